//! The localizer binary with its map from the mapper's `grid` topic: the largest grid the
//! message carries (2048 x 2048 cells), republished with a new version every second, must not
//! stall the service loop. Before the field was built on a worker thread, each rebuild (two
//! distance transforms, the tables, the free-cell index: about 0.5 s at this size on the loaded
//! 2-core machine) blocked the loop and its Health; the supervisor kills a service after 1 s
//! without Health.

use shared_types::map::GridMap;
use shared_types::msg::{GRID_MAX_HEIGHT, GRID_MAX_WIDTH};
use shared_types::time::monotonic_ns;
use shared_types::{topics, PoseStatus};
use std::time::{Duration, Instant};
use wheelchair_tests::feed::publish_standing;
use wheelchair_tests::{bin, data_dir, TestEnv};

#[test]
fn a_large_grid_does_not_stall_health_and_is_tracked_in() {
    let mut env = TestEnv::new("loc_grid");
    let tb3 = GridMap::load_yaml(data_dir().join("tb3_map.yaml")).unwrap();
    // The tb3 map pasted into the largest grid, unknown around it, in tb3's own frame.
    let (w, h) = (GRID_MAX_WIDTH, GRID_MAX_HEIGHT);
    let (di, dj) = (300u32, 300u32);
    let mut big = GridMap::unknown(
        w,
        h,
        tb3.resolution,
        tb3.origin_x - di as f64 * tb3.resolution,
        tb3.origin_y - dj as f64 * tb3.resolution,
    );
    for j in 0..tb3.height {
        for i in 0..tb3.width {
            let k = big.index(i + di, j + dj);
            big.cells[k] = tb3.get(i, j);
        }
    }
    // A free spot with a view, and its scan.
    let (x, y, theta) = (-2.0, -0.5, 0.3);
    assert!(
        tb3.cell_of(x, y)
            .is_some_and(|(i, j)| GridMap::is_free_value(tb3.get(i, j))),
        "the test pose is not free in tb3"
    );
    let cfg = env.dir.path().join("grid.toml");
    std::fs::write(
        &cfg,
        format!("[localizer]\ninitial_pose = [{x}, {y}, {theta}]\ngrid_rebuild_s = 1.0\n"),
    )
    .unwrap();
    let _ = bin("wheelchair-localizer");
    let rt = env.runtime("loc_grid_test");
    let grid_pub = rt.publisher(&topics::GRID).unwrap();
    let scan_pub = rt.publisher(&topics::SCAN).unwrap();
    let odom_pub = rt.publisher(&topics::ODOMETRY).unwrap();
    let poses = rt.subscriber(&topics::POSE).unwrap();
    let health = rt.subscriber(&topics::health("localizer")).unwrap();
    env.spawn(
        "loc",
        "wheelchair-localizer",
        &["run", "--config", cfg.to_str().unwrap()],
    );
    let publish_grid = |version: u64| {
        grid_pub
            .publish(None, monotonic_ns(), |g| {
                big.write_into(g).unwrap();
                g.version = version;
            })
            .unwrap();
    };
    let send = || publish_standing(&odom_pub, &scan_pub, &tb3, (x, y, theta));
    // Wait for the service's first Health, then run 8 s of 10 Hz scans with a new grid
    // version every second, recording the longest silence of Health.
    let t0 = Instant::now();
    let mut last_health: Option<u64> = None;
    while last_health.is_none() {
        assert!(
            t0.elapsed() < Duration::from_secs(10),
            "no Health from the localizer in 10 s: {}",
            env.stderr("loc")
        );
        while let Some(hm) = health.take().unwrap() {
            last_health = Some(hm.header().sent_ns);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let start = Instant::now();
    let (mut max_gap_ns, mut version, mut tracked) = (0u64, 0u64, None);
    let mut next_grid = Instant::now();
    while start.elapsed() < Duration::from_secs(8) {
        if Instant::now() >= next_grid {
            version += 1;
            publish_grid(version);
            next_grid += Duration::from_secs(1);
        }
        send();
        std::thread::sleep(Duration::from_millis(100));
        while let Some(hm) = health.take().unwrap() {
            let t = hm.header().sent_ns;
            if let Some(l) = last_health {
                max_gap_ns = max_gap_ns.max(t.saturating_sub(l));
            }
            last_health = Some(t);
        }
        // Silence up to now counts too (a stalled loop publishes nothing).
        if let Some(l) = last_health {
            max_gap_ns = max_gap_ns.max(monotonic_ns().saturating_sub(l));
        }
        while let Some(p) = poses.take().unwrap() {
            if p.status() == PoseStatus::Tracking {
                tracked = Some((p.x, p.y));
            }
        }
    }
    eprintln!(
        "grid {w}x{h}, {version} versions: longest Health silence {:.0} ms",
        max_gap_ns as f64 * 1e-6
    );
    // Health comes every 100 ms; 400 ms leaves room for a loaded machine and stays far below
    // the supervisor's 1 s.
    assert!(
        max_gap_ns < 400_000_000,
        "Health silent for {:.0} ms while grids arrived",
        max_gap_ns as f64 * 1e-6
    );
    let (px, py) = tracked.expect("no tracking pose in the grid's map within 8 s");
    assert!(
        (px - x).hypot(py - y) < 0.15,
        "tracked at ({px:.2}, {py:.2}), truth ({x:.2}, {y:.2})"
    );
}
