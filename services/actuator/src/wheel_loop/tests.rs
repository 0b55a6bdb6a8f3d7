//! Unit tests of the wheel loop, mostly closed loop on the chair model.

use super::*;
use wheelchair_model::encoder::Encoder;
use wheelchair_model::{pi, Plant, SlipParams};

const MS: u64 = 1_000_000;

fn cfg() -> LoopConfig {
    let chair = ChairParams::default();
    let period = pi::design(&chair.motor).unwrap().sample_period_s;
    LoopConfig {
        chair,
        gains: loaded_gains(&chair, 10.0, period).unwrap(),
        deadman: DeadmanConfig::default(),
        speed_window_s: 0.02,
        max_plausible_speed_rad_s: 1.5 * chair.no_load_wheel_speed_rad_s(12.0),
        max_wheel_accel_rad_s2: 30.0,
        speed_hold_s: 0.01,
        faults: FaultConfig::default(),
    }
}

fn cmd(l: f64, r: f64) -> WheelCommand {
    WheelCommand {
        omega: [l, r],
        ..Default::default()
    }
}

/// Closed loop on the model's chair: the loop reads the simulated encoders every period and
/// drives the plant's motors. Returns (plant, loop, time in ns).
fn run(
    lp: &mut WheelLoop,
    plant: &mut Plant,
    enc: &mut [Encoder; 2],
    t_ns: &mut u64,
    seconds: f64,
    mut each: impl FnMut(&mut WheelLoop, &Plant, u64),
) {
    let period = lp.config().gains.period_s;
    let n = (seconds / period).round() as usize;
    for _ in 0..n {
        each(lp, plant, *t_ns);
        let a = plant.wheel_angles();
        lp.on_encoders([enc[0].read(a[0]), enc[1].read(a[1])], *t_ns);
        let u = lp.control(*t_ns);
        plant.step(period, u);
        *t_ns += (period * 1e9) as u64;
    }
}

#[test]
fn loop_tracks_a_set_point_on_the_chair_and_odometry_follows_the_truth() {
    let c = cfg();
    let mut lp = WheelLoop::new(c);
    let mut plant = Plant::new(c.chair, SlipParams::default(), 3).unwrap();
    let mut enc = [Encoder::new(8192, 0.0, 1), Encoder::new(8192, 0.0, 2)];
    let mut t = 0;
    // 6 s at 2 rad/s straight (0.32 m/s), commands at 50 Hz.
    run(&mut lp, &mut plant, &mut enc, &mut t, 6.0, |lp, _, now| {
        if now % (20 * MS) < 2 * MS {
            lp.on_command(&cmd(2.0, 2.0), now);
        }
    });
    let w = plant.wheel_speeds();
    // Settled: within 2 % of the set-point (the loop is critically damped at 10 rad/s, and the
    // 5 rad/s² slew plus the 12 V limit take about 1 s).
    assert!(
        (w[0] - 2.0).abs() < 0.04 && (w[1] - 2.0).abs() < 0.04,
        "wheel speeds {w:?}"
    );
    // Odometry against the true pose: only quantization separates them (no slip): 1 tick is
    // 0.12 mm at the rim.
    let o = lp.odometry();
    assert!(
        (o.x - plant.x()).abs() < 0.002,
        "x {} vs {}",
        o.x,
        plant.x()
    );
    assert!(o.y.abs() < 0.002 && o.theta.abs() < 0.01, "{o:?}");
    assert!((o.v - plant.v()).abs() < 0.02, "v {} vs {}", o.v, plant.v());
}

