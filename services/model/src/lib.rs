//! The wheelchair's physics and its wheel-speed loop, as a pure library (no IPC).
//!
//! * [`motor`]: the DC gear motor of the seed (eq. 8.1-8.7) with the seed's simulation values
//!   ([`MotorParams::SEED`], ch. 13.2), its transfer function and open-loop poles (eq. 8.10-8.11).
//! * [`pi`]: the PI wheel-speed controller (eq. 8.12): design by pole placement ([`pi::design`]),
//!   the discrete Tustin form ([`pi::WheelSpeedPi`], ch. 9.2) with a ±12 V limit, anti-windup and
//!   bumpless take-over, and a simulated step response ([`pi::simulate_step`]) that measures rise and
//!   settling time of the discretized loop driving the motor model; and the loop the chair really
//!   runs: gains placed for the loaded wheel ([`pi::loaded_gains`]) and the positional PI with
//!   conditional-integration anti-windup those high gains need ([`pi::ClampedPi`]), used by the
//!   actuator and by the controller's offline runs.
//! * [`chair`]: the prototype's geometry and masses ([`ChairParams`], serde, every field documented).
//! * [`kinematics`]: S(q) of eq. 6.10 (q̇ = S(q)η) and wheel/body speed conversions.
//! * [`plant`]: the chair's dynamics (eq. 6.26-6.29) driven by two DC motors, integrated by RK2
//!   (eq. 9.1-9.9), with seeded wheel slip and an electromagnetic parking brake ([`Plant`]).
//! * [`encoder`]: 8-bit wrapping tick counters like the seed's motor input interface
//!   ([`encoder::Encoder`]) and their decoding into wheel angle and speed ([`encoder::TickDecoder`]).
//!
//! Figures (tests assert them; `cargo run -p wheelchair-model --example step_figures` prints them):
//! open-loop poles −25.4056 and −872.7764 rad/s; Ti = 39.36 ms; Kp = 2.794 V/(rad/s); dominant
//! closed-loop pole −101.6 rad/s (τ = 9.84 ms, seed 9.81 ms); G(s) bandwidth 25.38 rad/s, so
//! T = 1.970 ms (508 Hz); measured on the discretized loop driving the motor model: rise 19.5 ms,
//! settling 35.4 ms (seed 21 ms and 38 ms). On the loaded chair the same design saturates at the
//! start and reaches a 5 rad/s step with < 8 % overshoot (`--example chair_loop`).
//!
//! Inputs are voltages, set-points and time steps; outputs are states, volts and figures. Everything
//! is deterministic (seeded RNG, caller's clock). Used by `wheelchair-actuator` (which runs the loop),
//! `wheelchair-controller` (S(q), offline tracking runs) and `wheelchair-world` (the simulated body).
//! Run the tests with `cargo test -p wheelchair-model`; the benchmark of one plant substep and one
//! PI step with `cargo bench -p wheelchair-model`.
//!
//! Conventions: SI units; wheel arrays are `[left, right]` like the messages; the base frame is the
//! axle centre with x forward, y left; η = (v, ω), the axle centre's forward speed and the yaw rate.

pub mod chair;
pub mod encoder;
pub mod kinematics;
pub mod motor;
pub mod pi;
pub mod plant;
pub mod rk2;

pub use chair::{ChairParams, SlipParams};
pub use motor::MotorParams;
pub use pi::{ClampedPi, PiDesign, WheelSpeedPi};
pub use plant::Plant;

/// Errors from this library: parameters that make the physics or the design meaningless.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ModelError {
    /// A parameter is not finite or out of its physical range.
    #[error("invalid parameter {name} = {value}: {why}")]
    InvalidParameter {
        /// Field name as in the config.
        name: &'static str,
        /// The rejected value.
        value: f64,
        /// What the valid range is.
        why: &'static str,
    },
    /// The requested closed-loop pole cannot be reached on the root locus.
    #[error("pole placement impossible: {0}")]
    Design(String),
}
