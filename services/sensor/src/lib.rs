//! Laser sensor service (placeholder crate doc, completed below).
pub mod emulator;
pub mod replay;
pub mod scip;
pub mod sim;
pub mod urg;
