//! Planar poses and the frame algebra the filter needs (composition, inverse, angle wrapping).

/// A planar pose `(x, y, theta)`: metres and radians.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
}

/// Angle wrapping into (−π, π]: the workspace's one definition.
pub use shared_types::geometry::wrap_angle;

impl Pose {
    /// A pose from its components.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// `self ⊕ d`: the pose `d`, given in this pose's frame, expressed in the parent frame.
    pub fn compose(&self, d: &Pose) -> Pose {
        let (s, c) = self.theta.sin_cos();
        Pose::new(
            self.x + c * d.x - s * d.y,
            self.y + s * d.x + c * d.y,
            wrap_angle(self.theta + d.theta),
        )
    }

    /// `self⁻¹`, so that `self.inverse().compose(self)` is the identity.
    pub fn inverse(&self) -> Pose {
        let (s, c) = self.theta.sin_cos();
        Pose::new(
            -c * self.x - s * self.y,
            s * self.x - c * self.y,
            wrap_angle(-self.theta),
        )
    }

    /// `self⁻¹ ⊕ other`: `other` seen from this pose (the odometry increment between two
    /// readings).
    pub fn between(&self, other: &Pose) -> Pose {
        self.inverse().compose(other)
    }

    /// Euclidean distance of the positions.
    pub fn distance(&self, other: &Pose) -> f64 {
        (self.x - other.x).hypot(self.y - other.y)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_and_between_are_inverse() {
        let a = Pose::new(1.0, -2.0, 0.7);
        let b = Pose::new(-0.3, 4.0, -2.9);
        let d = a.between(&b);
        let b2 = a.compose(&d);
        assert!(b2.distance(&b) < 1e-12 && wrap_angle(b2.theta - b.theta).abs() < 1e-12);
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}
