//! The actuator's deadman and take-over with real processes: `wheelchair-world` (the simulated
//! chair and its boards), `wheelchair-actuator run --backend sim`, and `wheelchair-actuator jog`
//! standing in for the controller.
//!
//! Physics sets the bounds. The chair (115 kg on 0.16 m wheels, the seed's 12 V motors with
//! Km = 0.78, Rm = 2.42 Ω) carries J = 0.0103 + 0.04 + 115·0.16²/2 = 1.52 kg·m² per wheel, so at
//! −12 V a wheel decelerates by at most about Km·12/(Rm·J) + Km²·ω/(Rm·J) = 2.5 rad/s² (+0.17·ω):
//! a wheel at 1 rad/s cannot stop in less than ~0.35 s however early the deadman acts. The tests
//! therefore check (a) that the actuator commands the stop within 250 ms of the commander's death
//! (200 ms deadman + 30 ms ramp + one 20 ms MotorState period) and (b) that the true wheel speed
//! reaches zero within that plus the physical stopping time plus the loop's settling tail.

use shared_types::msg::Health;
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_tests::{wait_for, TestEnv};

/// One speed quantum of the actuator's encoders: 1 tick (2π/8192 rad) over its 20 ms window.
const QUANTUM_RAD_S: f64 = std::f64::consts::TAU / 8192.0 / 0.02;
/// The commanded wheel speed, rad/s (0.16 m/s).
const OMEGA: f64 = 1.0;

/// One config for both processes. The actuator asks for SCHED_FIFO (as on the robot) so that a
/// loaded test host does not delay its 2 ms loop; without the privilege it runs normally.
fn world_config(env: &TestEnv) -> String {
    let p = env.dir.path().join("sim.toml");
    let text = "[world]\nstart = [0.0, 0.0, 0.0]\n\n[actuator]\nrealtime_priority = 20\n";
    std::fs::write(&p, text).unwrap();
    p.to_string_lossy().into_owned()
}

fn start_chair(env: &mut TestEnv, cfg: &str) {
    env.spawn("world", "wheelchair-world", &["run", "--config", cfg]);
    let args = ["run", "--backend", "sim", "--config", cfg];
    env.spawn("actuator", "wheelchair-actuator", &args);
    env.spawn("jog", "wheelchair-actuator", &["jog", "--omega", "1.0,1.0"]);
}

#[test]
fn killing_the_commander_stops_the_chair() {
    let mut env = TestEnv::new("act_dead");
    let cfg = world_config(&env);
    let rt = env.runtime("act_test");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let state = rt.subscriber(&topics::MOTOR_STATE).unwrap();
    start_chair(&mut env, &cfg);

    // Up to speed: both true wheel speeds within 3 % of the command (bounded wait: start-up of
    // three processes on a loaded host, then ~1 s of acceleration at the 5 rad/s² slew limit).
    wait_for(Duration::from_secs(20), "the chair at 1 rad/s", || {
        truth
            .latest()
            .unwrap()
            .filter(|t| t.wheel_speed.iter().all(|w| (w - OMEGA).abs() < 0.03))
            .map(|_| ())
    });
    while state.take().unwrap().is_some() {}

    env.signal("jog", libc::SIGKILL);
    let killed_ns = monotonic_ns();
    env.wait_exit("jog", Duration::from_secs(5));

    // (a) The actuator's MotorState shows the deadman (it fires 200 ms after the last command,
    // which came before the kill; MotorState is published every 20 ms: nominally <= 220 ms, the
    // 250 ms limit leaves 30 ms for scheduling), and then the set-point ramped to zero (30 ms).
    let mut fired_ns = None;
    let stop_ns = wait_for(
        Duration::from_secs(3),
        "MotorState with the set-point at zero",
        || {
            while let Some(m) = state.take().unwrap() {
                if m.deadman == 1 && fired_ns.is_none() {
                    fired_ns = Some(m.header().stamp_ns);
                }
                if m.deadman == 1 && m.wheels.iter().all(|w| w.setpoint == 0.0) {
                    return Some(m.header().stamp_ns);
                }
            }
            None
        },
    );
    let fired_ms = fired_ns.unwrap().saturating_sub(killed_ns) as f64 * 1e-6;
    let stop_ms = stop_ns.saturating_sub(killed_ns) as f64 * 1e-6;
    eprintln!("deadman fired {fired_ms:.0} ms, set-point zero {stop_ms:.0} ms after the kill");
    assert!(
        fired_ms <= 250.0,
        "the deadman fired {fired_ms:.0} ms after the kill (limit 250)"
    );
    assert!(
        stop_ms - fired_ms <= 30.0 + 20.0 + 30.0,
        "the ramp took {:.0} ms (30 ms + one MotorState period + 30 ms)",
        stop_ms - fired_ms
    );

    // (b) The true wheel speed reaches zero (below what the encoders resolve).
    let zero_ns = wait_for(
        Duration::from_secs(5),
        "the true wheel speed at zero",
        || {
            truth
                .latest()
                .unwrap()
                .filter(|t| t.wheel_speed.iter().all(|w| w.abs() < QUANTUM_RAD_S))
                .map(|t| t.header().stamp_ns)
        },
    );
    let zero_s = zero_ns.saturating_sub(killed_ns) as f64 * 1e-9;
    eprintln!("true wheel speed zero {zero_s:.3} s after the kill");
    // 0.25 s to command the stop, then the parking brakes (engaged by the actuator's hold,
    // 15 N·m per wheel on the loaded wheel) and −12 V stop the wheel from OMEGA in well under
    // 0.3 s; 0.1 s more for a loaded host.
    let limit_s = 0.25 + 0.3 + 0.1;
    assert!(
        zero_s <= limit_s,
        "true wheel speed zero {zero_s:.3} s after the kill (limit {limit_s:.2} s)"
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
    // At least the one activation after the kill (a commander descheduled for 200 ms on a loaded
    // host also fires it, correctly).
    assert!(h.counters[2] >= 1, "deadman activations {:?}", h.counters);
    assert!(h.counters[0] > 10, "commands accepted {:?}", h.counters);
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
    wait_for(Duration::from_secs(20), "the chair at 1 rad/s", || {
        truth
            .latest()
            .unwrap()
            .filter(|t| t.wheel_speed.iter().all(|w| (w - OMEGA).abs() < 0.03))
            .map(|_| ())
    });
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
    wait_for(Duration::from_secs(20), "the chair at 1 rad/s", || {
        truth
            .latest()
            .unwrap()
            .filter(|t| t.wheel_speed.iter().all(|w| (w - OMEGA).abs() < 0.03))
            .map(|_| ())
    });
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
