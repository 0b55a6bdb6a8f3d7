//! The sensor's sim backend as a process: fed a true pose in the TurtleBot3 house map, it
//! publishes 10 Hz scans whose noiseless ranges equal an independent ray cast from the laser's
//! mount point, stamped with the true pose's time; when the true pose stops, scans stop and the
//! service reports itself degraded.

use shared_types::geometry::raycast;
use shared_types::map::GridMap;
use shared_types::msg::ServiceState;
use shared_types::{topics, TruthPose, CELL_UNKNOWN};
use std::time::{Duration, Instant};
use wheelchair_tests::{data_dir, TestEnv};

/// A free cell centre with 0.3 m of free space around it, nearest the map's centre.
fn free_pose(map: &GridMap) -> (f64, f64) {
    let r = (0.3 / map.resolution).ceil() as i64;
    let (cw, ch) = (map.width as i64 / 2, map.height as i64 / 2);
    let mut best = None;
    for j in r..map.height as i64 - r {
        for i in r..map.width as i64 - r {
            let clear = (-r..=r).all(|dj| {
                (-r..=r).all(|di| GridMap::is_free_value(map.get((i + di) as u32, (j + dj) as u32)))
            });
            let d = (i - cw).pow(2) + (j - ch).pow(2);
            if clear && best.is_none_or(|(bd, _, _)| d < bd) {
                best = Some((d, i, j));
            }
        }
    }
    let (_, i, j) = best.expect("no free cell in the map");
    map.center_of(i as u32, j as u32)
}

#[test]
fn sim_scans_match_an_independent_ray_cast_and_stop_without_a_true_pose() {
    let mut env = TestEnv::new("sens_sim");
    let map_yaml = data_dir().join("tb3_map.yaml");
    let map = GridMap::load_yaml(&map_yaml).unwrap();
    let (x, y) = free_pose(&map);
    let theta = 0.7;
    let cfg = env.dir.path().join("sim.toml");
    std::fs::write(
        &cfg,
        format!(
            "[sensor]\nbackend = \"sim\"\n[sensor.sim]\nmap = \"{}\"\nnoise_fraction = 0.0\n\
             invalid_fraction = 0.0\nmount_x_m = 0.145\n",
            map_yaml.display()
        ),
    )
    .unwrap();
    let rt = env.runtime("sensor_test");
    let truth_out = rt.publisher(&topics::TRUTH_POSE).unwrap();
    let scans = rt.subscriber(&topics::SCAN).unwrap();
    let health = rt.subscriber(&topics::health("sensor")).unwrap();
    env.spawn(
        "sensor",
        "wheelchair-sensor",
        &["run", "--config", cfg.to_str().unwrap()],
    );

    // Publish the true pose at 50 Hz for up to 15 s, until 20 scans have arrived.
    let mut got = Vec::new();
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut last_truth_stamp = Vec::new();
    while got.len() < 20 {
        assert!(
            Instant::now() < deadline,
            "only {} scans in 15 s; stderr: {}",
            got.len(),
            env.stderr("sensor")
        );
        let now = shared_types::time::monotonic_ns();
        truth_out
            .publish(None, now, |t: &mut TruthPose| {
                t.x = x;
                t.y = y;
                t.theta = theta;
            })
            .unwrap();
        last_truth_stamp.push(now);
        while let Some(s) = scans.take().unwrap() {
            got.push(*s);
        }
        std::thread::sleep(Duration::from_millis(20));
    }

    // Ranges: exactly the ray cast from the mount point (mm rounding), same blocking rule
    // (occupied or unknown cells stop the beam; nothing within 5.6 m reads 5600).
    let (lx, ly) = (x + 0.145 * theta.cos(), y + 0.145 * theta.sin());
    let s = &got[got.len() - 1];
    assert_eq!(s.count, 682);
    let mut hits = 0;
    for i in 0..682 {
        let a = theta + s.angle_min as f64 + i as f64 * s.angle_increment as f64;
        let want = raycast(&map, lx, ly, a, 5.6, |v| {
            GridMap::is_occupied_value(v) || v == CELL_UNKNOWN
        });
        let want_mm = (want * 1000.0).round();
        assert!(
            (s.ranges_mm[i] as f64 - want_mm).abs() <= 1.0,
            "beam {i}: {} mm, ray cast {want_mm} mm",
            s.ranges_mm[i]
        );
        hits += usize::from(want < 5.6);
    }
    assert!(
        hits > 300,
        "only {hits} beams hit anything: pose ({x}, {y}) is not in the house?"
    );
    assert!((s.angle_increment.to_degrees() - 0.3515625).abs() < 1e-5);
    assert_eq!(s.range_max_m, 5.6);
    // Header stamp = the measurement time: after the true pose it used (carried forward with
    // its speeds, zero here), within the sensor's pose age limit (300 ms), before the send.
    for s in &got {
        let used = last_truth_stamp
            .iter()
            .filter(|&&t| t <= s.header.stamp_ns)
            .max()
            .expect("a scan stamped before any true pose");
        assert!(
            s.header.stamp_ns - used <= 300_000_000 && s.header.stamp_ns <= s.header.sent_ns,
            "stamp {} truth {used} sent {}",
            s.header.stamp_ns,
            s.header.sent_ns
        );
    }
    // 10 Hz: the median stamp period of consecutive scans (sequence +1) is 100 ms. The median,
    // because a loaded host sometimes delays one tick, which says nothing about the rate.
    let mut periods: Vec<f64> = got
        .windows(2)
        .filter(|w| w[1].header.seq == w[0].header.seq + 1)
        .map(|w| (w[1].header.stamp_ns - w[0].header.stamp_ns) as f64 * 1e-6)
        .collect();
    assert!(
        periods.len() >= 10,
        "only {} consecutive pairs",
        periods.len()
    );
    periods.sort_by(f64::total_cmp);
    let median = periods[periods.len() / 2];
    assert!(
        (median - 100.0).abs() < 15.0,
        "median period {median} ms: {periods:?}"
    );

    // Stop the true pose: within 1 s the scans stop and health says degraded.
    let stop_at = Instant::now();
    let mut degraded = false;
    let mut scans_after = 0;
    while stop_at.elapsed() < Duration::from_secs(3) {
        while let Some(_s) = scans.take().unwrap() {
            if stop_at.elapsed() > Duration::from_millis(600) {
                scans_after += 1;
            }
        }
        while let Some(h) = health.take().unwrap() {
            if h.state() == ServiceState::Degraded && h.counters[2] > 0 {
                degraded = true;
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(
        degraded,
        "sensor never reported degraded without a true pose"
    );
    assert_eq!(scans_after, 0, "scans kept coming from a stale true pose");
}
