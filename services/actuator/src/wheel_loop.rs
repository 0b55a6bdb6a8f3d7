//! The wheel loop: one PI per wheel at the design's sample period, wheel speed from encoder ticks,
//! odometry integrated from the same ticks, and the [`MotorState`] the loop reports.
//!
//! Per period the caller (main.rs or a test) does: [`WheelLoop::on_encoders`] with the newest
//! counters (if the boards answered), [`WheelLoop::control`] for the voltages to send. Commands go
//! to [`WheelLoop::on_command`] whenever they arrive. Everything takes the caller's clock.

use crate::deadman::{CommandVerdict, Deadman, DeadmanConfig};
use crate::fault::{FaultConfig, FaultMonitor, WheelFault};
use serde::{Deserialize, Serialize};
use shared_types::msg::{MotorState, Odometry, WheelCommand};
use std::collections::VecDeque;
use wheelchair_model::encoder::TickDecoder;
use wheelchair_model::{kinematics, pi, ChairParams, ClampedPi, ModelError, WheelSpeedPi};

/// One wheel's PI: the seed's velocity form for the seed gains, the positional form with
/// conditional integration for the high-gain loaded loop (see [`pi::ClampedPi`] for why).
#[derive(Clone, Debug)]
enum WheelPi {
    Seed(WheelSpeedPi),
    Loaded(ClampedPi),
}

impl WheelPi {
    fn step(&mut self, setpoint: f64, measured: f64) -> f64 {
        match self {
            WheelPi::Seed(p) => p.step(setpoint, measured),
            WheelPi::Loaded(p) => p.step(setpoint, measured),
        }
    }
    fn reset(&mut self) {
        match self {
            WheelPi::Seed(p) => p.reset(),
            WheelPi::Loaded(p) => p.reset(),
        }
    }
    fn preload(&mut self, volts: f64, setpoint: f64, measured: f64) {
        match self {
            WheelPi::Seed(p) => p.preload(volts, setpoint, measured),
            WheelPi::Loaded(p) => p.preload(volts, setpoint, measured),
        }
    }
    fn saturated(&self) -> bool {
        match self {
            WheelPi::Seed(p) => p.saturated(),
            WheelPi::Loaded(p) => p.saturated(),
        }
    }
}

/// Which plant the PI gains are placed for.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum GainSet {
    /// The seed's design on the bare motor ([`pi::design`], eq. 8.12, ch. 13.2): Ti cancels the slow
    /// pole, Kp puts the dominant pole 4x faster. On the loaded chair (150x the rotor inertia at the
    /// wheel) it leaves a closed loop with damping ≈ 0.1: the chair oscillates around the set-point.
    Seed,
    /// Pole placement on the loaded wheel ([`loaded_gains`]): a critically damped pair at
    /// `loaded_bandwidth_rad_s`. The default.
    Loaded,
}

/// PI gains and period the loop runs with.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopGains {
    /// Which design they come from (selects the PI form).
    pub set: GainSet,
    /// Proportional gain, V per rad/s.
    pub kp: f64,
    /// Integral time, s.
    pub ti_s: f64,
    /// Sample period, s.
    pub period_s: f64,
    /// Output limit, V.
    pub voltage_limit: f64,
}

/// Gains for the wheel as it is loaded on the ground: [`pi::loaded_gains`] (a critically damped
/// double pole at `bandwidth_rad_s`, placed on the motor with the chair's inertia at its shaft),
/// run at `period_s` with the seed's ±12 V limit.
pub fn loaded_gains(
    chair: &ChairParams,
    bandwidth_rad_s: f64,
    period_s: f64,
) -> Result<LoopGains, ModelError> {
    let g = pi::loaded_gains(chair, bandwidth_rad_s)?;
    Ok(LoopGains {
        set: GainSet::Loaded,
        kp: g.kp,
        ti_s: g.ti_s,
        period_s,
        voltage_limit: pi::DesignSpec::SEED.voltage_limit,
    })
}

