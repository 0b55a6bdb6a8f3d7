//! The DC gear motor (seed eq. 8.1-8.7).
//!
//! Armature circuit (eq. 8.1-8.2): `V = Rm·i + Lm·di/dt + Ke·ω`; torque (eq. 8.3): `τ = Kt·i`;
//! rotor (eq. 8.4): `Jm·dω/dt + bm·ω = τ - τ_load`. Eliminating `i` gives the speed transfer
//! function (eq. 8.5-8.7) `G(s) = ω/V = Km / (A·s² + B·s + C)` with `A = Jm·Lm`,
//! `B = Jm·Rm + Lm·bm`, `C = bm·Rm + Km²` (Km = Kt = Ke), whose roots are the open-loop poles
//! (eq. 8.10-8.11).
//!
//! The seed's values (ch. 13.2) describe the gear motor as seen at its output shaft: Km = 0.78 V·s/rad
//! gives a no-load speed of 15.4 rad/s at 12 V, and Jm = 0.0103 kg·m² is the rotor inertia reflected
//! through the gearbox. ω here is therefore the gearbox output speed.

use serde::{Deserialize, Serialize};

use crate::ModelError;

/// Parameters of one DC gear motor (eq. 8.1-8.4), referred to the gearbox output shaft.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MotorParams {
    /// Rotor inertia (incl. gearbox, reflected to the output shaft), kg·m². Default 0.0103 (seed).
    pub jm: f64,
    /// Viscous friction, N·m·s/rad. Default 0.0034 (seed).
    pub bm: f64,
    /// Torque constant Kt = back-EMF constant Ke = Km, N·m/A = V·s/rad. Default 0.78 (seed).
    pub km: f64,
    /// Armature resistance, Ω. Default 2.4242 (seed).
    pub rm: f64,
    /// Armature inductance, H. Default 0.0027 (seed).
    pub lm: f64,
}

impl MotorParams {
    /// The seed's simulation values (ch. 13.2).
    pub const SEED: MotorParams = MotorParams {
        jm: 0.0103,
        bm: 0.0034,
        km: 0.78,
        rm: 2.4242,
        lm: 0.0027,
    };

    /// `A = Jm·Lm` of the characteristic polynomial (eq. 8.7).
    pub fn a(&self) -> f64 {
        self.jm * self.lm
    }
    /// `B = Jm·Rm + Lm·bm` (eq. 8.7).
    pub fn b(&self) -> f64 {
        self.jm * self.rm + self.lm * self.bm
    }
    /// `C = bm·Rm + Km²` (eq. 8.7).
    pub fn c(&self) -> f64 {
        self.bm * self.rm + self.km * self.km
    }

    /// Open-loop poles `[slow, fast]`, rad/s (eq. 8.10-8.11): roots of `A·s² + B·s + C`.
    /// Both are real and negative for any physical motor with these magnitudes; if the discriminant
    /// were negative the real part is returned twice.
    pub fn open_loop_poles(&self) -> [f64; 2] {
        let (a, b, c) = (self.a(), self.b(), self.c());
        let disc = b * b - 4.0 * a * c;
        if disc < 0.0 {
            let re = -b / (2.0 * a);
            return [re, re];
        }
        let sq = disc.sqrt();
        // Numerically stable quadratic roots (avoid cancellation in the slow pole).
        let q = -0.5 * (b + sq);
        let r1 = q / a;
        let r2 = c / q;
        let (slow, fast) = if r1.abs() < r2.abs() {
            (r1, r2)
        } else {
            (r2, r1)
        };
        [slow, fast]
    }

    /// DC gain of `G(s)`, (rad/s)/V: steady no-load speed per volt.
    pub fn dc_gain(&self) -> f64 {
        self.km / self.c()
    }

    /// |G(jω)|, (rad/s)/V, the magnitude of the speed transfer function at `omega` rad/s.
    pub fn gain_at(&self, omega: f64) -> f64 {
        let re = self.c() - self.a() * omega * omega;
        let im = self.b() * omega;
        self.km / (re * re + im * im).sqrt()
    }

    /// −3 dB bandwidth of `G(s)`, rad/s: the ω where |G(jω)| = |G(0)|/√2. From
    /// `(C − Aω²)² + B²ω² = 2C²`, a quadratic in ω².
    pub fn bandwidth_rad_s(&self) -> f64 {
        let (a, b, c) = (self.a(), self.b(), self.c());
        let p = b * b - 2.0 * a * c;
        let u = (-p + (p * p + 4.0 * a * a * c * c).sqrt()) / (2.0 * a * a);
        u.sqrt()
    }

