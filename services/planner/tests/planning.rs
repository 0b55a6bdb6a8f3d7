//! End-to-end planning checks on the recorded TurtleBot3 map and on synthetic mazes and long
//! corridors: a path to every reachable goal, never closer than the robot radius to an
//! obstacle cell, `unreachable` for a walled-off goal, and the comparison with A* shortest
//! paths on the same configuration space (printed; run with `--nocapture` to see it).

use shared_types::map::GridMap;
use shared_types::msg::{PathStatus, CELL_MAX};
use wheelchair_planner::astar;
use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::harmonic::{self, SolverConfig};
use wheelchair_planner::path;
use wheelchair_planner::planner::{plan_path, PlanOutcome, PlannerConfig};
use wheelchair_planner::synthetic;

const RADIUS: f64 = 0.20;

fn tb3() -> GridMap {
    GridMap::load_yaml(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/tb3_map.yaml"
    ))
    .expect("tb3 map loads")
}

fn plan(cs: &ConfigSpace, start: [f64; 2], goal: [f64; 2]) -> PlanOutcome {
    plan_path(cs, 1, start, goal, &PlannerConfig::default(), &mut None)
}

/// Checks the physical safety fact on a path: every point (sampled every quarter cell) is at
/// least the robot radius from every obstacle cell, taken as a square. Returns the minimum.
fn assert_clear(cs: &ConfigSpace, points: &[[f64; 2]], what: &str) -> f64 {
    assert!(
        path::is_safe(cs, points),
        "{what}: a segment crosses a blocked cell"
    );
    let c = cs.min_clearance_along(points, 5.0);
    // The sampled minimum is within res/8 of the true one; the construction guarantees >= r,
    // so demand r exactly at the samples (no tolerance needed beyond float noise).
    assert!(
        c >= RADIUS - 1e-9,
        "{what}: clearance {c:.3} m < radius {RADIUS} m"
    );
    c
}

/// Harmonic vs A* on one start/goal pair; returns (length ratio, harmonic clearance, A*
/// clearance).
fn compare(cs: &ConfigSpace, start: [f64; 2], goal: [f64; 2], what: &str) -> (f64, f64, f64) {
    let out = plan(cs, start, goal);
    assert_eq!(out.status, PathStatus::Ok, "{what}: {:?}", out.status);
    assert!(out.converged, "{what}: solver did not converge");
    let first = out.points[0];
    let last = *out.points.last().unwrap();
    assert!(
        (first[0] - start[0]).hypot(first[1] - start[1]) < 1e-9,
        "{what}: path starts at the start"
    );
    assert!(
        (last[0] - goal[0]).hypot(last[1] - goal[1]) < 1e-9,
        "{what}: path ends at the goal"
    );
    let hc = assert_clear(cs, &out.points, what);
    let s = cs.grid.cell_of(start[0], start[1]).unwrap();
    let g = cs.grid.cell_of(goal[0], goal[1]).unwrap();
    let mut a = astar::shortest_path(cs, s, g).expect("A* finds the same goal");
    // Same endpoints as the harmonic path (A* runs between cell centres; both ends lie inside
    // their free cells, so the joined segments stay free).
    a.insert(0, start);
    a.push(goal);
    let ac = cs.min_clearance_along(&a, 5.0);
    let ratio = out.length_m / path::length_m(&a);
    println!(
        "{what:>28}: harmonic {:7.2} m clearance {:.3} m | A* {:7.2} m clearance {:.3} m | length ratio {:.3} | {} sweeps {:.0} ms",
        out.length_m,
        hc,
        path::length_m(&a),
        ac,
        ratio,
        out.sweeps,
        out.solve_ms
    );
    // A* is optimal on the 8-connected cell graph; a continuous path can be shorter than that
    // graph path by at most the octile-vs-Euclidean factor (1.082), so a ratio below 0.92
    // would mean the harmonic path cut through blocked space.
    // (Only meaningful once the path is long against a cell: on short paths the cell-centre
    // detours at both ends dominate.)
    if path::length_m(&a) > 1.0 {
        assert!(
            ratio > 0.92,
            "{what}: harmonic path shorter than possible: {ratio}"
        );
    }
    // Harmonic paths follow the middle of free space; in these maps that never costs more than
    // 60 % extra length (measured ratios are printed above).
    assert!(
        ratio < 1.6,
        "{what}: harmonic path {ratio:.2} x the shortest"
    );
    (ratio, hc, ac)
}