/// Settings of the loop (built from the `[actuator]` config by [`crate::config`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LoopConfig {
    /// The chair as the actuator believes it is.
    pub chair: ChairParams,
    /// The PI gains and period.
    pub gains: LoopGains,
    /// Deadman and set-point limits.
    pub deadman: DeadmanConfig,
    /// Window over which wheel speed is differenced from encoder angles, s.
    pub speed_window_s: f64,
    /// The fastest a wheel can plausibly turn, rad/s (`encoder_max_speed_rad_s`; by default 1.5 x
    /// the no-load speed at 12 V, [`ChairParams::no_load_wheel_speed_rad_s`]: 22.8 rad/s). A read
    /// implying more is rejected (resync) and never stored as the wheel speed; it also bounds the
    /// prediction that unwraps the 8-bit counters, so the gap limit cannot collapse.
    pub max_plausible_speed_rad_s: f64,
    /// The largest wheel acceleration the counter unwrapping allows for between a measured speed
    /// and a read, rad/s² (`encoder_max_accel_rad_s2`, default 30: twice what the parking brake
    /// plus full reverse voltage give the loaded wheel, 15 rad/s²).
    pub max_wheel_accel_rad_s2: f64,
    /// While the wheel speed is unknown (the speed window refilling after a resync) the loop holds
    /// the last voltages for at most this long, then 0 V until the speed is measured again, s
    /// (`speed_hold_s`, default 0.01: 5 periods).
    pub speed_hold_s: f64,
    /// Stall and runaway detection ([`crate::fault`]).
    pub faults: FaultConfig,
}

/// Largest uncertainty of a predicted tick delta, ticks, for which the 8-bit counter is still
/// unwrapped (the chosen delta is right while the true one is within ±128 ticks of the
/// prediction; 100 leaves margin for quantization and read noise). Beyond it the decoders resync.
pub const MAX_PREDICTION_UNCERTAINTY_TICKS: f64 = 100.0;

/// Counters of the loop (Health).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopCounters {
    /// Encoder reads so far.
    pub encoder_reads: u64,
    /// Gaps between reads too long to unwrap the 8-bit counters with the predicted delta (its
    /// uncertainty above [`MAX_PREDICTION_UNCERTAINTY_TICKS`]); the decoders are resynchronised
    /// (that gap's motion is lost from odometry) and the speed is unknown until re-measured.
    pub encoder_gaps: u64,
    /// Gaps the signed 8-bit difference could not have decoded (more than ±127 ticks, or a
    /// wrapped counter) that the predicted delta bridged without losing motion.
    pub gaps_bridged: u64,
    /// Reads rejected because they implied a wheel speed above `max_plausible_speed_rad_s`
    /// (mis-stamped or corrupt reads); the decoders are resynchronised.
    pub implausible_reads: u64,
    /// Reads ignored because their time was not after the previous read's.
    pub stale_reads: u64,
    /// Longest interval between two accepted reads, ns (how gappy the boards are).
    pub max_read_interval_ns: u64,
    /// Intervals between accepted reads longer than `speed_hold_s`.
    pub long_read_intervals: u64,
    /// Times the loop lost its measured speed while driving and held the voltages (then 0 V)
    /// instead of running the PI on a stale speed.
    pub speed_holds: u64,
}

/// The newest window speed of a wheel (a full window, or a refilling one while it is the tighter
/// bound), to predict the ticks of the next read.
#[derive(Clone, Copy, Debug)]
struct SpeedRef {
    /// Speed, rad/s.
    w: f64,
    /// Its quantization error bound, rad/s (one tick at each end of the window).
    sigma: f64,
    /// Centre of its window, ns.
    t_ns: u64,
}

/// Wheel speed differenced over a sliding window of decoded angles.
#[derive(Clone, Debug)]
struct SpeedWindow {
    window_ns: u64,
    samples: VecDeque<(u64, f64)>,
}

impl SpeedWindow {
    fn new(window_s: f64) -> Self {
        Self {
            window_ns: (window_s.max(0.0) * 1e9) as u64,
            samples: VecDeque::with_capacity(64),
        }
    }

