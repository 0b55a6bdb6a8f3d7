//! The actuator through encoder gaps with real processes: `wheelchair-world` (the simulated chair
//! and boards), `wheelchair-actuator run --backend sim`, and `wheelchair-actuator jog` at 3 rad/s
//! (0.48 m/s) standing in for the controller.
//!
//! The recorded runaways (services/localizer/README.md, runs b2 and c4) came from a loaded host
//! that stalled both processes: the actuator then took an EncoderTicks report older than 50 ms,
//! re-stamped it with its receive time, and differenced it against the world's next, correctly
//! stamped report a millisecond later: tens of rad/s. That speed shrank the gap limit below the
//! read period, odometry froze and the PI drove on the frozen speed. Here the stall is made on
//! purpose with SIGSTOP: actuator stopped, one report published, world stopped, 60 ms, actuator
//! continued (it takes the 60 ms old report), 1 ms, world continued. Three such episodes (one
//! that a stall of the host itself also hits is repeated, at most ten in all); after
//! each the actuator's speed must be back on the truth, its odometry must move with the chair
//! (not freeze; gaps longer than the counters can be unwrapped across lose their motion, which
//! on a loaded host happens on its own), and the chair must keep cruising. Every figure is in
//! the failure messages.

use shared_types::msg::Health;
use shared_types::topics;
use shared_types::TruthPose;
use std::time::{Duration, Instant};
use wheelchair_tests::{wait_for, TestEnv};

/// The commanded wheel speed, rad/s.
const OMEGA: f64 = 3.0;

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill() on a child's pid with a valid signal number.
    let rc = unsafe { libc::kill(pid as i32, sig) };
    assert_eq!(
        rc,
        0,
        "kill({pid}, {sig}): {}",
        std::io::Error::last_os_error()
    );
}

/// Longest gaps between consecutive stamps of a stream, ns: while the episode recovers from the
/// made stall, and while it is measured.
#[derive(Default, Clone, Copy)]
struct Gaps {
    made_gap: u64,
    worst_gap: u64,
}

impl Gaps {
    /// Counts the gap from `*prev` (0: none yet) to `stamp`, then moves `*prev` on.
    fn see(&mut self, prev: &mut u64, stamp: u64, measuring: bool) {
        if *prev > 0 {
            let gap = stamp.saturating_sub(*prev);
            let slot = if measuring {
                &mut self.worst_gap
            } else {
                &mut self.made_gap
            };
            *slot = (*slot).max(gap);
        }
        *prev = stamp;
    }
}

