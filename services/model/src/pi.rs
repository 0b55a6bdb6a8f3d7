//! PI wheel-speed controller (seed eq. 8.12): design, discrete Tustin form, step-response check.
//!
//! Design ([`design`]), the seed's recipe (ch. 8, 13.2):
//! 1. `Ti = −1/p_slow`: the controller zero `−1/Ti` cancels the slow open-loop pole, leaving the
//!    loop `L(s) = Kp·Km / (A·s·(s − p_fast))`.
//! 2. `Kp` by pole placement on that root locus: the closed-loop polynomial is
//!    `s² − p_fast·s + Kp·Km/A`; putting its dominant root at `s₁ = k·p_slow` (k = 4, "4x faster")
//!    gives `Kp = A·s₁·(p_fast − s₁)/Km`. This is reachable only while `|s₁| ≤ |p_fast|/2` (the
//!    break-away point); beyond it the poles go complex and [`design`] reports an error.
//! 3. Sample period (seed rule): `ω_n = 20 × bandwidth of G_ol(s)`, `T = 1/ω_n`, where `G_ol` is the
//!    motor's open-loop speed transfer function (its −3 dB bandwidth is 25.3 rad/s, so T ≈ 2 ms).
//!
//! Discretization ([`WheelSpeedPi`]): Tustin (ch. 9.2), `s ← (2/T)(z−1)/(z+1)`, in velocity form
//! `u_k = u_{k−1} + Kp·(e_k − e_{k−1}) + Kp·T/(2Ti)·(e_k + e_{k−1})` (eq. 8.12 discretized).
//! The velocity form keeps the integrator in the output itself, so clamping the output to ±12 V
//! is the anti-windup (the seed has none; it matters when a loaded chair starts and saturates),
//! and a restarted actuator can load the last applied voltage for a bumpless take-over.
//!
//! On the chair ([`loaded_gains`], [`ClampedPi`]): the seed designs on the bare motor, but on the
//! ground each wheel carries 150x the rotor's inertia and that design is damped ≈ 0.1. The loop
//! the actuator runs (and the controller's offline runs model) places a critically damped double
//! pole for the loaded wheel instead, and its high gain (Kp ≈ 94 V/(rad/s)) needs the positional
//! form with conditional integration ([`ClampedPi`]) as its anti-windup: one implementation here,
//! used by `wheelchair-actuator` and `wheelchair-controller`.

use crate::chair::ChairParams;
use crate::motor::{DcMotor, MotorParams};
use crate::ModelError;

/// The design rule's two numbers; [`DesignSpec::SEED`] is the seed's choice.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DesignSpec {
    /// Dominant closed-loop pole / slow open-loop pole. Seed: 4.
    pub speedup: f64,
    /// Sampling "frequency" ω_n as a multiple of the open-loop bandwidth; T = 1/ω_n. Seed: 20.
    pub bandwidth_multiple: f64,
    /// Output limit, V (symmetric). Seed hardware: 12 V.
    pub voltage_limit: f64,
}

impl DesignSpec {
    /// The seed's rule: 4x faster dominant pole, ω_n = 20 × bandwidth, ±12 V.
    pub const SEED: DesignSpec = DesignSpec {
        speedup: 4.0,
        bandwidth_multiple: 20.0,
        voltage_limit: 12.0,
    };
}

impl Default for DesignSpec {
    fn default() -> Self {
        Self::SEED
    }
}

/// Result of [`design`]: gains, sample period and the predicted closed-loop figures.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PiDesign {
    /// Open-loop poles `[slow, fast]`, rad/s (eq. 8.10-8.11).
    pub open_loop_poles: [f64; 2],
    /// Closed-loop poles `[dominant, fast]`, rad/s.
    pub closed_loop_poles: [f64; 2],
    /// Proportional gain, V per rad/s.
    pub kp: f64,
    /// Integral time, s (`Ti = −1/p_slow`).
    pub ti_s: f64,
    /// −3 dB bandwidth of the motor's open-loop G(s), rad/s.
    pub bandwidth_rad_s: f64,
    /// Sample period T = 1/(multiple × bandwidth), s.
    pub sample_period_s: f64,
    /// Dominant closed-loop time constant −1/s₁, s (seed: 0.00981 s).
    pub tau_cl_s: f64,
    /// First-order prediction of the 10-90 % rise time, 2.2·τ, s (seed: 0.021 s).
    pub predicted_rise_s: f64,
    /// First-order prediction of the 2 % settling time, 3.9·τ, s (seed: 0.038 s).
    pub predicted_settling_s: f64,
    /// Output limit, V.
    pub voltage_limit: f64,
}

