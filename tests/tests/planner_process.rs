//! The planner binary as a process: grid, pose and goals fed from this test through the
//! runtime; every outcome comes back as a Path with a status. Also the offline `plan`
//! subcommand and `check-config`.

use shared_types::map::GridMap;
use shared_types::msg::{OccupancyGrid, PoseEstimate};
use shared_types::time::monotonic_ns;
use shared_types::{topics, PathStatus};
use std::time::Duration;
use wheelchair_runtime::Publisher;
use wheelchair_tests::feed::tracking_pose;
use wheelchair_tests::process::{assert_exit_code, assert_success};
use wheelchair_tests::{data_dir, wait_for, TestEnv};

const WAIT: Duration = Duration::from_secs(30);

/// Publishes `map` as grid version 1 and a tracking pose at `(x, y)` facing +x: what the
/// planner needs before it plans (the same version again is a no-op for it).
fn feed_map_and_pose(
    grid_pub: &Publisher<OccupancyGrid>,
    pose_pub: &Publisher<PoseEstimate>,
    map: &GridMap,
    (x, y): (f64, f64),
) {
    grid_pub
        .publish(None, monotonic_ns(), |g| {
            map.write_into(g).unwrap();
            g.version = 1;
        })
        .unwrap();
    pose_pub
        .publish(None, monotonic_ns(), |p| tracking_pose(p, x, y, 0.0))
        .unwrap();
}

#[test]
fn planner_answers_goals_with_paths_and_statuses() {
    let mut env = TestEnv::new("plan_run");
    let rt = env.runtime("planner_test");
    let grid_pub = rt.publisher(&topics::GRID).unwrap();
    let pose_pub = rt.publisher(&topics::POSE).unwrap();
    let goal_pub = rt.publisher(&topics::GOAL).unwrap();
    let path_sub = rt.subscriber(&topics::PATH).unwrap();
    env.spawn("planner", "wheelchair-planner", &["run"]);

    let map = GridMap::load_yaml(data_dir().join("tb3_map.yaml")).unwrap();
    let feed = || feed_map_and_pose(&grid_pub, &pose_pub, &map, (-2.0, -0.5));
    let send_goal = |id: u64, x: f64, y: f64, cancel: u8| {
        goal_pub
            .publish(None, monotonic_ns(), |g| {
                g.goal_id = id;
                g.x = x;
                g.y = y;
                g.theta = 0.0;
                g.has_theta = 0;
                g.cancel = cancel;
                g._pad = [0; 6];
            })
            .unwrap();
    };
    // Sends grid, pose and goal `id` every half second (the planner may connect after the
    // first send; the same grid version and goal id again are no-ops for it) until a path for
    // goal `id` arrives; returns (status, count, first, last).
    let answer = |id: u64, x: f64, y: f64, cancel: u8| {
        let mut last_send: Option<std::time::Instant> = None;
        wait_for(WAIT, &format!("a path for goal {id}"), || {
            if last_send.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
                feed();
                send_goal(id, x, y, cancel);
                last_send = Some(std::time::Instant::now());
            }
            let mut found = None;
            while let Some(p) = path_sub.take().unwrap() {
                if p.goal_id == id {
                    let pts = p.points();
                    found = Some((
                        p.status(),
                        p.count,
                        pts.first().copied(),
                        pts.last().copied(),
                    ));
                }
            }
            found
        })
    };
    let (status, count, first, last) = answer(1, 1.5, 1.0, 0);
    assert_eq!(
        status,
        PathStatus::Ok,
        "planner stderr: {}",
        env.stderr("planner")
    );
    assert!(count > 10, "{count} waypoints");
    let (first, last) = (first.unwrap(), last.unwrap());
    assert!(
        (first[0] + 2.0).hypot(first[1] + 0.5) < 1e-6,
        "starts at the pose: {first:?}"
    );
    // (1.5, 1.0) lies in the dilation zone of a pillar: the goal snaps to free space within
    // the configured 0.30 m.
    assert!(
        (last[0] - 1.5).hypot(last[1] - 1.0) <= 0.30,
        "ends at the goal: {last:?}"
    );

    assert_eq!(answer(2, f64::NAN, 0.0, 0).0, PathStatus::GoalOutsideMap);
    assert_eq!(answer(3, 50.0, 0.0, 0).0, PathStatus::GoalOutsideMap);
    // Far outside the arena but on the map: unknown space (obstacle by default).
    assert_eq!(answer(4, -8.0, -8.0, 0).0, PathStatus::GoalInObstacle);
    let (status, count, _, _) = answer(5, 0.0, 0.0, 1);
    assert_eq!(status, PathStatus::NoGoal);
    assert_eq!(count, 0);
    assert!(
        env.child("planner").try_wait().unwrap().is_none(),
        "planner died: {}",
        env.stderr("planner")
    );
}

#[test]
fn offline_plan_prints_json_and_draws_a_png() {
    let env = TestEnv::new("plan_cli");
    let png = env.dir.path().join("plan.png");
    let out = env
        .command("wheelchair-planner")
        .args(["plan", "--map"])
        .arg(data_dir().join("tb3_map.yaml"))
        .args(["--start", "-2,-0.5", "--goal", "1.5,1.0", "--json", "--png"])
        .arg(&png)
        .output()
        .unwrap();
    assert_success(&out);
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["status"], "ok");
    // Straight-line distance is 3.8 m; the path bends around one pillar row.
    let len = v["length_m"].as_f64().unwrap();
    assert!((3.8..6.0).contains(&len), "{len}");
    assert!(v["min_clearance_m"].as_f64().unwrap() >= 0.20);
    assert!(v["iterations"].as_u64().unwrap() > 0);
    assert!(v["solve_ms"].as_f64().is_some());
    let bytes = std::fs::read(&png).unwrap();
    assert_eq!(&bytes[1..4], b"PNG");

    let bad = env
        .command("wheelchair-planner")
        .args(["plan", "--map"])
        .arg(data_dir().join("tb3_map.yaml"))
        .args(["--start", "-2,-0.5", "--goal", "-8,-8", "--json"])
        .output()
        .unwrap();
    assert!(bad.status.success());
    let v: serde_json::Value = serde_json::from_slice(&bad.stdout).unwrap();
    assert_eq!(v["status"], "goal_in_obstacle");
}