#[test]
fn a_frozen_encoder_at_speed_latches_a_stall_and_0_v_and_normal_driving_never_does() {
    let c = cfg();
    let mut lp = WheelLoop::new(c);
    let mut plant = Plant::new(c.chair, SlipParams::default(), 3).unwrap();
    let mut enc = [Encoder::new(8192, 0.0, 1), Encoder::new(8192, 0.0, 2)];
    let mut t = 0;
    // Start, turn, stop hard and start again: no fault (the monitor's false-alarm side).
    for (secs, l, r) in [
        (3.0, 6.0, 6.0),
        (1.0, 2.0, 6.0),
        (1.0, 0.0, 0.0),
        (3.0, 8.0, 8.0),
    ] {
        run(&mut lp, &mut plant, &mut enc, &mut t, secs, |lp, _, now| {
            lp.on_command(&cmd(l, r), now);
        });
        assert_eq!(lp.fault(), None, "{l} / {r} rad/s");
    }
    assert!(plant.wheel_speeds()[0] > 6.0, "{:?}", plant.wheel_speeds());
    // The left counter freezes at over 6 rad/s (1 m/s): the board still answers.
    let frozen = plant.wheel_angles()[0];
    let t_freeze = t;
    let period = lp.config().gains.period_s;
    let mut fault_at = None;
    for _ in 0..(1.0 / period) as usize {
        lp.on_command(&cmd(8.0, 8.0), t);
        let a = plant.wheel_angles();
        lp.on_encoders([enc[0].read(frozen), enc[1].read(a[1])], t);
        let u = lp.control(t);
        if lp.fault().is_some() {
            fault_at.get_or_insert(t);
            assert_eq!(u, [0.0; 2], "a latched fault applies 0 V");
        }
        plant.step(period, u);
        t += (period * 1e9) as u64;
    }
    let at = fault_at.expect("the frozen encoder was not detected");
    let after_s = (at - t_freeze) as f64 * 1e-9;
    eprintln!("frozen encoder detected {after_s:.3} s after the freeze");
    // Two blocks of fault_time_s at most: the PI winds up within a few periods.
    assert!(
        after_s <= 2.0 * c.faults.time_s,
        "detected {after_s:.3} s after the freeze"
    );
    assert!(
        matches!(lp.fault(), Some(WheelFault::Stall { wheel: 0, .. })),
        "{:?}",
        lp.fault()
    );
    // Latched whatever is commanded next.
    lp.on_command(&cmd(1.0, 1.0), t);
    assert_eq!(lp.control(t), [0.0; 2]);
}

#[test]
fn spin_in_place_odometry_matches_heading() {
    let c = cfg();
    let mut lp = WheelLoop::new(c);
    let mut plant = Plant::new(c.chair, SlipParams::default(), 3).unwrap();
    let mut enc = [Encoder::new(8192, 0.0, 1), Encoder::new(8192, 0.0, 2)];
    let mut t = 0;
    run(&mut lp, &mut plant, &mut enc, &mut t, 4.0, |lp, _, now| {
        lp.on_command(&cmd(-1.0, 1.0), now);
    });
    let o = lp.odometry();
    assert!(
        (wrap_angle(o.theta - plant.theta())).abs() < 0.01,
        "{} vs {}",
        o.theta,
        plant.theta()
    );
    assert!(plant.theta().abs() > 0.5, "did not spin: {}", plant.theta());
    assert!(o.x.abs() < 0.003 && o.y.abs() < 0.003, "{o:?}");
}

#[test]
fn silence_stops_the_chair_and_it_stays_stopped() {
    let c = cfg();
    let mut lp = WheelLoop::new(c);
    let mut plant = Plant::new(c.chair, SlipParams::default(), 3).unwrap();
    let mut enc = [Encoder::new(8192, 0.0, 1), Encoder::new(8192, 0.0, 2)];
    let mut t = 0;
    run(&mut lp, &mut plant, &mut enc, &mut t, 3.0, |lp, _, now| {
        lp.on_command(&cmd(1.0, 1.0), now);
    });
    assert!((plant.wheel_speeds()[0] - 1.0).abs() < 0.05);
    // Commands stop. Physics: at −12 V the loaded wheel decelerates at about
    // Km·12/(Rm·J) = 2.5 rad/s², so 1 rad/s takes ≥ 0.4 s after the deadman (0.1 s). (This
    // plant has no brakes: in the processes the boards' parking brakes add 9.9 rad/s².)
    let timeout = c.deadman.timeout_s;
    let t_silent = t;
    let mut stopped_at = None;
    run(&mut lp, &mut plant, &mut enc, &mut t, 3.0, |_, p, now| {
        let w = p.wheel_speeds();
        if stopped_at.is_none() && w[0].abs() < 0.038 && w[1].abs() < 0.038 {
            stopped_at = Some(now);
        }
    });
    let stop_s = (stopped_at.expect("never stopped") - t_silent) as f64 * 1e-9;
    let m = c.chair.loaded_motor_params();
    let decel = m.km * 12.0 / (m.rm * m.jm);
    // No faster than physics allows, no slower than deadman + ramp + physics + 0.3 s of PI tail.
    assert!(
        stop_s > timeout + 0.8 / decel,
        "stop in {stop_s} s is faster than 12 V allows"
    );
    assert!(
        stop_s < timeout + 0.03 + 1.0 / decel + 0.3,
        "stop took {stop_s} s"
    );
    // "Stopped" = below one speed quantum (1 tick per 20 ms window, 0.038 rad/s): what the
    // encoders can tell from zero.
    let w = plant.wheel_speeds();
    assert!(
        w[0].abs() < 0.038 && w[1].abs() < 0.038,
        "still moving {w:?}"
    );
    assert_eq!(lp.deadman.counters.activations, 1);
    assert!(lp.volts()[0].abs() < 1.0, "volts at rest {:?}", lp.volts());
}

