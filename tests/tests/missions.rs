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

/// nav2's depot with its speed and keepout masks (`tests/data/maps/depot_speed.yaml`,
/// `depot_keepout.yaml`, read as nav2's tests read them: percent, base 100, multiplier -1): a
/// trip from one side of a rack to the other, both ends in a 75 % speed zone. The straight way
/// (5.2 m) runs through the rack's keepout zone; the planned one goes round it (9.4 m).
#[test]
fn a_depot_trip_keeps_to_the_speed_zones_and_out_of_the_keepout_zones() {
    use shared_types::masks::{KeepoutMask, SpeedMask, SpeedUnit};
    use shared_types::msg::TruthPose;
    use std::time::{Duration, Instant};
    use wheelchair_runtime::Subscriber;
    use wheelchair_tests::mission::{spawn_sim, MissionBounds};

    let maps = data_dir().join("maps");
    let (speed_path, keepout_path) = (
        maps.join("depot_speed.yaml"),
        maps.join("depot_keepout.yaml"),
    );
    let speed = SpeedMask::load(&speed_path, 100.0, -1.0, SpeedUnit::Percent).unwrap();
    let keepout = KeepoutMask::load(&keepout_path).unwrap();
    let top = MissionBounds::of_sim_config().reference_speed_m_s;
    let (start, goal) = ([15.8, 12.0], [19.0, 9.0]);
    assert!(
        speed.limit_at(start[0], start[1], top).is_some() && !keepout.contains(goal[0], goal[1])
    );

    let mut env = wheelchair_tests::TestEnv::new("zones");
    let rt = env.runtime("zones-probe");
    let truth: Subscriber<TruthPose> = rt.subscriber(&shared_types::topics::TRUTH_POSE).unwrap();
    let report = env.dir.path().join("report.json");
    let run_dir = env.dir.path().join("run");
    let world = maps.join("depot.yaml");
    let args = [
        "--world",
        world.to_str().unwrap(),
        "--start=15.8,12.0,0",
        "--goal=19.0,9.0",
        "--speed-mask",
        speed_path.to_str().unwrap(),
        "--keepout-mask",
        keepout_path.to_str().unwrap(),
    ];
    spawn_sim(&mut env, &args, 150, Some(&report), &run_dir);
    // Every true pose until the sim exits (bounded: its timeout plus two minutes).
    let (mut samples, mut in_keepout, mut over_limit) = (0u32, Vec::new(), Vec::new());
    let (mut in_zone, mut max_ratio) = (0u32, 0.0f64);
    let deadline = Instant::now() + Duration::from_secs(150 + 120);
    let status = loop {
        while let Ok(Some(t)) = truth.take() {
            samples += 1;
            if keepout.contains(t.x, t.y) {
                in_keepout.push((t.x, t.y));
            }
            if let Some(limit) = speed.limit_at(t.x, t.y, top) {
                in_zone += 1;
                max_ratio = max_ratio.max(t.v.abs() / limit);
                if t.v.abs() > 1.05 * limit {
                    over_limit.push((t.x, t.y, t.v, limit));
                }
            }
        }
        if let Some(s) = env.child("sim").try_wait().unwrap() {
            break s;
        }
        assert!(Instant::now() < deadline, "the depot sim did not end");
        std::thread::sleep(Duration::from_millis(5));
    };
    let r: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&report).unwrap_or_default())
            .unwrap_or_else(|e| panic!("no report ({e}); sim stderr: {}", env.stderr("sim")));
    eprintln!(
        "depot zones: {samples} true poses, {in_zone} in a speed zone, fastest {:.0} % of the \
         zone's limit, {} in a keepout zone; reached {} in {} s over {} m",
        max_ratio * 100.0,
        in_keepout.len(),
        r["reached"],
        r["time_s"],
        r["path_length_m"]
    );
    assert_eq!(
        r["reached"],
        true,
        "not reached: {r}; {}",
        env.stderr("sim")
    );
    assert_eq!(r["collisions"], 0, "{r}");
    assert!(status.success(), "sim exit {status:?}");
    assert!(
        r["path_length_m"].as_f64().is_some_and(|l| l > 7.0),
        "the path did not go round the rack's keepout zone: {r}"
    );
    assert!(
        samples > 1000 && in_zone > 500,
        "{samples} samples, {in_zone} in a zone"
    );
    assert!(
        in_keepout.is_empty(),
        "{} true poses inside a keepout cell, first {:?}",
        in_keepout.len(),
        in_keepout.first()
    );
    assert!(
        over_limit.is_empty(),
        "{} true poses faster than their zone's limit + 5 %, first (x, y, v, limit) {:?}",
        over_limit.len(),
        over_limit.first()
    );
}