#[test]
fn check_config_accepts_the_fragment_and_names_a_bad_key() {
    let env = TestEnv::new("plan_cfg");
    let fragment =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../services/planner/config.toml");
    env.assert_config_accepted("wheelchair-planner", &fragment);
    let bad_path = env.dir.path().join("bad.toml");
    std::fs::write(&bad_path, "[planner]\nrobot_radius = 0.3\n").unwrap();
    let err = assert_exit_code(&env.check_config("wheelchair-planner", &bad_path), 2);
    assert!(
        err.contains("robot_radius") && err.contains("bad.toml"),
        "{err}"
    );
    std::fs::write(&bad_path, "[planner]\nsor_omega = 2.5\n").unwrap();
    let bad = env.check_config("wheelchair-planner", &bad_path);
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("sor_omega"));
}

/// On nav2's warehouse (1006 x 1674 cells, a whole-floor solve of most of a second) the
/// planner's loop keeps publishing Health, saying `planning`, while the worker solves; and the
/// goals that can have no path are answered through `wheelchair goal` with their status: one in
/// a closed room (`unreachable`, by the flood fill, no solve), one on a wall
/// (`goal_in_obstacle`), one off the map (`goal_outside_map`).
#[test]
fn on_the_warehouse_health_flows_while_solving_and_bad_goals_get_their_status() {
    let mut env = TestEnv::new("plan_wh");
    let rt = env.runtime("planner_test");
    let grid_pub = rt.publisher(&topics::GRID).unwrap();
    let pose_pub = rt.publisher(&topics::POSE).unwrap();
    let goal_pub = rt.publisher(&topics::GOAL).unwrap();
    let path_sub = rt.subscriber(&topics::PATH).unwrap();
    let health = rt.subscriber(&topics::health("planner")).unwrap();
    env.spawn("planner", "wheelchair-planner", &["run"]);

    let mut map = GridMap::load_yaml(data_dir().join("maps/warehouse.yaml")).unwrap();
    // A closed 2 m room of walls on the open floor round (-12, -15).
    let (ci, cj) = map.cell_of(-12.0, -15.0).unwrap();
    for j in cj - 33..=cj + 33 {
        for i in ci - 33..=ci + 33 {
            if j.abs_diff(cj) == 33 || i.abs_diff(ci) == 33 {
                let k = map.index(i, j);
                map.cells[k] = shared_types::msg::CELL_MAX;
            }
        }
    }
    let feed = || feed_map_and_pose(&grid_pub, &pose_pub, &map, (-12.0, -22.0));
    // The planner may connect after the first send: feed until it reports a map.
    wait_for(WAIT, "the planner to take the warehouse map", || {
        feed();
        std::thread::sleep(Duration::from_millis(100));
        let mut running = None;
        while let Some(h) = health.take().unwrap() {
            running = (h.state() == shared_types::ServiceState::Running).then_some(());
        }
        running
    });
    // Until the path comes: every Health's send time, and whether one said "planning". The
    // goal, the grid and the pose go out every half second (the same goal and grid version
    // again are no-ops for the planner) in case a subscriber connected after the first send.
    let (mut last_sent, mut longest_gap_ns, mut said_planning) = (0u64, 0u64, false);
    let mut goal_sent: Option<std::time::Instant> = None;
    let status = wait_for(Duration::from_secs(60), "the path to (0, 16)", || {
        if goal_sent.is_none_or(|t| t.elapsed() > Duration::from_millis(500)) {
            feed();
            goal_pub
                .publish(None, monotonic_ns(), |g| {
                    g.goal_id = 1;
                    g.x = 0.0;
                    g.y = 16.0;
                })
                .unwrap();
            goal_sent = Some(std::time::Instant::now());
        }
        while let Some(h) = health.take().unwrap() {
            if last_sent > 0 {
                longest_gap_ns = longest_gap_ns.max(h.header.sent_ns.saturating_sub(last_sent));
            }
            last_sent = h.header.sent_ns;
            said_planning |= shared_types::msg::read_str(&h.text) == "planning";
        }
        let mut found = None;
        while let Some(p) = path_sub.take().unwrap() {
            if p.goal_id == 1 {
                found = Some(p.status());
            }
        }
        found
    });
    assert_eq!(status, PathStatus::Ok, "{}", env.stderr("planner"));
    assert!(said_planning, "Health never said planning during the solve");
    // The supervisor kills a planner that is silent for 1 s; its loop publishes every 100 ms.
    assert!(
        longest_gap_ns < 1_000_000_000,
        "Health paused for {} ms during the solve",
        longest_gap_ns / 1_000_000
    );
    for (x, y, says) in [
        ("-12", "-15", "unreachable"),
        ("-12", "-14.005", "goal_in_obstacle"),
        ("100", "100", "goal_outside_map"),
    ] {
        let out = env
            .command("wheelchair")
            .args(["goal", "--", x, y])
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "goal ({x}, {y}) has no path");
        assert!(
            err.contains(&format!("the planner says {says}")),
            "goal ({x}, {y}): {err}"
        );
    }
    assert!(
        env.child("planner").try_wait().unwrap().is_none(),
        "planner died: {}",
        env.stderr("planner")
    );
}
