//! What the controller's newest command does: [`Mode`], one value in place of a flag per move.
//!
//! A tick either stops the chair (for a [`StopReason`]) or moves it with one [`Move`]: tracking
//! the path on the linearizing law, or one of the recovery moves of [`crate::recovery`]. The
//! transitions are [`Mode::moving`] and [`Mode::stopped`]; the rules that read the mode are
//! [`Mode::is_moving`] (a stop zeroes the set-point and the next motion restarts the
//! reference from rest), [`Mode::is_aligning`] (a turn to face the path goes on until it faces
//! it) and [`Mode::is_turning`] (a turn on the spot round an obstacle is logged when it
//! begins).

use crate::stop::StopReason;

/// How the chair moves on a tick that does not stop it.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Move {
    /// Following the path on the linearizing law (eq. 7.27).
    Tracking,
    /// Turning on the spot at `omega` rad/s to face the path before moving off
    /// ([`crate::recovery::needs_aligning`]).
    Aligning {
        /// Yaw rate, rad/s.
        omega: f64,
    },
    /// Blocked ahead: turning on the spot at `omega` rad/s towards the path
    /// ([`crate::recovery::pivot_rate`]).
    Pivoting {
        /// Yaw rate, rad/s.
        omega: f64,
    },
    /// Blocked ahead: crawling along the clear arc of curvature `kappa` towards the path
    /// ([`crate::obstacle::detour_kappa`]).
    Detouring {
        /// Curvature of the arc, 1/m.
        kappa: f64,
    },
}

impl Move {
    /// True for the turns on the spot (v = 0).
    pub fn is_turn(self) -> bool {
        matches!(self, Self::Aligning { .. } | Self::Pivoting { .. })
    }
}

/// What the newest command does (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Mode {
    /// No command computed yet.
    Starting,
    /// The newest command moves the chair.
    Moving(Move),
    /// The newest command stops the chair for `reason`.
    Stopped {
        /// Why.
        reason: StopReason,
        /// The move a stop interrupted that the move itself did not decide (the rider's
        /// button, a stale pose, the goal, ...): a turn on the spot that resumes after such a
        /// pause is the same turn, not announced again. An obstacle stop ends the move: none.
        paused: Option<Move>,
    },
}

impl Mode {
    /// The mode after a tick that moved the chair with `how`.
    pub fn moving(how: Move) -> Self {
        Self::Moving(how)
    }

    /// The mode after a tick that stopped the chair for `reason`, from mode `self`.
    pub fn stopped(self, reason: StopReason) -> Self {
        let paused = match (reason, self) {
            (StopReason::Obstacle, _) => None,
            (_, Self::Moving(m)) => Some(m),
            (_, Self::Stopped { paused, .. }) => paused,
            (_, Self::Starting) => None,
        };
        Self::Stopped { reason, paused }
    }

    /// True when the newest command moved the chair.
    pub fn is_moving(self) -> bool {
        matches!(self, Self::Moving(_))
    }

    /// True when the newest command was a turn on the spot to face the path.
    pub fn is_aligning(self) -> bool {
        matches!(self, Self::Moving(Move::Aligning { .. }))
    }

    /// True when the chair is in a turn on the spot: the newest command is one, or is a stop
    /// that paused one.
    pub fn is_turning(self) -> bool {
        match self {
            Self::Moving(m)
            | Self::Stopped {
                paused: Some(m), ..
            } => m.is_turn(),
            _ => false,
        }
    }

    /// The stop reason of the newest command (`None` while moving and before the first).
    pub fn reason(self) -> Option<StopReason> {
        match self {
            Self::Stopped { reason, .. } => Some(reason),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::msg::PathStatus;

    const TURN: Move = Move::Pivoting { omega: 0.4 };
    const ALIGN: Move = Move::Aligning { omega: -0.4 };
    const ARC: Move = Move::Detouring { kappa: 1.0 };

    #[test]
    fn starting_is_neither_moving_nor_stopped() {
        let m = Mode::Starting;
        assert!(!m.is_moving() && !m.is_aligning() && !m.is_turning());
        assert_eq!(m.reason(), None);
        assert_eq!(
            m.stopped(StopReason::NoPose),
            Mode::Stopped {
                reason: StopReason::NoPose,
                paused: None
            }
        );
    }

    #[test]
    fn a_moving_tick_is_moving_and_says_how() {
        assert!(Mode::moving(Move::Tracking).is_moving());
        assert!(!Mode::moving(Move::Tracking).is_turning());
        assert!(Mode::moving(ALIGN).is_aligning() && Mode::moving(ALIGN).is_turning());
        assert!(!Mode::moving(TURN).is_aligning() && Mode::moving(TURN).is_turning());
        assert!(!Mode::moving(ARC).is_turning());
        assert_eq!(Mode::moving(TURN).reason(), None);
    }

    #[test]
    fn a_stop_the_move_did_not_decide_pauses_it() {
        let paused = Mode::moving(TURN).stopped(StopReason::StopRequested);
        assert!(!paused.is_moving() && !paused.is_aligning());
        assert!(paused.is_turning(), "{paused:?}");
        assert_eq!(paused.reason(), Some(StopReason::StopRequested));
        // A second stop keeps what the first paused.
        let again = paused.stopped(StopReason::PoseStale);
        assert_eq!(
            again,
            Mode::Stopped {
                reason: StopReason::PoseStale,
                paused: Some(TURN)
            }
        );
        let goal = Mode::moving(ALIGN).stopped(StopReason::GoalReached);
        assert!(goal.is_turning());
        let lost = Mode::moving(ARC).stopped(StopReason::NoPath(PathStatus::Unreachable));
        assert!(!lost.is_turning());
    }

    #[test]
    fn an_obstacle_stop_ends_the_move() {
        let blocked = Mode::moving(TURN).stopped(StopReason::Obstacle);
        assert_eq!(
            blocked,
            Mode::Stopped {
                reason: StopReason::Obstacle,
                paused: None
            }
        );
        assert!(!blocked.is_turning());
        // And a later stop has nothing to pause.
        assert!(!blocked.stopped(StopReason::StopRequested).is_turning());
    }
}