/// Designs the PI loop for `motor` with the seed's rule ([`DesignSpec::SEED`]).
pub fn design(motor: &MotorParams) -> Result<PiDesign, ModelError> {
    design_with(motor, &DesignSpec::SEED)
}

/// Designs the PI loop for `motor` with an explicit rule (see the module doc).
pub fn design_with(motor: &MotorParams, spec: &DesignSpec) -> Result<PiDesign, ModelError> {
    motor.validate()?;
    if !(spec.speedup.is_finite() && spec.speedup > 0.0) {
        return Err(ModelError::InvalidParameter {
            name: "speedup",
            value: spec.speedup,
            why: "must be > 0",
        });
    }
    if !(spec.bandwidth_multiple.is_finite() && spec.bandwidth_multiple > 0.0) {
        return Err(ModelError::InvalidParameter {
            name: "bandwidth_multiple",
            value: spec.bandwidth_multiple,
            why: "must be > 0",
        });
    }
    if !(spec.voltage_limit.is_finite() && spec.voltage_limit > 0.0) {
        return Err(ModelError::InvalidParameter {
            name: "voltage_limit",
            value: spec.voltage_limit,
            why: "must be > 0",
        });
    }
    let [slow, fast] = motor.open_loop_poles();
    if slow == fast {
        return Err(ModelError::Design(
            "open-loop poles are complex or repeated; no slow pole to cancel".into(),
        ));
    }
    let ti_s = -1.0 / slow;
    let s1 = spec.speedup * slow;
    if s1.abs() > fast.abs() / 2.0 {
        return Err(ModelError::Design(format!(
            "dominant pole {s1:.3} rad/s is beyond the break-away point {:.3} rad/s",
            fast / 2.0
        )));
    }
    // Closed loop s² − p_fast·s + Kp·Km/A: roots s1 and s2 = p_fast − s1.
    let kp = motor.a() * s1 * (fast - s1) / motor.km;
    let s2 = fast - s1;
    let bw = motor.bandwidth_rad_s();
    let t = 1.0 / (spec.bandwidth_multiple * bw);
    let tau = -1.0 / s1;
    Ok(PiDesign {
        open_loop_poles: [slow, fast],
        closed_loop_poles: [s1, s2],
        kp,
        ti_s,
        bandwidth_rad_s: bw,
        sample_period_s: t,
        tau_cl_s: tau,
        predicted_rise_s: 2.2 * tau,
        predicted_settling_s: 3.9 * tau,
        voltage_limit: spec.voltage_limit,
    })
}

/// The discrete PI wheel-speed controller of one wheel (Tustin velocity form, see module doc).
///
/// Call [`WheelSpeedPi::step`] once per sample period with the set-point and the measured speed;
/// it returns the voltage to apply until the next sample.
#[derive(Debug, Clone)]
pub struct WheelSpeedPi {
    kp: f64,
    /// Kp·T/(2Ti), the Tustin integral coefficient.
    ki_half: f64,
    limit: f64,
    u_prev: f64,
    e_prev: Option<f64>,
    saturated: bool,
}

impl WheelSpeedPi {
    /// A controller with the design's gains and period, output at 0 V.
    pub fn new(design: &PiDesign) -> Self {
        Self::with_gains(
            design.kp,
            design.ti_s,
            design.sample_period_s,
            design.voltage_limit,
        )
    }

    /// A controller with explicit gains: `kp` V/(rad/s), `ti_s` s, period `t_s` s (the rate the
    /// caller really runs at), `limit` V.
    pub fn with_gains(kp: f64, ti_s: f64, t_s: f64, limit: f64) -> Self {
        Self {
            kp,
            ki_half: kp * t_s / (2.0 * ti_s),
            limit,
            u_prev: 0.0,
            e_prev: Some(0.0),
            saturated: false,
        }
    }