#[test]
fn tb3_map_paths_reach_every_sampled_goal_with_clearance() {
    let map = tb3();
    let cs = ConfigSpace::build(&map, RADIUS, true);
    // Sample free cells of the start's component on a coarse lattice as goals.
    let start = [-2.0, -0.5];
    let s = cs.grid.cell_of(start[0], start[1]).unwrap();
    assert!(
        cs.is_free(s.0 as i64, s.1 as i64),
        "start must be in free C-space"
    );
    let mut n = 0;
    let mut ratios = Vec::new();
    let mut gain = Vec::new();
    for j in (0..cs.height()).step_by(23) {
        for i in (0..cs.width()).step_by(23) {
            if !cs.is_free(i as i64, j as i64) || astar::shortest_path(&cs, s, (i, j)).is_none() {
                continue;
            }
            let (x, y) = cs.grid.center_of(i, j);
            let (r, hc, ac) = compare(&cs, start, [x, y], &format!("tb3 goal ({x:.2},{y:.2})"));
            ratios.push(r);
            gain.push(hc - ac);
            n += 1;
        }
    }
    assert!(n >= 8, "only {n} reachable sample goals on the tb3 map");
    let mean = ratios.iter().sum::<f64>() / n as f64;
    let mean_gain = gain.iter().sum::<f64>() / n as f64;
    println!(
        "tb3: {n} goals, mean length ratio {mean:.3}, mean clearance gain over A* {mean_gain:.3} m"
    );
    // The point of the harmonic field: on average more clearance than the shortest path.
    assert!(
        mean_gain > 0.0,
        "harmonic paths should clear obstacles by more than A*"
    );
}

#[test]
fn maze_paths_reach_every_cell_and_keep_clearance() {
    // Passages 20 cells (1.0 m) wide: 10 free C-space cells after the 0.27 m dilation.
    let (p, w) = (20, 2);
    let map = synthetic::maze(8, 8, p, w, 7);
    let cs = ConfigSpace::build(&map, RADIUS, true);
    let start = synthetic::maze_cell_centre(0, 0, p, w);
    let mut gains = Vec::new();
    for (a, b) in [(7, 7), (7, 0), (0, 7), (3, 4), (5, 2)] {
        let goal = synthetic::maze_cell_centre(a, b, p, w);
        let (_, hc, ac) = compare(&cs, start, goal, &format!("maze cell ({a},{b})"));
        gains.push(hc - ac);
    }
    assert!(gains.iter().sum::<f64>() >= 0.0);
}

#[test]
fn long_corridor_600_by_10_free_cells_is_planned_end_to_end() {
    // Map corridor 20 cells wide: the 5 cells next to each wall are within the dilation
    // (5.41 cells), leaving exactly 10 free C-space cells across.
    let map = synthetic::corridor(620, 20);
    let cs = ConfigSpace::build(&map, RADIUS, true);
    let across = (0..24).filter(|&j| cs.is_free(300, j)).count();
    assert_eq!(across, 10, "free C-space width");
    let along = (0..624).filter(|&i| cs.is_free(i, 11)).count();
    assert!(along >= 600, "free C-space length {along}");
    let y = 0.05 * 12.0;
    let start = [0.05 * 10.0, y];
    let goal = [0.05 * 612.0, y];
    let (ratio, _, _) = compare(&cs, start, goal, "corridor 600x10");
    // A straight corridor: the path is straight, within 1 % of the shortest.
    assert!(ratio < 1.01, "{ratio}");
}