#[test]
fn take_over_continues_from_the_given_voltage() {
    let c = cfg();
    let mut lp = WheelLoop::new(c);
    // The chair is rolling at 20 ticks per 2 ms (7.7 rad/s) under the previous actuator's 3 V;
    // one speed window (20 ms) of reads, then the take-over.
    for k in 0..=10u64 {
        lp.on_encoders([(20 * k % 256) as u8; 2], 2 * k * MS);
    }
    assert!(lp.speed_ready());
    lp.take_over([3.0, 3.0], 20 * MS);
    lp.on_encoders([220; 2], 22 * MS);
    let u = lp.control(22 * MS);
    // The set-point starts at the measured speed, so the error is zero and the output stays
    // at the voltage taken over: no step, no kick.
    assert!(
        (u[0] - 3.0).abs() < 1e-9 && (u[1] - 3.0).abs() < 1e-9,
        "{u:?}"
    );
    assert!((lp.setpoint()[0] - lp.odometry().wheel_speed[0]).abs() < 1e-9);
}

/// One period of the closed loop with a chosen encoder read: `read` is `None` (no report this
/// period) or `Some((true read time, stamp))`: the counter is sampled at the plant's state of
/// the true read time (the plant is stepped in 0.5 ms pieces so reads can fall between
/// periods), the loop sees `stamp`.
struct Rig {
    lp: WheelLoop,
    plant: Plant,
    enc: [Encoder; 2],
    t: u64,
    cmd: f64,
    /// Every period's voltages after the disturbance.
    volts: Vec<[f64; 2]>,
}

impl Rig {
    /// A chair cruising straight at `w` rad/s (commands at every period, 6 s to settle: the
    /// 12 V limit, not the 5 rad/s² slew, bounds the acceleration near 8 rad/s).
    fn cruising(w: f64) -> Self {
        let c = cfg();
        let mut r = Rig {
            lp: WheelLoop::new(c),
            plant: Plant::new(c.chair, SlipParams::default(), 3).unwrap(),
            enc: [Encoder::new(8192, 0.0, 1), Encoder::new(8192, 0.0, 2)],
            t: 0,
            cmd: w,
            volts: Vec::new(),
        };
        for _ in 0..3000 {
            r.period(true);
        }
        let s = r.plant.wheel_speeds();
        assert!((s[0] - w).abs() < 0.05 && (s[1] - w).abs() < 0.05, "{s:?}");
        r.volts.clear();
        r
    }

    fn period_ns(&self) -> u64 {
        (self.lp.config().gains.period_s * 1e9) as u64
    }

    /// One period: command, optionally a read stamped `stamp_offset_ns` after its true time,
    /// control, physics.
    fn period_with(&mut self, read: Option<i64>) {
        let now = self.t;
        self.lp.on_command(&cmd(self.cmd, self.cmd), now);
        if let Some(off) = read {
            let a = self.plant.wheel_angles();
            let c = [self.enc[0].read(a[0]), self.enc[1].read(a[1])];
            self.lp.on_encoders(c, (now as i64 + off) as u64);
        }
        let u = self.lp.control(now);
        self.volts.push(u);
        let p = self.period_ns();
        self.plant.step(p as f64 * 1e-9, u);
        self.t += p;
    }

