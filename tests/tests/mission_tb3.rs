//! `wheelchair sim` on the TurtleBot3 arena (`tests/data/tb3_map.yaml`, a SLAM map of a
//! hexagonal arena with a 3 x 3 grid of pillars and 0.8 m gaps between them): three start and
//! goal pairs, each reached without a collision as judged by `wheelchair-world` from the true
//! trajectory (the chair's 0.25 m footprint never touches an occupied cell).
//!
//! The pairs cross the pillar grid through its gaps: along a row, up a column, and from one
//! side region to the other with a change of row. The third stood for good now and then (a CI
//! run stood 0.8 m from its start for 86 s) until the controller learnt to crawl along the
//! clear arc to the path when the law's own arc grazed a pillar at a gap's mouth
//! (`obstacle::detour_kappa`). Turning round a pillar inside the grid, e.g. (2.1, -0.3, π) ->
//! (-1.9, 0.55), is reached in most runs but not all: see the README.

use std::time::Duration;
use wheelchair_tests::{data_dir, TestEnv};

/// Runs one mission and returns its report; panics with the sim's stderr if it does not end.
fn mission(start: &str, goal: &str) -> serde_json::Value {
    let mut env = TestEnv::new("tb3");
    let report = env.dir.path().join("report.json");
    let run_dir = env.dir.path().join("run");
    let world = data_dir().join("tb3_map.yaml");
    let start_arg = format!("--start={start}");
    let goal_arg = format!("--goal={goal}");
    env.spawn(
        "sim",
        "wheelchair",
        &[
            "sim",
            "--world",
            world.to_str().unwrap(),
            &start_arg,
            &goal_arg,
            "--timeout",
            "90",
            "--report",
            report.to_str().unwrap(),
            "--run-dir",
            run_dir.to_str().unwrap(),
        ],
    );
    let status = env.wait_exit("sim", Duration::from_secs(150));
    let text = std::fs::read_to_string(&report).unwrap_or_else(|e| {
        panic!(
            "{start} -> {goal}: no report ({e}, exit {status:?}); sim stderr: {}",
            env.stderr("sim")
        )
    });
    let r: serde_json::Value = serde_json::from_str(&text).expect("report JSON");
    eprintln!(
        "{start} -> {goal}: reached {} in {:.1} s, collisions {}, min clearance {:.3} m, \
         tracking RMSE {:.3} m, localization RMSE {:.3} m",
        r["reached"],
        r["time_s"].as_f64().unwrap_or(f64::NAN),
        r["collisions"],
        r["min_clearance_m"].as_f64().unwrap_or(f64::NAN),
        r["tracking_rmse_m"].as_f64().unwrap_or(f64::NAN),
        r["localization_rmse_m"].as_f64().unwrap_or(f64::NAN),
    );
    assert_eq!(
        r["collisions"], 0,
        "{start} -> {goal}: the footprint touched a wall: {r}"
    );
    assert!(
        r["min_clearance_m"].as_f64().is_some_and(|c| c > 0.0),
        "{start} -> {goal}: no clearance left: {r}"
    );
    assert_eq!(
        r["reached"],
        true,
        "{start} -> {goal}: goal not reached: {r}; sim stderr: {}",
        env.stderr("sim")
    );
    assert!(status.success(), "{start} -> {goal}: sim exit {status:?}");
    r
}

#[test]
fn three_start_and_goal_pairs_across_the_pillar_grid_are_reached_without_collision() {
    // One after the other: each mission loads the machine like the robot's computer.
    for (start, goal) in [
        // Along the upper row of gaps, west to east.
        ("-2.0,0.55,0", "2.0,0.55"),
        // Up the right column of gaps, south to north.
        ("0.55,-1.9,1.5708", "0.55,1.9"),
        // From the west side region to the east one, changing to the lower row.
        ("-2.2,0.0,0", "1.9,-0.55"),
    ] {
        mission(start, goal);
    }
}
