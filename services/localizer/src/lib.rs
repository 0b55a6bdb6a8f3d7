//! KLD-sampling Monte Carlo localization for the wheelchair (the seed's chapter 4,
//! algorithm 4.1, after Fox 2003).
//!
//! **Inputs**: laser scans (`scan`), wheel odometry (`odom`), and a map: a static map file
//! (`[localizer] map`) or the mapper's occupancy grid (`grid`). **Output**: the pose of the base
//! in the map frame with its covariance, status and particle count (`pose`, a history-1 topic),
//! at scan rate.
//!
//! * [`filter`]: the sampling loop of algorithm 4.1 — draw by weight, propagate with
//!   [`motion::sample_motion_model_odometry`], weight with the measurement model, count occupied
//!   `(x, y, theta)` bins `k` and stop at `M >= M_x(k, epsilon, delta)` and `M >= M_min`
//!   ([`kld`]); random injection from short- and long-term fit averages (augmented MCL) for the
//!   kidnapped robot; the estimate is the weighted mean and covariance of the dominant cluster.
//! * [`measurement`]: likelihood field over the map's distance transform (default) or the
//!   ray-cast beam model, on an evenly spread subset of the usable beams.
//! * [`localizer`]: the service logic — filter update after a configured travel or rotation
//!   (or `update_max_interval_s` while scans keep coming, so a standing chair's scans are still
//!   checked), the published pose propagated with odometry in between, status
//!   (initializing / global / tracking / lost), initial and restored poses, and the blank
//!   start: on an empty grid the initial pose (else the origin) carried by the odometry is
//!   published as `initializing`, so the mapper can build the first map at it
//!   ([`Localizer::set_blank_map`]).
//! * [`service`]: the service around the localizer — static or `grid` map, pose restore at
//!   start-up ([`state`]), the newest-scan policy, state file saves and the Health report;
//!   `main.rs` only moves messages between the topics and [`service::LocalizerService`].
//! * [`eval`]: `wheelchair-localizer eval` on CARMEN logs with reference poses (read by
//!   [`shared_types::carmen`]).
//! * [`sim`]: a synthetic building, drive, laser and odometry for tests and benchmarks.
//!
//! Run: `wheelchair-localizer run --config deploy/config/sim.toml`;
//! offline: `wheelchair-localizer eval --map MAP.yaml --log LOG --scans odd --odom-noise
//! 0.01,0.01,0.01,0.01 --seed 1 --json`.
//!
//! # Health counters
//!
//! | index | meaning |
//! |---|---|
//! | 0 | scans received |
//! | 1 | filter updates run |
//! | 2 | particles in the filter now |
//! | 3 | odometry messages received |
//! | 4 | status: 0 initializing, 1 global, 2 tracking, 3 lost |
//! | 5 | random particles injected in total (augmented MCL) |
//! | 6 | duration of the last filter update, µs |
//! | 7 | times the status went to lost |
//!
//! The service handles only the newest of several queued scans (a late pose is no use; working
//! through a backlog would block the loop); the Health text counts the scans dropped and the scans
//! handled without odometry motion (`no-odom`: the odometry was implausible). A map
//! from the `grid` topic is turned into a likelihood field on a worker thread
//! ([`FieldBuilder`]), so the loop never stalls on it.
//!
//! Errors (`Health::errors`) count scans skipped (no map, no usable beam), scans without
//! odometry, implausible odometry readings (faster than `odom_max_speed_m_s` /
//! `odom_max_rate_rad_s`, or a jump; the scans then carry the pose alone), and failed map loads.

pub mod config;
pub mod eval;
pub mod filter;
pub mod kld;
pub mod localizer;
pub mod measurement;
pub mod motion;
pub mod pose;
pub mod service;
pub mod sim;
pub mod state;

pub use config::LocalizerConfig;
pub use localizer::{FieldBuilder, Localizer, LocalizerOutput};
pub use pose::Pose;