    /// Adds a sample; the speed over the window, or `None` until there are two samples.
    fn push(&mut self, t_ns: u64, angle: f64) -> Option<f64> {
        self.samples.push_back((t_ns, angle));
        // Keep the oldest sample that is still at least a window old, so the difference spans the
        // full window once there is enough history.
        while self.samples.len() > 2 && t_ns.saturating_sub(self.samples[1].0) >= self.window_ns {
            self.samples.pop_front();
        }
        let (t0, a0) = self.samples[0];
        let dt = t_ns.saturating_sub(t0) as f64 * 1e-9;
        (dt > 0.0).then(|| (angle - a0) / dt)
    }

    fn clear(&mut self) {
        self.samples.clear();
    }

    /// True once the samples span a whole window.
    fn full(&self) -> bool {
        self.span_ns() >= self.window_ns.max(1)
    }

    /// Time between the oldest and the newest sample, ns.
    fn span_ns(&self) -> u64 {
        match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) => b.0.saturating_sub(a.0),
            _ => 0,
        }
    }
}

/// Dead-reckoned pose of the axle centre in the `odom` frame.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct OdometryState {
    /// Position, m.
    pub x: f64,
    /// Position, m.
    pub y: f64,
    /// Heading, rad, wrapped to (−π, π].
    pub theta: f64,
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
    /// Accumulated wheel angles `[left, right]`, rad.
    pub wheel_angle: [f64; 2],
    /// Wheel speeds `[left, right]`, rad/s.
    pub wheel_speed: [f64; 2],
}

/// The two wheel loops, their encoders and the odometry.
#[derive(Clone, Debug)]
pub struct WheelLoop {
    cfg: LoopConfig,
    /// Set-point guard (deadman, limits, ramps).
    pub deadman: Deadman,
    pis: [WheelPi; 2],
    decoders: [TickDecoder; 2],
    speed: [SpeedWindow; 2],
    last_read_ns: Option<u64>,
    rad_per_tick: f64,
    speed_ref: [Option<SpeedRef>; 2],
    /// Both wheels' speeds measured over a full window since the last resync.
    speed_known: bool,
    /// When the loop started holding for want of a measured speed.
    unknown_since_ns: Option<u64>,
    odom: OdometryState,
    volts: [f64; 2],
    setpoint: [f64; 2],
    /// Stall and runaway detection; a fault holds 0 V until the loop is made anew.
    monitor: FaultMonitor,
    /// Counters.
    pub counters: LoopCounters,
}

impl WheelLoop {
    /// A loop at rest: 0 V, set-point held at zero until the first command.
    pub fn new(cfg: LoopConfig) -> Self {
        let g = cfg.gains;
        let pi = match g.set {
            GainSet::Seed => WheelPi::Seed(WheelSpeedPi::with_gains(
                g.kp,
                g.ti_s,
                g.period_s,
                g.voltage_limit,
            )),
            GainSet::Loaded => {
                WheelPi::Loaded(ClampedPi::new(g.kp, g.ti_s, g.period_s, g.voltage_limit))
            }
        };
        let n = cfg.chair.encoder_ticks_per_rev;
        let rad_per_tick = std::f64::consts::TAU / n as f64;
        Self {
            deadman: Deadman::new(cfg.deadman),
            pis: [pi.clone(), pi],
            decoders: [TickDecoder::new(n), TickDecoder::new(n)],
            speed: [
                SpeedWindow::new(cfg.speed_window_s),
                SpeedWindow::new(cfg.speed_window_s),
            ],
            last_read_ns: None,
            rad_per_tick,
            speed_ref: [None; 2],
            speed_known: false,
            unknown_since_ns: None,
            odom: OdometryState::default(),
            volts: [0.0; 2],
            setpoint: [0.0; 2],
            monitor: FaultMonitor::new(cfg.faults),
            counters: LoopCounters::default(),
            cfg,
        }
    }

