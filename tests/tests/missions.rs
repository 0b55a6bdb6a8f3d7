//! `wheelchair sim` missions on real maps, each reached with no collision (as judged by
//! `wheelchair-world` from the true trajectory: the chair's 0.25 m footprint never touches an
//! occupied cell), no service restarted, and exit 0 (the shared [`wheelchair_tests::mission`]).
//!
//! * The TurtleBot3 arena (`tests/data/tb3_map.yaml`, a SLAM map of a hexagonal arena with a
//!   3 x 3 grid of pillars and 0.8 m gaps): three pairs through the gaps, along a row, up a
//!   column, and from one side region to the other with a change of row (the controller's
//!   crawl along the clear arc to the path, `obstacle::detour_kappa`, takes the gap's mouth).
//! * nav2's warehouse (`tests/data/maps/warehouse.yaml`, 1006 x 1674 cells at 0.03 m): a 44 m
//!   trip from the south-west corner to the middle of the north half. Its whole-floor solve
//!   takes most of a second, on the planner's worker thread: the planner's longest Health gap
//!   must stay under 200 ms and its CPU share low.
//! * A real furnished house (`tests/data/maps/small-house.yaml`, 500 x 500 cells at 0.05 m):
//!   from one end of the house to the other, through the rooms.
//!
//! The test harness runs up to two of these at once (2 cores): each mission uses a few percent
//! of a core, and they assert outcomes, not timings.

use wheelchair_tests::data_dir;

/// One mission on the arena (90 s of navigation at most).
fn mission(start: &str, goal: &str) -> serde_json::Value {
    wheelchair_tests::mission("tb3", &data_dir().join("tb3_map.yaml"), start, goal, 90)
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

/// The planner's Health must never pause for long: its loop publishes every 100 ms while the
/// worker thread solves. 200 ms leaves room for this host's own stalls (README).
fn assert_planner_never_blocked(r: &serde_json::Value) {
    let gap = r["longest_health_gap_ms"]["planner"].as_f64();
    assert!(
        gap.is_some_and(|g| g < 200.0),
        "planner Health gap {gap:?} ms: {r}"
    );
}

#[test]
fn a_44_m_trip_across_the_warehouse_is_reached_and_the_planner_never_blocks() {
    let world = data_dir().join("maps/warehouse.yaml");
    let r = wheelchair_tests::mission("warehouse", &world, "-12,-22,1.5708", "0,16", 360);
    assert_planner_never_blocked(&r);
    // One solve per goal, not one per grid: a small share of a core over the trip.
    let cpu = r["cpu_percent"]["planner"].as_f64().unwrap_or(f64::NAN);
    assert!(cpu < 5.0, "planner {cpu} % of a core: {r}");
    assert!(
        r["path_length_m"].as_f64().is_some_and(|l| l > 40.0),
        "a trip of at least 40 m: {r}"
    );
}

#[test]
fn a_trip_through_the_small_house_is_reached_and_the_planner_never_blocks() {
    let world = data_dir().join("maps/small-house.yaml");
    let r = wheelchair_tests::mission("house", &world, "7.62,-2.82,0", "-8.38,-0.47", 240);
    assert_planner_never_blocked(&r);
}
