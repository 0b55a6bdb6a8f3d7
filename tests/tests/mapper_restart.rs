//! The mapper binary as a process: scans and poses fed from this test through the runtime,
//! kill -9 while mapping, restart, and the republished grid keeps what was known.

use shared_types::map::GridMap;
use shared_types::msg::{LaserScan, PoseEstimate};
use shared_types::time::monotonic_ns;
use shared_types::{topics, CELL_MAX, CELL_UNKNOWN};
use std::time::{Duration, Instant};
use wheelchair_runtime::Publisher;
use wheelchair_tests::feed::{tracking_pose, urg_scan};
use wheelchair_tests::{wait_for, TestEnv};

/// A 12 m x 4 m corridor (0.05 m cells) with a few pillars, walls one cell thick.
fn corridor() -> GridMap {
    let (w, h) = (240u32, 80u32);
    let mut m = GridMap::unknown(w, h, 0.05, 0.0, 0.0);
    for j in 0..h {
        for i in 0..w {
            let wall = i == 0 || j == 0 || i == w - 1 || j == h - 1;
            let pillar = (i % 60 < 4) && (30..34).contains(&j) && i > 10;
            let k = m.index(i, j);
            m.cells[k] = if wall || pillar { CELL_MAX } else { 0 };
        }
    }
    m
}

/// A tracking pose at `pose` and the URG scan ray cast on `world` from it, with one stamp: what
/// the localizer and the sensor would publish for a chair there.
fn publish_scan_at(
    pose_pub: &Publisher<PoseEstimate>,
    scan_pub: &Publisher<LaserScan>,
    world: &GridMap,
    pose: (f64, f64, f64),
) {
    let stamp = monotonic_ns();
    let (x, y, theta) = pose;
    pose_pub
        .publish(None, stamp, |p| tracking_pose(p, x, y, theta))
        .unwrap();
    scan_pub
        .publish(None, stamp, |s| urg_scan(s, world, pose))
        .unwrap();
}

fn known(cells: &[u8]) -> usize {
    cells.iter().filter(|&&v| v != CELL_UNKNOWN).count()
}

#[test]
fn kill_9_while_mapping_then_restart_keeps_at_least_95_percent_of_known_cells() {
    let mut env = TestEnv::new("map_kill");
    let cfg = env.dir.path().join("mapper.toml");
    // The service defaults: saves every 10 s, and early when the known area grew by 2%.
    std::fs::write(
        &cfg,
        "[mapper]\nsave_path = \"maps/live.yaml\"\npublish_hz = 5.0\n",
    )
    .unwrap();
    let cfg_arg = cfg.to_string_lossy().into_owned();
    let rt = env.runtime("mapper_test");
    let scan_pub = rt.publisher(&topics::SCAN).unwrap();
    let pose_pub = rt.publisher(&topics::POSE).unwrap();
    let grid_sub = rt.subscriber(&topics::GRID).unwrap();
    env.spawn(
        "mapper",
        "wheelchair-mapper",
        &["run", "--config", &cfg_arg],
    );

    let world = corridor();
    // The robot drives down the corridor at 0.4 m/s, scanning at 10 Hz.
    let send = |k: usize| {
        let (x, y, theta) = (
            1.0 + 0.04 * k as f64,
            2.0 + 0.3 * (k as f64 * 0.05).sin(),
            0.0,
        );
        publish_scan_at(&pose_pub, &scan_pub, &world, (x, y, theta));
    };

    // Wait for the mapper to be up (its first grid), then map for 4 s, keeping the newest grid.
    wait_for(Duration::from_secs(10), "the mapper's first grid", || {
        grid_sub.latest().unwrap().map(|_| ())
    });
    let start = Instant::now();
    let mut k = 0;
    let mut before = 0usize;
    let mut version = 0u64;
    while start.elapsed() < Duration::from_secs(4) {
        send(k);
        k += 1;
        std::thread::sleep(Duration::from_millis(100));
        if let Some(g) = grid_sub.latest().unwrap() {
            before = known(g.cells());
            assert!(g.version >= version, "grid version went back");
            version = g.version;
        }
    }
    assert!(
        before > 5000,
        "the mapper mapped only {before} cells in 4 s"
    );
    assert!(
        env.dir.path().join("maps/live.lodds").exists(),
        "no save in 4 s of exploring (save_growth_fraction = 0.02)"
    );
    // kill -9 while scans still flow.
    env.signal("mapper", libc::SIGKILL);
    env.wait_exit("mapper", Duration::from_secs(5));
    let killed_at = monotonic_ns();

    env.spawn(
        "mapper2",
        "wheelchair-mapper",
        &["run", "--config", &cfg_arg],
    );
    let after = wait_for(
        Duration::from_secs(10),
        "the restarted mapper's grid",
        || {
            let g = grid_sub.latest().unwrap()?;
            (g.header().sent_ns > killed_at).then(|| known(g.cells()))
        },
    );
    let kept = after as f64 / before as f64;
    eprintln!(
        "known cells: {before} before kill -9, {after} republished after restart ({:.1}%)",
        100.0 * kept
    );
    assert!(
        kept >= 0.95,
        "restart kept only {:.1}% of the known cells",
        100.0 * kept
    );
    // The map_server files are there too.
    let saved = GridMap::load_yaml(env.dir.path().join("maps/live.yaml")).unwrap();
    assert!(saved.width > 0 && saved.height > 0);
}