    /// The same motor with `extra_inertia` kg·m² added at the output shaft (a wheel and its share
    /// of the chair, see [`crate::ChairParams::loaded_motor_params`]).
    pub fn with_load_inertia(&self, extra_inertia: f64) -> MotorParams {
        MotorParams {
            jm: self.jm + extra_inertia,
            ..*self
        }
    }

    /// Rejects non-finite or non-positive values (bm may be zero).
    pub fn validate(&self) -> Result<(), ModelError> {
        for (name, value, min_ok) in [
            ("jm", self.jm, false),
            ("bm", self.bm, true),
            ("km", self.km, false),
            ("rm", self.rm, false),
            ("lm", self.lm, false),
        ] {
            let ok = value.is_finite() && (value > 0.0 || (min_ok && value == 0.0));
            if !ok {
                return Err(ModelError::InvalidParameter {
                    name,
                    value,
                    why: "must be finite and > 0",
                });
            }
        }
        Ok(())
    }
}

impl Default for MotorParams {
    fn default() -> Self {
        Self::SEED
    }
}

/// State of one motor: output shaft speed and armature current.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MotorState {
    /// Output shaft speed, rad/s.
    pub omega: f64,
    /// Armature current, A.
    pub current: f64,
}

/// One DC motor alone on its shaft (no chair), for the PI design checks: eq. 8.1-8.4 integrated
/// with RK2 (eq. 9.1-9.9).
#[derive(Debug, Clone)]
pub struct DcMotor {
    /// Its parameters.
    pub params: MotorParams,
    /// Its state.
    pub state: MotorState,
}

impl DcMotor {
    /// A motor at rest.
    pub fn new(params: MotorParams) -> Self {
        Self {
            params,
            state: MotorState::default(),
        }
    }

    /// Time derivative of (ω, i) at armature voltage `volts` and load torque `load` (eq. 8.1-8.4).
    pub fn derivative(&self, s: MotorState, volts: f64, load: f64) -> MotorState {
        let p = &self.params;
        MotorState {
            omega: (p.km * s.current - p.bm * s.omega - load) / p.jm,
            current: (volts - p.rm * s.current - p.km * s.omega) / p.lm,
        }
    }

    /// Advances by `dt` seconds with one RK2 (Heun) step at constant voltage and load.
    pub fn step(&mut self, dt: f64, volts: f64, load: f64) {
        let s0 = self.state;
        let k1 = self.derivative(s0, volts, load);
        let s1 = MotorState {
            omega: s0.omega + dt * k1.omega,
            current: s0.current + dt * k1.current,
        };
        let k2 = self.derivative(s1, volts, load);
        self.state = MotorState {
            omega: s0.omega + 0.5 * dt * (k1.omega + k2.omega),
            current: s0.current + 0.5 * dt * (k1.current + k2.current),
        };
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Relative agreement to 4 significant digits: |a-b| < 0.5e-4·|b| (rounding of the 4th digit).
    fn sig4(a: f64, b: f64) -> bool {
        (a - b).abs() <= 0.5e-4 * b.abs()
    }

    #[test]
    fn seed_poles_to_four_significant_digits() {
        let [slow, fast] = MotorParams::SEED.open_loop_poles();
        assert!(sig4(slow, -25.4056), "slow pole {slow}");
        assert!(sig4(fast, -872.7764), "fast pole {fast}");
    }

    #[test]
    fn bandwidth_is_where_gain_drops_3db() {
        let m = MotorParams::SEED;
        let w = m.bandwidth_rad_s();
        let ratio = m.gain_at(w) / m.dc_gain();
        assert!((ratio - 0.5f64.sqrt()).abs() < 1e-9, "ratio {ratio}");
        // Slightly below the slow pole because the fast pole also rolls off.
        assert!(w < 25.4056 && w > 24.0, "bandwidth {w}");
    }

    #[test]
    fn motor_reaches_no_load_speed() {
        // Steady state of eq. 8.1-8.4: ω = Km·V / C. Time constants 39 ms and 1.1 ms: 1 s is 25 τ.
        let mut m = DcMotor::new(MotorParams::SEED);
        for _ in 0..10_000 {
            m.step(1e-4, 12.0, 0.0);
        }
        let want = 12.0 * MotorParams::SEED.dc_gain();
        assert!(
            (m.state.omega - want).abs() < 1e-6 * want,
            "{} vs {want}",
            m.state.omega
        );
    }
}
