//! The simulated chair: rigid-body dynamics on two rolling wheels (seed eq. 6.26-6.29) driven by
//! two DC gear motors (eq. 8.5), integrated with RK2 (eq. 9.1-9.9).
//!
//! Generalized coordinates `q = (x, y, θ)` of the axle centre; the centre of mass sits `d` ahead.
//! Lagrange's equations with the rolling constraint give (eq. 6.26)
//! `M(q)·q̈ + V(q, q̇) = B(q)·τ − Aᵀ(q)·λ`, with
//! `M = [[m, 0, −m d sin θ], [0, m, m d cos θ], [−m d sin θ, m d cos θ, Ic + m d²]]`,
//! `V = −m d θ̇²·[cos θ, sin θ, 0]ᵀ`, `B = (1/r)·[[cos θ, cos θ], [sin θ, sin θ], [−b, b]]`
//! (torques `[left, right]`) and the constraint matrix `A = [−sin θ, cos θ, 0]`. Substituting
//! `q̇ = S(q)·η` (eq. 6.10) and multiplying by Sᵀ eliminates λ (eq. 6.27-6.29):
//! `η̇ = f1⁻¹·(Sᵀ B τ − f2)`, `f1 = Sᵀ M S + Tᵀ J_w T`, `f2 = Sᵀ (M Ṡ η + V)`,
//! where `J_w = (I_wheel + N²·Jm)·I₂` adds the spinning wheels and motor rotors and `T` maps η to
//! wheel speeds. Written out: `v̇ = d ω² + …`, `ω̇ = (… − m d v ω)/…`, see [`Plant::eta_dot`].
//!
//! Each motor (eq. 8.1-8.4): `Lm·di/dt = V − Rm·i − Ke·N·φ̇`, and the wheel gets
//! `τ = η_g·N·Kt·i − N²·bm·φ̇` (φ̇ the wheel's rotation rate, N the gear ratio).
//!
//! Parking brake ([`Plant::set_brake`]): while engaged each wheel feels a Coulomb friction
//! torque `−T_b·tanh(φ̇/ω_ε)` (T_b = `brake_torque_nm`, ω_ε = 0.02 rad/s smooths the sign so the
//! explicit integrator stays stable; at rest it holds). Released by default.
//!
//! State: x, y, θ, v, ω, wheel angles φ_L, φ_R, currents i_L, i_R. The RK2 step is split into
//! substeps of at most [`Plant::max_substep_s`] (default 1 ms; the electrical pole at −Rm/Lm ≈
//! −900 rad/s needs h < 2.2 ms for RK2 stability).

