//! The localizer binary as a process: config checking, tracking from a configured pose on a
//! static map with scans and odometry fed from this test, and a restart (kill -9) that resumes
//! from the saved pose instead of starting global localization again.

use shared_types::geometry::obstacle_distance_m;
use shared_types::map::GridMap;
use shared_types::time::monotonic_ns;
use shared_types::{topics, PoseStatus};
use std::time::Duration;
use wheelchair_tests::feed::publish_standing;
use wheelchair_tests::process::assert_exit_code;
use wheelchair_tests::{bin, data_dir, wait_for, TestEnv};

/// The free cell farthest from any obstacle in the tb3 map: a pose with a clear view.
fn open_spot(map: &GridMap) -> (f64, f64) {
    let d = obstacle_distance_m(map);
    let k = (0..d.len())
        .filter(|&k| GridMap::is_free_value(map.cells[k]))
        .max_by(|&a, &b| d[a].total_cmp(&d[b]))
        .unwrap();
    map.center_of(k as u32 % map.width, k as u32 / map.width)
}

#[test]
fn check_config_accepts_the_fragment_and_names_a_bad_key() {
    let env = TestEnv::new("loc_cfg");
    let fragment =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../services/localizer/config.toml");
    env.assert_config_accepted("wheelchair-localizer", &fragment);
    let bad = env.dir.path().join("bad.toml");
    std::fs::write(&bad, "[localizer]\nbeamz = 30\n").unwrap();
    let err = assert_exit_code(&env.check_config("wheelchair-localizer", &bad), 2);
    assert!(err.contains("beamz") && err.lines().count() == 1, "{err}");
    std::fs::write(&bad, "[localizer]\nkld_delta = 1.5\n").unwrap();
    let out = env.check_config("wheelchair-localizer", &bad);
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("kld_delta"));
}

#[test]
fn tracks_then_resumes_from_the_saved_pose_after_kill_9() {
    let mut env = TestEnv::new("loc_run");
    let map_path = data_dir().join("tb3_map.yaml");
    let map = GridMap::load_yaml(&map_path).unwrap();
    let (x, y) = open_spot(&map);
    let theta = 0.3;
    let state = env.dir.path().join("pose.json");
    let with_pose = env.dir.path().join("a.toml");
    let without = env.dir.path().join("b.toml");
    let common = format!(
        "[localizer]\nmap = {:?}\nstate_file = {:?}\n",
        map_path.to_str().unwrap(),
        state.to_str().unwrap()
    );
    std::fs::write(
        &with_pose,
        format!("{common}initial_pose = [{x}, {y}, {theta}]\n"),
    )
    .unwrap();
    std::fs::write(&without, &common).unwrap();
    let _ = bin("wheelchair-localizer");
    let rt = env.runtime("localizer_test");
    let scan_pub = rt.publisher(&topics::SCAN).unwrap();
    let odom_pub = rt.publisher(&topics::ODOMETRY).unwrap();
    let poses = rt.subscriber(&topics::POSE).unwrap();
    // A standing chair: odometry at the origin, scans ray cast from the true pose.
    let send = || publish_standing(&odom_pub, &scan_pub, &map, (x, y, theta));
    let wait_tracking = |what: &str| {
        wait_for(Duration::from_secs(20), what, || {
            send();
            std::thread::sleep(Duration::from_millis(100));
            let p = poses.latest().unwrap()?;
            (p.status() == PoseStatus::Tracking).then(|| (p.x, p.y, p.theta, p.particles))
        })
    };
    env.spawn(
        "loc",
        "wheelchair-localizer",
        &["run", "--config", with_pose.to_str().unwrap()],
    );
    let (px, py, _, n) = wait_tracking("a tracking pose from the configured initial pose");
    assert!(
        (px - x).hypot(py - y) < 0.1,
        "pose ({px:.2}, {py:.2}) vs ({x:.2}, {y:.2})"
    );
    assert!(n > 0);
    wait_for(Duration::from_secs(10), "the state file", || {
        state.exists().then_some(())
    });
    env.signal("loc", libc::SIGKILL);
    env.wait_exit("loc", Duration::from_secs(5));
    // Restarted without an initial pose: it must resume tracking, not start global localization.
    let restart_ns = monotonic_ns();
    env.spawn(
        "loc2",
        "wheelchair-localizer",
        &["run", "--config", without.to_str().unwrap()],
    );
    let first = wait_for(
        Duration::from_secs(20),
        "a pose from the restarted localizer",
        || {
            send();
            std::thread::sleep(Duration::from_millis(100));
            let p = poses.latest().unwrap()?;
            (p.header().sent_ns > restart_ns).then(|| (p.status(), p.x, p.y))
        },
    );
    assert_ne!(
        first.0,
        PoseStatus::Global,
        "the restart started global localization"
    );
    let (px, py, _, _) = wait_tracking("tracking after the restart");
    assert!(
        (px - x).hypot(py - y) < 0.1,
        "restored pose ({px:.2}, {py:.2}) vs ({x:.2}, {y:.2})"
    );
}
