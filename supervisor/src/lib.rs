//! The supervisor and command line of the wheelchair (`wheelchair`).
//!
//! `wheelchair up --config FILE` reads the `[launch]` section of the robot or simulation
//! config ([`config`]), checks every service's section with `wheelchair-<svc> check-config`,
//! starts the service binaries found next to its own executable in dependency order (world,
//! actuator, sensor, mapper, localizer, planner, controller, and the optional console), each
//! once the one before it publishes `Health` from its loop, and then supervises them: restarts with a doubling delay and a cap
//! ([`restart`]), hung detection, run-time backend swaps, ordered shutdown, and systemd
//! readiness and watchdog ([`notify`]). It publishes its status table
//! ([`shared_types::supervisor::STATUS`]) for `wheelchair status`, and takes requests
//! ([`shared_types::supervisor::REQUEST`]) from `wheelchair restart`.
//!
//! Everything that decides lives in this library and is unit-tested on a virtual clock: the
//! state machine ([`machine`]), restart policy, config parsing, systemd notifications and the
//! printed reports ([`report`]). The binary (`src/main.rs`, `src/up.rs`, `src/client.rs`) only
//! spawns, signals, reaps, subscribes and publishes.
//!
//! ```text
//! wheelchair up --config deploy/config/sim.toml --replace sensor=replay:run.log
//! wheelchair status --json
//! wheelchair restart sensor --backend sim
//! wheelchair goal 2.0 1.5 0.0
//! wheelchair trace --seconds 10 --chrome trace.json
//! ```

pub mod config;
pub mod cpu;
pub mod destination;
pub mod hand_pose;
pub mod machine;
pub mod notify;
pub mod report;
pub mod restart;
pub mod service;
pub mod trace;

pub use config::{ConfigError, LaunchConfig};
pub use machine::{Action, Supervisor};
pub use service::{Backend, Service};
