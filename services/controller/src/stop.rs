//! Why the controller commands zero: the safety stops of DESIGN.md in priority order, their
//! Health codes and names.

use shared_types::msg::PathStatus;

/// Why the controller commands zero. The order is the priority: the first that applies is
/// reported. [`StopReason::code`] is the value of Health counter 1.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    /// The rider's console asked to stop (`topics::STOP`, stop = 1).
    StopRequested,
    /// No localizer pose yet.
    NoPose,
    /// The newest localizer pose is older than `pose_timeout_ms`.
    PoseStale,
    /// The localizer reports `Lost`.
    Lost,
    /// The localizer is initializing or localizing globally: its pose means nothing yet.
    NotLocalized,
    /// No path, or the newest path's status is not `Ok` (carried).
    NoPath(PathStatus),
    /// P_l is within `goal_tolerance_m` of the goal (held until a new goal id).
    GoalReached,
    /// No scan within `scan_timeout_ms`: the obstacle check would be blind.
    ScanStale,
    /// `blind_scans` scans in a row saw almost nothing ahead (`blind_min_fraction`): a covered
    /// or failing laser reads as an obstacle.
    LaserBlind,
    /// The scan shows an obstacle inside the stopping distance in the direction of travel.
    Obstacle,
}

impl StopReason {
    /// Numeric code for Health counter 1 (0 means moving).
    pub fn code(self) -> u64 {
        match self {
            Self::StopRequested => 1,
            Self::NoPose => 2,
            Self::PoseStale => 3,
            Self::Lost => 4,
            Self::NotLocalized => 5,
            Self::NoPath(_) => 6,
            Self::GoalReached => 7,
            Self::ScanStale => 8,
            Self::Obstacle => 9,
            Self::LaserBlind => 10,
        }
    }

    /// Short name for logs and the Health text.
    pub fn name(self) -> &'static str {
        match self {
            Self::StopRequested => "stop requested",
            Self::NoPose => "no pose",
            Self::PoseStale => "pose stale",
            Self::Lost => "localizer lost",
            Self::NotLocalized => "not localized",
            Self::NoPath(_) => "no valid path",
            Self::GoalReached => "goal reached",
            Self::ScanStale => "scan stale",
            Self::LaserBlind => "laser blind",
            Self::Obstacle => "obstacle",
        }
    }

    /// True for the stops that protect the rider from a fault (not the rider's own stop
    /// button, not arrival, not the wait for a first pose or path).
    pub fn is_safety_stop(self) -> bool {
        matches!(
            self,
            Self::PoseStale | Self::Lost | Self::ScanStale | Self::Obstacle | Self::LaserBlind
        ) || matches!(self, Self::NoPath(s) if s != PathStatus::NoGoal)
    }
}