    /// The loop's settings.
    pub fn config(&self) -> &LoopConfig {
        &self.cfg
    }

    /// Takes a wheel command received at `now_ns` (see [`Deadman::on_command`]).
    pub fn on_command(&mut self, cmd: &WheelCommand, now_ns: u64) -> CommandVerdict {
        self.deadman.on_command(cmd, now_ns)
    }

    /// Takes a wheel command from publisher `source` (see [`Deadman::on_command_from`]).
    pub fn on_command_from(
        &mut self,
        cmd: &WheelCommand,
        source: u128,
        now_ns: u64,
    ) -> CommandVerdict {
        self.deadman.on_command_from(cmd, source, now_ns)
    }

    /// Takes the boards' counters `[left, right]` read at `now_ns`: updates wheel angles, speeds
    /// and the odometry (midpoint integration of `q̇ = S(q)·η`, eq. 6.10, over the read interval).
    ///
    /// The 8-bit counters are unwrapped with the predicted tick delta ([`TickDecoder::delta_near`]:
    /// the newest window speed, within its quantization and `max_wheel_accel_rad_s2` times
    /// its age, clamped to ±`max_plausible_speed_rad_s`, times the read interval), so a gap keeps
    /// its motion while that prediction is certain to ±[`MAX_PREDICTION_UNCERTAINTY_TICKS`];
    /// beyond, the decoders resync. A read implying a speed above the plausible maximum is
    /// rejected (resync) and a window speed above it is never stored. After a resync the speed
    /// is unknown (and the last measured one is reported) until the window is full again.
    pub fn on_encoders(&mut self, counters: [u8; 2], now_ns: u64) {
        self.counters.encoder_reads += 1;
        let Some(t) = self.last_read_ns else {
            self.resync_at(counters, now_ns);
            return;
        };
        if now_ns <= t {
            self.counters.stale_reads += 1;
            return;
        }
        let dt = (now_ns - t) as f64 * 1e-9;
        self.counters.max_read_interval_ns = self.counters.max_read_interval_ns.max(now_ns - t);
        self.counters.long_read_intervals += (dt > self.cfg.speed_hold_s) as u64;
        let rpt = self.rad_per_tick;
        let w_max = self.cfg.max_plausible_speed_rad_s;
        let mut delta = [0i64; 2];
        let (mut gap, mut implausible, mut bridged) = (false, false, false);
        for k in 0..2 {
            let (lo, hi) = self.speed_interval(k, now_ns);
            if (hi - lo) / 2.0 * dt / rpt > MAX_PREDICTION_UNCERTAINTY_TICKS {
                gap = true;
                continue;
            }
            let predicted = (lo + hi) / 2.0 * dt / rpt;
            let Some(d) = self.decoders[k].delta_near(counters[k], predicted) else {
                gap = true;
                continue;
            };
            delta[k] = d;
            // One tick of quantization at each end of the interval is not motion.
            if (d.abs() as f64 - 2.0).max(0.0) * rpt / dt > w_max {
                implausible = true;
            }
            let signed = self.decoders[k].delta_near(counters[k], 0.0) == Some(d);
            bridged |= !signed;
        }
        if gap {
            self.counters.encoder_gaps += 1;
            self.resync_at(counters, now_ns);
            return;
        }
        if implausible {
            self.counters.implausible_reads += 1;
            self.resync_at(counters, now_ns);
            return;
        }
        self.counters.gaps_bridged += bridged as u64;
        self.last_read_ns = Some(now_ns);
        let mut dphi = [0.0; 2];
        let mut window = [None; 2];
        for k in 0..2 {
            let angle = self.decoders[k].advance(counters[k], delta[k]);
            dphi[k] = angle - self.odom.wheel_angle[k];
            self.odom.wheel_angle[k] = angle;
            window[k] = self.speed[k].push(now_ns, angle);
        }
        self.integrate(dphi);
        let full = self.speed.iter().all(SpeedWindow::full);
        let plausible = window.iter().all(|w| w.is_some_and(|w| w.abs() <= w_max));
        if full && !plausible {
            // Every read passed, yet the window says more than physics allows (reads stamped
            // close together): drop the window, keep the angles.
            self.counters.implausible_reads += 1;
            for (s, a) in self.speed.iter_mut().zip(self.odom.wheel_angle) {
                s.clear();
                s.push(now_ns, a);
            }
            self.speed_known = false;
            return;
        }
        self.speed_known = full;
        let a_max = self.cfg.max_wheel_accel_rad_s2;
        for (k, w) in window.iter().enumerate() {
            let span = self.speed[k].span_ns();
            let Some(w) = *w else { continue };
            if span == 0 || w.abs() > w_max {
                continue;
            }
            let r = SpeedRef {
                w,
                sigma: 2.0 * rpt / (span as f64 * 1e-9),
                t_ns: now_ns - span / 2,
            };
            // A refilling window refines the prediction once it is tighter than the aged one
            // (e.g. after boards_restarted, when there is none).
            let aged =
                |o: SpeedRef| o.sigma + a_max * (now_ns.saturating_sub(o.t_ns) as f64 * 1e-9);
            if full || self.speed_ref[k].is_none_or(|o| aged(o) > r.sigma) {
                self.speed_ref[k] = Some(r);
            }
            if full {
                self.odom.wheel_speed[k] = w;
            }
        }
        if full {
            self.update_body_speeds();
        }
    }

