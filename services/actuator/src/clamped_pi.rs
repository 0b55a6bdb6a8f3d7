//! The PI in positional form with conditional integration, for the high-gain loaded loop.
//!
//! `wheelchair_model::WheelSpeedPi` is the seed's Tustin PI in velocity form (eq. 8.12
//! discretized as `u_k = u_{k−1} + Kp·Δe + Kp·T/(2Ti)·(e_k + e_{k−1})`), whose anti-windup is the
//! clamp of `u` itself. That is exact for the seed's gains, but with the loaded chair's gains
//! (Kp ≈ 94 V/(rad/s)) one encoder tick of speed noise moves `Kp·Δe` by ±3.6 V each period, and
//! at the 12 V clamp the upward half of that noise is cut off while the downward half passes: the
//! output ratchets away from the limit and the chair accelerates far below what 12 V can do (seen
//! in the process tests: 1 rad/s reached after 4 s instead of 0.6 s). Here the same Tustin integral
//! (`I_k = I_{k−1} + Kp·T/(2Ti)·(e_k + e_{k−1})`) is kept as a state of its own, the output is
//! `u = Kp·e + I` clamped to ±limit, and `I` only integrates while that does not push `u` further
//! into the limit; noise then averages out instead of ratcheting.

/// Positional Tustin PI with conditional-integration anti-windup (see the module doc).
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
    /// `kp` V/(rad/s), `ti_s` s, period `t_s` s, output limit `limit` V.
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

    /// True when the last output was clamped.
    pub fn saturated(&self) -> bool {
        self.saturated
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn matches_the_velocity_form_while_unsaturated() {
        // Same Tustin discretization: without saturation both forms give the same output (from
        // a start at zero error: the velocity form takes its first output as the reference).
        let (kp, ti, t) = (2.794, 0.03936, 0.00197);
        let mut a = ClampedPi::new(kp, ti, t, 12.0);
        let mut b = wheelchair_model::WheelSpeedPi::with_gains(kp, ti, t, 12.0);
        for k in 0..200 {
            let m = 1.0 - 0.5 * (k as f64 * 0.05).sin();
            let (ua, ub) = (a.step(1.0, m), b.step(1.0, m));
            assert!((ua - ub).abs() < 1e-9, "k {k}: {ua} vs {ub}");
        }
    }

    #[test]
    fn noise_at_the_limit_does_not_ratchet_the_output_down() {
        // Large error (the chair far below its set-point) plus ±1 quantum of measurement noise:
        // the output must stay at the limit.
        let (kp, ti, t) = (93.8, 0.198, 0.00197);
        let mut pi = ClampedPi::new(kp, ti, t, 12.0);
        let mut vel = wheelchair_model::WheelSpeedPi::with_gains(kp, ti, t, 12.0);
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
    fn preload_is_bumpless_and_integration_stops_in_saturation() {
        let mut pi = ClampedPi::new(10.0, 0.1, 0.002, 12.0);
        pi.preload(3.0, 1.0, 0.9);
        let u = pi.step(1.0, 0.9);
        // Only the integral of the unchanged 0.1 error moves it: Kp·T/Ti·0.1 = 0.02 V.
        assert!((u - 3.02).abs() < 1e-12, "{u}");
        for _ in 0..1000 {
            pi.step(10.0, 0.0);
        }
        assert!(pi.saturated());
        // Leaves saturation as soon as the error reverses (no wound-up integral).
        let u = pi.step(0.0, 0.5);
        assert!(u < 12.0, "{u}");
    }
}
