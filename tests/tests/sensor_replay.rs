//! The sensor binary as a process: `check --json` on the real URG capture, and a replay of the
//! BreezySLAM log at 10x that publishes every scan and odometry reading with the recorded
//! spacing in the header stamps.

use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_tests::{data_dir, TestEnv};

#[test]
fn check_json_summarises_the_real_capture() {
    let env = TestEnv::new("sens_chk");
    let out = env
        .command("wheelchair-sensor")
        .args(["check", "--json"])
        .arg(data_dir().join("urg04lx_gd_scan.bin"))
        .output()
        .expect("run wheelchair-sensor check");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["command"], "GD0044072501");
    assert_eq!(v["encoding_chars"], 3);
    assert_eq!(v["ranges"], 682);
    assert_eq!(v["invalid"], 0);
    assert_eq!(v["checksum_errors"], 0);
    assert_eq!(v["timestamp_ms"], 4_106_836);
}

#[test]
fn bad_config_key_exits_2_naming_it() {
    let env = TestEnv::new("sens_cfg");
    env.assert_config_rejected(
        "wheelchair-sensor",
        "[sensor.urg]\nbaudrate = 9600\n",
        "baudrate",
    );
}

#[test]
fn replay_of_exp1_publishes_every_scan_at_the_recorded_spacing() {
    const SPEED: f64 = 10.0;
    let mut env = TestEnv::new("sens_rep");
    let rt = env.runtime("sensor_test");
    let scans = rt.subscriber(&topics::SCAN).unwrap();
    let health = rt.subscriber(&topics::health("sensor")).unwrap();
    let log = data_dir().join("exp1.dat");
    // Recorded scan times, s (field 0, microseconds).
    let times: Vec<f64> = std::fs::read_to_string(&log)
        .unwrap()
        .lines()
        .filter_map(|l| l.split_whitespace().next()?.parse::<f64>().ok())
        .map(|us| us * 1e-6)
        .collect();
    assert_eq!(times.len(), 756);
    let backend = format!("replay:{}", log.display());
    env.spawn(
        "sensor",
        "wheelchair-sensor",
        &["run", "--backend", &backend, "--speed", "10"],
    );
    // 74.6 s at 10x is 7.5 s; bounded at 30 s.
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut got: Vec<(u64, u64, u32)> = Vec::new(); // (seq, stamp, count)
    let mut last_health = None;
    loop {
        while let Some(s) = scans.take().unwrap() {
            got.push((s.header().seq, s.header().stamp_ns, s.count));
        }
        while let Some(h) = health.take().unwrap() {
            last_health = Some(*h);
        }
        if env.child("sensor").try_wait().unwrap().is_some() {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "replay did not finish in 30 s; got {} scans; stderr: {}",
            got.len(),
            env.stderr("sensor")
        );
        std::thread::sleep(Duration::from_millis(1));
    }
    while let Some(s) = scans.take().unwrap() {
        got.push((s.header().seq, s.header().stamp_ns, s.count));
    }
    while let Some(h) = health.take().unwrap() {
        last_health = Some(*h);
    }
    let status = env.wait_exit("sensor", Duration::from_secs(5));
    assert!(status.success(), "{}", env.stderr("sensor"));
    // The service's own count is exact; the test's subscriber (a 4-deep queue, 40 ms of slack
    // at 10x, polled every millisecond on a loaded machine) may miss some.
    let h = last_health.expect("no health from the sensor");
    assert_eq!(h.counters[0], 756, "scans published: {:?}", h.counters);
    assert_eq!(h.counters[6], 756, "odometry published: {:?}", h.counters);
    assert!(got.len() >= 567, "received only {} of 756 scans", got.len());
    assert!(got.iter().all(|g| g.2 == 682));
    // Consecutive scans keep the recorded spacing divided by the speed (stamps are the due
    // times on the replay clock, not the jittery wake-up times): within 1 us.
    let mut checked = 0;
    for w in got.windows(2) {
        let ((s0, t0, _), (s1, t1, _)) = (w[0], w[1]);
        if s1 == s0 + 1 {
            let want = (times[s1 as usize - 1] - times[s0 as usize - 1]) / SPEED * 1e9;
            assert!(
                ((t1 - t0) as f64 - want).abs() < 1_000.0,
                "scan {s1}: {} ns apart, want {want}",
                t1 - t0
            );
            checked += 1;
        }
    }
    assert!(checked > 400, "only {checked} consecutive pairs");
}
