//! Path quality against the solver tolerance: for start/goal pairs on the TurtleBot3 map and
//! the synthetic office floors, the path at each tolerance against the path at 1e-6 (largest
//! distance of its waypoints from the reference polyline, length difference, clearance) and
//! the cycles it took. `cargo run -p wheelchair-planner --example tolerance_quality`.

use shared_types::map::GridMap;
use std::time::Instant;
use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::planner::{plan_path, PlannerConfig};
use wheelchair_planner::synthetic;

fn seg_dist(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
    let l2 = dx * dx + dy * dy;
    let t = if l2 > 0.0 {
        (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    (p[0] - a[0] - t * dx).hypot(p[1] - a[1] - t * dy)
}

/// Largest distance of any point of `a` from polyline `b`, both ways.
fn deviation(a: &[[f64; 2]], b: &[[f64; 2]]) -> f64 {
    let one = |a: &[[f64; 2]], b: &[[f64; 2]]| {
        a.iter()
            .map(|&p| {
                b.windows(2)
                    .map(|w| seg_dist(p, w[0], w[1]))
                    .fold(f64::INFINITY, f64::min)
            })
            .fold(0.0f64, f64::max)
    };
    one(a, b).max(one(b, a))
}

fn main() {
    let tb3 = GridMap::load_yaml(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/tb3_map.yaml"
    ))
    .expect("tb3 map");
    let office = synthetic::office(400, 400, 3);
    let big = synthetic::office(1200, 1000, 3);
    let cases: Vec<(&str, &GridMap, [f64; 2], [f64; 2])> = vec![
        ("tb3", &tb3, [-2.0, -0.5], [1.5, 0.5]),
        ("tb3", &tb3, [-2.0, -0.5], [0.5, 1.8]),
        ("office 400", &office, [1.0, 1.0], [17.0, 17.0]),
        ("office 400", &office, [1.0, 1.0], [18.0, 3.0]),
        ("office 1200x1000", &big, [1.0, 1.0], [55.0, 45.0]),
    ];
    for (name, map, start, goal) in cases {
        let cs = ConfigSpace::build(map, 0.20, true);
        let at = |tol: f64| {
            let cfg = PlannerConfig {
                tolerance: tol,
                max_sweeps: 100_000,
                ..Default::default()
            };
            let t0 = Instant::now();
            let out = plan_path(&cs, 1, start, goal, &cfg, &mut None);
            (out, t0.elapsed().as_secs_f64() * 1e3)
        };
        // The f32 field's residual floor is ~2e-7, so the reference is a 1e-6 solve (1e-4 and
        // 1e-5 paths already agree with it to the millimetre).
        let (reference, _) = at(1e-6);
        println!(
            "{name} {start:?} -> {goal:?}: status {:?}, reference length {:.3} m",
            reference.status, reference.length_m
        );
        for tol in [1e-1, 1e-2, 1e-3, 1e-4, 1e-5] {
            let (out, ms) = at(tol);
            let clear = cs.min_clearance_along(&out.points, 5.0);
            println!(
                "  tol {tol:.0e}: {:4} fine sweeps, {:7.1} ms, deviation {:.3} m, length {:+.4} m, clearance {clear:.3} m",
                out.sweeps,
                ms,
                deviation(&out.points, &reference.points),
                out.length_m - reference.length_m
            );
        }
    }
}
