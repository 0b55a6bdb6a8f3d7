//! Fixed-layout messages. Every one is `#[repr(C)]`, plain old data ([`bytemuck::Pod`]) and
//! [`ZeroCopySend`], starts with a [`Header`], holds no pointer, `usize` or `bool`, pads
//! explicitly, and has a compile-time size and alignment assertion, so its layout is identical
//! on 32- and 64-bit targets and a subscriber built against another layout is refused by
//! iceoryx2 (the type name, size and alignment are part of the service's static config).
//!
//! Large messages ([`OccupancyGrid`], [`Path`]) are meant to be written in place into a loaned
//! sample, never built on the stack.

use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;

macro_rules! assert_layout {
    ($t:ty, $size:expr, $align:expr) => {
        const _: () = assert!(core::mem::size_of::<$t>() == $size);
        const _: () = assert!(core::mem::align_of::<$t>() == $align);
    };
}
pub(crate) use assert_layout;

/// A one-byte enum on the wire: `#[repr(u8)]` with its values, `from_u8` (an unknown byte, from
/// a newer or a corrupt sender, decodes as the named safe variant, never as an error the reader
/// could ignore) and `name` (the lower-case spelling logs, JSON and the CLI use).
macro_rules! wire_enum {
    (
        $(#[$meta:meta])*
        pub enum $name:ident {
            $( $(#[$vmeta:meta])* $variant:ident = $value:literal => $text:literal, )+
        }
        unknown => $fallback:ident ($why:literal)
    ) => {
        $(#[$meta])*
        #[repr(u8)]
        #[derive(Clone, Copy, Debug, PartialEq, Eq)]
        pub enum $name {
            $( $(#[$vmeta])* $variant = $value, )+
        }

        impl $name {
            #[doc = concat!("Decodes the wire value; an unknown value reads as `",
                stringify!($fallback), "` (", $why, ").")]
            pub fn from_u8(v: u8) -> Self {
                match v {
                    $( $value => Self::$variant, )+
                    _ => Self::$fallback,
                }
            }
            /// Lower-case name for logs, JSON and the command line.
            pub fn name(self) -> &'static str {
                match self {
                    $( Self::$variant => $text, )+
                }
            }
        }
    };
}
pub(crate) use wire_enum;

/// Writes `text` into a fixed, NUL-padded byte field (truncated at a UTF-8 boundary).
pub fn write_str(field: &mut [u8], text: &str) {
    field.fill(0);
    let mut n = text.len().min(field.len());
    while !text.is_char_boundary(n) {
        n -= 1;
    }
    field[..n].copy_from_slice(&text.as_bytes()[..n]);
}

/// Reads a NUL-padded byte field written by [`write_str`].
pub fn read_str(field: &[u8]) -> &str {
    let end = field.iter().position(|&b| b == 0).unwrap_or(field.len());
    core::str::from_utf8(&field[..end]).unwrap_or("<invalid utf-8>")
}

/// The start of every message. With these five stamps any stage can tell transport latency
/// (`sent_ns` to receipt), processing time, and end-to-end age (`origin_stamp_ns` to now)
/// without a central clock. All times are `CLOCK_MONOTONIC` nanoseconds.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::Header")]
pub struct Header {
    /// Per-publisher sequence number, starting at 1 (0 means never stamped).
    pub seq: u64,
    /// When the data this message describes was true (e.g. the laser's measurement time).
    pub stamp_ns: u64,
    /// When the publisher handed the sample to shared memory.
    pub sent_ns: u64,
    /// Data time of the sensor reading at the root of this message's causal chain.
    pub origin_stamp_ns: u64,
    /// Sequence number of that root sensor reading.
    pub origin_seq: u64,
}
assert_layout!(Header, 40, 8);

/// Messages that start with a [`Header`]; the runtime stamps and reads it through this trait.
pub trait Message: Pod + ZeroCopySend + core::fmt::Debug + 'static {
    /// The header at the start of the message.
    fn header(&self) -> &Header;
    /// Mutable access for stamping.
    fn header_mut(&mut self) -> &mut Header;
}

macro_rules! message {
    ($($t:ty),* $(,)?) => {$(
        impl Message for $t {
            fn header(&self) -> &Header { &self.header }
            fn header_mut(&mut self) -> &mut Header { &mut self.header }
        }
    )*};
}

/// Beams a [`LaserScan`] can hold: 1081 covers the larger Hokuyos; the URG-04LX uses 682.
pub const SCAN_CAPACITY: usize = 1081;

/// Range value that marks an invalid beam (the URG's error codes below 20 mm map to it).
pub const RANGE_INVALID: u16 = 0;

/// One laser scan, counter-clockwise, in the laser frame.
///
/// `ranges_mm[i]` is the range of beam `i` at angle `angle_min + i * angle_increment`;
/// [`RANGE_INVALID`] marks an invalid reading, and a value at or above `range_max_m` means no
/// return within range.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::LaserScan")]
pub struct LaserScan {
    pub header: Header,
    /// Angle of beam 0 in radians (x forward, counter-clockwise positive).
    pub angle_min: f32,
    /// Angle between consecutive beams in radians.
    pub angle_increment: f32,
    /// Shortest valid range in metres.
    pub range_min_m: f32,
    /// Longest valid range in metres.
    pub range_max_m: f32,
    /// Time for one revolution, in seconds (0.1 s for the URG-04LX).
    pub scan_time_s: f32,
    /// Number of valid entries in `ranges_mm`.
    pub count: u32,
    pub ranges_mm: [u16; SCAN_CAPACITY],
    pub _pad: [u8; 6],
}
assert_layout!(LaserScan, 2232, 8);

impl LaserScan {
    /// The populated beams.
    pub fn ranges(&self) -> &[u16] {
        &self.ranges_mm[..(self.count as usize).min(SCAN_CAPACITY)]
    }

    /// Angle of beam `i` in radians.
    pub fn angle(&self, i: usize) -> f32 {
        self.angle_min + i as f32 * self.angle_increment
    }

    /// Range of beam `i` in metres, or `None` for an invalid reading or no return.
    pub fn range_m(&self, i: usize) -> Option<f32> {
        let r = *self.ranges().get(i)?;
        let m = r as f32 * 1e-3;
        (r != RANGE_INVALID && m >= self.range_min_m && m < self.range_max_m).then_some(m)
    }
}

/// Dead-reckoned odometry in the `odom` frame (drifts, but is continuous).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::Odometry")]
pub struct Odometry {
    pub header: Header,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Linear velocity of the axle centre, m/s.
    pub v: f64,
    /// Angular velocity, rad/s.
    pub omega: f64,
    /// Accumulated wheel angles (left, right) in radians.
    pub wheel_angle: [f64; 2],
    /// Wheel angular speeds (left, right) in rad/s.
    pub wheel_speed: [f64; 2],
}
assert_layout!(Odometry, 112, 8);

wire_enum! {
    /// Localization state reported by the localizer.
    pub enum PoseStatus {
        Initializing = 0 => "initializing",
        Global = 1 => "global",
        Tracking = 2 => "tracking",
        Lost = 3 => "lost",
    }
    unknown => Lost ("the safe interpretation: the controller does not drive")
}

/// Default spread of a pose given by hand ("I am here", `initial_pose`): a press on a map is good
/// to about 0.3 m, a drag to about 0.3 rad (one standard deviation).
pub const HAND_POSE_STD_XY_M: f64 = 0.3;
/// See [`HAND_POSE_STD_XY_M`].
pub const HAND_POSE_STD_THETA_RAD: f64 = 0.3;
/// The position spreads a hand-given pose may have, m: tighter claims no press can make, wider
/// ones are no pose.
pub const HAND_POSE_STD_XY_RANGE_M: (f64, f64) = (0.05, 5.0);
/// The heading spreads a hand-given pose may have, rad.
pub const HAND_POSE_STD_THETA_RANGE_RAD: (f64, f64) = (0.02, std::f64::consts::PI);

impl PoseEstimate {
    /// A pose given by hand at (x, y, theta) with spreads `std_xy` (m) and `std_theta` (rad)
    /// on the covariance's diagonal, for the `initial_pose` topic.
    pub fn given_by_hand(x: f64, y: f64, theta: f64, std_xy: f64, std_theta: f64) -> Self {
        let mut covariance = [0.0; 9];
        covariance[0] = std_xy * std_xy;
        covariance[4] = std_xy * std_xy;
        covariance[8] = std_theta * std_theta;
        Self {
            x,
            y,
            theta,
            covariance,
            ..bytemuck::Zeroable::zeroed()
        }
    }
}

/// The robot's pose in the `map` frame with its uncertainty.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::PoseEstimate")]
pub struct PoseEstimate {
    pub header: Header,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Row-major 3x3 covariance of (x, y, theta).
    pub covariance: [f64; 9],
    /// A [`PoseStatus`] value.
    pub status: u8,
    pub _pad: [u8; 3],
    /// Particles in the filter when this estimate was made.
    pub particles: u32,
}
assert_layout!(PoseEstimate, 144, 8);

impl PoseEstimate {
    /// The decoded status.
    pub fn status(&self) -> PoseStatus {
        PoseStatus::from_u8(self.status)
    }
}

/// Widest grid a message can carry (cells).
pub const GRID_MAX_WIDTH: u32 = 2048;
/// Tallest grid a message can carry (cells).
pub const GRID_MAX_HEIGHT: u32 = 2048;
/// Cell capacity of [`OccupancyGrid`]: a 100 m x 100 m building at 5 cm.
pub const GRID_CAPACITY: usize = (GRID_MAX_WIDTH * GRID_MAX_HEIGHT) as usize;
/// Cell value reserved for "never observed".
pub const CELL_UNKNOWN: u8 = 255;
/// Largest cell value: probability 1.
pub const CELL_MAX: u8 = 254;

/// Quantizes an occupancy probability into a cell value (0 = free for certain, 254 = occupied).
pub fn cell_from_probability(p: f32) -> u8 {
    if p.is_nan() {
        return CELL_UNKNOWN;
    }
    (p.clamp(0.0, 1.0) * CELL_MAX as f32).round() as u8
}

/// The occupancy probability of a cell value, `None` for [`CELL_UNKNOWN`].
pub fn cell_probability(v: u8) -> Option<f32> {
    (v != CELL_UNKNOWN).then(|| v as f32 / CELL_MAX as f32)
}

/// Occupancy grid in the `map` frame. Cell `(i, j)` (column `i`, row `j`) is at index
/// `j * width + i`; row 0 is at `origin_y` (the bottom, unlike a PGM image); cell centres are at
/// `origin + (i + 0.5, j + 0.5) * resolution`. Only the first `width * height` cells are
/// meaningful; the rest of the capacity is not cleared between publications.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::OccupancyGrid")]
pub struct OccupancyGrid {
    pub header: Header,
    pub width: u32,
    pub height: u32,
    /// Cell edge in metres.
    pub resolution: f64,
    /// World position of the corner of cell (0, 0).
    pub origin_x: f64,
    pub origin_y: f64,
    /// Incremented by the producer whenever any cell changed, so consumers can skip work.
    pub version: u64,
    pub cells: [u8; GRID_CAPACITY],
}
assert_layout!(OccupancyGrid, 40 + 40 + GRID_CAPACITY, 8);

impl OccupancyGrid {
    /// The meaningful cells.
    pub fn cells(&self) -> &[u8] {
        let n = (self.width as usize * self.height as usize).min(GRID_CAPACITY);
        &self.cells[..n]
    }
}

wire_enum! {
    /// Outcome of a planning request.
    pub enum PathStatus {
        Ok = 0 => "ok",
        GoalOutsideMap = 1 => "goal_outside_map",
        GoalInObstacle = 2 => "goal_in_obstacle",
        StartInObstacle = 3 => "start_in_obstacle",
        Unreachable = 4 => "unreachable",
        NoMap = 5 => "no_map",
        /// No goal yet, or the goal was cancelled.
        NoGoal = 6 => "no_goal",
    }
    unknown => Unreachable ("a path that is never followed")
}

/// Waypoints a [`Path`] can hold.
pub const PATH_CAPACITY: usize = 4096;

/// A planned path in the `map` frame, from the robot towards `goal`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::Path")]
pub struct Path {
    pub header: Header,
    /// A [`PathStatus`] value; waypoints are meaningful only when it is `Ok`.
    pub status: u8,
    pub _pad: [u8; 3],
    pub count: u32,
    /// The [`Goal::goal_id`] this path answers.
    pub goal_id: u64,
    pub goal_x: f64,
    pub goal_y: f64,
    /// Waypoints (x, y) in metres.
    pub points: [[f64; 2]; PATH_CAPACITY],
}
assert_layout!(Path, 40 + 32 + 16 * PATH_CAPACITY, 8);

impl Path {
    /// The decoded status.
    pub fn status(&self) -> PathStatus {
        PathStatus::from_u8(self.status)
    }
    /// The populated waypoints.
    pub fn points(&self) -> &[[f64; 2]] {
        &self.points[..(self.count as usize).min(PATH_CAPACITY)]
    }
}

/// A destination picked by the rider, in the `map` frame.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::Goal")]
pub struct Goal {
    pub header: Header,
    /// Distinguishes goals; a new goal gets a new id (the sender's send time is a good one).
    pub goal_id: u64,
    pub x: f64,
    pub y: f64,
    /// Final heading, meaningful when `has_theta` is 1.
    pub theta: f64,
    pub has_theta: u8,
    /// 1 cancels navigation (the controller stops, the planner publishes `NoGoal`).
    pub cancel: u8,
    pub _pad: [u8; 6],
}
assert_layout!(Goal, 80, 8);

/// Wheel-speed set-points for the actuator's PI loops.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::WheelCommand")]
pub struct WheelCommand {
    pub header: Header,
    /// Left and right wheel angular velocity in rad/s.
    pub omega: [f64; 2],
    /// 1 asks for a ramped stop regardless of `omega`.
    pub stop: u8,
    pub _pad: [u8; 7],
}
assert_layout!(WheelCommand, 64, 8);

/// State of one wheel's motor, as the actuator sees it.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::MotorWheel")]
pub struct MotorWheel {
    /// Applied armature voltage, V.
    pub voltage: f64,
    /// Armature current, A (estimated where the board cannot measure it).
    pub current: f64,
    /// Measured wheel speed, rad/s.
    pub speed: f64,
    /// Commanded wheel speed, rad/s.
    pub setpoint: f64,
    /// 1 when the voltage is at its limit.
    pub saturated: u8,
    pub _pad: [u8; 7],
}
assert_layout!(MotorWheel, 40, 8);

/// Both motors' state, published by the actuator.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::MotorState")]
pub struct MotorState {
    pub header: Header,
    /// Left, right.
    pub wheels: [MotorWheel; 2],
    /// 1 while the deadman holds the wheels at zero.
    pub deadman: u8,
    pub _pad: [u8; 7],
}
assert_layout!(MotorState, 128, 8);

/// Simulation only: the chair's true pose in the world, from `wheelchair-world`.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::TruthPose")]
pub struct TruthPose {
    pub header: Header,
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    pub v: f64,
    pub omega: f64,
    /// True wheel speeds (left, right), rad/s.
    pub wheel_speed: [f64; 2],
}
assert_layout!(TruthPose, 96, 8);

/// Simulation only: drive voltages sent to the simulated motor output board.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::MotorDrive")]
pub struct MotorDrive {
    pub header: Header,
    /// Left, right armature voltage, V.
    pub voltage: [f64; 2],
    /// 1 engages the parking brakes (electromagnetic, fail-safe on a powered chair): the
    /// actuator asks for them whenever it holds the wheels at zero (start-up, deadman, stop
    /// request, shutdown), so a stop does not depend on the motors' weak back-EMF braking.
    pub brake: u8,
    pub _pad: [u8; 7],
}
assert_layout!(MotorDrive, 64, 8);

/// Simulation only: what the simulated motor input board reports, an 8-bit tick counter per
/// wheel like the seed's interface (wraps; the reader differences consecutive values).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::EncoderTicks")]
pub struct EncoderTicks {
    pub header: Header,
    /// Left, right counters.
    pub counter: [u8; 2],
    pub _pad: [u8; 6],
}
assert_layout!(EncoderTicks, 48, 8);

/// Simulation only: faults injected into the simulated hardware, for fault tests. The newest
/// message says which faults hold: a frozen encoder keeps reporting its last count while its
/// wheel turns on (the board still answers), as a broken encoder disc or a loose magnet would
/// (applied by `wheelchair-world`); a blind laser reads every beam as an error code, as a
/// covered window would (applied by the sensor's `sim` backend).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::WorldFault")]
pub struct WorldFault {
    pub header: Header,
    /// Left, right: 1 = the encoder counter is frozen, 0 = it counts.
    pub freeze_encoder: [u8; 2],
    /// 1 = the simulated laser is covered: every beam reads as an error code.
    pub blind_laser: u8,
    pub _pad: [u8; 5],
}
assert_layout!(WorldFault, 48, 8);

/// Simulation only: the world's running verdict on the mission (judged from the true pose).
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::RunVerdict")]
pub struct RunVerdict {
    pub header: Header,
    /// Simulated time since the world started, s.
    pub sim_time_s: f64,
    /// Distance travelled by the axle centre, m.
    pub distance_m: f64,
    /// Smallest distance between the footprint and an occupied cell so far, m.
    pub min_clearance_m: f64,
    /// Number of distinct contacts (footprint entering an occupied cell).
    pub collisions: u32,
    /// 1 while the footprint touches an occupied cell.
    pub in_collision: u8,
    pub _pad: [u8; 3],
}
assert_layout!(RunVerdict, 72, 8);

/// A stop request from the rider's console: the controller honours it at once.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::StopRequest")]
pub struct StopRequest {
    pub header: Header,
    /// 1 stop and hold; 0 resume.
    pub stop: u8,
    pub _pad: [u8; 7],
}
assert_layout!(StopRequest, 48, 8);

wire_enum! {
    /// Life-cycle state a service reports in [`Health`].
    pub enum ServiceState {
        Starting = 0 => "starting",
        Running = 1 => "running",
        /// Running, but an input is silent or an error rate is up.
        Degraded = 2 => "degraded",
        Stopping = 3 => "stopping",
        Failed = 4 => "failed",
    }
    unknown => Failed ("a service that is not known to be well")
}

/// `Health::flags` bit: the controller has reached its goal.
pub const HEALTH_FLAG_GOAL_REACHED: u8 = 1;

/// Liveness and counters of one service, published at 5 Hz or more.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::Health")]
pub struct Health {
    pub header: Header,
    /// Service name, NUL-padded.
    pub service: [u8; 16],
    /// A [`ServiceState`] value.
    pub state: u8,
    /// `HEALTH_FLAG_*` bits.
    pub flags: u8,
    pub _pad: [u8; 2],
    pub pid: u32,
    /// Cycles run since start.
    pub cycles: u64,
    /// Duration of the last cycle, ns.
    pub last_cycle_ns: u64,
    /// Sum of all error counters.
    pub errors: u64,
    /// Service-specific counters; each service documents their meaning.
    pub counters: [u64; 8],
    /// Send time of the service's latest output message (0: none yet).
    pub last_output_ns: u64,
    /// Short human-readable status, NUL-padded.
    pub text: [u8; 64],
}
assert_layout!(Health, 224, 8);

impl Health {
    /// The decoded state.
    pub fn state(&self) -> ServiceState {
        ServiceState::from_u8(self.state)
    }
}

/// Count and percentiles of one latency distribution, nanoseconds.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::LatencyStats")]
pub struct LatencyStats {
    pub count: u64,
    pub p50_ns: u64,
    pub p99_ns: u64,
    pub max_ns: u64,
}
assert_layout!(LatencyStats, 32, 8);

/// Latency of one named input or output.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::TopicLatency")]
pub struct TopicLatency {
    /// Topic name without namespace, NUL-padded.
    pub topic: [u8; 32],
    pub stats: LatencyStats,
}
assert_layout!(TopicLatency, 64, 8);

/// Inputs a [`LatencyReport`] can describe.
pub const LATENCY_MAX_INPUTS: usize = 8;
/// Outputs a [`LatencyReport`] can describe.
pub const LATENCY_MAX_OUTPUTS: usize = 4;

/// A service's latency over the last window (about a second): transport latency per input
/// (`sent_ns` to receipt), processing time per cycle, end-to-end age of each output
/// (`origin_stamp_ns` to send).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::LatencyReport")]
pub struct LatencyReport {
    pub header: Header,
    pub service: [u8; 16],
    /// Length of the window these figures cover, ns.
    pub window_ns: u64,
    pub n_inputs: u32,
    pub n_outputs: u32,
    pub inputs: [TopicLatency; LATENCY_MAX_INPUTS],
    pub processing: LatencyStats,
    pub outputs: [TopicLatency; LATENCY_MAX_OUTPUTS],
}
assert_layout!(LatencyReport, 872, 8);

message!(
    LaserScan,
    Odometry,
    PoseEstimate,
    OccupancyGrid,
    Path,
    Goal,
    WheelCommand,
    MotorState,
    TruthPose,
    MotorDrive,
    EncoderTicks,
    WorldFault,
    RunVerdict,
    StopRequest,
    Health,
    LatencyReport,
);

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn wire_enums_round_trip_and_read_unknown_bytes_as_the_safe_variant() {
        for s in [
            PoseStatus::Initializing,
            PoseStatus::Global,
            PoseStatus::Tracking,
            PoseStatus::Lost,
        ] {
            assert_eq!(PoseStatus::from_u8(s as u8), s);
        }
        assert_eq!(PoseStatus::from_u8(200), PoseStatus::Lost);
        assert_eq!(PathStatus::from_u8(99), PathStatus::Unreachable);
        assert_eq!(PathStatus::from_u8(6), PathStatus::NoGoal);
        assert_eq!(ServiceState::from_u8(5), ServiceState::Failed);
        assert_eq!(PathStatus::GoalInObstacle.name(), "goal_in_obstacle");
        assert_eq!(PoseStatus::Tracking.name(), "tracking");
    }

    #[test]
    fn cell_quantization_round_trips_within_half_a_step() {
        for k in 0..=100 {
            let p = k as f32 / 100.0;
            let back = cell_probability(cell_from_probability(p)).unwrap();
            assert!(
                (back - p).abs() <= 0.5 / CELL_MAX as f32 + 1e-6,
                "{p} -> {back}"
            );
        }
        assert_eq!(cell_probability(CELL_UNKNOWN), None);
        assert_eq!(cell_from_probability(f32::NAN), CELL_UNKNOWN);
    }

    #[test]
    fn strings_are_truncated_on_char_boundaries() {
        let mut f = [0u8; 4];
        write_str(&mut f, "aéé");
        assert_eq!(read_str(&f), "aé");
        write_str(&mut f, "ab");
        assert_eq!(read_str(&f), "ab");
    }

    #[test]
    fn scan_range_accessor_rejects_invalid_and_max() {
        let mut s: LaserScan = bytemuck::Zeroable::zeroed();
        s.count = 3;
        s.range_min_m = 0.02;
        s.range_max_m = 5.6;
        s.ranges_mm[..3].copy_from_slice(&[0, 1500, 5600]);
        assert_eq!(s.range_m(0), None);
        assert!((s.range_m(1).unwrap() - 1.5).abs() < 1e-6);
        assert_eq!(s.range_m(2), None);
        assert_eq!(s.range_m(3), None);
    }

    #[test]
    fn unknown_enum_values_decode_to_the_safe_side() {
        assert_eq!(PoseStatus::from_u8(99), PoseStatus::Lost);
        assert_eq!(PathStatus::from_u8(99), PathStatus::Unreachable);
        assert_eq!(ServiceState::from_u8(99), ServiceState::Failed);
    }
}
