//! wheelchair-actuator library (crate doc written below once the loop lands).
pub mod deadman;
pub mod protocol;
pub mod serial;
pub mod wheel_loop;
