//! Typed topic constants with their quality of service.
//!
//! A [`Topic<T>`] ties a name to its message type, so a service cannot subscribe to `pose` with
//! the wrong layout by accident, and to its [`Qos`], so every publisher and subscriber of a topic
//! agrees on history and buffer sizes (iceoryx2 refuses to open a service with settings it does
//! not provide). Names resolve under the namespace prefix from `WHEELCHAIR_NS` (default
//! `wheelchair`), so parallel test runs never see each other. Every topic uses safe overflow:
//! producers never wait for slow consumers, the oldest sample is dropped.

use crate::msg::*;
use std::borrow::Cow;
use std::marker::PhantomData;

/// Environment variable that selects the namespace.
pub const NAMESPACE_ENV: &str = "WHEELCHAIR_NS";
/// Namespace used when `WHEELCHAIR_NS` is unset.
pub const DEFAULT_NAMESPACE: &str = "wheelchair";

/// The namespace of this process: `WHEELCHAIR_NS`, or `wheelchair`. Only ASCII letters, digits,
/// `-` and `_` are allowed (the name becomes part of file names), at most 24 characters (iceoryx2 puts it twice into Unix socket paths, which are limited to 108 bytes).
pub fn namespace() -> Result<String, String> {
    let ns = std::env::var(NAMESPACE_ENV).unwrap_or_else(|_| DEFAULT_NAMESPACE.to_string());
    validate_namespace(&ns)?;
    Ok(ns)
}

/// Checks a namespace name (see [`namespace`]).
pub fn validate_namespace(ns: &str) -> Result<(), String> {
    if ns.is_empty()
        || ns.len() > 24
        || !ns
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || c == '-' || c == '_')
    {
        return Err(format!(
            "{NAMESPACE_ENV}={ns:?} is not a valid namespace: use 1 to 24 ASCII letters, digits, '-' or '_'"
        ));
    }
    Ok(())
}

/// Quality of service of a topic.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Qos {
    /// Samples a late subscriber receives at once (1 for state topics).
    pub history: u32,
    /// Samples a subscriber can queue before the oldest is dropped.
    pub subscriber_buffer: u32,
    /// Subscribers the topic admits (every service, the CLI, the console, tests).
    pub max_subscribers: u32,
    /// Publishers the topic admits (a restarted producer may overlap a dying one).
    pub max_publishers: u32,
}

impl Qos {
    /// A stream: no history, a small queue.
    pub const fn stream(buffer: u32) -> Self {
        Self {
            history: 0,
            subscriber_buffer: buffer,
            max_subscribers: 12,
            max_publishers: 4,
        }
    }
    /// A state topic: history 1, so a restarted or late subscriber gets the latest value at once.
    pub const fn state(buffer: u32) -> Self {
        Self {
            history: 1,
            subscriber_buffer: buffer,
            max_subscribers: 12,
            max_publishers: 4,
        }
    }
}

/// A topic: a name (without namespace), a message type and its [`Qos`].
pub struct Topic<T> {
    /// Name below the namespace, e.g. `scan` or `health/mapper`.
    pub name: Cow<'static, str>,
    pub qos: Qos,
    _type: PhantomData<fn() -> T>,
}

impl<T> Clone for Topic<T> {
    fn clone(&self) -> Self {
        Self {
            name: self.name.clone(),
            qos: self.qos,
            _type: PhantomData,
        }
    }
}

impl<T> core::fmt::Debug for Topic<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        write!(f, "Topic({})", self.name)
    }
}

impl<T> Topic<T> {
    /// A topic with a fixed name.
    pub const fn new(name: &'static str, qos: Qos) -> Self {
        Self {
            name: Cow::Borrowed(name),
            qos,
            _type: PhantomData,
        }
    }
    /// A topic whose name is built at run time (per-service topics).
    pub fn named(name: String, qos: Qos) -> Self {
        Self {
            name: Cow::Owned(name),
            qos,
            _type: PhantomData,
        }
    }
    /// The full service name: `<namespace>/<name>`.
    pub fn resolved(&self, namespace: &str) -> String {
        format!("{namespace}/{}", self.name)
    }
}

