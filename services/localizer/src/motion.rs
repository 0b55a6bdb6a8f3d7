//! The odometry motion model: `sample_motion_model_odometry` (Thrun, Burgard and Fox,
//! Probabilistic Robotics, table 5.6), which the seed's algorithm 4.1 uses to propagate each
//! drawn particle.
//!
//! The odometry increment between two readings is decomposed into a rotation `rot1` towards the
//! direction of travel, a translation `trans` and a final rotation `rot2`; each is perturbed by
//! zero-mean Gaussian noise whose variance grows with the motion:
//!
//! * `var(rot1) = alpha1 rot1^2 + alpha2 trans^2`
//! * `var(trans) = alpha3 trans^2 + alpha4 (rot1^2 + rot2^2)`
//! * `var(rot2) = alpha1 rot2^2 + alpha2 trans^2`

use crate::pose::{wrap_angle, Pose};
use rand::Rng;
use rand_distr::StandardNormal;

/// An odometry increment decomposed as in table 5.6.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OdometryIncrement {
    /// Rotation towards the direction of travel, rad.
    pub rot1: f64,
    /// Translation, m (negative when driving backwards).
    pub trans: f64,
    /// Final rotation, rad.
    pub rot2: f64,
}

/// Translations shorter than this count as turning on the spot (the direction of travel of a
/// 1 mm move is meaningless, and its rot1 would inject a spurious rotation).
const MIN_TRANS_M: f64 = 1e-3;

impl OdometryIncrement {
    /// Decomposes the motion from odometry pose `from` to `to`. A backwards move is represented
    /// with a negative translation, so `rot1` stays small (driving backwards is not a half turn).
    pub fn between(from: &Pose, to: &Pose) -> Self {
        let (dx, dy) = (to.x - from.x, to.y - from.y);
        let dist = dx.hypot(dy);
        let dtheta = wrap_angle(to.theta - from.theta);
        if dist < MIN_TRANS_M {
            return Self {
                rot1: 0.0,
                trans: dist,
                rot2: dtheta,
            };
        }
        let mut rot1 = wrap_angle(dy.atan2(dx) - from.theta);
        let mut trans = dist;
        if rot1.abs() > std::f64::consts::FRAC_PI_2 {
            rot1 = wrap_angle(rot1 + std::f64::consts::PI);
            trans = -dist;
        }
        Self {
            rot1,
            trans,
            rot2: wrap_angle(dtheta - rot1),
        }
    }

    /// Whether the increment is exactly zero (no motion at all).
    pub fn is_zero(&self) -> bool {
        self.rot1 == 0.0 && self.trans == 0.0 && self.rot2 == 0.0
    }
}

/// The four noise parameters of table 5.6.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MotionNoise {
    /// Rotation noise from rotation, rad²/rad².
    pub alpha1: f64,
    /// Rotation noise from translation, rad²/m².
    pub alpha2: f64,
    /// Translation noise from translation, m²/m².
    pub alpha3: f64,
    /// Translation noise from rotation, m²/rad².
    pub alpha4: f64,
}

impl MotionNoise {
    /// From `[alpha1, alpha2, alpha3, alpha4]`.
    pub fn from_array(a: [f64; 4]) -> Self {
        Self {
            alpha1: a[0],
            alpha2: a[1],
            alpha3: a[2],
            alpha4: a[3],
        }
    }

    /// Standard deviations of (rot1, trans, rot2) for increment `u` (table 5.6, lines 5-7).
    pub fn std_devs(&self, u: &OdometryIncrement) -> (f64, f64, f64) {
        let (r1, t, r2) = (u.rot1 * u.rot1, u.trans * u.trans, u.rot2 * u.rot2);
        (
            (self.alpha1 * r1 + self.alpha2 * t).sqrt(),
            (self.alpha3 * t + self.alpha4 * (r1 + r2)).sqrt(),
            (self.alpha1 * r2 + self.alpha2 * t).sqrt(),
        )
    }
}

/// Draws a successor of `pose` under increment `u` (table 5.6). `sd` are the standard deviations
/// from [`MotionNoise::std_devs`], computed once per update rather than once per particle.
pub fn sample_motion_model_odometry<R: Rng + ?Sized>(
    pose: &Pose,
    u: &OdometryIncrement,
    sd: (f64, f64, f64),
    rng: &mut R,
) -> Pose {
    let n = |rng: &mut R| -> f64 { rng.sample(StandardNormal) };
    let rot1 = u.rot1 - sd.0 * n(rng);
    let trans = u.trans - sd.1 * n(rng);
    let rot2 = u.rot2 - sd.2 * n(rng);
    let heading = pose.theta + rot1;
    let (s, c) = heading.sin_cos();
    Pose::new(
        pose.x + trans * c,
        pose.y + trans * s,
        wrap_angle(heading + rot2),
    )
}

/// Applies a noisy version of `u` to `pose` the way [`sample_motion_model_odometry`] does, with
/// the noise of `noise`; used to simulate wheel odometry (and its drift) from true motion.
pub fn perturb<R: Rng + ?Sized>(
    pose: &Pose,
    u: &OdometryIncrement,
    noise: &MotionNoise,
    rng: &mut R,
) -> Pose {
    sample_motion_model_odometry(pose, u, noise.std_devs(u), rng)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn noiseless_model_reproduces_the_increment() {
        let a = Pose::new(1.0, 2.0, 0.3);
        for b in [
            Pose::new(1.5, 2.4, 1.2),
            Pose::new(0.2, 1.9, 0.25), // backwards
            Pose::new(1.0, 2.0, -2.0), // on the spot
            Pose::new(-1.0, 5.0, 3.1),
        ] {
            let u = OdometryIncrement::between(&a, &b);
            assert!(u.rot1.abs() <= std::f64::consts::FRAC_PI_2 + 1e-12);
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let c = sample_motion_model_odometry(&a, &u, (0.0, 0.0, 0.0), &mut rng);
            assert!(c.distance(b) < 1e-9, "{b:?} -> {c:?}");
            assert!(wrap_angle(c.theta - b.theta).abs() < 1e-9);
        }
    }

    #[test]
    fn spread_matches_the_noise_parameters() {
        // A 1 m straight move with alpha3 = 0.01 has a translation std of 0.1 m.
        let noise = MotionNoise::from_array([0.0, 0.0, 0.01, 0.0]);
        let u = OdometryIncrement::between(&Pose::default(), &Pose::new(1.0, 0.0, 0.0));
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(7);
        let n = 20000;
        let xs: Vec<f64> = (0..n)
            .map(|_| perturb(&Pose::default(), &u, &noise, &mut rng).x)
            .collect();
        let mean = xs.iter().sum::<f64>() / n as f64;
        let sd = (xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64).sqrt();
        // Sampling error of the std over 20000 draws is about 0.5 %, so 3 % is generous.
        assert!((mean - 1.0).abs() < 0.005, "{mean}");
        assert!((sd - 0.1).abs() < 0.003, "{sd}");
    }
}
