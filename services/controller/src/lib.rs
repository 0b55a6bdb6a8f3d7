//! Path tracking for the wheelchair: input-output feedback linearization on the point P_l
//! (seed ch. 7, eq. 7.22-7.27), with the safety stops of DESIGN.md.
//!
//! (Full documentation below is being written; see the modules.)

pub mod config;
pub mod controller;
pub mod curve;
pub mod dead_reckoning;
pub mod linearization;
pub mod obstacle;
pub mod reference;
pub mod track;

pub use config::ControllerConfig;
pub use controller::{counter, Controller, StopReason, WheelCommandOut};