    /// One sample: returns the voltage, clamped to ±limit (eq. 8.12, Tustin). Non-finite inputs
    /// hold the previous output (the caller counts them).
    pub fn step(&mut self, setpoint_rad_s: f64, measured_rad_s: f64) -> f64 {
        let e = setpoint_rad_s - measured_rad_s;
        if !e.is_finite() {
            return self.u_prev;
        }
        let e_prev = self.e_prev.unwrap_or(e);
        let u = self.u_prev + self.kp * (e - e_prev) + self.ki_half * (e + e_prev);
        let clamped = u.clamp(-self.limit, self.limit);
        self.saturated = clamped != u;
        self.u_prev = clamped;
        self.e_prev = Some(e);
        clamped
    }

    /// Back to rest: 0 V and a zero error history, so a set-point step then gets the full
    /// proportional kick (a loop at rest really had zero error).
    pub fn reset(&mut self) {
        self.u_prev = 0.0;
        self.e_prev = Some(0.0);
        self.saturated = false;
    }

    /// Bumpless take-over: the next [`step`](Self::step) continues from `volts` (e.g. the voltage
    /// the boards last applied) with no proportional kick, as if the error had been constant
    /// (the error history is unknown after a restart).
    pub fn set_output(&mut self, volts: f64) {
        self.u_prev = if volts.is_finite() {
            volts.clamp(-self.limit, self.limit)
        } else {
            0.0
        };
        self.e_prev = None;
        self.saturated = false;
    }

    /// Bumpless take-over with a known last error: continues from `volts` with
    /// `e_{k−1} = setpoint − measured`, so the next output differs from `volts` only by the
    /// controller's response to the change in error.
    pub fn preload(&mut self, volts: f64, setpoint_rad_s: f64, measured_rad_s: f64) {
        self.set_output(volts);
        let e = setpoint_rad_s - measured_rad_s;
        self.e_prev = e.is_finite().then_some(e);
    }

    /// The last output, V.
    pub fn output(&self) -> f64 {
        self.u_prev
    }

    /// True when the last output was clamped to the limit.
    pub fn saturated(&self) -> bool {
        self.saturated
    }

    /// The output limit, V.
    pub fn limit(&self) -> f64 {
        self.limit
    }
}

/// Gains of [`loaded_gains`]: the PI placed for the wheel as it is loaded on the ground.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LoadedGains {
    /// Proportional gain, V per rad/s.
    pub kp: f64,
    /// Integral time, s.
    pub ti_s: f64,
    /// The closed loop's double pole, rad/s (the requested bandwidth).
    pub bandwidth_rad_s: f64,
}

/// PI gains for a critically damped double pole at `−bandwidth_rad_s` on the wheel as it is
/// loaded on the ground (the actuator's default "loaded" design; the controller's offline runs
/// use the same). The seed's motor (eq. 8.1-8.4) with the chair's straight-driving inertia at its
/// shaft ([`ChairParams::loaded_motor_params`]) is, with the electrical pole (−900 rad/s)
/// neglected, `J·ω̇ = (Km/Rm)·V − (Km²/Rm + bm)·ω`, i.e. `ω̇ = b0·V − a0·ω`. With the PI
/// `V = Kp·(e + ∫e/Ti)` (eq. 8.12) the closed loop is `s² + (a0 + b0·Kp)·s + b0·Kp/Ti`; placing
/// both roots at `−ω_n` gives `Kp = (2ω_n − a0)/b0` and `Ti = b0·Kp/ω_n²`. With the default chair
/// and ω_n = 10 rad/s: Kp = 93.8 V/(rad/s), Ti = 0.198 s. The sample period stays the seed's
/// (ω_n ≪ 1/T).
pub fn loaded_gains(chair: &ChairParams, bandwidth_rad_s: f64) -> Result<LoadedGains, ModelError> {
    chair.validate()?;
    if !(bandwidth_rad_s.is_finite() && bandwidth_rad_s > 0.0) {
        return Err(ModelError::InvalidParameter {
            name: "loaded_bandwidth_rad_s",
            value: bandwidth_rad_s,
            why: "must be > 0",
        });
    }
    let m = chair.loaded_motor_params();
    let b0 = m.km / (m.jm * m.rm);
    let a0 = m.c() / (m.jm * m.rm);
    let wn = bandwidth_rad_s;
    if 2.0 * wn <= a0 {
        return Err(ModelError::Design(format!(
            "loaded bandwidth {wn} rad/s is slower than the open loop ({a0:.3}/2 rad/s)"
        )));
    }
    let kp = (2.0 * wn - a0) / b0;
    Ok(LoadedGains {
        kp,
        ti_s: b0 * kp / (wn * wn),
        bandwidth_rad_s: wn,
    })
}