#[test]
fn sigterm_saves_and_bad_config_key_exits_2() {
    let mut env = TestEnv::new("map_term");
    env.assert_config_rejected(
        "wheelchair-mapper",
        "[mapper]\nsave_intervall_s = 3\n",
        "save_intervall_s",
    );

    let cfg = env.dir.path().join("mapper.toml");
    // Only requested and shutdown saves: no growth saves, a period longer than the test.
    std::fs::write(
        &cfg,
        "[mapper]\nsave_path = \"m.yaml\"\nsave_growth_fraction = 0.0\nsave_interval_s = 600\n",
    )
    .unwrap();
    let rt = env.runtime("mapper_test");
    let scan_pub = rt.publisher(&topics::SCAN).unwrap();
    let pose_pub = rt.publisher(&topics::POSE).unwrap();
    let grid_sub = rt.subscriber(&topics::GRID).unwrap();
    let cfg_arg = cfg.to_string_lossy().into_owned();
    env.spawn(
        "mapper",
        "wheelchair-mapper",
        &["run", "--config", &cfg_arg],
    );
    wait_for(Duration::from_secs(10), "the mapper's first grid", || {
        grid_sub.latest().unwrap().map(|_| ())
    });
    let world = corridor();
    for _ in 0..3 {
        publish_scan_at(&pose_pub, &scan_pub, &world, (2.0, 2.0, 0.0));
        std::thread::sleep(Duration::from_millis(100));
    }
    // The grid shows the scans; nothing saved yet.
    wait_for(
        Duration::from_secs(5),
        "a grid with the scans in it",
        || {
            let g = grid_sub.latest().unwrap()?;
            (known(g.cells()) > 1000).then_some(())
        },
    );
    let lodds = env.dir.path().join("m.lodds");
    assert!(!lodds.exists(), "saved before any request");
    // SIGUSR1: saved on request, and the mapper keeps running and publishing.
    env.signal("mapper", libc::SIGUSR1);
    wait_for(Duration::from_secs(5), "the requested save", || {
        lodds.exists().then_some(())
    });
    let t = monotonic_ns();
    wait_for(
        Duration::from_secs(5),
        "a grid published after the save request",
        || {
            let g = grid_sub.latest().unwrap()?;
            (g.header().sent_ns > t).then_some(())
        },
    );
    assert!(
        env.child("mapper").try_wait().unwrap().is_none(),
        "SIGUSR1 stopped the mapper"
    );
    // SIGTERM: exit 0 with the map saved again (more scans first, so there is something new).
    std::fs::remove_file(&lodds).unwrap();
    std::fs::remove_file(env.dir.path().join("m.yaml")).unwrap();
    publish_scan_at(&pose_pub, &scan_pub, &world, (3.0, 2.0, 0.0));
    let v = grid_sub.latest().unwrap().map_or(0, |g| g.version);
    wait_for(Duration::from_secs(5), "the last scan in the grid", || {
        let g = grid_sub.latest().unwrap()?;
        (g.version > v).then_some(())
    });
    env.signal("mapper", libc::SIGTERM);
    let status = env.wait_exit("mapper", Duration::from_secs(10));
    assert!(
        status.success(),
        "exit status {status}; stderr: {}",
        env.stderr("mapper")
    );
    let saved = GridMap::load_yaml(env.dir.path().join("m.yaml")).expect("map saved on SIGTERM");
    assert!(known(&saved.cells) > 1000);
    assert!(lodds.exists());
}