    fn period(&mut self, read: bool) {
        self.period_with(read.then_some(0));
    }
}

/// A recorded runaway reproduced on the virtual clock: a chair cruising at 5 rad/s
/// (0.8 m/s), the host stalls for 30 ms (no encoder reads: 196 ticks, beyond the ±127 of the
/// signed 8-bit difference), then a loaded host delivers one read whose stamp is 8 ms later
/// than the counter (a stale report stamped with its receive time) and the next one on
/// time. Differencing the two reads after the resync over the 0.5 ms between their stamps
/// would give 55 ticks (~85 rad/s); that speed would shrink the gap limit below the read
/// period, every later read would resync, odometry would freeze and the PI would drive the
/// wheels backwards on the frozen 85 rad/s. The test holds that none of that happens.
#[test]
fn a_stall_and_a_mis_stamped_read_do_not_freeze_odometry_or_run_the_chair_away() {
    let mut r = Rig::cruising(5.0);
    let p = r.period_ns() as i64;
    let a_start = r.plant.wheel_angles();
    let o_start = r.lp.odometry().wheel_angle;
    // 30 ms without reads (the loop keeps running on its last speed).
    for _ in 0..15 {
        r.period(false);
    }
    // The stale report: counter of now, stamp 8 ms later. Then one 0.5 ms after that stamp.
    r.period_with(Some(8_000_000));
    r.period_with(Some(8_500_000 - p));
    // Normal reads again for 1 s.
    let a0 = r.plant.wheel_angles();
    let o0 = r.lp.odometry().wheel_angle;
    let mut worst_after_settle: f64 = 0.0;
    let (mut a_late, mut o_late) = (a0, o0);
    for k in 0..500 {
        r.period(true);
        let truth = r.plant.wheel_speeds();
        let est = r.lp.odometry().wheel_speed;
        // Implausible speeds never stand, not even for a period.
        assert!(
            est[0].abs() < 25.0 && est[1].abs() < 25.0,
            "period {k}: speed estimate {est:?} (truth {truth:?})"
        );
        if k == 14 {
            a_late = r.plant.wheel_angles();
            o_late = r.lp.odometry().wheel_angle;
        }
        // Within a speed window plus a few periods the estimate is back on the truth.
        if k >= 15 {
            let e = (est[0] - truth[0]).abs().max((est[1] - truth[1]).abs());
            worst_after_settle = worst_after_settle.max(e);
        }
    }
    assert!(
        worst_after_settle < 0.2,
        "speed estimate off the truth by {worst_after_settle} rad/s after it settled"
    );
    // Odometry follows the wheels: over the whole episode it lost at most the motion of the
    // mis-stamped 8 ms (the read that contradicts the stamps is rejected with its delta:
    // 5 rad/s × 8 ms = 0.04 rad), and over the last 0.97 s (4.8 rad) it is within 2 ticks.
    let a1 = r.plant.wheel_angles();
    let o1 = r.lp.odometry().wheel_angle;
    let tick = std::f64::consts::TAU / 8192.0;
    for k in 0..2 {
        let (truth, est) = (a1[k] - a_start[k], o1[k] - o_start[k]);
        assert!(
            est <= truth + 2.0 * tick && est > truth - 5.0 * 0.008 - 2.0 * tick,
            "wheel {k}: odometry moved {est} rad over the episode, the wheel {truth} rad"
        );
    }
    let (a1, o1) = (a1, o1);
    let _ = (a0, o0);
    for k in 0..2 {
        let (truth, est) = (a1[k] - a_late[k], o1[k] - o_late[k]);
        assert!(
            (truth - est).abs() < 2.0 * tick && truth > 4.5,
            "wheel {k}: odometry moved {est} rad, the wheel {truth} rad"
        );
    }
    // The chair kept cruising: no wheel ran away, no voltage reversed it.
    let w = r.plant.wheel_speeds();
    assert!(
        (w[0] - 5.0).abs() < 0.5 && (w[1] - 5.0).abs() < 0.5,
        "wheels {w:?}"
    );
    let vmin = r.volts.iter().flatten().copied().fold(f64::MAX, f64::min);
    assert!(vmin > -1.0, "a cruising chair got {vmin} V");
    // The contradicting read was rejected and the loop held while it re-measured the speed.
    let c = r.lp.counters;
    assert!(c.implausible_reads >= 1 && c.speed_holds >= 1, "{c:?}");
    eprintln!("counters {c:?}, worst speed error after settling {worst_after_settle}, vmin {vmin}");
}