/// The PI in positional form with conditional integration, for the high-gain loaded loop.
///
/// [`WheelSpeedPi`] is the seed's Tustin PI in velocity form (eq. 8.12 discretized as
/// `u_k = u_{k−1} + Kp·Δe + Kp·T/(2Ti)·(e_k + e_{k−1})`), whose anti-windup is the clamp of `u`
/// itself. That is exact for the seed's gains, but with the loaded chair's gains (Kp ≈ 94
/// V/(rad/s)) one encoder tick of speed noise moves `Kp·Δe` by ±3.6 V each period, and at the
/// 12 V clamp the upward half of that noise is cut off while the downward half passes: the output
/// ratchets away from the limit and the chair accelerates far below what 12 V can do (seen in the
/// process tests: 1 rad/s reached after 4 s instead of 0.6 s). Here the same Tustin integral
/// (`I_k = I_{k−1} + Kp·T/(2Ti)·(e_k + e_{k−1})`) is kept as a state of its own, the output is
/// `u = Kp·e + I` clamped to ±limit, and `I` only integrates while that does not push `u` further
/// into the limit; noise then averages out instead of ratcheting.
#[derive(Clone, Debug)]
pub struct ClampedPi {
    kp: f64,
    ki_half: f64,
    limit: f64,
    integral: f64,
    e_prev: Option<f64>,
    u: f64,
    saturated: bool,
}

impl ClampedPi {
    /// `kp` V/(rad/s), `ti_s` s, period `t_s` s (the rate the caller really runs at), output
    /// limit `limit` V.
    pub fn new(kp: f64, ti_s: f64, t_s: f64, limit: f64) -> Self {
        Self {
            kp,
            ki_half: kp * t_s / (2.0 * ti_s),
            limit,
            integral: 0.0,
            e_prev: None,
            u: 0.0,
            saturated: false,
        }
    }

    /// One sample: the voltage for the next period. Non-finite inputs hold the previous output.
    pub fn step(&mut self, setpoint: f64, measured: f64) -> f64 {
        let e = setpoint - measured;
        if !e.is_finite() {
            return self.u;
        }
        let e_prev = self.e_prev.unwrap_or(e);
        let candidate = self.integral + self.ki_half * (e + e_prev);
        let u_free = self.kp * e + candidate;
        // Integrate unless the output is saturated and integrating would drive it further in.
        let winding = (u_free > self.limit && e > 0.0) || (u_free < -self.limit && e < 0.0);
        if !winding {
            self.integral = candidate.clamp(-self.limit, self.limit);
        }
        let u = self.kp * e + self.integral;
        self.u = u.clamp(-self.limit, self.limit);
        self.saturated = self.u != u;
        self.e_prev = Some(e);
        self.u
    }

    /// Back to rest: 0 V, no history.
    pub fn reset(&mut self) {
        self.integral = 0.0;
        self.e_prev = None;
        self.u = 0.0;
        self.saturated = false;
    }

    /// Bumpless take-over: the output continues from `volts` at the current error (the integral is
    /// set to `volts − Kp·e`).
    pub fn preload(&mut self, volts: f64, setpoint: f64, measured: f64) {
        let v = if volts.is_finite() {
            volts.clamp(-self.limit, self.limit)
        } else {
            0.0
        };
        let e = setpoint - measured;
        let e = if e.is_finite() { e } else { 0.0 };
        self.integral = v - self.kp * e;
        self.e_prev = Some(e);
        self.u = v;
        self.saturated = false;
    }

    /// The last output, V.
    pub fn output(&self) -> f64 {
        self.u
    }

    /// True when the last output was clamped.
    pub fn saturated(&self) -> bool {
        self.saturated
    }
}