    /// The interval `[lo, hi]` the wheel's mean speed over the next read interval lies in, rad/s:
    /// the newest window speed ± (its quantization + `max_wheel_accel_rad_s2` × its age), within
    /// ±`max_plausible_speed_rad_s` (all of it when no speed was measured yet).
    fn speed_interval(&self, k: usize, now_ns: u64) -> (f64, f64) {
        let w_max = self.cfg.max_plausible_speed_rad_s;
        match self.speed_ref[k] {
            Some(r) => {
                let age = now_ns.saturating_sub(r.t_ns) as f64 * 1e-9;
                let sigma = r.sigma + self.cfg.max_wheel_accel_rad_s2 * age;
                let (lo, hi) = ((r.w - sigma).max(-w_max), (r.w + sigma).min(w_max));
                if lo <= hi {
                    (lo, hi)
                } else {
                    (-w_max, w_max)
                }
            }
            None => (-w_max, w_max),
        }
    }

    /// New baseline at `now_ns` from `counters` (first read, a gap too long to unwrap, an
    /// implausible read): the accumulated angles are kept, the speed windows restart and the
    /// speed is unknown until they are full.
    fn resync_at(&mut self, counters: [u8; 2], now_ns: u64) {
        self.last_read_ns = Some(now_ns);
        for (k, &c) in counters.iter().enumerate() {
            self.decoders[k].resync();
            let a = self.decoders[k].advance(c, 0);
            self.speed[k].clear();
            self.speed[k].push(now_ns, a);
        }
        self.speed_known = false;
    }

    /// Midpoint integration of the wheel angle increments `dphi` (eq. 6.10).
    fn integrate(&mut self, dphi: [f64; 2]) {
        let (r, b) = (
            self.cfg.chair.wheel_radius_m,
            self.cfg.chair.half_axle_width_m,
        );
        let ds = r * (dphi[0] + dphi[1]) / 2.0;
        let dth = r * (dphi[1] - dphi[0]) / (2.0 * b);
        let mid = self.odom.theta + dth / 2.0;
        self.odom.x += ds * mid.cos();
        self.odom.y += ds * mid.sin();
        self.odom.theta = wrap_angle(self.odom.theta + dth);
    }

    fn update_body_speeds(&mut self) {
        let (r, b) = (
            self.cfg.chair.wheel_radius_m,
            self.cfg.chair.half_axle_width_m,
        );
        let (v, w) = kinematics::body_speeds(self.odom.wheel_speed, r, b);
        self.odom.v = v;
        self.odom.omega = w;
    }

