//! The planar pose and angle wrapping the filter uses: the workspace's, from `shared-types`
//! (tested there).

/// A planar pose `(x, y, theta)`: the workspace's SE(2) type ([`shared_types::geometry::Pose2`]:
/// compose, inverse, between, distance).
pub use shared_types::geometry::Pose2 as Pose;

/// Angle wrapping into (−π, π]: the workspace's one definition.
pub use shared_types::geometry::wrap_angle;
