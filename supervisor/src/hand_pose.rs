//! "I am here": `wheelchair pose X Y THETA` (and the carer's press-and-drag on the console)
//! tells the localizer where the chair is. The localizer restarts its filter around the pose with
//! the given spread and reports `global` (converging) until the scans confirm it, so the
//! controller does not drive on a guess.

use crate::report::{parse_coordinate, GoalError};
use shared_types::msg::{PoseEstimate, HAND_POSE_STD_THETA_RANGE_RAD, HAND_POSE_STD_XY_RANGE_M};

/// Spread of a hand-given position, metres (a press on a map is good to about this).
pub const DEFAULT_STD_XY_M: f64 = shared_types::msg::HAND_POSE_STD_XY_M;
/// Spread of a hand-given heading, radians (a drag is good to about this).
pub const DEFAULT_STD_THETA_RAD: f64 = shared_types::msg::HAND_POSE_STD_THETA_RAD;

/// The `initial_pose` message for `X Y THETA` with spreads `std_xy` (m) and `std_theta` (rad):
/// finite coordinates, spreads within the localizer's bounds
/// ([`HAND_POSE_STD_XY_RANGE_M`], [`HAND_POSE_STD_THETA_RANGE_RAD`]).
pub fn pose_request(
    x: &str,
    y: &str,
    theta: &str,
    std_xy: f64,
    std_theta: f64,
) -> Result<PoseEstimate, GoalError> {
    let x = parse_coordinate("pose X", "metres", x)?;
    let y = parse_coordinate("pose Y", "metres", y)?;
    let theta = parse_coordinate("pose THETA", "radians", theta)?;
    // The localizer's own bounds: a pose it would refuse is refused here, by name.
    let ((xy_lo, xy_hi), (t_lo, t_hi)) = (HAND_POSE_STD_XY_RANGE_M, HAND_POSE_STD_THETA_RANGE_RAD);
    if !(std_xy.is_finite() && (xy_lo..=xy_hi).contains(&std_xy)) {
        return Err(GoalError(format!(
            "--std-xy {std_xy}: must be in [{xy_lo}, {xy_hi}] metres"
        )));
    }
    if !(std_theta.is_finite() && (t_lo..=t_hi).contains(&std_theta)) {
        return Err(GoalError(format!(
            "--std-theta {std_theta}: must be in [{t_lo}, {t_hi:.3}] radians"
        )));
    }
    Ok(PoseEstimate::given_by_hand(x, y, theta, std_xy, std_theta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_request_carries_the_pose_and_its_spread() {
        let p = pose_request("1.5", "-2", "0.5", 0.3, 0.2).unwrap();
        assert_eq!((p.x, p.y, p.theta), (1.5, -2.0, 0.5));
        assert!((p.covariance[0] - 0.09).abs() < 1e-12);
        assert!((p.covariance[4] - 0.09).abs() < 1e-12);
        assert!((p.covariance[8] - 0.04).abs() < 1e-12);
    }

    #[test]
    fn bad_numbers_and_spreads_are_refused_by_name() {
        assert!(pose_request("a", "0", "0", 0.3, 0.3)
            .unwrap_err()
            .0
            .contains("pose X \"a\""));
        assert!(pose_request("0", "inf", "0", 0.3, 0.3)
            .unwrap_err()
            .0
            .contains("not finite"));
        assert!(pose_request("0", "0", "0", 0.0, 0.3)
            .unwrap_err()
            .0
            .contains("--std-xy"));
        assert!(pose_request("0", "0", "0", 0.3, 4.0)
            .unwrap_err()
            .0
            .contains("--std-theta"));
    }
}
