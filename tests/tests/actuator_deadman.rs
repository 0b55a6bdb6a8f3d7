//! The actuator's deadman and take-over with real processes: `wheelchair-world` (the simulated
//! chair and its boards), `wheelchair-actuator run --backend sim`, and `wheelchair-actuator jog`
//! standing in for the controller (a second jog plays a leftover commander).
//!
//! Physics sets the bounds. The chair (115 kg on 0.16 m wheels, the seed's 12 V motors with
//! Km = 0.78, Rm = 2.42 Ω) carries J = 0.0103 + 0.04 + 115·0.16²/2 = 1.52 kg·m² per wheel, so at
//! −12 V alone a wheel decelerates by at most about Km·12/(Rm·J) + Km²·ω/(Rm·J) = 2.5 rad/s²
//! (+0.17·ω), too weak to stop it quickly. The actuator's deadman (100 ms without a valid command)
//! therefore also engages the parking brakes (15 N·m per wheel: +9.9 rad/s²): 12.6 rad/s², i.e.
//! 2.0 m/s² at the rim (0.2 g), so from 1 rad/s (0.16 m/s) the wheel stops in about 80 ms. Where
//! the time goes after a kill -9 of the commander (measured, unloaded host): the last command came
//! 0-20 ms before the kill, the deadman brakes 100 ms after it (+1-2 ms for the 2 ms loop and the
//! IPC), the wheels are at rest 80 ms later: about 0.18 s, against the 0.25 s. The test
//! takes the brake time from the stamps of the actuator's MotorDrive samples and the stop time
//! from the world's TruthPose samples (500 Hz in this config), each taken as it comes, so the
//! test's polling does not add to the figures; every figure is in the failure messages.

use shared_types::msg::{Health, TruthPose};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_runtime::Subscriber;
use wheelchair_tests::{wait_for, TestEnv};

/// One speed quantum of the actuator's encoders: 1 tick (2π/8192 rad) over its 20 ms window.
const QUANTUM_RAD_S: f64 = std::f64::consts::TAU / 8192.0 / 0.02;
/// The commanded wheel speed, rad/s (0.16 m/s).
const OMEGA: f64 = 1.0;