/// Speed unknown after a resync: the last voltage is held for `speed_hold_s`, then 0 V until
/// the window is full again; the PI then continues from 0 V without a kick. Under the
/// deadman it is 0 V at once.
#[test]
fn unknown_speed_holds_then_zeroes_the_drive_and_resumes_bumplessly() {
    let mut r = Rig::cruising(5.0);
    let p = r.period_ns();
    let hold_periods = (r.lp.config().speed_hold_s / (p as f64 * 1e-9)).ceil() as usize;
    let holds0 = r.lp.counters.speed_holds;
    // No reads for 200 ms: the speed goes stale after `speed_hold_s`, the voltage is held
    // for `speed_hold_s` more, then 0 V. Then the gap cannot be unwrapped: resync.
    for _ in 0..100 {
        r.period(false);
    }
    let gap: Vec<[f64; 2]> = std::mem::take(&mut r.volts);
    let held = gap[hold_periods + 1];
    assert!(held[0] > 2.0, "{held:?}");
    let first_zero = gap.iter().position(|v| *v == [0.0; 2]).unwrap();
    assert!(
        first_zero <= 2 * hold_periods + 2,
        "0 V only from gap period {first_zero}"
    );
    for (i, v) in gap.iter().enumerate().skip(hold_periods + 1) {
        let want = if i < first_zero { held } else { [0.0; 2] };
        assert_eq!(*v, want, "gap period {i}");
    }
    let mut volts = Vec::new();
    for _ in 0..30 {
        r.period(true);
        volts.push((r.lp.speed_known(), r.lp.volts()));
    }
    assert_eq!(r.lp.counters.speed_holds, holds0 + 1, "one episode");
    assert_eq!(r.lp.counters.encoder_gaps, 1);
    let unknown = volts.iter().take_while(|(k, _)| !k).count();
    // The window (20 ms) refills in 10-11 periods, at 0 V.
    assert!(
        (10..=12).contains(&unknown),
        "unknown for {unknown} periods"
    );
    for (i, (_, v)) in volts.iter().take(unknown).enumerate() {
        assert_eq!(*v, [0.0; 2], "period {i}");
    }
    // Resumed: from 0 V, the first outputs stay within the PI's integral steps (no jump to the
    // limit on an old error).
    let first = volts[unknown].1;
    assert!(
        first[0].abs() < 4.0,
        "first output after the hold {first:?}"
    );
    // The deadman with an unknown speed: 0 V at once.
    let mut lp = WheelLoop::new(cfg());
    lp.on_encoders([0, 0], 0);
    assert!(!lp.speed_known());
    assert_eq!(lp.control(MS), [0.0; 2]);
}

/// A read stamped right after the previous one but carrying many ticks (a stale report
/// re-stamped late, a corrupt counter) implies more than the plausible speed: it is rejected,
/// never stored, and does not shrink any gap limit.
#[test]
fn an_implausible_read_is_rejected_not_stored() {
    let mut lp = WheelLoop::new(cfg());
    for k in 0..=10u64 {
        lp.on_encoders([(10 * k) as u8; 2], 2 * k * MS);
    }
    let w = lp.odometry().wheel_speed[0];
    assert!((w - 3.83).abs() < 0.05, "{w}");
    // 60 ticks in 0.3 ms = 153 rad/s.
    lp.on_encoders([160, 160], 20 * MS + 300_000);
    assert_eq!(lp.counters.implausible_reads, 1);
    assert_eq!(lp.odometry().wheel_speed[0], w);
    assert!(!lp.speed_known());
    // Normal reads continue (no gap storm) and the speed is measured again after a window.
    for k in 1..=11u64 {
        lp.on_encoders([(160 + 10 * k) as u8; 2], 20 * MS + 300_000 + 2 * k * MS);
    }
    assert_eq!(lp.counters.encoder_gaps, 0);
    assert!(lp.speed_known());
    let w = lp.odometry().wheel_speed[0];
    assert!((w - 3.83).abs() < 0.05, "{w}");
}