    /// One control period at `now_ns`: the guarded set-point, then the PI of each wheel on the
    /// latest measured speed (eq. 8.12, Tustin). Returns the armature voltages `[left, right]`.
    ///
    /// Holding zero (deadman, stop, shutdown, once the ramp is done): a wheel within one speed
    /// quantum of rest (one tick over the speed window, 0.038 rad/s by default) gets 0 V (the
    /// boards short the armature: a dynamic brake) instead of chattering by ±Kp·quantum (±3.6 V with
    /// the default gains), and a wheel still rolling gets only braking voltage: an output that would
    /// push it the other way (the integral left over from the stop) is replaced by 0 V and the PI
    /// restarts, so a stopped chair does not back up.
    ///
    /// Speed unknown (the window refilling after a resync: [`WheelLoop::speed_known`], or no
    /// read for longer than `speed_hold_s`): the PI
    /// neither runs nor integrates on the stale speed. The last voltages are held for at most
    /// `speed_hold_s`, then 0 V (the boards' dynamic brake) until the speed is measured again;
    /// while the deadman or a stop holds, 0 V at once. Then the PIs continue bumplessly from the
    /// voltage applied. Each such episode counts in [`LoopCounters::speed_holds`].
    pub fn control(&mut self, now_ns: u64) -> [f64; 2] {
        self.setpoint = self.deadman.setpoint(now_ns);
        if self.monitor.fault().is_some() {
            // Latched: 0 V (the boards' brake) whatever is commanded.
            for p in &mut self.pis {
                p.reset();
            }
            self.volts = [0.0; 2];
            return self.volts;
        }
        let hold_ns = (self.cfg.speed_hold_s * 1e9) as u64;
        let stale = self
            .last_read_ns
            .is_none_or(|t| now_ns.saturating_sub(t) > hold_ns);
        if !self.speed_known || stale {
            let since = *self.unknown_since_ns.get_or_insert_with(|| {
                self.counters.speed_holds += 1;
                now_ns
            });
            let held_s = now_ns.saturating_sub(since) as f64 * 1e-9;
            if held_s >= self.cfg.speed_hold_s || self.deadman.hold_reason().is_some() {
                self.volts = [0.0; 2];
            }
            return self.volts;
        }
        if self.unknown_since_ns.take().is_some() {
            for k in 0..2 {
                self.pis[k].preload(self.volts[k], self.setpoint[k], self.odom.wheel_speed[k]);
            }
        }
        let holding = self.deadman.hold_reason().is_some() && self.deadman.at_rest();
        let quantum = std::f64::consts::TAU
            / self.cfg.chair.encoder_ticks_per_rev as f64
            / self.cfg.speed_window_s.max(self.cfg.gains.period_s);
        for k in 0..2 {
            let w = self.odom.wheel_speed[k];
            let u = self.pis[k].step(self.setpoint[k], w);
            // Holding zero: brake (a voltage against the motion) or nothing; never drive the wheel
            // the other way, which the integral left over from the stop would otherwise do.
            let pushes = u * w > 0.0 || (w == 0.0 && u != 0.0);
            self.volts[k] = if holding && (w.abs() <= 1.01 * quantum || pushes) {
                self.pis[k].reset();
                0.0
            } else {
                u
            };
        }
        let o = &self.odom;
        if self
            .monitor
            .step(
                now_ns,
                self.volts,
                o.wheel_angle,
                o.wheel_speed,
                self.setpoint,
            )
            .is_some()
        {
            self.volts = [0.0; 2];
        }
        self.volts
    }

    /// The latched stall or runaway fault, if any ([`crate::fault`]).
    pub fn fault(&self) -> Option<WheelFault> {
        self.monitor.fault()
    }