/// Laser scans, 10 Hz, from the sensor.
pub const SCAN: Topic<LaserScan> = Topic::new("scan", Qos::stream(4));
/// Wheel odometry, 50 Hz, from the actuator (or a replayed log).
pub const ODOMETRY: Topic<Odometry> = Topic::new("odom", Qos::stream(32));
/// Pose in the map frame, 10 Hz, from the localizer.
pub const POSE: Topic<PoseEstimate> = Topic::new("pose", Qos::state(2));
/// The occupancy grid, 2 Hz, from the mapper.
pub const GRID: Topic<OccupancyGrid> = Topic::new("grid", Qos::state(1));
/// The planned path, from the planner.
pub const PATH: Topic<Path> = Topic::new("path", Qos::state(1));
/// The rider's destination.
pub const GOAL: Topic<Goal> = Topic::new("goal", Qos::state(2));
/// Wheel-speed commands, 50 Hz, from the controller.
pub const WHEEL_COMMAND: Topic<WheelCommand> = Topic::new("wheel_command", Qos::stream(4));
/// Motor state, from the actuator.
pub const MOTOR_STATE: Topic<MotorState> = Topic::new("motor_state", Qos::state(4));
/// "I am here": a pose given by hand (the carer's console, `wheelchair pose`); the localizer
/// restarts its filter around it, converging (`global`) until the scans confirm it. A stream: a
/// localizer started later never applies an old one.
pub const INITIAL_POSE: Topic<PoseEstimate> = Topic::new("initial_pose", Qos::stream(2));
/// Rider stop/resume requests (console).
pub const STOP: Topic<StopRequest> = Topic::new("stop", Qos::state(2));
/// Simulation: true pose from `wheelchair-world`.
pub const TRUTH_POSE: Topic<TruthPose> = Topic::new("sim/truth_pose", Qos::state(4));
/// Simulation: drive voltages to the simulated motor boards.
pub const MOTOR_DRIVE: Topic<MotorDrive> = Topic::new("sim/motor_drive", Qos::stream(4));
/// Simulation: encoder counters from the simulated motor boards.
pub const ENCODER_TICKS: Topic<EncoderTicks> = Topic::new("sim/encoder_ticks", Qos::stream(8));
/// Simulation: faults injected into the simulated hardware (fault tests).
pub const WORLD_FAULT: Topic<WorldFault> = Topic::new("sim/world_fault", Qos::state(1));
/// Simulation: the world's running verdict (collisions, clearance).
pub const RUN_VERDICT: Topic<RunVerdict> = Topic::new("sim/verdict", Qos::state(2));

/// `Health` of one service (`health/<service>`), 5 Hz or more.
pub fn health(service: &str) -> Topic<Health> {
    Topic::named(format!("health/{service}"), Qos::state(4))
}

/// `LatencyReport` of one service (`latency/<service>`), once a second.
pub fn latency(service: &str) -> Topic<LatencyReport> {
    Topic::named(format!("latency/{service}"), Qos::state(2))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_resolve_under_the_namespace() {
        assert_eq!(SCAN.resolved("ns1"), "ns1/scan");
        assert_eq!(health("mapper").resolved("x"), "x/health/mapper");
    }

    #[test]
    fn bad_namespaces_are_refused_with_the_variable_named() {
        assert!(validate_namespace("test_42-a").is_ok());
        let e = validate_namespace("a/b").unwrap_err();
        assert!(e.contains("WHEELCHAIR_NS"), "{e}");
        assert!(validate_namespace("").is_err());
    }

    #[test]
    fn state_topics_keep_history() {
        assert_eq!(GRID.qos.history, 1);
        assert_eq!(POSE.qos.history, 1);
        assert_eq!(PATH.qos.history, 1);
        assert_eq!(GOAL.qos.history, 1);
        assert_eq!(SCAN.qos.history, 0);
    }
}