#[test]
fn plain_f64_iteration_goes_flat_in_a_long_corridor_but_log_space_does_not() {
    let map = synthetic::corridor(620, 20);
    let cs = ConfigSpace::build(&map, RADIUS, true);
    let goal = (612u32, 12u32);
    let pot = harmonic::solve(&cs, goal, &SolverConfig::default(), None);
    assert!(pot.converged);
    // ln ψ must strictly increase towards the goal all along the corridor centre line.
    for i in 11..611 {
        let (a, b) = (pot.log_psi_at(i, 12), pot.log_psi_at(i + 1, 12));
        assert!(b > a, "no gradient at column {i}: {a} vs {b}");
    }
    // The far end is ~170 nats down: ψ ~ 1e-74, far below what 1 - φ can represent.
    let far = pot.log_psi_at(11, 12);
    assert!(far < -100.0, "{far}");
    // The seed's φ = 1 - ψ, in f64, started from the exact solution: beyond about a hundred
    // cells from the goal φ rounds to exactly 1 and the gradient vanishes.
    let phi: Vec<f64> = pot.log_psi.iter().map(|u| 1.0 - u.exp()).collect();
    let plain = harmonic::solve_plain(
        &cs,
        goal,
        1e-12,
        3,
        std::time::Duration::from_secs(5),
        Some(&phi),
    );
    let w = cs.width() as usize;
    let flat_from = (11..612usize)
        .rev()
        .find(|&i| plain.phi[12 * w + i] == 1.0 && plain.phi[12 * w + i + 1] == 1.0)
        .expect("plain φ goes flat somewhere");
    let dist = 612 - flat_from;
    println!("plain f64 φ flat from {dist} cells before the goal");
    assert!(
        (60..250).contains(&dist),
        "flat after {dist} cells (expected about a hundred)"
    );
}

#[test]
fn walled_off_goal_is_unreachable_and_bad_goals_get_a_status() {
    // A room split in two by a full wall.
    let mut map = GridMap::unknown(120, 80, 0.05, 0.0, 0.0);
    map.cells.fill(0);
    for j in 0..80 {
        for i in 58..62 {
            let k = map.index(i, j);
            map.cells[k] = CELL_MAX;
        }
    }
    let cs = ConfigSpace::build(&map, RADIUS, true);
    let start = [1.0, 2.0];
    assert_eq!(plan(&cs, start, [5.0, 2.0]).status, PathStatus::Unreachable);
    assert_eq!(plan(&cs, start, [2.0, 3.0]).status, PathStatus::Ok);
    assert_eq!(
        plan(&cs, start, [30.0, 2.0]).status,
        PathStatus::GoalOutsideMap
    );
    assert_eq!(
        plan(&cs, start, [f64::NAN, 2.0]).status,
        PathStatus::GoalOutsideMap
    );
    assert_eq!(
        plan(&cs, start, [2.99, 2.0]).status,
        PathStatus::GoalInObstacle
    );
    assert_eq!(
        plan(&cs, [3.0, 2.0], [1.0, 1.0]).status,
        PathStatus::StartInObstacle
    );
    // Goal 0.15 m from the wall face: inside the dilation, snapped to free space.
    let near = plan(&cs, start, [2.75, 2.0]);
    assert_eq!(near.status, PathStatus::Ok);
    assert_clear(&cs, &near.points, "snapped goal");
    // Unknown space: a goal in it is in an obstacle when unknown cells block.
    let mut m2 = map.clone();
    for j in 0..80 {
        for i in 0..20 {
            let k = m2.index(i, j);
            m2.cells[k] = 255;
        }
    }
    let cs2 = ConfigSpace::build(&m2, RADIUS, true);
    assert_eq!(
        plan(&cs2, start.map(|v| v + 1.0), [0.3, 2.0]).status,
        PathStatus::GoalInObstacle
    );
}

