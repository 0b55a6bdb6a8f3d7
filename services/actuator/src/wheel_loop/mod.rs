//! The wheel loop: one PI per wheel at the design's sample period, wheel speed from encoder ticks,
//! odometry integrated from the same ticks, and the [`MotorState`] the loop reports.
//!
//! Per period the caller (main.rs or a test) does: [`WheelLoop::on_encoders`] with the newest
//! counters (if the boards answered), [`WheelLoop::control`] for the voltages to send. Commands go
//! to [`WheelLoop::on_command`] whenever they arrive. Everything takes the caller's clock.
//!
//! The PI gains and forms are in [`gains`], the encoder speed window in `speed`, the stall and
//! runaway monitor in [`crate::fault`], the set-point guard in [`crate::deadman`].

use crate::deadman::{CommandVerdict, Deadman, DeadmanConfig};
use crate::fault::{FaultConfig, FaultMonitor, WheelFault};
use shared_types::msg::{MotorState, Odometry, WheelCommand};
use wheelchair_model::encoder::TickDecoder;
use wheelchair_model::{kinematics, ChairParams, ClampedPi, WheelSpeedPi};

pub mod gains;
mod speed;
#[cfg(test)]
mod tests;

use gains::WheelPi;
pub use gains::{loaded_gains, GainSet, LoopGains};
use speed::{SpeedRef, SpeedWindow};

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