#[test]
fn stalls_with_a_stale_encoder_report_neither_freeze_odometry_nor_run_the_chair_away() {
    let mut env = TestEnv::new("act_gaps");
    let cfg = env.dir.path().join("sim.toml");
    std::fs::write(&cfg, "[world]\nstart = [0.0, 0.0, 0.0]\n").unwrap();
    let cfg = cfg.to_string_lossy().into_owned();
    let rt = env.runtime("act_gaps_test");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let odom = rt.subscriber(&topics::ODOMETRY).unwrap();
    let health = rt.subscriber(&topics::health("actuator")).unwrap();
    let world = env.spawn("world", "wheelchair-world", &["run", "--config", &cfg]);
    let args = ["run", "--backend", "sim", "--config", &cfg];
    let actuator = env.spawn("actuator", "wheelchair-actuator", &args);
    env.spawn("jog", "wheelchair-actuator", &["jog", "--omega", "3.0,3.0"]);

    // Up to speed (bounded: start-up, then 3 rad/s at the 5 rad/s² slew and the 12 V limit).
    wait_for(Duration::from_secs(30), "the chair at 3 rad/s", || {
        truth
            .latest()
            .unwrap()
            .filter(|t| t.wheel_speed.iter().all(|w| (w - OMEGA).abs() < 0.1))
            .map(|_| ())
    });

    // Over every episode, stalled or not: the slowest and fastest true wheel speed.
    let (mut slowest, mut fastest) = (OMEGA, OMEGA);
    let mut report = Vec::new();
    // An episode with a gap in the world's TruthPose (100 Hz) or the actuator's Odometry (50 Hz)
    // beyond STALL_NS while measured, or beyond MADE_STALL_NS while recovering (the made stall
    // is 61-64 ms; one made longer than the boards' 100 ms watchdog gets the chair braked), was
    // hit by a stall of this host (several a second here, 20-150 ms: the pipeline bench's host
    // probe) on top of the one made on purpose; its figures measure the host. It is reported,
    // checked only for what must hold whatever the host does (no runaway, below), and
    // repeated: until CLEAN_EPISODES clean ones, at most MAX_EPISODES in all, and at least one
    // must be clean.
    const CLEAN_EPISODES: usize = 3;
    const MAX_EPISODES: usize = 10;
    const STALL_NS: u64 = 45_000_000;
    const MADE_STALL_NS: u64 = 90_000_000;
    let mut clean = 0;
    for episode in 0..MAX_EPISODES {
        if clean == CLEAN_EPISODES {
            break;
        }
        signal(actuator, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(3)); // the world publishes a report or two
        signal(world, libc::SIGSTOP);
        std::thread::sleep(Duration::from_millis(60));
        signal(actuator, libc::SIGCONT); // takes the 60 ms old report
        std::thread::sleep(Duration::from_millis(1));
        signal(world, libc::SIGCONT);

        // 0.5 s to recover (a speed window is 20 ms), then 0.5 s measured.
        let settle = Instant::now() + Duration::from_millis(500);
        let end = settle + Duration::from_millis(500);
        let (mut first, mut last) = (None, None); // (odometry x, truth x) at the ends
        let mut worst_speed_error: f64 = 0.0;
        let mut last_truth: Option<TruthPose> = None;
        // This episode's true wheel speed furthest from the command.
        let mut worst_true_speed: f64 = OMEGA;
        let (mut truth_prev, mut odom_prev) = (0u64, 0u64);
        let mut gaps = Gaps::default();
        while Instant::now() < end {
            while let Some(t) = truth.take().unwrap() {
                gaps.see(&mut truth_prev, t.header.stamp_ns, Instant::now() >= settle);
                last_truth = Some(*t);
                for w in t.wheel_speed {
                    if (w - OMEGA).abs() > (worst_true_speed - OMEGA).abs() {
                        worst_true_speed = w;
                    }
                    slowest = slowest.min(w);
                    fastest = fastest.max(w);
                }
            }
            while let Some(o) = odom.take().unwrap() {
                // Implausible speeds are never published.
                assert!(
                    o.wheel_speed.iter().all(|w| w.abs() < 25.0),
                    "episode {episode}: odometry wheel speed {:?}",
                    o.wheel_speed
                );
                gaps.see(&mut odom_prev, o.header.stamp_ns, Instant::now() >= settle);
                if let (true, Some(t)) = (Instant::now() >= settle, last_truth) {
                    let e = (0..2)
                        .map(|k| (o.wheel_speed[k] - t.wheel_speed[k]).abs())
                        .fold(0.0, f64::max);
                    worst_speed_error = worst_speed_error.max(e);
                    let pair = (o.x, t.x);
                    first.get_or_insert(pair);
                    last = Some(pair);
                }
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        let (first, last) = (first.expect("no odometry after the stall"), last.unwrap());
        let odom_moved = last.0 - first.0;
        let truth_moved = last.1 - first.1;
        let Gaps {
            made_gap,
            worst_gap,
        } = gaps;
        let stalled = worst_gap > STALL_NS || made_gap > MADE_STALL_NS;
        report.push(format!(
            "episode {episode}: speed error after 0.5 s <= {worst_speed_error:.3} rad/s, odometry \
             moved {odom_moved:.3} m vs truth {truth_moved:.3} m, longest TruthPose/Odometry gap \
             {:.0} ms recovering, {:.0} ms measured{}",
            made_gap as f64 * 1e-6,
            worst_gap as f64 * 1e-6,
            if stalled {
                " (host stall: repeated)"
            } else {
                ""
            }
        ));
        if stalled {
            // Only reported: with a stall inside the window even the pairs of odometry and
            // true position are sampled apart (a CI run read a 0.021 m "gain" from that).
            continue;
        }
        clean += 1;
        let all = report.join("; ");
        // The speed estimate follows the truth (1-2 ticks over the 20 ms window, plus the
        // TruthPose/Odometry sampling offsets at a steady speed).
        assert!(worst_speed_error < 0.3, "{all}");
        // Odometry is not frozen: it moved with the chair (0.48 m/s for ~0.5 s). It may lose the
        // motion of gaps too long to unwrap (a loaded host stalls the processes for up to a few
        // hundred ms: resyncs), never gain any.
        assert!(
            truth_moved > 0.15 && odom_moved > 0.5 * truth_moved && odom_moved < truth_moved + 0.02,
            "{all}"
        );
        // And the chair kept cruising through the made stall.
        assert!(
            (worst_true_speed - OMEGA).abs() < 1.0,
            "true wheel speed reached {worst_true_speed} rad/s; {all}"
        );
    }
    assert!(
        clean >= 1,
        "no episode of {MAX_EPISODES} was free of host stalls: {}",
        report.join("; ")
    );
    // No runaway, in any episode (the recorded ones went to -0.9 and +1.7 m/s). A host stall
    // longer than the boards' 100 ms watchdog may slow the chair (the boards cut the motors
    // and brake: the designed stop), never speed it up or turn a wheel backwards.
    assert!(
        fastest < OMEGA + 1.0 && slowest > -0.3,
        "true wheel speeds from {slowest:.2} to {fastest:.2} rad/s; {}",
        report.join("; ")
    );
    // The Health counters moved: speed holds (slot 7) for each stall; bad replies (slot 5:
    // resyncs + implausible reads).
    let h: Health = wait_for(Duration::from_secs(5), "actuator Health", || {
        health.latest().unwrap().map(|h| *h)
    });
    eprintln!(
        "{}; actuator Health counters {:?}",
        report.join("; "),
        h.counters
    );
    assert!(h.counters[7] >= 3, "speed holds {:?}", h.counters);
}