/// A simulated step response of the sampled loop: PI at period T, zero-order hold, motor model.
#[derive(Debug, Clone, Default)]
pub struct StepResponse {
    /// Times of the fine-grained samples, s.
    pub t: Vec<f64>,
    /// Motor speed at those times, rad/s.
    pub omega: Vec<f64>,
    /// Applied voltage at those times, V.
    pub volts: Vec<f64>,
    /// The set-point, rad/s.
    pub setpoint: f64,
}

/// Rise and settling figures of a step response.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StepMetrics {
    /// 10-90 % rise time of the speed, s (linear interpolation between fine samples).
    pub rise_time_s: f64,
    /// 2 % settling time: the last time the speed was outside ±2 % of the set-point, s.
    pub settling_time_s: f64,
    /// Peak overshoot as a fraction of the set-point (0 when it never exceeds it).
    pub overshoot: f64,
    /// Largest |voltage| applied, V.
    pub peak_volts: f64,
}

/// Simulates a step of `setpoint` rad/s for `duration_s` with the discretized loop (the PI sampled
/// every `design.sample_period_s`, voltage held between samples) driving the motor model, which is
/// integrated with RK2 at `substeps` steps per period. `load_torque` N·m acts on the shaft throughout.
pub fn simulate_step(
    motor: &MotorParams,
    design: &PiDesign,
    setpoint: f64,
    duration_s: f64,
    substeps: usize,
    load_torque: f64,
) -> StepResponse {
    let substeps = substeps.max(1);
    let mut pi = WheelSpeedPi::new(design);
    let mut m = DcMotor::new(*motor);
    let t_s = design.sample_period_s;
    let h = t_s / substeps as f64;
    let n = (duration_s / t_s).ceil() as usize;
    let mut out = StepResponse {
        setpoint,
        ..Default::default()
    };
    out.t.push(0.0);
    out.omega.push(0.0);
    out.volts.push(0.0);
    for k in 0..n {
        let u = pi.step(setpoint, m.state.omega);
        for j in 0..substeps {
            m.step(h, u, load_torque);
            out.t.push(k as f64 * t_s + (j + 1) as f64 * h);
            out.omega.push(m.state.omega);
            out.volts.push(u);
        }
    }
    out
}

/// Measures rise (10-90 %), settling (2 %) and overshoot of a response towards `r.setpoint`.
pub fn measure(r: &StepResponse) -> StepMetrics {
    let sp = r.setpoint;
    let cross = |level: f64| -> f64 {
        for i in 1..r.t.len() {
            let (a, b) = (r.omega[i - 1] / sp, r.omega[i] / sp);
            if a < level && b >= level {
                return r.t[i - 1] + (level - a) / (b - a) * (r.t[i] - r.t[i - 1]);
            }
        }
        f64::NAN
    };
    let rise = cross(0.9) - cross(0.1);
    let mut settling = 0.0;
    for i in (0..r.t.len()).rev() {
        if (r.omega[i] / sp - 1.0).abs() > 0.02 {
            settling = if i + 1 < r.t.len() {
                // Interpolate the exit from the band between samples i and i+1.
                let (a, b) = (r.omega[i] / sp - 1.0, r.omega[i + 1] / sp - 1.0);
                let edge = if a > 0.0 { 0.02 } else { -0.02 };
                r.t[i] + (edge - a) / (b - a) * (r.t[i + 1] - r.t[i])
            } else {
                f64::NAN // never settled within the run
            };
            break;
        }
    }
    let peak = r.omega.iter().fold(f64::MIN, |m, &w| m.max(w / sp));
    let peak_volts = r.volts.iter().fold(0.0f64, |m, &v| m.max(v.abs()));
    StepMetrics {
        rise_time_s: rise,
        settling_time_s: settling,
        overshoot: (peak - 1.0).max(0.0),
        peak_volts,
    }
}