    /// Bumpless take-over at `now_ns` of a chair the boards drive with `volts` (what they last
    /// applied: the previous actuator's last `MotorState` voltages if younger than the boards'
    /// watchdog, else 0 V). The set-point starts at the measured wheel speeds
    /// ([`Deadman::take_over`]) and the PIs continue from `volts` with the current error as their
    /// previous error, so the output neither steps nor jumps. Call it once, after the first speed
    /// window of encoder reads and before the first [`WheelLoop::control`].
    pub fn take_over(&mut self, volts: [f64; 2], now_ns: u64) {
        let volts = volts.map(|v| if v.is_finite() { v } else { 0.0 });
        self.deadman.take_over(self.odom.wheel_speed, now_ns);
        self.setpoint = self.deadman.setpoint(now_ns);
        for (k, pi) in self.pis.iter_mut().enumerate() {
            pi.preload(volts[k], self.setpoint[k], self.odom.wheel_speed[k]);
        }
        self.volts = volts;
        self.unknown_since_ns = None;
    }

    /// After the boards were lost and found again (they hold 0 V after their `Stop`): the PIs
    /// restart from 0 V and the encoders from a new baseline.
    pub fn boards_restarted(&mut self) {
        for p in &mut self.pis {
            p.reset();
        }
        self.volts = [0.0; 2];
        for d in &mut self.decoders {
            d.resync();
        }
        for s in &mut self.speed {
            s.clear();
        }
        self.last_read_ns = None;
        self.speed_known = false;
        self.speed_ref = [None; 2];
        self.odom.wheel_speed = [0.0; 2];
    }

    /// True once both wheels' speeds are measured over a full speed window (a take-over needs it).
    pub fn speed_ready(&self) -> bool {
        self.speed_known
    }

    /// True while both wheel speeds are measured over a full window since the last resync: the
    /// PI runs only then (see [`WheelLoop::control`]).
    pub fn speed_known(&self) -> bool {
        self.speed_known
    }

    /// Starts the final ramp to zero (SIGTERM).
    pub fn shutdown(&mut self, now_ns: u64) {
        self.deadman.shutdown(now_ns);
    }

    /// The dead-reckoned odometry.
    pub fn odometry(&self) -> &OdometryState {
        &self.odom
    }

    /// The last voltages from [`WheelLoop::control`].
    pub fn volts(&self) -> [f64; 2] {
        self.volts
    }

    /// The last guarded set-point, rad/s.
    pub fn setpoint(&self) -> [f64; 2] {
        self.setpoint
    }

    /// Writes the odometry into a message (header left to the publisher).
    pub fn fill_odometry(&self, m: &mut Odometry) {
        let o = &self.odom;
        m.x = o.x;
        m.y = o.y;
        m.theta = o.theta;
        m.v = o.v;
        m.omega = o.omega;
        m.wheel_angle = o.wheel_angle;
        m.wheel_speed = o.wheel_speed;
    }

    /// Writes the motor state into a message. The boards cannot measure current, so it is the
    /// armature's quasi-steady value `(V − Km·ω)/Rm` (eq. 8.1 with di/dt = 0; the electrical time
    /// constant is 1.1 ms, shorter than a period).
    pub fn fill_motor_state(&self, m: &mut MotorState) {
        let p = &self.cfg.chair.motor;
        let n = self.cfg.chair.gear_ratio;
        for k in 0..2 {
            let w = &mut m.wheels[k];
            w.voltage = self.volts[k];
            w.speed = self.odom.wheel_speed[k];
            w.current = (self.volts[k] - p.km * n * w.speed) / p.rm;
            w.setpoint = self.setpoint[k];
            w.saturated = self.pis[k].saturated() as u8;
            w._pad = [0; 7];
        }
        m.deadman = self.deadman.deadman_active() as u8;
        m._pad = [0; 7];
    }
}

/// Angle wrapping into (−π, π]: the workspace's one definition.
pub use shared_types::geometry::wrap_angle;

#[cfg(test)]
mod tests {
    use super::*;
    use wheelchair_model::encoder::Encoder;
    use wheelchair_model::{Plant, SlipParams};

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
        eprintln!(
            "counters {c:?}, worst speed error after settling {worst_after_settle}, vmin {vmin}"
        );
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
}
