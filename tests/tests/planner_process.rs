//! The planner binary as a process: grid, pose and goals fed from this test through the
//! runtime; every outcome comes back as a Path with a status. Also the offline `plan`
//! subcommand and `check-config`.

use shared_types::map::GridMap;
use shared_types::time::monotonic_ns;
use shared_types::{topics, PathStatus, PoseStatus};
use std::time::Duration;
use wheelchair_tests::{data_dir, wait_for, TestEnv};

const WAIT: Duration = Duration::from_secs(30);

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
    let feed = || {
        grid_pub
            .publish(None, monotonic_ns(), |g| {
                map.write_into(g).unwrap();
                g.version = 1;
            })
            .unwrap();
        pose_pub
            .publish(None, monotonic_ns(), |p| {
                p.x = -2.0;
                p.y = -0.5;
                p.theta = 0.0;
                p.covariance = [0.0; 9];
                p.status = PoseStatus::Tracking as u8;
                p.particles = 0;
            })
            .unwrap();
    };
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
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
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
    let ok = env
        .command("wheelchair-planner")
        .args(["check-config", "--config"])
        .arg(&fragment)
        .output()
        .unwrap();
    assert!(
        ok.status.success(),
        "{}",
        String::from_utf8_lossy(&ok.stderr)
    );
    let bad_path = env.dir.path().join("bad.toml");
    std::fs::write(&bad_path, "[planner]\nrobot_radius = 0.3\n").unwrap();
    let bad = env
        .command("wheelchair-planner")
        .args(["check-config", "--config"])
        .arg(&bad_path)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(
        err.contains("robot_radius") && err.contains("bad.toml"),
        "{err}"
    );
    std::fs::write(&bad_path, "[planner]\nsor_omega = 2.5\n").unwrap();
    let bad = env
        .command("wheelchair-planner")
        .args(["check-config", "--config"])
        .arg(&bad_path)
        .output()
        .unwrap();
    assert_eq!(bad.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&bad.stderr).contains("sor_omega"));
}