#[test]
fn warm_start_after_a_small_map_change_needs_fewer_sweeps() {
    let map = synthetic::office(400, 400, 3);
    let cs = ConfigSpace::build(&map, RADIUS, true);
    let start = [3.0, 3.0];
    let goal_c = cs.grid.cell_of(17.0, 17.0).unwrap();
    let goal = {
        let (x, y) = cs.grid.center_of(goal_c.0, goal_c.1);
        [x, y]
    };
    let cfg = PlannerConfig::default();
    let mut cache = None;
    let cold = plan_path(&cs, 1, start, goal, &cfg, &mut cache);
    assert_eq!(cold.status, PathStatus::Ok);
    // The start moves only: the field is reused, no sweeps.
    let moved = plan_path(&cs, 1, [3.2, 3.1], goal, &cfg, &mut cache);
    assert!(moved.reused_field && moved.sweeps == 0);
    // A small box appears somewhere: warm start.
    let mut m2 = map.clone();
    for j in 200..206 {
        for i in 100..106 {
            let k = m2.index(i, j);
            m2.cells[k] = CELL_MAX;
        }
    }
    let cs2 = ConfigSpace::build(&m2, RADIUS, true);
    let warm = plan_path(&cs2, 2, start, goal, &cfg, &mut cache);
    assert_eq!(warm.status, PathStatus::Ok);
    assert!(warm.warm_started && warm.converged);
    let fresh = plan_path(&cs2, 2, start, goal, &cfg, &mut None);
    println!(
        "cold {} sweeps, warm {} sweeps, fresh on new map {} sweeps",
        cold.sweeps, warm.sweeps, fresh.sweeps
    );
    // Multigrid cycles are set by the residual reduction, not by how far the error reaches,
    // and a new box puts an O(1) relative residual next to it either way; what the warm start
    // saves is the Newton phase that corrects the geodesic guess (measured: 15 vs 27 sweeps, with
    // the previous field corrected by the change of the geodesic guess).
    assert!(
        warm.sweeps < fresh.sweeps,
        "warm {} vs fresh {}",
        warm.sweeps,
        fresh.sweeps
    );
    // Same field to within the tolerance, so the same path (to well under a cell, 5 cm).
    assert_eq!(warm.points.len(), fresh.points.len());
    let worst = warm
        .points
        .iter()
        .zip(&fresh.points)
        .map(|(a, b)| (a[0] - b[0]).hypot(a[1] - b[1]))
        .fold(0.0f64, f64::max);
    assert!(worst < 0.01, "warm and fresh paths differ by {worst} m");
}

/// Two solver threads (the split smoothing passes, the split decay rates, the structure built
/// alongside the Dijkstra, the kept second thread) give the same ln ψ, to the bit, as one on
/// the recorded map and a maze, cold and warm-started (on the warm path nothing is built
/// alongside the guess, so both orders are exercised), with goals on either side of the
/// smoothing pass's cut.
#[test]
fn two_solver_threads_give_the_same_field_as_one_on_the_recorded_map_and_a_maze() {
    let tb3 = ConfigSpace::build(&tb3(), RADIUS, true);
    let maze = ConfigSpace::build(&synthetic::maze(6, 6, 20, 2, 3), RADIUS, true);
    let maze_goal = synthetic::maze_cell_centre(5, 4, 20, 2);
    let cases = [
        ("tb3 (1.5, 0.5)", &tb3, [1.5, 0.5]),
        ("tb3 (-0.78, -1.92)", &tb3, [-0.78, -1.92]),
        ("maze (5, 4)", &maze, maze_goal),
    ];
    let bits = |p: &harmonic::Potential| p.log_psi.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
    for (what, cs, goal) in cases {
        let g = cs.grid.cell_of(goal[0], goal[1]).expect("goal on the map");
        assert!(
            cs.is_free(g.0 as i64, g.1 as i64),
            "{what}: goal must be free"
        );
        let solve = |threads: u32, warm: Option<&harmonic::Potential>| {
            let cfg = SolverConfig {
                threads,
                ..Default::default()
            };
            harmonic::solve(cs, g, &cfg, warm)
        };
        let (one, two) = (solve(1, None), solve(2, None));
        assert!(
            one.converged && one.cycles >= 2,
            "{what}: a trivial solve tests nothing"
        );
        assert_eq!((one.sweeps, one.cycles), (two.sweeps, two.cycles), "{what}");
        assert!(bits(&one) == bits(&two), "{what}: ln psi differs (cold)");
        let (one_w, two_w) = (solve(1, Some(&one)), solve(2, Some(&one)));
        assert!(one_w.warm_started && two_w.warm_started);
        assert!(
            bits(&one_w) == bits(&two_w),
            "{what}: ln psi differs (warm)"
        );
    }
}
