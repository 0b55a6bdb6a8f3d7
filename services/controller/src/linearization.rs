//! Input-output feedback linearization on the point P_l (seed ch. 7, eq. 7.22-7.27).
//!
//! Output (eq. 7.22): y = h(q) = (x_c + (d+L) cos θ, y_c + (d+L) sin θ), the point P_l that
//! lies L ahead of the centre of mass, d + L ahead of the axle centre (x_c, y_c).
//! Differentiating along q̇ = S(q) η (eq. 6.10, η = (v, ω)):
//! ẏ = J_h(q) S(q) η = Φ(q) η (eq. 7.23-7.24), with J_h = ∂h/∂q. Here
//! Φ = [[cos θ, -(d+L) sin θ], [sin θ, (d+L) cos θ]], det Φ = d + L, so Φ is invertible for
//! every heading as long as P_l is off the axle (d + L ≠ 0).
//! Differentiating once more: ÿ = Φ η̇ + Φ̇ η. Choosing η̇ = u = Φ⁻¹(ν - Φ̇ η) (eq. 7.27) gives
//! ÿ = ν, two decoupled double integrators, closed with the linear law
//! ν = ÿ_ref + K_d (ẏ_ref - ẏ) + K_p (y_ref - y) (eq. 7.25-7.26), so the error e = y_ref - y
//! obeys ë + K_d ė + K_p e = 0 with the poles of the config.
//!
//! The heading θ is not an output: it is the zero dynamics, θ̇ = ω = (-sin θ ẏ_1 + cos θ ẏ_2) /
//! (d + L). Tracking a path forward, θ converges to the direction of the path (P_l pulls the
//! axle behind it like a trailer), so it stays bounded; see the tests in `track`.

use nalgebra::{Matrix2, Matrix2x3, Vector2};
use wheelchair_model::kinematics::s_matrix;

/// The output point P_l and its decoupling matrix for one chair.
#[derive(Clone, Copy, Debug)]
pub struct Linearization {
    /// d + L: distance from the axle centre to P_l, m.
    pub offset_m: f64,
    /// K_p, 1/s^2.
    pub kp: f64,
    /// K_d, 1/s.
    pub kd: f64,
}

/// One evaluation of the control law.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LawOutput {
    /// y = h(q), m (eq. 7.22).
    pub y: [f64; 2],
    /// ẏ = Φ η, m/s (eq. 7.23).
    pub dy: [f64; 2],
    /// u = η̇ = (v̇, ω̇), m/s^2 and rad/s^2 (eq. 7.27).
    pub u: [f64; 2],
}

impl Linearization {
    /// y = h(q) for the axle-centre pose (x, y, θ) (eq. 7.22).
    pub fn output(&self, x: f64, y: f64, theta: f64) -> [f64; 2] {
        let (s, c) = theta.sin_cos();
        [x + self.offset_m * c, y + self.offset_m * s]
    }

    /// J_h = ∂h/∂q (eq. 7.23).
    fn jacobian(&self, theta: f64) -> Matrix2x3<f64> {
        let (s, c) = theta.sin_cos();
        Matrix2x3::new(1.0, 0.0, -self.offset_m * s, 0.0, 1.0, self.offset_m * c)
    }

    /// Φ(q) = J_h(q) S(q), the decoupling matrix (eq. 7.24).
    pub fn phi(&self, theta: f64) -> Matrix2<f64> {
        self.jacobian(theta) * s_matrix(theta)
    }

    /// Φ̇ = (∂Φ/∂θ) θ̇ with θ̇ = ω. ∂Φ/∂θ is taken as a central difference of `phi` (exact to
    /// about 1e-10 for these trigonometric entries), so Φ̇ follows whatever S(q) the model gives.
    pub fn phi_dot(&self, theta: f64, omega: f64) -> Matrix2<f64> {
        const H: f64 = 1e-5;
        (self.phi(theta + H) - self.phi(theta - H)) * (omega / (2.0 * H))
    }

