//! The URG driver against an emulated URG-04LX on a pseudo-terminal pair, speaking SCIP 2.0
//! built from the bytes of a real capture, with faults injected into the stream.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::{Duration, Instant};
use wheelchair_sensor::emulator::{Fault, UrgEmulator};
use wheelchair_sensor::scip::{decode_scan, parse_reply, ReplySplitter};
use wheelchair_sensor::urg::{open_serial, LinkKind, PortOpener, UrgConfig, UrgDriver, UrgScan};

const CAPTURE: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/data/urg04lx_gd_scan.bin"
));

fn capture_ranges() -> Vec<u16> {
    let mut s = ReplySplitter::new();
    let mut lines = Vec::new();
    s.push(CAPTURE, |r| lines = r);
    decode_scan(&parse_reply(&lines).unwrap())
        .unwrap()
        .ranges_mm
}

#[test]
fn driver_streams_survives_faults_and_resumes() {
    // Start 2 s before the 24-bit wrap so the stream crosses it.
    let first_ts = (1u32 << 24) - 2_000;
    let faults = vec![
        (15, Fault::FlipByte),
        (20, Fault::TruncateLine),
        (30, Fault::Silence(Duration::from_secs(2))),
        (45, Fault::Disappear(Duration::from_millis(500))),
    ];
    let emu = UrgEmulator::start(CAPTURE, faults, first_ts).expect("pty pair");
    let path = emu.path.clone();
    let cfg = UrgConfig {
        device: emu.device_path(),
        link: LinkKind::Rs232, // exercise the SS bit-rate switch
        baud: 19200,
        reply_timeout_ms: 300,
        scan_timeout_ms: 800,
        backoff_initial_ms: 50,
        backoff_max_ms: 400,
        ..UrgConfig::default()
    };
    let opener: PortOpener = Box::new(move |c: &UrgConfig| {
        let p = path.lock().unwrap().clone();
        open_serial(&p, c.baud, Duration::from_millis(c.read_timeout_ms))
    });
    let mut driver = UrgDriver::with_opener(cfg, opener);
    let stats = driver.stats();
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = mpsc::channel::<UrgScan>();
    let worker = {
        let stop = stop.clone();
        std::thread::spawn(move || {
            driver.run(&stop, |s| {
                let _ = tx.send(s);
            });
            driver
        })
    };

    // Collect until every fault has happened and at least 50 good scans arrived, and 10 more
    // since the device reappeared. Bounded: the schedule needs about 9 s.
    let deadline = Instant::now() + Duration::from_secs(20);
    let mut scans = Vec::new();
    let mut after_reappear = 0;
    while Instant::now() < deadline {
        if let Ok(s) = rx.recv_timeout(Duration::from_millis(100)) {
            if emu.stats.reappearances.load(Ordering::Relaxed) > 0 {
                after_reappear += 1;
            }
            scans.push(s);
        }
        if scans.len() >= 50 && after_reappear >= 10 {
            break;
        }
    }
    stop.store(true, Ordering::Relaxed);
    let driver = worker.join().expect("driver thread");
    let st = stats.snapshot();
    eprintln!("driver counters: {st:?}, scans received {}", scans.len());
    assert!(
        scans.len() >= 50 && after_reappear >= 10,
        "only {} scans ({} after the device reappeared) in 20 s; counters {st:?}",
        scans.len(),
        after_reappear
    );

    // Every delivered scan is the real capture, unchanged: no corrupted scan slipped through.
    let truth = capture_ranges();
    for s in &scans {
        assert_eq!(s.ranges_mm, truth);
        assert_eq!(s.ranges_mm.len(), 682);
    }
    // The faults show in the counters.
    assert!(st.checksum_errors >= 1, "one flipped byte: {st:?}");
    assert!(st.malformed >= 1, "truncated line not counted: {st:?}");
    assert!(st.dropped >= 2, "{st:?}");
    assert!(st.timeouts >= 1, "2 s of silence not noticed: {st:?}");
    assert!(st.io_errors >= 1, "vanished port not noticed: {st:?}");
    assert!(st.reconnects >= 2, "{st:?}");
    assert!(st.vv_sum_warnings >= 1, "bad VV sum not reported: {st:?}");
    assert_eq!(
        st.baud, 115_200,
        "RS-232 link not switched to the fastest rate"
    );
    assert_eq!(st.scans as usize, scans.len());
    assert_eq!(driver.version().serial, "H0807228");

    // 10 Hz: the median spacing of sensor stamps within a session is 100 ms (the emulator
    // steps its clock by exactly 100 ms) and host stamps follow within scheduling jitter.
    let mut d_sensor = Vec::new();
    let mut d_host = Vec::new();
    for w in scans.windows(2) {
        if w[1].sensor_ms > w[0].sensor_ms && w[1].sensor_ms - w[0].sensor_ms <= 300 {
            d_sensor.push(w[1].sensor_ms - w[0].sensor_ms);
            d_host.push(w[1].stamp_ns as i64 - w[0].stamp_ns as i64);
        }
    }
    d_sensor.sort_unstable();
    d_host.sort_unstable();
    assert_eq!(d_sensor[d_sensor.len() / 2], 100);
    let med_host_ms = d_host[d_host.len() / 2] as f64 * 1e-6;
    assert!(
        (med_host_ms - 100.0).abs() < 10.0,
        "median host spacing {med_host_ms} ms"
    );
    // The stream crossed the 24-bit wrap without a jump: unwrapped stamps pass 2^24.
    assert!(scans.iter().any(|s| s.sensor_ms >= 1 << 24));
    // Host stamps never run ahead of the receive time. The receive time carries the host's
    // scheduling jitter (two cores shared by many builds: up to ~200 ms seen); the stamps,
    // mapped from the sensor clock with the minimum-delay offset, lag it by little typically.
    let mut lags: Vec<u64> = scans.iter().map(|s| s.received_ns - s.stamp_ns).collect();
    assert!(scans.iter().all(|s| s.stamp_ns <= s.received_ns));
    lags.sort_unstable();
    let median_lag_ms = lags[lags.len() / 2] as f64 * 1e-6;
    assert!(median_lag_ms < 30.0, "median stamp lag {median_lag_ms} ms");
    assert!(
        lags[lags.len() - 1] < 1_000_000_000,
        "a stamp lags its receipt by > 1 s"
    );
    // Geometry from PP.
    let s = &scans[0];
    assert!((s.angle_min.to_degrees() + 119.53125).abs() < 1e-3);
    assert!((s.angle_increment.to_degrees() - 0.3515625).abs() < 1e-5);
    assert_eq!(s.range_max_m, 5.6);
}