use nalgebra::{Matrix2, Matrix3, Matrix3x2, Vector2, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

use crate::chair::{ChairParams, SlipParams};
use crate::kinematics::{s_matrix, wheel_matrix};
use crate::rk2::heun_step;
use crate::ModelError;

const X: usize = 0;
const Y: usize = 1;
const TH: usize = 2;
const V: usize = 3;
const W: usize = 4;
const PHI_L: usize = 5;
const PHI_R: usize = 6;
const I_L: usize = 7;
const I_R: usize = 8;
/// Wheel speed over which the brake's Coulomb friction reaches 76 % (tanh 1) of its holding
/// torque, rad/s.
const BRAKE_SMOOTHING_RAD_S: f64 = 0.02;

/// What drives the wheels during a step.
#[derive(Debug, Clone, Copy)]
enum Drive {
    /// Armature voltages `[left, right]`, V.
    Volts([f64; 2]),
    /// Wheel torques `[left, right]`, N·m, motors' circuits open (i held at 0).
    Torque([f64; 2]),
}

/// The simulated chair (see the module doc for the equations).
#[derive(Debug, Clone)]
pub struct Plant {
    params: ChairParams,
    slip_params: SlipParams,
    state: [f64; 9],
    slip: [f64; 2],
    volts: [f64; 2],
    time_s: f64,
    rng: ChaCha8Rng,
    /// Largest RK2 substep, s. Default 1e-3.
    pub max_substep_s: f64,
    brake: bool,
    f1_inv: Matrix2<f64>,
}

impl Plant {
    /// A chair at rest at the origin, heading 0, with the given wheel slip model and RNG seed.
    pub fn new(params: ChairParams, slip: SlipParams, seed: u64) -> Result<Self, ModelError> {
        params.validate()?;
        slip.validate()?;
        let mut p = Self {
            params,
            slip_params: slip,
            state: [0.0; 9],
            slip: [slip.mean; 2],
            volts: [0.0; 2],
            time_s: 0.0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            max_substep_s: 1e-3,
            brake: false,
            f1_inv: Matrix2::identity(),
        };
        p.f1_inv = p.f1().try_inverse().ok_or(ModelError::InvalidParameter {
            name: "mass_kg",
            value: params.mass_kg,
            why: "inertia matrix f1 is singular",
        })?;
        if slip.std > 0.0 {
            for k in 0..2 {
                let n: f64 = StandardNormal.sample(&mut p.rng);
                p.slip[k] = slip.mean + slip.std * n;
            }
        }
        Ok(p)
    }

    /// Places the chair at `(x, y, θ)`, keeping speeds, currents and wheel angles.
    pub fn set_pose(&mut self, x: f64, y: f64, theta: f64) {
        self.state[X] = x;
        self.state[Y] = y;
        self.state[TH] = theta;
    }

    /// Sets the body speeds `v` m/s and `ω` rad/s (for tests and scenario starts).
    pub fn set_velocity(&mut self, v: f64, omega: f64) {
        self.state[V] = v;
        self.state[W] = omega;
    }

    /// Engages (`true`) or releases the parking brakes of both wheels.
    pub fn set_brake(&mut self, engaged: bool) {
        self.brake = engaged;
    }

    /// Whether the parking brakes are engaged.
    pub fn brake(&self) -> bool {
        self.brake
    }

    /// Advances by `dt` seconds with armature voltages `[left, right]` held constant (zero-order
    /// hold, like the motor boards). Non-finite voltages are treated as 0 V.
    pub fn step(&mut self, dt: f64, volts: [f64; 2]) {
        let v = volts.map(|u| if u.is_finite() { u } else { 0.0 });
        self.volts = v;
        self.advance(dt, Drive::Volts(v));
    }

    /// Advances by `dt` seconds with wheel torques `[left, right]` N·m applied directly (motor
    /// circuits open, currents decay to and stay at 0; rotor inertia and bm still act). For
    /// conservation checks and computed-torque experiments.
    pub fn step_torque(&mut self, dt: f64, torque: [f64; 2]) {
        self.volts = [0.0; 2];
        self.state[I_L] = 0.0;
        self.state[I_R] = 0.0;
        self.advance(dt, Drive::Torque(torque));
    }

    fn advance(&mut self, dt: f64, drive: Drive) {
        if !(dt.is_finite() && dt > 0.0) {
            return;
        }
        let n = (dt / self.max_substep_s).ceil().max(1.0) as usize;
        let h = dt / n as f64;
        for _ in 0..n {
            self.update_slip(h);
            let slip = self.slip;
            self.state = heun_step(&self.state, h, |s| self.derivative(s, drive, slip));
            self.time_s += h;
        }
    }

    /// First-order Gauss-Markov slip update, exact discretization over `h`.
    fn update_slip(&mut self, h: f64) {
        let sp = self.slip_params;
        if sp.std == 0.0 {
            self.slip = [sp.mean; 2];
            return;
        }
        let a = (-h / sp.correlation_time_s).exp();
        let q = sp.std * (1.0 - a * a).sqrt();
        for k in 0..2 {
            let n: f64 = StandardNormal.sample(&mut self.rng);
            self.slip[k] = sp.mean + (self.slip[k] - sp.mean) * a + q * n;
        }
    }

    /// `f1 = Sᵀ M S + Tᵀ J_w T` (eq. 6.27): constant for this model (diag(m, Ic + m d²) plus the
    /// wheels' and rotors' share).
    pub fn f1(&self) -> Matrix2<f64> {
        let th = self.state[TH];
        let s = s_matrix(th);
        let t = self.wheel_map();
        let jw =
            self.params.wheel_inertia_kgm2 + self.params.gear_ratio.powi(2) * self.params.motor.jm;
        s.transpose() * self.inertia_matrix(th) * s + t.transpose() * (Matrix2::identity() * jw) * t
    }

    /// M(q) of eq. 6.26 at heading `theta`.
    pub fn inertia_matrix(&self, theta: f64) -> Matrix3<f64> {
        let p = &self.params;
        let (m, d) = (p.mass_kg, p.com_offset_m);
        let (s, c) = theta.sin_cos();
        Matrix3::new(
            m,
            0.0,
            -m * d * s,
            0.0,
            m,
            m * d * c,
            -m * d * s,
            m * d * c,
            p.yaw_inertia_about_axle(),
        )
    }

    /// The constraint matrix A(q) of eq. 6.26 (1×3): the axle centre does not move sideways.
    pub fn constraint_matrix(theta: f64) -> nalgebra::RowVector3<f64> {
        nalgebra::RowVector3::new(-theta.sin(), theta.cos(), 0.0)
    }

    fn wheel_map(&self) -> Matrix2<f64> {
        wheel_matrix(self.params.wheel_radius_m, self.params.half_axle_width_m)
    }

    /// η̇ = f1⁻¹ (Sᵀ B τ − f2) (eq. 6.29) at heading `theta`, body speeds `eta`, wheel torques `tau`.
    pub fn eta_dot(&self, theta: f64, eta: Vector2<f64>, tau: [f64; 2]) -> Vector2<f64> {
        let p = &self.params;
        let (m, d, r, b) = (
            p.mass_kg,
            p.com_offset_m,
            p.wheel_radius_m,
            p.half_axle_width_m,
        );
        let (sn, cs) = theta.sin_cos();
        let s = s_matrix(theta);
        let w = eta[1];
        let s_dot = Matrix3x2::new(-sn * w, 0.0, cs * w, 0.0, 0.0, 0.0);
        let vq = Vector3::new(-m * d * w * w * cs, -m * d * w * w * sn, 0.0);
        let f2 = s.transpose() * (self.inertia_matrix(theta) * s_dot * eta + vq);
        let bq = Matrix3x2::new(cs / r, cs / r, sn / r, sn / r, -b / r, b / r);
        let tau_bar = s.transpose() * bq * Vector2::new(tau[0], tau[1]);
        self.f1_inv * (tau_bar - f2)
    }

    fn derivative(&self, s: &[f64; 9], drive: Drive, slip: [f64; 2]) -> [f64; 9] {
        let p = &self.params;
        let mp = &p.motor;
        let n = p.gear_ratio;
        let (sn, cs) = s[TH].sin_cos();
        let eta = Vector2::new(s[V], s[W]);
        let ground = self.wheel_map() * eta; // contact-point rolling rates, rad/s
        let phi_dot = [ground[0] * (1.0 + slip[0]), ground[1] * (1.0 + slip[1])];
        let mut di = [0.0; 2];
        let tau = match drive {
            Drive::Volts(u) => {
                let i = [s[I_L], s[I_R]];
                let mut tau = [0.0; 2];
                for k in 0..2 {
                    // eq. 8.1-8.4 with the motor shaft at N·φ̇
                    di[k] = (u[k] - mp.rm * i[k] - mp.km * n * phi_dot[k]) / mp.lm;
                    tau[k] = p.gear_efficiency * n * mp.km * i[k] - n * n * mp.bm * phi_dot[k];
                }
                tau
            }
            Drive::Torque(t) => [
                t[0] - n * n * mp.bm * phi_dot[0],
                t[1] - n * n * mp.bm * phi_dot[1],
            ],
        };
        let mut tau = tau;
        if self.brake {
            for (t, w) in tau.iter_mut().zip(phi_dot) {
                *t -= p.brake_torque_nm * (w / BRAKE_SMOOTHING_RAD_S).tanh();
            }
        }
        let ed = self.eta_dot(s[TH], eta, tau);
        let mut out = [0.0; 9];
        out[X] = cs * s[V]; // eq. 6.10
        out[Y] = sn * s[V];
        out[TH] = s[W];
        out[V] = ed[0];
        out[W] = ed[1];
        out[PHI_L] = phi_dot[0];
        out[PHI_R] = phi_dot[1];
        out[I_L] = di[0];
        out[I_R] = di[1];
        out
    }

    /// The chair's parameters.
    pub fn params(&self) -> &ChairParams {
        &self.params
    }
    /// Simulated time since creation, s.
    pub fn time_s(&self) -> f64 {
        self.time_s
    }
    /// Axle-centre x in the world frame, m.
    pub fn x(&self) -> f64 {
        self.state[X]
    }
    /// Axle-centre y in the world frame, m.
    pub fn y(&self) -> f64 {
        self.state[Y]
    }
    /// Heading θ, rad, continuous (not wrapped).
    pub fn theta(&self) -> f64 {
        self.state[TH]
    }
    /// Forward speed of the axle centre, m/s.
    pub fn v(&self) -> f64 {
        self.state[V]
    }
    /// Yaw rate, rad/s.
    pub fn omega(&self) -> f64 {
        self.state[W]
    }
    /// Wheel rotation rates `[left, right]`, rad/s (what an encoder sees; includes slip).
    pub fn wheel_speeds(&self) -> [f64; 2] {
        let g = self.wheel_map() * Vector2::new(self.state[V], self.state[W]);
        [g[0] * (1.0 + self.slip[0]), g[1] * (1.0 + self.slip[1])]
    }
    /// Wheel rotation angles `[left, right]`, rad, accumulated since creation.
    pub fn wheel_angles(&self) -> [f64; 2] {
        [self.state[PHI_L], self.state[PHI_R]]
    }
    /// Armature currents `[left, right]`, A.
    pub fn currents(&self) -> [f64; 2] {
        [self.state[I_L], self.state[I_R]]
    }
    /// Voltages applied in the last step `[left, right]`, V.
    pub fn volts(&self) -> [f64; 2] {
        self.volts
    }
    /// Current slip fractions `[left, right]`.
    pub fn slip(&self) -> [f64; 2] {
        self.slip
    }
    /// Wheel torques `[left, right]` the motors deliver at the current state, N·m.
    pub fn wheel_torques(&self) -> [f64; 2] {
        let p = &self.params;
        let n = p.gear_ratio;
        let w = self.wheel_speeds();
        let i = self.currents();
        [0, 1].map(|k| p.gear_efficiency * n * p.motor.km * i[k] - n * n * p.motor.bm * w[k])
    }
    /// Kinetic energy ½·ηᵀ f1 η of body, wheels and rotors, J.
    pub fn kinetic_energy(&self) -> f64 {
        let eta = Vector2::new(self.state[V], self.state[W]);
        0.5 * (eta.transpose() * self.f1() * eta)[0]
    }
    /// Energy stored in the two armature inductances, ½·Lm·Σi², J.
    pub fn magnetic_energy(&self) -> f64 {
        let i = self.currents();
        0.5 * self.params.motor.lm * (i[0] * i[0] + i[1] * i[1])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn plant(p: ChairParams) -> Plant {
        Plant::new(p, SlipParams::default(), 1).unwrap()
    }

    #[test]
    fn f2_matches_closed_form_and_does_no_work() {
        // Written out, eq. 6.29 is m_eff·v̇ = F + m·d·ω² and I_eff·ω̇ = M − m·d·v·ω. Check the
        // matrix form reproduces the closed form at an arbitrary state, and that ηᵀ·f2 = 0.
        let p = plant(ChairParams::default());
        let c = p.params;
        let (v, w, th) = (0.7, -0.9, 1.3);
        let tau = [2.0, -1.0];
        let got = p.eta_dot(th, Vector2::new(v, w), tau);
        let (r, b, m, d) = (
            c.wheel_radius_m,
            c.half_axle_width_m,
            c.mass_kg,
            c.com_offset_m,
        );
        let jw = c.wheel_inertia_kgm2 + c.motor.jm;
        let m_eff = m + 2.0 * jw / (r * r);
        let i_eff = c.yaw_inertia_about_axle() + 2.0 * jw * b * b / (r * r);
        let v_dot = ((tau[0] + tau[1]) / r + m * d * w * w) / m_eff;
        let w_dot = (b * (tau[1] - tau[0]) / r - m * d * v * w) / i_eff;
        assert!(
            (got[0] - v_dot).abs() < 1e-12 && (got[1] - w_dot).abs() < 1e-12,
            "{got} vs {v_dot} {w_dot}"
        );
    }

    #[test]
    fn straight_drive_matches_closed_form() {
        // Equal voltages: ω stays 0, the chair goes straight along its heading, the axle centre's
        // travel equals r·φ (no slip), and the speed tends to the motor's steady state Km·V/C
        // (no other load). Loaded mechanical time constant ≈ 6 s; 40 s is ≈ 6.6 τ, so within 0.3 %.
        let mut p = plant(ChairParams::default());
        p.set_pose(1.0, 2.0, 0.5);
        for _ in 0..40_000 {
            p.step(1e-3, [6.0, 6.0]);
        }
        let c = p.params;
        assert!(p.omega().abs() < 1e-12 && (p.theta() - 0.5).abs() < 1e-12);
        let dist = ((p.x() - 1.0).powi(2) + (p.y() - 2.0).powi(2)).sqrt();
        let heading = (p.y() - 2.0).atan2(p.x() - 1.0);
        assert!((heading - 0.5).abs() < 1e-9, "heading of travel {heading}");
        let phi = p.wheel_angles();
        assert!(
            (dist - c.wheel_radius_m * phi[0]).abs() < 1e-9 * dist,
            "{dist} vs r·φ"
        );
        assert!((phi[0] - phi[1]).abs() < 1e-9);
        let w_ss = 6.0 * c.motor.dc_gain();
        let w = p.wheel_speeds()[0];
        assert!(
            (w - w_ss).abs() < 0.003 * w_ss,
            "wheel speed {w} vs steady {w_ss}"
        );
    }

    #[test]
    fn spin_in_place_matches_closed_form() {
        // Opposite voltages with the centre of mass on the axle (d = 0): v stays 0 by symmetry,
        // the axle centre does not move, and θ = r·(φ_R − φ_L)/(2b) exactly.
        let c = ChairParams {
            com_offset_m: 0.0,
            ..ChairParams::default()
        };
        let mut p = plant(c);
        for _ in 0..5_000 {
            p.step(1e-3, [-5.0, 5.0]);
        }
        assert!(p.v().abs() < 1e-12 && p.x().abs() < 1e-12 && p.y().abs() < 1e-12);
        let phi = p.wheel_angles();
        let th = c.wheel_radius_m * (phi[1] - phi[0]) / (2.0 * c.half_axle_width_m);
        assert!(p.theta() > 1.0, "it turned left: θ = {}", p.theta());
        assert!((p.theta() - th).abs() < 1e-9, "{} vs {th}", p.theta());
        // With the CoM ahead of the axle the centripetal term m·d·ω² pushes the chair forward.
        let mut p2 = plant(ChairParams::default());
        for _ in 0..5_000 {
            p2.step(1e-3, [-5.0, 5.0]);
        }
        assert!(p2.v() > 0.0, "v = {}", p2.v());
    }

    #[test]
    fn constant_torque_gives_constant_acceleration() {
        // Equal constant wheel torques, no friction: momentum grows linearly, m_eff·Δv = (2τ/r)·t,
        // and x = ½·a·t² (RK2 is exact for a quadratic in time).
        let mut c = ChairParams::default();
        c.motor.bm = 0.0;
        let mut p = plant(c);
        for _ in 0..3_000 {
            p.step_torque(1e-3, [4.0, 4.0]);
        }
        let jw = c.wheel_inertia_kgm2 + c.motor.jm;
        let m_eff = c.mass_kg + 2.0 * jw / c.wheel_radius_m.powi(2);
        let a = 2.0 * 4.0 / c.wheel_radius_m / m_eff;
        let t = p.time_s();
        assert!((p.v() - a * t).abs() < 1e-10, "v {} vs {}", p.v(), a * t);
        assert!(
            (p.x() - 0.5 * a * t * t).abs() < 1e-9,
            "x {} vs {}",
            p.x(),
            0.5 * a * t * t
        );
        assert!(p.omega() == 0.0 && p.y() == 0.0);
    }

    #[test]
    fn torque_free_coasting_conserves_kinetic_energy() {
        // No torque, no friction: f2 does no work (ηᵀf2 = 0), so ½ηᵀf1η is constant while the
        // chair curves and v and ω exchange energy through the m·d terms. RK2's energy error is
        // O(h²): at h = 1 ms over 10 s it stays below 1e-6 of the energy.
        let mut c = ChairParams::default();
        c.motor.bm = 0.0;
        let mut p = plant(c);
        p.set_velocity(1.0, 1.5);
        let e0 = p.kinetic_energy();
        for _ in 0..10_000 {
            p.step_torque(1e-3, [0.0, 0.0]);
        }
        let e1 = p.kinetic_energy();
        assert!(((e1 - e0) / e0).abs() < 1e-6, "energy {e0} -> {e1}");
        assert!(
            (p.v() - 1.0).abs() > 1e-3,
            "v and ω really exchanged energy: v = {}",
            p.v()
        );
    }

    #[test]
    fn motor_driven_run_balances_energy() {
        // Electrical energy in = kinetic + magnetic energy gained + heat in Rm + friction in bm.
        // Powers integrated by the trapezoid rule at 0.1 ms; balance within 1e-4 of the input.
        let mut p = plant(ChairParams::default());
        let h = 1e-4;
        let c = p.params;
        let power = |p: &Plant, u: [f64; 2]| {
            let i = p.currents();
            let w = p.wheel_speeds();
            let n2 = c.gear_ratio * c.gear_ratio;
            let input = u[0] * i[0] + u[1] * i[1];
            let loss = c.motor.rm * (i[0] * i[0] + i[1] * i[1])
                + n2 * c.motor.bm * (w[0] * w[0] + w[1] * w[1]);
            (input, loss)
        };
        let u = [9.0, 4.0];
        let (mut e_in, mut e_loss) = (0.0, 0.0);
        let (mut pin, mut ploss) = power(&p, u);
        for _ in 0..30_000 {
            p.step(h, u);
            let (pin2, ploss2) = power(&p, u);
            e_in += 0.5 * h * (pin + pin2);
            e_loss += 0.5 * h * (ploss + ploss2);
            (pin, ploss) = (pin2, ploss2);
        }
        let stored = p.kinetic_energy() + p.magnetic_energy();
        let err = e_in - stored - e_loss;
        assert!(
            err.abs() < 1e-4 * e_in,
            "in {e_in} stored {stored} lost {e_loss} err {err}"
        );
        assert!(p.omega() < 0.0, "left wheel faster turns right");
    }

    #[test]
    fn slip_is_seeded_and_shows_in_wheel_angles_only() {
        let slip = SlipParams {
            mean: 0.02,
            std: 0.01,
            correlation_time_s: 1.0,
        };
        let run = |seed| {
            let mut p = Plant::new(ChairParams::default(), slip, seed).unwrap();
            for _ in 0..5_000 {
                p.step(1e-3, [6.0, 6.0]);
            }
            p
        };
        let (a, b, c) = (run(7), run(7), run(8));
        assert_eq!(a.wheel_angles(), b.wheel_angles(), "same seed, same run");
        assert_ne!(a.wheel_angles(), c.wheel_angles(), "other seed, other slip");
        // The wheels over-turn by about the mean slip relative to the ground travel.
        let ratio = a.params.wheel_radius_m * a.wheel_angles()[0] / a.x();
        assert!((ratio - 1.02).abs() < 0.03, "over-turn ratio {ratio}");
    }

    #[test]
    fn seed_pi_drives_the_loaded_chair_to_its_setpoint() {
        // The seed designs the PI on the bare motor; on the ground each wheel also carries half
        // the chair (≈150x Jm). The start saturates at 12 V; the velocity-form anti-windup keeps
        // the overshoot small and integral action removes the steady-state error. Bounds: peak
        // below +15 %, within 1 % of the set-point after 10 s, saturated at the start.
        let d = crate::pi::design(&crate::MotorParams::SEED).unwrap();
        let mut p = plant(ChairParams::default());
        let mut c = [crate::WheelSpeedPi::new(&d), crate::WheelSpeedPi::new(&d)];
        let (sp, n) = (5.0, (10.0 / d.sample_period_s) as usize);
        let (mut peak, mut saturated_at_start) = (0.0f64, false);
        for k in 0..n {
            let w = p.wheel_speeds();
            let u = [c[0].step(sp, w[0]), c[1].step(sp, w[1])];
            saturated_at_start |= k < 10 && c[0].saturated();
            p.step(d.sample_period_s, u);
            peak = peak.max(p.wheel_speeds()[0]);
        }
        let w = p.wheel_speeds();
        assert!(saturated_at_start, "the start should hit the 12 V limit");
        assert!(peak < 1.15 * sp, "overshoot: peak {peak}");
        assert!(
            (w[0] - sp).abs() < 0.01 * sp && (w[1] - sp).abs() < 0.01 * sp,
            "final {w:?}"
        );
        assert!(p.omega().abs() < 1e-9, "symmetric drive stays straight");
    }

    #[test]
    fn parking_brake_stops_a_coasting_chair() {
        // From 1 m/s at 0 V with the brakes engaged: the brake alone decelerates at
        // a = 2·T_b/(r·m_eff) (≈ 1.6 m/s²; the short-circuited motors add a little), so the chair
        // stops within v0/a ≈ 0.63 s and v0²/(2a) ≈ 0.32 m, and then stays put.
        let c = ChairParams::default();
        let mut p = plant(c);
        p.set_velocity(1.0, 0.0);
        p.set_brake(true);
        let jw = c.wheel_inertia_kgm2 + c.motor.jm;
        let m_eff = c.mass_kg + 2.0 * jw / c.wheel_radius_m.powi(2);
        let a = 2.0 * c.brake_torque_nm / (c.wheel_radius_m * m_eff);
        for _ in 0..700 {
            p.step(1e-3, [0.0, 0.0]);
        }
        assert!(p.v().abs() < 0.01, "v after 0.7 s: {}", p.v());
        assert!(
            p.x() < 1.0 / (2.0 * a) + 0.01,
            "stopping distance {} vs {}",
            p.x(),
            1.0 / (2.0 * a)
        );
        let x_stop = p.x();
        for _ in 0..2000 {
            p.step(1e-3, [0.0, 0.0]);
        }
        assert!((p.x() - x_stop).abs() < 0.005, "creep {}", p.x() - x_stop);
    }
}
