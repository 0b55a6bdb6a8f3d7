//! The chair's current pose: the newest localizer pose carried forward with the odometry
//! received since that pose's time stamp.
//!
//! The localizer's pose describes the instant of its scan (`header.stamp_ns`), some 100-200 ms
//! in the past when it arrives. Odometry is continuous but drifts. So the controller keeps a
//! short buffer of odometry poses (odom frame), looks up the odometry pose at the localizer's
//! stamp (interpolated), and composes the localizer pose with the odometry motion since then:
//! `pose_now = pose_map(t_p) ⊕ (odom(t_p)⁻¹ ⊕ odom(now))`. Between localizer updates every new
//! odometry message moves the estimate on, so the 50 Hz loop never waits for a scan.

use std::collections::VecDeque;

/// The workspace's SE(2) type.
pub use shared_types::geometry::Pose2;

/// Angle wrapping into (−π, π]: the workspace's one definition.
pub use shared_types::geometry::wrap_angle;

/// Newest localizer pose plus buffered odometry.
#[derive(Clone, Debug)]
pub struct DeadReckoning {
    odom: VecDeque<(u64, Pose2)>,
    keep_ns: u64,
    pose: Option<(u64, Pose2)>,
    /// Poses whose stamp predates the whole odometry buffer (carried with what there is).
    pub pose_before_buffer: u64,
    /// Odometry discontinuities (a restarted actuator starts a new odom frame): the buffer was
    /// cleared so no motion is read across the jump.
    pub odometry_resets: u64,
}

/// A step between consecutive odometry samples larger than this is a new odom frame, not
/// motion (0.5 m or 0.5 rad: 25 m/s at 50 Hz).
const ODOM_JUMP_M: f64 = 0.5;
const ODOM_JUMP_RAD: f64 = 0.5;

impl DeadReckoning {
    /// Keeps `keep_s` seconds of odometry.
    pub fn new(keep_s: f64) -> Self {
        Self {
            odom: VecDeque::new(),
            keep_ns: (keep_s * 1e9) as u64,
            pose: None,
            pose_before_buffer: 0,
            odometry_resets: 0,
        }
    }

    /// Records an odometry pose (odom frame) measured at `stamp_ns`. Out-of-order samples
    /// are dropped (the buffer must stay sorted).
    pub fn on_odometry(&mut self, stamp_ns: u64, odom: Pose2) {
        if let Some(&(t, last)) = self.odom.back() {
            if t >= stamp_ns {
                return;
            }
            let jump = (odom.x - last.x).hypot(odom.y - last.y) > ODOM_JUMP_M
                || wrap_angle(odom.theta - last.theta).abs() > ODOM_JUMP_RAD;
            if jump {
                self.odom.clear();
                self.odometry_resets += 1;
            }
        }
        self.odom.push_back((stamp_ns, odom));
        while self
            .odom
            .front()
            .is_some_and(|&(t, _)| t + self.keep_ns < stamp_ns)
        {
            self.odom.pop_front();
        }
    }

    /// Records a localizer pose (map frame) valid at `stamp_ns`.
    pub fn on_pose(&mut self, stamp_ns: u64, pose: Pose2) {
        if self.odom.front().is_some_and(|&(t, _)| stamp_ns < t) {
            self.pose_before_buffer += 1;
        }
        self.pose = Some((stamp_ns, pose));
    }

    /// Time stamp of the newest localizer pose.
    pub fn pose_stamp_ns(&self) -> Option<u64> {
        self.pose.map(|(t, _)| t)
    }

