//! `wheelchair-world` as a process: it publishes the truth at the start pose, encoder counters
//! every 2 ms and the verdict; drive voltages move the chair and the encoders see it; when drive
//! commands stop, the boards' own 100 ms watchdog cuts the voltage; bad config exits 2.

use shared_types::msg::{read_str, Health};
use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_tests::{wait_for, TestEnv};

#[test]
fn bad_config_exits_2_naming_the_key() {
    let env = TestEnv::new("wld_cfg");
    env.assert_config_rejected(
        "wheelchair-world",
        "[world]\nphysics_rate_hz = 200.0\n",
        "physics_rate_hz",
    );
}

#[test]
fn live_world_drives_reports_and_its_boards_time_out() {
    let mut env = TestEnv::new("wld_live");
    let cfg = env.dir.path().join("world.toml");
    std::fs::write(
        &cfg,
        "[world]\nstart = [1.0, 2.0, 0.5]\ntrajectory_csv = \"traj.csv\"\n",
    )
    .unwrap();
    let rt = env.runtime("world_test");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let ticks = rt.subscriber(&topics::ENCODER_TICKS).unwrap();
    let verdict = rt.subscriber(&topics::RUN_VERDICT).unwrap();
    let health = rt.subscriber(&topics::health("world")).unwrap();
    let drive = rt.publisher(&topics::MOTOR_DRIVE).unwrap();
    env.spawn(
        "world",
        "wheelchair-world",
        &["run", "--config", cfg.to_str().unwrap()],
    );

    // At rest at the start pose.
    let t0 = wait_for(Duration::from_secs(10), "first TruthPose", || {
        truth.latest().unwrap().map(|t| *t)
    });
    assert!(
        (t0.x - 1.0).abs() < 1e-9 && (t0.y - 2.0).abs() < 1e-9 && (t0.theta - 0.5).abs() < 1e-9,
        "{t0:?}"
    );
    wait_for(Duration::from_secs(5), "RunVerdict", || {
        verdict.latest().unwrap().map(|_| ())
    });

    // Encoder counters at 500 Hz: the header sequence numbers and data stamps over ~0.5 s give
    // the published rate even if this test thread is descheduled and its buffer overflows.
    // Bounds: not above 500 Hz (+1 %), not below half of it on a loaded 2-core host.
    let first = wait_for(Duration::from_secs(1), "EncoderTicks", || {
        ticks.latest().unwrap().map(|t| *t.header())
    });
    std::thread::sleep(Duration::from_millis(500));
    let last = wait_for(Duration::from_secs(1), "EncoderTicks", || {
        ticks.latest().unwrap().map(|t| *t.header())
    });
    let rate = (last.seq - first.seq) as f64 / ((last.stamp_ns - first.stamp_ns) as f64 * 1e-9);
    eprintln!("EncoderTicks published at {rate:.1} Hz");
    assert!(
        (250.0..=505.0).contains(&rate),
        "EncoderTicks at {rate:.0} Hz (expected 500)"
    );

    // Drive 8 V on both wheels for 1 s, a command every 20 ms: the chair moves along θ = 0.5 and
    // the encoder counters change.
    let c0 = wait_for(Duration::from_secs(1), "ticks", || {
        ticks.latest().unwrap().map(|t| t.counter)
    });
    let begin = Instant::now();
    while begin.elapsed() < Duration::from_secs(1) {
        drive
            .publish(None, shared_types::time::monotonic_ns(), |m| {
                m.voltage = [8.0, 8.0]
            })
            .unwrap();
        std::thread::sleep(Duration::from_millis(20));
    }
    let moving = wait_for(Duration::from_secs(1), "TruthPose while driving", || {
        truth.latest().unwrap().map(|t| *t)
    });
    assert!(moving.v > 0.05 && moving.wheel_speed[0] > 0.3, "{moving:?}");
    let heading = (moving.y - 2.0).atan2(moving.x - 1.0);
    assert!((heading - 0.5).abs() < 1e-6, "travel heading {heading}");
    let c1 = wait_for(Duration::from_secs(1), "ticks", || {
        ticks.latest().unwrap().map(|t| t.counter)
    });
    assert_ne!(c0, c1, "encoder counters must move");

    // Commands stop: the boards' watchdog trips (Health counter 2) within its 100 ms (+ slack).
    let h: Health = wait_for(
        Duration::from_secs(2),
        "world Health showing a watchdog trip",
        || {
            let mut found = None;
            while let Some(h) = health.take().unwrap() {
                if h.counters[2] >= 1 {
                    found = Some(*h);
                }
            }
            found
        },
    );
    assert!(
        h.counters[0] >= 30,
        "drive commands accepted: {}",
        h.counters[0]
    );
    assert_eq!(h.counters[1], 0, "none rejected");
    assert!(h.counters[5] > 1000, "physics substeps: {}", h.counters[5]);
    assert_eq!(read_str(&h.service), "world");
    // The tripped boards hold the parking brakes: from ~0.2 m/s the chair stops in well under 1 s.
    let stopped = wait_for(
        Duration::from_secs(2),
        "the chair to stop after the watchdog",
        || {
            truth
                .latest()
                .unwrap()
                .filter(|t| t.v.abs() < 1e-3 && t.wheel_speed[0].abs() < 0.01)
                .map(|t| *t)
        },
    );
    assert!(stopped.omega.abs() < 1e-3, "{stopped:?}");

    // SIGTERM: a clean exit that writes the true trajectory (100 Hz) next to the config.
    env.signal("world", libc::SIGTERM);
    let status = env.wait_exit("world", Duration::from_secs(5));
    assert!(status.success(), "{status:?}: {}", env.stderr("world"));
    let csv = std::fs::read_to_string(env.dir.path().join("traj.csv")).expect("trajectory CSV");
    let mut lines = csv.lines();
    assert_eq!(lines.next(), Some("t_s,x,y,theta,v,omega"));
    let rows: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|f| f.parse().unwrap()).collect())
        .collect();
    let last_t = rows.last().unwrap()[0];
    // More than 1.5 s of driving and stopping were recorded, one sample per published TruthPose:
    // at most one per 10 ms of sim time, and at least half of those even on a loaded host (a
    // wake later than a whole period publishes once, it does not burst).
    let n = rows.len() as f64;
    assert!(
        last_t > 1.5 && n <= 100.0 * last_t + 2.0 && n >= 50.0 * last_t,
        "{} samples up to t = {last_t} s",
        rows.len()
    );
    let last = rows.last().unwrap();
    assert!(
        (last[1] - stopped.x).abs() < 0.01 && (last[2] - stopped.y).abs() < 0.01,
        "{last:?} vs {stopped:?}"
    );
}
