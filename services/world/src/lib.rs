//! `wheelchair-world`: the simulated world (simulation only). It stands in for the chair's body
//! (dynamics eq. 6.26-6.29 and DC motors eq. 8.5 from `wheelchair-model`, integrated by RK2), its
//! two motor boards (drive voltage in, 8-bit encoder counters out, a 100 ms command watchdog of
//! their own, after which they cut the voltage and engage the parking brakes, as they do before
//! the first command) and the building (the world map), and it judges the run from the true pose.
//!
//! Inputs: `MotorDrive` (`sim/motor_drive`). Outputs: `EncoderTicks` (`sim/encoder_ticks`, every
//! 2 ms), `TruthPose` (`sim/truth_pose`, 100 Hz), `RunVerdict` (`sim/verdict`, 10 Hz), and on
//! shutdown optionally the true trajectory as CSV.
//!
//! The loop wakes on the runtime's 2 ms interval and on every MotorDrive, and integrates the
//! plant in 1 ms substeps up to the current monotonic time ([`sim::World::advance_to`]); it does
//! not wake at the physics rate.
//!
//! Run: `wheelchair-world run [--config FILE]` (section `[world]`, see `services/world/config.toml`),
//! `wheelchair-world check-config --config FILE`.
//!
//! Health counters (`Health.counters[i]`):
//! 0 drive commands accepted, 1 drive commands rejected (NaN/inf), 2 board watchdog trips,
//! 3 EncoderTicks published, 4 TruthPose published, 5 physics substeps, 6 collisions,
//! 7 lag skips (the loop fell more than `max_lag_s` behind and skipped the gap).
//! `Health.errors` = rejected commands + lag skips; the text shows pose and clearance.
//!
//! Modules: [`config`] (the `[world]` section), [`judge`] (clearance, collisions, trajectory),
//! [`boards`] (the motor boards and their watchdog), [`sim`] (the world on a caller's clock),
//! [`offline`] (the `drive` tool: constant voltages on a virtual clock).

pub mod boards;
pub mod config;
pub mod judge;
pub mod offline;
pub mod sim;

pub use config::WorldConfig;
pub use sim::World;
