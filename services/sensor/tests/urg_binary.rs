//! The `wheelchair-sensor` binary against the emulated URG-04LX on a pty: `dump --json` prints
//! the identity and one GD scan; `run --backend urg:DEVICE` publishes the stream on the scan
//! topic with the capture's ranges and sensor-derived stamps.

use shared_types::topics;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use wheelchair_sensor::emulator::UrgEmulator;

const CAPTURE: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/data/urg04lx_gd_scan.bin"
));
const BIN: &str = env!("CARGO_BIN_EXE_wheelchair-sensor");

#[test]
fn dump_prints_identity_and_one_scan() {
    let emu = UrgEmulator::start(CAPTURE, Vec::new(), 4_106_836).expect("pty pair");
    let mut child = Command::new(BIN)
        .args(["dump", "--json", "--port", &emu.device_path()])
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(20);
    while child.try_wait().unwrap().is_none() {
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("dump did not finish in 20 s");
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    assert_eq!(v["product"], "SOKUIKI Sensor URG-04LX");
    assert_eq!(v["serial"], "H0807228");
    assert_eq!(v["bad_sum_lines"][0], "SERI");
    assert_eq!(v["amin"], 44);
    assert_eq!(v["amax"], 725);
    assert_eq!(v["afrt"], 384);
    assert_eq!(v["ranges_mm"].as_array().unwrap().len(), 682);
    assert_eq!(v["ranges_mm"][0], 161);
    assert_eq!(v["timestamp_ms"], 4_106_836);
}

#[test]
fn run_publishes_the_urg_stream() {
    let emu = UrgEmulator::start(CAPTURE, Vec::new(), 1_000).expect("pty pair");
    let ns = format!("tsens_urg_{}", std::process::id());
    wheelchair_runtime::namespace::remove_namespace_files(&ns);
    let rt = wheelchair_runtime::Runtime::with_namespace("urg_test", &ns).unwrap();
    let scans = rt.subscriber(&topics::SCAN).unwrap();
    let health = rt.subscriber(&topics::health("sensor")).unwrap();
    let backend = format!("urg:{}", emu.device_path());
    let mut child = Command::new(BIN)
        .args(["run", "--backend", &backend])
        .env("WHEELCHAIR_NS", &ns)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let deadline = Instant::now() + Duration::from_secs(15);
    let mut got = Vec::new();
    let mut last_health = None;
    while got.len() < 20 && Instant::now() < deadline {
        while let Some(s) = scans.take().unwrap() {
            got.push(*s);
        }
        while let Some(h) = health.take().unwrap() {
            last_health = Some(*h);
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    // SIGTERM: the service stops cleanly (laser off, node removed).
    // SAFETY: kill(2) on the pid of a child we started and have not reaped.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    let stopped = Instant::now() + Duration::from_secs(5);
    while child.try_wait().unwrap().is_none() && Instant::now() < stopped {
        std::thread::sleep(Duration::from_millis(10));
    }
    let exited_cleanly = child.try_wait().unwrap().is_some_and(|s| s.success());
    let _ = child.kill();
    let _ = child.wait();
    drop((scans, health, rt));
    let _ = wheelchair_runtime::namespace::cleanup_dead_nodes(&ns);
    wheelchair_runtime::namespace::remove_namespace_files(&ns);
    assert!(
        exited_cleanly,
        "the sensor did not exit 0 within 5 s of SIGTERM"
    );
    assert!(got.len() >= 20, "only {} scans in 15 s", got.len());
    let s = &got[got.len() - 1];
    assert_eq!(s.count, 682);
    assert_eq!(s.ranges_mm[0], 161);
    assert!((s.angle_min.to_degrees() + 119.53125).abs() < 1e-3);
    assert!((s.scan_time_s - 0.1).abs() < 1e-6);
    // Stamps from the sensor clock: 100 ms apart for consecutive scans (within the offset
    // estimator's adjustments), never after the send time.
    let mut d: Vec<i64> = got
        .windows(2)
        .filter(|w| w[1].header.seq == w[0].header.seq + 1)
        .map(|w| w[1].header.stamp_ns as i64 - w[0].header.stamp_ns as i64)
        .collect();
    d.sort_unstable();
    let median_ms = d[d.len() / 2] as f64 * 1e-6;
    assert!(
        (median_ms - 100.0).abs() < 10.0,
        "median spacing {median_ms} ms"
    );
    assert!(got.iter().all(|s| s.header.stamp_ns <= s.header.sent_ns));
    let h = last_health.expect("no health");
    assert!(h.counters[0] >= 19, "{:?}", h.counters);
    assert_eq!(h.counters[1], 0, "checksum errors on a clean stream");
}