/// A 30 ms gap at 8 rad/s (313 ticks: the 8-bit counter wraps once and a bit) is bridged by
/// the predicted tick delta: no motion is lost from odometry and no resync happens.
#[test]
fn a_gap_that_aliases_the_counter_is_unwrapped_with_the_predicted_delta() {
    let mut r = Rig::cruising(8.0);
    let a0 = r.plant.wheel_angles();
    let o0 = r.lp.odometry().wheel_angle;
    let gaps0 = r.lp.counters.encoder_gaps;
    for _ in 0..15 {
        r.period(false);
    }
    for _ in 0..20 {
        r.period(true);
    }
    let a1 = r.plant.wheel_angles();
    let o1 = r.lp.odometry().wheel_angle;
    let tick = std::f64::consts::TAU / 8192.0;
    for k in 0..2 {
        let (truth, est) = (a1[k] - a0[k], o1[k] - o0[k]);
        assert!(
            (truth - est).abs() < 2.0 * tick,
            "wheel {k}: odometry moved {est} rad, the wheel {truth} rad"
        );
    }
    assert_eq!(r.lp.counters.encoder_gaps, gaps0, "no resync needed");
    let est = r.lp.odometry().wheel_speed;
    let truth = r.plant.wheel_speeds();
    assert!((est[0] - truth[0]).abs() < 0.1, "{est:?} vs {truth:?}");
}

/// With no speed measured yet (after `boards_restarted`) the prediction spans ±22.8 rad/s,
/// too wide to unwrap a 4 ms interval; the refilling window must narrow it, or a loaded host
/// reading every 4 ms would resync forever (0 V forever).
#[test]
fn a_restart_on_a_host_that_reads_every_4_ms_measures_the_speed_again() {
    let mut lp = WheelLoop::new(cfg());
    lp.boards_restarted();
    // 5.1 rad/s: 26.6 ticks per 4 ms; reads at 2, then every 4 ms.
    let ticks = |t_ms: f64| (t_ms * 26.6 / 4.0).floor() as i64;
    lp.on_encoders([0, 0], 0);
    let mut t = 2.0;
    let mut known_at = None;
    while t < 60.0 {
        let c = ticks(t).rem_euclid(256) as u8;
        lp.on_encoders([c, c], (t * 1e6) as u64);
        if known_at.is_none() && lp.speed_known() {
            known_at = Some(t);
        }
        t += 4.0;
    }
    assert_eq!(lp.counters.encoder_gaps, 0, "{:?}", lp.counters);
    let known_at = known_at.expect("speed never known");
    assert!(known_at <= 26.0, "speed known only at {known_at} ms");
    let w = lp.odometry().wheel_speed[0];
    let truth = 26.6 / 4.0 * std::f64::consts::TAU / 8192.0 * 1e3;
    assert!((w - truth).abs() < 0.1, "{w} vs {truth}");
    let a = lp.odometry().wheel_angle[0];
    let want = ticks(58.0) as f64 * std::f64::consts::TAU / 8192.0;
    assert!((a - want).abs() < 1e-9, "{a} vs {want}");
}

#[test]
fn a_long_encoder_gap_resyncs_instead_of_decoding_a_wrong_angle() {
    let mut lp = WheelLoop::new(cfg());
    lp.on_encoders([0, 0], 0);
    lp.on_encoders([10, 10], 2 * MS);
    // 200 ms later the counter could have wrapped many times: no angle is decoded from it.
    lp.on_encoders([200, 200], 202 * MS);
    assert_eq!(lp.counters.encoder_gaps, 1);
    let step = std::f64::consts::TAU / 8192.0;
    assert!((lp.odometry().wheel_angle[0] - 10.0 * step).abs() < 1e-12);
}
