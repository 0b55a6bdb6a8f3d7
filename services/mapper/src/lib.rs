//! The wheelchair's mapper: a Bayesian occupancy grid built live and kept across restarts.
//!
//! * [`logodds`]: the recursive Bayes update of eq. 3.2 in clamped, fixed-point log-odds form.
//! * [`insert`]: the inverse sensor model (free before the hit, an occupied lobe widening with
//!   range at the hit, nothing beyond) and scan insertion by exact grid traversal
//!   ([`shared_types::geometry::traverse`]), each cell updated at most once per scan.
//! * [`grid`]: the log-odds grid with its message-ready view, growing or shifting near its edge
//!   within the message capacity without dropping observed cells.
//! * [`mapper`]: the live mapper: scans matched to the localizer's poses by time stamp, the
//!   mapping and navigation modes, when to save.
//! * [`persist`]: atomic save (PGM + YAML for map_server, plus raw log-odds) and reload.
//! * [`service`]: what the service decides around the mapper: the map it starts from, the saves
//!   of the live map, its Health counters and state.
//! * [`build`]: offline map building from CARMEN corrected logs (read by
//!   [`shared_types::carmen`]), PNG rendering.
//!
//! Inputs: `scan` (LaserScan) and `pose` (PoseEstimate). Output: `grid` (OccupancyGrid, 2 Hz,
//! written in place, `version` bumped when cells change). Run it as
//! `wheelchair-mapper run --config FILE`, or offline as
//! `wheelchair-mapper build --log LOG --out MAP.yaml [--png MAP.png]`.

pub mod build;
pub mod config;
pub mod grid;
pub mod insert;
pub mod logodds;
pub mod mapper;
pub mod persist;
pub mod service;

pub use config::{MapperConfig, Mode};
pub use grid::OccupancyMap;
pub use insert::{InsertStats, Pose2, ScanInserter, SensorModel};
pub use mapper::{Mapper, MapperCounters};