/// The design's figures measured on the discretized loop: a 2 rad/s step (the proportional kick
/// Kp·2 ≈ 5.6 V stays below the 12 V limit, so the loop is linear), 0.2 s (5x the settling time),
/// 50 RK2 substeps per period, no load.
pub fn measured_step(motor: &MotorParams, design: &PiDesign) -> StepMetrics {
    measure(&simulate_step(motor, design, 2.0, 0.2, 50, 0.0))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn seed() -> PiDesign {
        design(&MotorParams::SEED).unwrap()
    }

    #[test]
    fn ti_cancels_slow_pole_and_kp_places_dominant_pole() {
        let d = seed();
        // Zero of the PI at the slow pole.
        assert!((-1.0 / d.ti_s - d.open_loop_poles[0]).abs() < 1e-12);
        // The closed loop of C(s)G(s) really has a root at 4 × the slow pole: evaluate the full
        // (uncancelled) characteristic polynomial Ti·s·(A s² + B s + C) + Kp·Km·(Ti s + 1) there.
        let m = MotorParams::SEED;
        let s = d.closed_loop_poles[0];
        let ch =
            d.ti_s * s * (m.a() * s * s + m.b() * s + m.c()) + d.kp * m.km * (d.ti_s * s + 1.0);
        let scale = d.kp * m.km * (d.ti_s * s).abs();
        assert!(ch.abs() < 1e-9 * scale, "residual {ch}");
        assert!((s / d.open_loop_poles[0] - 4.0).abs() < 1e-12);
        // Seed τ_cl = 0.00981 s; our exact 4x gives 1/(4·25.4056) = 0.009840 s: within 0.5 %.
        assert!(
            (d.tau_cl_s - 0.00981).abs() < 0.005 * 0.00981,
            "tau {}",
            d.tau_cl_s
        );
    }

    #[test]
    fn sample_period_is_about_2ms() {
        let d = seed();
        // Seed: "about 2 ms, a 500 Hz loop"; T = 1/(20 × 25.3 rad/s) = 1.98 ms. 2 % tolerance.
        assert!(
            (d.sample_period_s - 0.002).abs() < 0.02 * 0.002,
            "T {}",
            d.sample_period_s
        );
    }

    #[test]
    fn discretized_loop_meets_seed_rise_and_settling_within_10_percent() {
        let d = seed();
        let m = measured_step(&MotorParams::SEED, &d);
        assert!(
            (m.rise_time_s - 0.021).abs() < 0.1 * 0.021,
            "rise {}",
            m.rise_time_s
        );
        assert!(
            (m.settling_time_s - 0.038).abs() < 0.1 * 0.038,
            "settling {}",
            m.settling_time_s
        );
        assert!(m.peak_volts < 12.0, "step saturated: {} V", m.peak_volts);
    }

    #[test]
    fn steady_state_error_vanishes_under_load() {
        // Integral action: a constant load torque leaves no steady-state error.
        let d = seed();
        let r = simulate_step(&MotorParams::SEED, &d, 2.0, 0.5, 20, 0.5);
        let last = *r.omega.last().unwrap();
        assert!((last - 2.0).abs() < 1e-3, "final speed {last}");
    }

    #[test]
    fn anti_windup_limits_output_and_recovers_quickly() {
        // A 40 rad/s step cannot be reached at 12 V (no-load max 15.2 rad/s): the output sits at
        // the limit. Dropping the set-point to 5 rad/s must leave saturation within one sample
        // (no integrator to unwind), since the velocity form's state is the clamped output.
        let d = seed();
        let mut pi = WheelSpeedPi::new(&d);
        let mut m = DcMotor::new(MotorParams::SEED);
        for _ in 0..500 {
            let u = pi.step(40.0, m.state.omega);
            assert!(u.abs() <= 12.0);
            for _ in 0..10 {
                m.step(d.sample_period_s / 10.0, u, 0.0);
            }
        }
        assert!(pi.saturated());
        let u = pi.step(5.0, m.state.omega);
        assert!(u < 12.0 - 1.0, "still wound up: {u}");
    }

    #[test]
    fn set_output_is_bumpless() {
        let d = seed();
        let mut pi = WheelSpeedPi::new(&d);
        pi.set_output(6.5);
        let u = pi.step(5.0, 5.0);
        assert_eq!(u, 6.5, "zero error must hold the loaded voltage");
        let mut pi2 = WheelSpeedPi::new(&d);
        pi2.preload(6.5, 5.0, 4.9);
        let u2 = pi2.step(5.0, 4.9);
        // Only integral action on the unchanged 0.1 rad/s error: Kp·T/Ti·0.1.
        let want = 6.5 + d.kp * d.sample_period_s / d.ti_s * 0.1;
        assert!((u2 - want).abs() < 1e-12, "{u2} vs {want}");
        pi2.reset();
        assert_eq!(pi2.output(), 0.0);
    }

    #[test]
    fn loaded_gains_place_a_double_pole() {
        let chair = ChairParams::default();
        let g = loaded_gains(&chair, 10.0).unwrap();
        let m = chair.loaded_motor_params();
        let (b0, a0) = (m.km / (m.jm * m.rm), m.c() / (m.jm * m.rm));
        // s² + (a0 + b0 Kp) s + b0 Kp / Ti = (s + 10)²
        assert!((a0 + b0 * g.kp - 20.0).abs() < 1e-9);
        assert!((b0 * g.kp / g.ti_s - 100.0).abs() < 1e-9);
        // The figures the docs quote: Kp 93.8 V/(rad/s), Ti 0.198 s.
        assert!(
            (g.kp - 93.83).abs() < 0.01 && (g.ti_s - 0.198).abs() < 5e-4,
            "{g:?}"
        );
        assert!(matches!(
            loaded_gains(&chair, 0.05),
            Err(ModelError::Design(_))
        ));
        assert!(matches!(
            loaded_gains(&chair, f64::NAN),
            Err(ModelError::InvalidParameter { .. })
        ));
    }

    #[test]
    fn clamped_pi_matches_the_velocity_form_while_unsaturated() {
        // Same Tustin discretization: without saturation both forms give the same output (from
        // a start at zero error: the velocity form takes its first output as the reference).
        let (kp, ti, t) = (2.794, 0.03936, 0.00197);
        let mut a = ClampedPi::new(kp, ti, t, 12.0);
        let mut b = WheelSpeedPi::with_gains(kp, ti, t, 12.0);
        for k in 0..200 {
            let m = 1.0 - 0.5 * (k as f64 * 0.05).sin();
            let (ua, ub) = (a.step(1.0, m), b.step(1.0, m));
            assert!((ua - ub).abs() < 1e-9, "k {k}: {ua} vs {ub}");
        }
    }

    #[test]
    fn clamped_pi_noise_at_the_limit_does_not_ratchet_the_output_down() {
        // Large error (the chair far below its set-point) plus ±1 quantum of measurement noise:
        // the output must stay at the limit.
        let (kp, ti, t) = (93.8, 0.198, 0.00197);
        let mut pi = ClampedPi::new(kp, ti, t, 12.0);
        let mut vel = WheelSpeedPi::with_gains(kp, ti, t, 12.0);
        let q = 0.038;
        let (mut low_c, mut low_v) = (0, 0);
        for k in 0..500 {
            let sign = if k % 2 == 0 { 1.0 } else { -1.0 };
            let m = 0.3 + sign * q * ((k / 3) % 2) as f64;
            if pi.step(1.0, m) < 11.9 {
                low_c += 1;
            }
            if vel.step(1.0, m) < 11.9 {
                low_v += 1;
            }
        }
        assert_eq!(low_c, 0, "positional form left the limit {low_c} times");
        assert!(
            low_v > 100,
            "velocity form expected to ratchet (left the limit {low_v} times)"
        );
    }

    #[test]
    fn clamped_pi_preload_is_bumpless_and_integration_stops_in_saturation() {
        let mut pi = ClampedPi::new(10.0, 0.1, 0.002, 12.0);
        pi.preload(3.0, 1.0, 0.9);
        let u = pi.step(1.0, 0.9);
        // Only the integral of the unchanged 0.1 error moves it: Kp·T/Ti·0.1 = 0.02 V.
        assert!((u - 3.02).abs() < 1e-12, "{u}");
        assert_eq!(pi.output(), u);
        for _ in 0..1000 {
            pi.step(10.0, 0.0);
        }
        assert!(pi.saturated());
        // Leaves saturation as soon as the error reverses (no wound-up integral).
        let u = pi.step(0.0, 0.5);
        assert!(u < 12.0, "{u}");
        pi.reset();
        assert_eq!(pi.output(), 0.0);
    }

    #[test]
    fn unreachable_pole_is_an_error() {
        let spec = DesignSpec {
            speedup: 30.0,
            ..DesignSpec::SEED
        };
        assert!(matches!(
            design_with(&MotorParams::SEED, &spec),
            Err(ModelError::Design(_))
        ));
    }
}