#[test]
fn driver_switches_a_scip1_sensor_to_scip2_over_usb() {
    let emu = UrgEmulator::start_with(CAPTURE, Vec::new(), 5_000, true).expect("pty pair");
    let path = emu.path.clone();
    let cfg = UrgConfig {
        device: emu.device_path(),
        link: LinkKind::Usb, // no SS on USB
        reply_timeout_ms: 300,
        ..UrgConfig::default()
    };
    let opener: PortOpener = Box::new(move |c: &UrgConfig| {
        let p = path.lock().unwrap().clone();
        open_serial(&p, c.baud, Duration::from_millis(c.read_timeout_ms))
    });
    let mut driver = UrgDriver::with_opener(cfg, opener);
    driver.connect(true).expect("connect to a SCIP 1.1 sensor");
    let deadline = Instant::now() + Duration::from_secs(5);
    let mut scans = Vec::new();
    while scans.len() < 5 {
        assert!(
            Instant::now() < deadline,
            "no stream after the SCIP 2.0 switch"
        );
        scans.extend(driver.poll().expect("stream"));
    }
    assert_eq!(scans[0].ranges_mm, capture_ranges());
    assert_eq!(emu.stats.baud_changes.load(Ordering::Relaxed), 0);
    assert_eq!(driver.stats().snapshot().baud, 19200);
}
