//! The PI gains of the wheel loop and the two PI forms that run them: the seed's design on the
//! bare motor, or pole placement on the loaded wheel (the default).

use serde::{Deserialize, Serialize};
use wheelchair_model::{pi, ChairParams, ClampedPi, ModelError, WheelSpeedPi};

/// One wheel's PI: the seed's velocity form for the seed gains, the positional form with
/// conditional integration for the high-gain loaded loop (see [`pi::ClampedPi`] for why).
#[derive(Clone, Debug)]
pub(super) enum WheelPi {
    Seed(WheelSpeedPi),
    Loaded(ClampedPi),
}

impl WheelPi {
    pub(super) fn step(&mut self, setpoint: f64, measured: f64) -> f64 {
        match self {
            WheelPi::Seed(p) => p.step(setpoint, measured),
            WheelPi::Loaded(p) => p.step(setpoint, measured),
        }
    }
    pub(super) fn reset(&mut self) {
        match self {
            WheelPi::Seed(p) => p.reset(),
            WheelPi::Loaded(p) => p.reset(),
        }
    }
    pub(super) fn preload(&mut self, volts: f64, setpoint: f64, measured: f64) {
        match self {
            WheelPi::Seed(p) => p.preload(volts, setpoint, measured),
            WheelPi::Loaded(p) => p.preload(volts, setpoint, measured),
        }
    }
    pub(super) fn saturated(&self) -> bool {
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
