//! Every layout that crosses a process or file boundary in the wheelchair pipeline.
//!
//! * [`msg`]: the fixed-layout, plain-old-data messages exchanged over iceoryx2 shared memory
//!   (`#[repr(C)]`, [`bytemuck::Pod`], [`iceoryx2::prelude::ZeroCopySend`], fixed capacity, no
//!   pointers, no `usize`, no `bool`, explicit padding, compile-time size assertions).
//! * [`topics`]: typed topic constants carrying their quality of service, resolved under the
//!   `WHEELCHAIR_NS` namespace prefix so parallel runs never see each other.
//! * [`map`]: the ROS `map_server` map format (YAML + PGM or PNG) to and from [`map::GridMap`]
//!   and the [`msg::OccupancyGrid`] message.
//! * [`carmen`]: CARMEN text logs (`FLASER`, `ODOM`), the one reader and the one beam-angle
//!   rule the mapper, the localizer and the sensor's replay share.
//! * [`places`]: the rider's named destinations (YAML beside the map) and their check against
//!   the map.
//! * [`time`]: `CLOCK_MONOTONIC` nanoseconds, the one clock all processes on the host share.
//!
//! Units are SI throughout (metres, radians, seconds); ranges on the wire are millimetres as
//! `u16`, like the sensor sends them.

pub mod carmen;
pub mod geometry;
pub mod map;
pub mod masks;
pub mod msg;
pub mod places;
pub mod supervisor;
pub mod time;
pub mod topics;

pub use msg::*;
pub use topics::{Qos, Topic};