/// One config for both processes. The actuator asks for SCHED_FIFO (as on the robot) so that a
/// loaded test host does not delay its 2 ms loop; without the privilege it runs normally.
fn world_config(env: &TestEnv) -> String {
    let p = env.dir.path().join("sim.toml");
    let text = "[world]\nstart = [0.0, 0.0, 0.0]\ntruth_rate_hz = 500.0\n\n[actuator]\nrealtime_priority = 20\n";
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

/// Puts the simulated world (the chair's physics and boards) under SCHED_FIFO like the actuator,
/// when the host allows it: real physics is never descheduled, and a world process that a loaded
/// host stalls for tens of ms integrates the stall in retrospect with the drive commands it missed
/// (its MotorDrive buffer holds 4, 8 ms), which would delay the brakes in simulated time by the
/// stall. Without the privilege the figures show the stall (largest TruthPose gap).
fn physics_in_real_time(pid: u32) {
    let param = libc::sched_param { sched_priority: 20 };
    // SAFETY: sched_setscheduler on a child's pid with a valid, initialized sched_param.
    let rc = unsafe { libc::sched_setscheduler(pid as i32, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        eprintln!(
            "wheelchair-world stays at normal priority: {}",
            std::io::Error::last_os_error()
        );
    }
}

/// Waits (bounded) until both true wheel speeds are within 3 % of the jog command.
fn wait_at_speed(truth: &Subscriber<TruthPose>) {
    wait_for(Duration::from_secs(20), "the chair at 1 rad/s", || {
        truth
            .latest()
            .unwrap()
            .filter(|t| t.wheel_speed.iter().all(|w| (w - OMEGA).abs() < 0.03))
            .map(|_| ())
    });
}

fn start_chair(env: &mut TestEnv, cfg: &str) {
    let world = env.spawn("world", "wheelchair-world", &["run", "--config", cfg]);
    physics_in_real_time(world);
    let args = ["run", "--backend", "sim", "--config", cfg];
    env.spawn("actuator", "wheelchair-actuator", &args);
    env.spawn("jog", "wheelchair-actuator", &["jog", "--omega", "1.0,1.0"]);
}

/// Trials of the kill test when the simulated world stalls (see the test).
const TRIALS: u32 = 3;
/// A TruthPose gap beyond this is a stalled world process (it publishes every 2 ms), ns.
const STALL_NS: u64 = 20_000_000;

#[test]
fn killing_the_commander_stops_the_chair() {
    for trial in 1..=TRIALS {
        let mut env = TestEnv::new("act_dead");
        let cfg = world_config(&env);
        let rt = env.runtime("act_test");
        let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
        let state = rt.subscriber(&topics::MOTOR_STATE).unwrap();
        let drive = rt.subscriber(&topics::MOTOR_DRIVE).unwrap();
        let commands = rt.subscriber(&topics::WHEEL_COMMAND).unwrap();
        start_chair(&mut env, &cfg);

        // Up to speed: both true wheel speeds within 3 % of the command (bounded wait: start-up of
        // three processes on a loaded host, then ~1 s of acceleration at the 5 rad/s² slew limit).
        wait_at_speed(&truth);
        // Drain everything older than the kill.
        while state.take().unwrap().is_some() {}
        while drive.take().unwrap().is_some() {}
        while truth.take().unwrap().is_some() {}
        let mut last_cmd_ns = 0;
        while let Some(c) = commands.take().unwrap() {
            last_cmd_ns = c.header().sent_ns;
        }

        env.signal("jog", libc::SIGKILL);
        let killed_ns = monotonic_ns();
        // A command sent in the instant before the kill may still be queued.
        while let Some(c) = commands.take().unwrap() {
            last_cmd_ns = c.header().sent_ns;
        }
        let ms = |t: u64| t.saturating_sub(killed_ns) as f64 * 1e-6;
        let silence_ms = killed_ns.saturating_sub(last_cmd_ns) as f64 * 1e-6;

        // Everything after the kill is measured on the stamps of the samples themselves, each taken
        // as it comes (the actuator's MotorDrive every 2 ms, the world's TruthPose every 2 ms), so
        // neither the test's polling nor a late look at the topics adds to the figures.
        let mut brake_ns = None; // first MotorDrive with the brakes on
        let mut zero_ns = None; // first TruthPose with both wheels below one speed quantum
        let mut prev: Option<(u64, f64)> = None;
        let mut peak_decel = 0.0f64; // m/s² at the rim, from consecutive TruthPose samples
        let mut truth_gap = 0u64; // largest gap between TruthPose samples (world stalls), ns
        let mut drive_gap = 0u64; // largest gap between MotorDrive samples (actuator stalls), ns
        let mut prev_drive: Option<u64> = None;
        let r = 0.16;
        let figures = |brake: Option<u64>, zero: Option<u64>, decel: f64, tg: u64, dg: u64| {
            format!(
                "last command {silence_ms:.1} ms before the kill; brakes on {}; true wheel speed zero \
                 {}; peak deceleration {decel:.2} m/s²; largest gaps: TruthPose {:.1} ms, MotorDrive \
                 {:.1} ms",
                brake.map_or("never".into(), |t| format!("{:.1} ms", ms(t))),
                zero.map_or("never".into(), |t| format!("{:.1} ms", ms(t))),
                tg as f64 * 1e-6,
                dg as f64 * 1e-6,
            )
        };
        // Bounded wait, polled every 0.5 ms (fast enough to take every 2 ms sample before a buffer
        // of 4 overflows).
        let deadline = Instant::now() + Duration::from_secs(3);
        while brake_ns.is_none() || zero_ns.is_none() {
            while let Some(d) = drive.take().unwrap() {
                let ds = d.header().stamp_ns;
                if let Some(p) = prev_drive {
                    drive_gap = drive_gap.max(ds.saturating_sub(p));
                }
                prev_drive = Some(ds);
                if d.brake != 0 && brake_ns.is_none() {
                    brake_ns = Some(ds);
                }
            }
            while let Some(t) = truth.take().unwrap() {
                let ts = t.header().stamp_ns;
                let w = 0.5 * (t.wheel_speed[0] + t.wheel_speed[1]);
                if let Some((tp, wp)) = prev {
                    truth_gap = truth_gap.max(ts.saturating_sub(tp));
                    if ts > tp + 500_000 {
                        peak_decel = peak_decel.max((wp - w) * r / ((ts - tp) as f64 * 1e-9));
                    }
                }
                prev = Some((ts, w));
                if zero_ns.is_none() && t.wheel_speed.iter().all(|w| w.abs() < QUANTUM_RAD_S) {
                    zero_ns = Some(ts);
                }
            }
            assert!(
                Instant::now() < deadline,
                "no brakes or no stop 3 s after the kill: {}",
                figures(brake_ns, zero_ns, peak_decel, truth_gap, drive_gap)
            );
            std::thread::sleep(Duration::from_micros(500));
        }
        let text = figures(brake_ns, zero_ns, peak_decel, truth_gap, drive_gap);
        eprintln!("kill -9 of the commander (trial {trial}): {text}");
        // A stalled world (TruthPose gap beyond STALL_NS) integrates the stall in retrospect with
        // the commands it missed, which moves the stop in simulated time by the stall: that trial
        // measures the host, not the chair. Repeat it (at most TRIALS times; the last one counts
        // whatever happened, and its figures name the stall).
        if truth_gap > STALL_NS && trial < TRIALS {
            eprintln!(
                "  the simulated world stalled {:.1} ms: trial repeated",
                truth_gap as f64 * 1e-6
            );
            continue;
        }
        let (brake_ms, zero_ms) = (ms(brake_ns.unwrap()), ms(zero_ns.unwrap()));
        // (a) The deadman fires 100 ms after the last valid command (which came before the kill) and
        // engages the brakes in the same 2 ms period (measured 71-113 ms under load); 50 ms allowed
        // for a loaded host. A 200 ms deadman would fail here.
        assert!(
            brake_ms <= 100.0 + 50.0,
            "the deadman braked {brake_ms:.1} ms after the kill (limit 150: 100 ms timeout + 50 ms \
             scheduling): {text}"
        );
        // (b) The figure: the true wheel speed (wheelchair-world) at zero within 250 ms of the
        // kill. From 0.16 m/s the brakes and -12 V stop the chair in about 80 ms (2 m/s²), so the
        // nominal figure is about 180 ms and 70 ms are left for a loaded host.
        assert!(
            zero_ms <= 250.0,
            "true wheel speed zero {zero_ms:.1} ms after the kill (limit 250): {text}"
        );
        // Not by an implausible stop: the deceleration stays what a seated rider can take (the
        // docs state 2.0-2.3 m/s², 0.2 g); 3 m/s² allows for the sampling of the truth.
        assert!(
            peak_decel <= 3.0,
            "peak deceleration {peak_decel:.2} m/s² is too harsh for a rider: {text}"
        );

        // (c) The actuator's MotorState shows the deadman with the set-point at zero.
        let stop_ns = wait_for(
            Duration::from_secs(3),
            "MotorState with the deadman flag and the set-point at zero",
            || {
                while let Some(m) = state.take().unwrap() {
                    if m.deadman == 1 && m.wheels.iter().all(|w| w.setpoint == 0.0) {
                        return Some(m.header().stamp_ns);
                    }
                }
                None
            },
        );
        eprintln!(
            "MotorState set-point zero {:.0} ms after the kill",
            ms(stop_ns)
        );

        // The actuator keeps holding zero and counts one deadman activation. (The true speed is not
        // re-checked here: when the simulated world process is descheduled on a loaded host it
        // integrates the stall with the last braking voltage it received and the chair backs up in
        // the simulation; on the robot the boards apply each command as it comes.)
        std::thread::sleep(Duration::from_millis(500));
        while let Some(m) = state.take().unwrap() {
            assert!(
                m.deadman == 1 && m.wheels.iter().all(|w| w.setpoint == 0.0),
                "not holding zero: {:?}",
                *m
            );
        }
        let health = rt.subscriber(&topics::health("actuator")).unwrap();
        let h: Health = wait_for(Duration::from_secs(2), "actuator health", || {
            health.latest().unwrap().map(|h| *h)
        });
        // At least the one activation after the kill (a commander descheduled for 100 ms on a loaded
        // host also fires it, correctly).
        assert!(h.counters[2] >= 1, "deadman activations {:?}", h.counters);
        assert!(h.counters[0] > 10, "commands accepted {:?}", h.counters);
        break;
    }
}

#[test]
fn a_killed_actuator_is_stopped_by_the_boards_and_a_restart_takes_over_smoothly() {
    let mut env = TestEnv::new("act_take");
    let cfg = world_config(&env);
    let rt = env.runtime("act_test");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let drive = rt.subscriber(&topics::MOTOR_DRIVE).unwrap();
    let world_health = rt.subscriber(&topics::health("world")).unwrap();
    start_chair(&mut env, &cfg);
    wait_at_speed(&truth);
    let trips_before = wait_for(Duration::from_secs(2), "world health", || {
        world_health.latest().unwrap().map(|h| h.counters[2])
    });

    // kill -9: no shutdown code runs, the last drive voltage stays on the boards until their
    // own 100 ms watchdog cuts it.
    env.signal("actuator", libc::SIGKILL);
    let killed = Instant::now();
    env.wait_exit("actuator", Duration::from_secs(5));
    let speed_at_kill = truth
        .latest()
        .unwrap()
        .map(|t| t.wheel_speed[0])
        .unwrap_or(OMEGA);
    wait_for(Duration::from_secs(2), "the boards' watchdog trip", || {
        world_health
            .latest()
            .unwrap()
            .filter(|h| h.counters[2] > trips_before)
            .map(|_| ())
    });
    let trip_after = killed.elapsed();
    assert!(
        trip_after >= Duration::from_millis(95),
        "watchdog tripped {trip_after:?} after the kill: before its 100 ms?"
    );
    // After the trip the boards hold 0 V and their parking brakes: the chair stops.
    wait_for(
        Duration::from_secs(3),
        "the chair stopped by the boards",
        || {
            truth
                .latest()
                .unwrap()
                .filter(|t| t.wheel_speed.iter().all(|w| w.abs() < QUANTUM_RAD_S))
                .map(|_| ())
        },
    );
    assert!(
        speed_at_kill > 0.9,
        "was not moving at the kill: {speed_at_kill}"
    );

    // Restart: the new actuator reads the encoders for a window, then drives from the 0 V the
    // boards apply, the set-point slewing up from the measured (zero) speed.
    while drive.take().unwrap().is_some() {}
    env.spawn(
        "actuator2",
        "wheelchair-actuator",
        &["run", "--backend", "sim", "--config", &cfg],
    );
    let mut volts: Vec<(u64, [f64; 2])> = Vec::new();
    let t0 = Instant::now();
    while t0.elapsed() < Duration::from_secs(20) && volts.len() < 150 {
        while let Some(d) = drive.take().unwrap() {
            volts.push((d.header().seq, d.voltage));
        }
        std::thread::sleep(Duration::from_micros(500));
    }
    assert!(
        volts.len() >= 150,
        "only {} MotorDrive samples from the restarted actuator",
        volts.len()
    );
    let first = volts[0].1;
    assert!(
        first.iter().all(|v| v.abs() < 1.0),
        "first voltage {first:?}: the boards were at 0 V"
    );
    // No jump through the take-over (its first 25 periods, 50 ms): between consecutive samples
    // the voltage moves by less than the encoders' quantization can explain (Kp = 93.8 V/(rad/s)
    // × one speed quantum 0.038 rad/s = 3.6 V; allow two quanta). A restart without take-over
    // would step by up to 12 V at once. Later periods are not checked: when the simulated world
    // process is descheduled on a loaded host its encoder stream pauses, and the catch-up is a
    // real step in the measured speed.
    let kp = 93.834;
    let max_step = 2.0 * kp * QUANTUM_RAD_S;
    let mut worst = 0.0f64;
    for w in volts[..26].windows(2) {
        if w[1].0 == w[0].0 + 1 {
            for k in 0..2 {
                worst = worst.max((w[1].1[k] - w[0].1[k]).abs());
            }
        }
    }
    eprintln!("take-over: first drive {first:?} V, largest step {worst:.2} V in 25 periods");
    assert!(
        worst <= max_step,
        "voltage jumped by {worst:.2} V between periods (limit {max_step:.2} V)"
    );
    // And it follows the command again.
    wait_for(Duration::from_secs(10), "the chair back at 1 rad/s", || {
        truth
            .latest()
            .unwrap()
            .filter(|t| t.wheel_speed.iter().all(|w| (w - OMEGA).abs() < 0.03))
            .map(|_| ())
    });
}

#[test]
fn sigterm_brakes_and_exits_zero() {
    let mut env = TestEnv::new("act_term");
    let cfg = world_config(&env);
    let rt = env.runtime("act_test");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let drive = rt.subscriber(&topics::MOTOR_DRIVE).unwrap();
    start_chair(&mut env, &cfg);
    wait_at_speed(&truth);
    while drive.take().unwrap().is_some() {}
    env.signal("actuator", libc::SIGTERM);
    // Collect its drive samples while it brakes (a dead publisher's samples are gone).
    let mut all = Vec::new();
    let t0 = Instant::now();
    let status = loop {
        while let Some(d) = drive.take().unwrap() {
            all.push(d.voltage);
        }
        if let Some(s) = env.child("actuator").try_wait().unwrap() {
            break s;
        }
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "actuator still running 5 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_micros(500));
    };
    assert!(
        status.success(),
        "exit {status:?}: {}",
        env.stderr("actuator")
    );
    // The last drive it sent is 0 V, and it braked before that (negative voltage on a chair
    // rolling forward, and the wheels slowed down).
    assert_eq!(
        all.last(),
        Some(&[0.0, 0.0]),
        "last MotorDrive {:?}",
        all.last()
    );
    assert!(
        all.iter().any(|v| v[0] < -1.0 && v[1] < -1.0),
        "never braked: {:?}",
        &all[..all.len().min(10)]
    );
    let t = truth.latest().unwrap().expect("TruthPose");
    assert!(
        t.wheel_speed[0] < OMEGA - 0.3,
        "did not brake on SIGTERM: {:?}",
        t.wheel_speed
    );
}

#[test]
fn a_second_commander_cannot_drive_the_chair_nor_inherit_it() {
    let mut env = TestEnv::new("act_two");
    let cfg = world_config(&env);
    let rt = env.runtime("act_test");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let health = rt.subscriber(&topics::health("actuator")).unwrap();
    start_chair(&mut env, &cfg);
    wait_at_speed(&truth);
    // A second jog asks for a spin the other way; the first stays the commander.
    env.spawn(
        "jog2",
        "wheelchair-actuator",
        &["jog", "--omega", "-1.0,1.0"],
    );
    std::thread::sleep(Duration::from_secs(1));
    let t: TruthPose = *truth.latest().unwrap().expect("TruthPose");
    assert!(
        t.wheel_speed.iter().all(|w| (w - OMEGA).abs() < 0.05),
        "the second commander moved the wheels: {:?}",
        t.wheel_speed
    );
    let foreign = wait_for(
        Duration::from_secs(5),
        "the foreign count in Health",
        || {
            let mut text = None;
            while let Some(h) = health.take().unwrap() {
                text = Some(shared_types::msg::read_str(&h.text).to_string());
            }
            text.filter(|t| !t.ends_with("foreign 0"))
        },
    );
    assert!(foreign.contains("foreign"), "{foreign}");
    // The first commander dies: the second, which was sending all along, does not inherit the
    // chair; the wheels stop.
    env.signal("jog", libc::SIGKILL);
    wait_for(Duration::from_secs(3), "the chair at rest", || {
        truth
            .latest()
            .unwrap()
            .filter(|t| t.wheel_speed.iter().all(|w| w.abs() < QUANTUM_RAD_S))
            .map(|_| ())
    });
    std::thread::sleep(Duration::from_millis(500));
    let t: TruthPose = *truth.latest().unwrap().expect("TruthPose");
    assert!(
        t.wheel_speed.iter().all(|w| w.abs() < QUANTUM_RAD_S),
        "the leftover commander drove the chair: {:?}",
        t.wheel_speed
    );
}