    /// Odometry pose at `t`, interpolated; clamped to the ends of the buffer.
    fn odom_at(&self, t: u64) -> Option<Pose2> {
        let first = *self.odom.front()?;
        if t <= first.0 {
            return Some(first.1);
        }
        let last = *self.odom.back()?;
        if t >= last.0 {
            return Some(last.1);
        }
        let i = self.odom.partition_point(|&(ts, _)| ts <= t);
        let (t0, a) = self.odom[i - 1];
        let (t1, b) = self.odom[i];
        let f = (t - t0) as f64 / (t1 - t0) as f64;
        Some(Pose2 {
            x: a.x + f * (b.x - a.x),
            y: a.y + f * (b.y - a.y),
            theta: wrap_angle(a.theta + f * wrap_angle(b.theta - a.theta)),
        })
    }

    /// The current map-frame pose: the localizer pose carried forward with the odometry
    /// received since its stamp, and the time it is valid at. `None` before the first pose.
    pub fn current(&self) -> Option<(u64, Pose2)> {
        let (tp, pose) = self.pose?;
        let Some(&(tl, latest)) = self.odom.back() else {
            return Some((tp, pose));
        };
        if tl <= tp {
            return Some((tp, pose));
        }
        let at_pose = self.odom_at(tp)?;
        Some((tl, pose.compose(at_pose.between(latest))))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: Pose2, b: Pose2, tol: f64) -> bool {
        (a.x - b.x).abs() < tol
            && (a.y - b.y).abs() < tol
            && wrap_angle(a.theta - b.theta).abs() < tol
    }

    #[test]
    fn a_delayed_pose_is_carried_forward_by_odometry() {
        // The chair drives along +x at 0.5 m/s; odometry has a rotated, shifted frame
        // (drifted), the localizer reports the true pose 150 ms late.
        let drift = Pose2 {
            x: 3.0,
            y: 1.0,
            theta: 0.7,
        };
        let mut dr = DeadReckoning::new(2.0);
        for k in 0..=50u64 {
            let t = k * 20_000_000;
            let truth = Pose2 {
                x: 0.5 * t as f64 * 1e-9,
                y: 0.0,
                theta: 0.0,
            };
            dr.on_odometry(t, drift.compose(truth));
        }
        // Pose measured at t = 0.85 s (between odometry samples), true x = 0.425.
        dr.on_pose(
            850_000_000,
            Pose2 {
                x: 0.425,
                y: 0.0,
                theta: 0.0,
            },
        );
        let (t, p) = dr.current().unwrap();
        assert_eq!(t, 1_000_000_000);
        assert!(
            close(
                p,
                Pose2 {
                    x: 0.5,
                    y: 0.0,
                    theta: 0.0
                },
                1e-9
            ),
            "{p:?}"
        );
        assert_eq!(dr.pose_before_buffer, 0);
    }

    #[test]
    fn a_new_odometry_frame_is_not_read_as_motion() {
        let mut dr = DeadReckoning::new(2.0);
        dr.on_odometry(
            0,
            Pose2 {
                x: 5.0,
                y: 5.0,
                theta: 1.0,
            },
        );
        dr.on_pose(
            10,
            Pose2 {
                x: 1.0,
                y: 0.0,
                theta: 0.0,
            },
        );
        dr.on_odometry(
            20,
            Pose2 {
                x: 5.0,
                y: 5.0,
                theta: 1.0,
            },
        );
        // The actuator restarts: odometry starts again at the origin; then 5 cm forward.
        dr.on_odometry(40, Pose2::default());
        dr.on_odometry(
            60,
            Pose2 {
                x: 0.05,
                y: 0.0,
                theta: 0.0,
            },
        );
        assert_eq!(dr.odometry_resets, 1);
        let (_, p) = dr.current().unwrap();
        assert!((p.x - 1.05).abs() < 1e-9 && p.y.abs() < 1e-9, "{p:?}");
    }

    #[test]
    fn without_odometry_the_pose_is_used_as_is() {
        let mut dr = DeadReckoning::new(2.0);
        assert!(dr.current().is_none());
        let p = Pose2 {
            x: 1.0,
            y: 2.0,
            theta: 0.1,
        };
        dr.on_pose(5, p);
        assert_eq!(dr.current(), Some((5, p)));
    }
}