    /// The control law: u = Φ⁻¹(ν - Φ̇ η) with ν = ÿ_ref + K_d (ẏ_ref - ẏ) + K_p (y_ref - y)
    /// (eq. 7.25-7.27). `eta` = (v, ω) is the chair's current body velocity.
    pub fn law(
        &self,
        pose: [f64; 3],
        eta: [f64; 2],
        y_ref: [f64; 2],
        dy_ref: [f64; 2],
        ddy_ref: [f64; 2],
    ) -> LawOutput {
        let theta = pose[2];
        let phi = self.phi(theta);
        let eta_v = Vector2::new(eta[0], eta[1]);
        let y = self.output(pose[0], pose[1], theta);
        let dy = phi * eta_v;
        let nu = Vector2::new(
            ddy_ref[0] + self.kd * (dy_ref[0] - dy[0]) + self.kp * (y_ref[0] - y[0]),
            ddy_ref[1] + self.kd * (dy_ref[1] - dy[1]) + self.kp * (y_ref[1] - y[1]),
        );
        let rhs = nu - self.phi_dot(theta, eta[1]) * eta_v;
        // det Φ = d + L != 0 (checked when the controller is built), so the inverse exists.
        let u = phi.try_inverse().map_or(Vector2::zeros(), |inv| inv * rhs);
        LawOutput {
            y,
            dy: [dy[0], dy[1]],
            u: [u[0], u[1]],
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lin() -> Linearization {
        Linearization {
            offset_m: 0.27,
            kp: 7.5,
            kd: 5.5,
        }
    }

    #[test]
    fn phi_matches_the_closed_form_and_its_determinant_is_d_plus_l() {
        let l = lin();
        for k in 0..12 {
            let th = k as f64 * 0.55 - 3.0;
            let p = l.phi(th);
            let (s, c) = th.sin_cos();
            let want = Matrix2::new(c, -0.27 * s, s, 0.27 * c);
            assert!((p - want).norm() < 1e-15, "{p} vs {want}");
            assert!((p.determinant() - 0.27).abs() < 1e-12);
            let dp = l.phi_dot(th, 0.8);
            let want_dot = Matrix2::new(-s, -0.27 * c, c, -0.27 * s) * 0.8;
            assert!((dp - want_dot).norm() < 1e-9, "{dp} vs {want_dot}");
        }
    }

    #[test]
    fn the_law_makes_the_output_a_double_integrator() {
        // Apply u for a tiny step from an arbitrary state: ÿ must equal ν.
        let l = lin();
        let pose = [0.3, -0.2, 0.9];
        let eta = [0.4, 0.3];
        let (yr, dyr, ddyr) = ([1.0, 0.0], [0.2, 0.1], [0.05, -0.02]);
        let out = l.law(pose, eta, yr, dyr, ddyr);
        let nu = [
            ddyr[0] + l.kd * (dyr[0] - out.dy[0]) + l.kp * (yr[0] - out.y[0]),
            ddyr[1] + l.kd * (dyr[1] - out.dy[1]) + l.kp * (yr[1] - out.y[1]),
        ];
        // Numerically: ÿ ≈ (ẏ(t+h) - ẏ(t-h)) / 2h along q̇ = S η, η̇ = u.
        let h = 1e-5;
        let dy_at = |dt: f64| {
            let e = [eta[0] + out.u[0] * dt, eta[1] + out.u[1] * dt];
            // θ(t + dt) to first order; the velocity term is what matters.
            let th = pose[2] + eta[1] * dt;
            let d = l.phi(th) * Vector2::new(e[0], e[1]);
            [d[0], d[1]]
        };
        let (a, b) = (dy_at(h), dy_at(-h));
        for k in 0..2 {
            let ddy = (a[k] - b[k]) / (2.0 * h);
            assert!((ddy - nu[k]).abs() < 1e-6, "axis {k}: {ddy} vs {}", nu[k]);
        }
    }
}
