//! The wheel loop: one PI per wheel at the design's sample period, wheel speed from encoder ticks,
//! odometry integrated from the same ticks, and the [`MotorState`] the loop reports.
//!
//! Per period the caller (main.rs or a test) does: [`WheelLoop::on_encoders`] with the newest
//! counters (if the boards answered), [`WheelLoop::control`] for the voltages to send. Commands go
//! to [`WheelLoop::on_command`] whenever they arrive. Everything takes the caller's clock.

use crate::deadman::{CommandVerdict, Deadman, DeadmanConfig};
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
}

/// Counters of the loop (Health).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LoopCounters {
    /// Encoder reads so far.
    pub encoder_reads: u64,
    /// Gaps between reads long enough for the 8-bit counter to be ambiguous at the speed limit;
    /// the decoder is resynchronised (that gap's motion is lost from odometry).
    pub encoder_gaps: u64,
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
        match (self.samples.front(), self.samples.back()) {
            (Some(a), Some(b)) => b.0.saturating_sub(a.0) >= self.window_ns,
            _ => false,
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
    odom: OdometryState,
    volts: [f64; 2],
    setpoint: [f64; 2],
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
            odom: OdometryState::default(),
            volts: [0.0; 2],
            setpoint: [0.0; 2],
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

    /// Takes the boards' counters `[left, right]` read at `now_ns`: updates wheel angles, speeds
    /// and the odometry (midpoint integration of `q̇ = S(q)·η`, eq. 6.10, over the read interval).
    pub fn on_encoders(&mut self, counters: [u8; 2], now_ns: u64) {
        self.counters.encoder_reads += 1;
        if let Some(t) = self.last_read_ns {
            // The signed 8-bit difference is unambiguous below 128 ticks between reads; allow 100
            // at 1.5x the current speed plus 1 rad/s of margin for a wheel that accelerates.
            let w = self.odom.wheel_speed[0]
                .abs()
                .max(self.odom.wheel_speed[1].abs());
            let max_gap_ns = ((100.0 * self.rad_per_tick / (1.5 * w + 1.0)) * 1e9) as u64;
            if now_ns.saturating_sub(t) > max_gap_ns {
                self.counters.encoder_gaps += 1;
                for d in &mut self.decoders {
                    d.resync();
                }
                for s in &mut self.speed {
                    s.clear();
                }
            }
        }
        let dt = self
            .last_read_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9);
        self.last_read_ns = Some(now_ns);
        let mut dphi = [0.0; 2];
        for k in 0..2 {
            let r = self.decoders[k].update(counters[k], dt);
            dphi[k] = r.angle_rad - self.odom.wheel_angle[k];
            self.odom.wheel_angle[k] = r.angle_rad;
            // Until the window has two samples again (after a resync) the last speed stands.
            if let Some(w) = self.speed[k].push(now_ns, r.angle_rad) {
                self.odom.wheel_speed[k] = w;
            }
        }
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
    pub fn control(&mut self, now_ns: u64) -> [f64; 2] {
        self.setpoint = self.deadman.setpoint(now_ns);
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
        self.volts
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
        self.odom.wheel_speed = [0.0; 2];
    }

    /// True once both wheels' speeds are measured over a full speed window (a take-over needs it).
    pub fn speed_ready(&self) -> bool {
        self.speed.iter().all(SpeedWindow::full)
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

/// Wraps an angle to (−π, π].
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r -= t;
    }
    r
}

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
        // The chair is rolling at 20 ticks per 2 ms (7.7 rad/s) under the previous actuator's 3 V.
        lp.on_encoders([0, 0], 0);
        lp.on_encoders([20, 20], 2 * MS);
        lp.take_over([3.0, 3.0], 2 * MS);
        lp.on_encoders([40, 40], 4 * MS);
        let u = lp.control(4 * MS);
        // The set-point starts at the measured speed, so the error is zero and the output stays
        // at the voltage taken over: no step, no kick.
        assert!(
            (u[0] - 3.0).abs() < 1e-9 && (u[1] - 3.0).abs() < 1e-9,
            "{u:?}"
        );
        assert!((lp.setpoint()[0] - lp.odometry().wheel_speed[0]).abs() < 1e-9);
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
