//! Differential-drive kinematics (seed eq. 6.10): `q̇ = S(q)·η`, q = (x, y, θ) of the axle centre,
//! η = (v, ω); and the linear map between η and the wheel speeds.

use nalgebra::{Matrix2, Matrix3x2, Vector2};

/// S(q) of eq. 6.10: the columns span the velocities allowed by the rolling constraint
/// `A(q)·q̇ = 0`, `A(q) = [−sin θ, cos θ, 0]` (no sideways motion of the axle centre).
pub fn s_matrix(theta: f64) -> Matrix3x2<f64> {
    let (s, c) = theta.sin_cos();
    Matrix3x2::new(c, 0.0, s, 0.0, 0.0, 1.0)
}

/// The wheel-speed map `[ω_L, ω_R] = T·η`, `T = (1/r)·[[1, −b], [1, b]]`.
pub fn wheel_matrix(wheel_radius: f64, half_axle_width: f64) -> Matrix2<f64> {
    let (r, b) = (wheel_radius, half_axle_width);
    Matrix2::new(1.0 / r, -b / r, 1.0 / r, b / r)
}

/// Wheel angular speeds `[left, right]`, rad/s, for body speeds `v` m/s, `omega` rad/s.
pub fn wheel_speeds(v: f64, omega: f64, wheel_radius: f64, half_axle_width: f64) -> [f64; 2] {
    let w = wheel_matrix(wheel_radius, half_axle_width) * Vector2::new(v, omega);
    [w[0], w[1]]
}

/// Body speeds `(v, ω)` from wheel angular speeds `[left, right]`, the inverse of [`wheel_speeds`].
pub fn body_speeds(wheel: [f64; 2], wheel_radius: f64, half_axle_width: f64) -> (f64, f64) {
    let r = wheel_radius;
    (
        (wheel[0] + wheel[1]) * r / 2.0,
        (wheel[1] - wheel[0]) * r / (2.0 * half_axle_width),
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn s_spans_the_null_space_of_the_constraint() {
        for k in 0..16 {
            let th = k as f64 * 0.4 - 3.0;
            let a = nalgebra::RowVector3::new(-th.sin(), th.cos(), 0.0);
            let prod = a * s_matrix(th);
            assert!(prod.norm() < 1e-15, "A·S = {prod}");
        }
    }

    #[test]
    fn wheel_and_body_speeds_round_trip() {
        let w = wheel_speeds(0.8, -0.6, 0.16, 0.26);
        assert!((w[0] - (0.8 + 0.26 * 0.6) / 0.16).abs() < 1e-12);
        let (v, om) = body_speeds(w, 0.16, 0.26);
        assert!((v - 0.8).abs() < 1e-12 && (om + 0.6).abs() < 1e-12);
    }
}
