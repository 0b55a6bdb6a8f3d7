//! The particle filter: KLD-sampling MCL (the seed's algorithm 4.1, Fox 2003) with the random
//! injection of augmented MCL (Thrun, Burgard and Fox, table 8.3) and a clustered estimate.
//!
//! One [`ParticleFilter::update`] runs the loop of algorithm 4.1: draw a particle from the
//! previous set by weight, propagate it with `sample_motion_model_odometry`, weight it with the
//! measurement model, and count the occupied `(x, y, theta)` histogram bins `k`; stop when
//! `M >= M_x(k, epsilon, delta)` and `M >= M_min` (or at `M_max`). With probability
//! `max(0, 1 - w_fast / w_slow)` a draw is replaced by a pose uniform over free space
//! (augmented MCL), where `w_fast`, `w_slow` are short- and long-term averages of the per-beam fit.

use crate::kld::{inverse_normal_cdf, kld_sample_bound, pack_bin, BinSet};
use crate::measurement::{MapField, PreparedScan};
use crate::motion::{sample_motion_model_odometry, MotionNoise, OdometryIncrement};
use crate::pose::{wrap_angle, Pose};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hasher};

/// A multiplicative hasher for integer bin coordinates: the clustering does up to 27 map
/// lookups per occupied bin, where SipHash's cost dominated the estimate of a global set.
#[derive(Default, Clone, Copy)]
struct BinHasher(u64);

impl Hasher for BinHasher {
    fn finish(&self) -> u64 {
        self.0
    }
    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.write_u64(b as u64);
        }
    }
    fn write_u64(&mut self, v: u64) {
        self.0 = (self.0.rotate_left(5) ^ v).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    fn write_i64(&mut self, v: i64) {
        self.write_u64(v as u64);
    }
    fn write_usize(&mut self, v: usize) {
        self.write_u64(v as u64);
    }
}

type BinMap<K, V> = HashMap<K, V, BuildHasherDefault<BinHasher>>;

/// Parameters of the sampling loop.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FilterParams {
    /// `M_min`: fewest particles per update.
    pub min_particles: usize,
    /// `M_max`: most particles per update (and the size of a global initialization).
    pub max_particles: usize,
    /// KLD error bound epsilon.
    pub kld_epsilon: f64,
    /// KLD confidence delta (the bound holds with probability `1 - delta`).
    pub kld_delta: f64,
    /// Histogram bin edge in x and y, m.
    pub bin_xy_m: f64,
    /// Histogram bin edge in heading, rad (rounded so that a whole number of bins fill a turn).
    pub bin_theta_rad: f64,
    /// Odometry noise `alpha1..alpha4` of the motion model.
    pub noise: MotionNoise,
    /// Smoothing of the long-term fit average `w_slow` (per update).
    pub alpha_slow: f64,
    /// Smoothing of the short-term fit average `w_fast` (per update).
    pub alpha_fast: f64,
    /// Upper limit of the injected fraction per update.
    pub max_injection: f64,
}

impl Default for FilterParams {
    fn default() -> Self {
        Self {
            min_particles: 100,
            max_particles: 30000,
            kld_epsilon: 0.05,
            kld_delta: 0.01,
            bin_xy_m: 0.5,
            bin_theta_rad: 10f64.to_radians(),
            noise: MotionNoise::from_array([0.05, 0.05, 0.05, 0.05]),
            alpha_slow: 0.001,
            alpha_fast: 0.2,
            max_injection: 0.5,
        }
    }
}

/// What one update did.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct UpdateStats {
    /// Particles drawn (`M`).
    pub particles: usize,
    /// Occupied histogram bins (`k`).
    pub bins: usize,
    /// Draws replaced by random poses.
    pub injected: usize,
    /// Mean per-beam fit of the new set, `mean_i exp(mean_beams ln q)` (0..1).
    pub fit: f64,
    /// Short- and long-term fit averages after this update.
    pub w_fast: f64,
    pub w_slow: f64,
}

/// The filter's estimate: weighted mean and covariance of the dominant cluster.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Estimate {
    pub pose: Pose,
    /// Row-major covariance of (x, y, theta) of the dominant cluster.
    pub covariance: [f64; 9],
    /// Share of the total weight in the dominant cluster (0..1).
    pub cluster_weight: f64,
    /// Number of clusters found.
    pub clusters: usize,
}

impl Estimate {
    /// Position standard deviation `sqrt(var x + var y)`, m.
    pub fn position_std(&self) -> f64 {
        (self.covariance[0] + self.covariance[4]).max(0.0).sqrt()
    }
    /// Heading standard deviation, rad.
    pub fn heading_std(&self) -> f64 {
        self.covariance[8].max(0.0).sqrt()
    }
}

/// A weighted particle set and the machinery to update it.
#[derive(Clone)]
pub struct ParticleFilter {
    params: FilterParams,
    z: f64,
    n_theta: i64,
    particles: Vec<Pose>,
    weights: Vec<f64>,
    next: Vec<Pose>,
    next_log: Vec<f64>,
    /// Whether each particle of `next` is a random injection.
    next_random: Vec<bool>,
    cdf: Vec<f64>,
    bins: BinSet,
    rng: ChaCha8Rng,
    w_slow: f64,
    w_fast: f64,
    /// Updates that entered the averages since they were last reset.
    fit_updates: u64,
}

/// The fit averages of augmented MCL and how many updates they hold (see
/// [`ParticleFilter::fit_averages`]).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct FitAverages {
    /// Short-term average fit.
    pub w_fast: f64,
    /// Long-term average fit.
    pub w_slow: f64,
    /// Updates averaged since the last reset.
    pub updates: u64,
}

impl ParticleFilter {
    /// An empty filter; call one of the `init_*` methods before updating.
    pub fn new(params: FilterParams, seed: u64) -> Self {
        let n_theta = (std::f64::consts::TAU / params.bin_theta_rad)
            .round()
            .max(1.0) as i64;
        Self {
            params,
            z: inverse_normal_cdf(1.0 - params.kld_delta),
            n_theta,
            particles: Vec::new(),
            weights: Vec::new(),
            next: Vec::new(),
            next_log: Vec::new(),
            next_random: Vec::new(),
            cdf: Vec::new(),
            bins: BinSet::with_capacity(params.max_particles.max(16)),
            rng: ChaCha8Rng::seed_from_u64(seed),
            w_slow: 0.0,
            w_fast: 0.0,
            fit_updates: 0,
        }
    }

    /// The parameters.
    pub fn params(&self) -> &FilterParams {
        &self.params
    }

    /// `z_{1-delta}` used by the bound.
    pub fn z_quantile(&self) -> f64 {
        self.z
    }

    /// The current particles.
    pub fn particles(&self) -> &[Pose] {
        &self.particles
    }

    /// Their normalized weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// Number of particles.
    pub fn len(&self) -> usize {
        self.particles.len()
    }

    /// Whether the filter holds no particle (not initialized).
    pub fn is_empty(&self) -> bool {
        self.particles.is_empty()
    }

    /// Particles around a known pose: Gaussian with std `std_xy` in x and y and `std_theta` in
    /// heading (pose tracking, a restored pose).
    pub fn init_gaussian(&mut self, pose: Pose, std_xy: f64, std_theta: f64, count: usize) {
        let n = count.clamp(1, self.params.max_particles.max(1));
        self.particles.clear();
        for _ in 0..n {
            let dx: f64 = self.rng.sample(StandardNormal);
            let dy: f64 = self.rng.sample(StandardNormal);
            let dt: f64 = self.rng.sample(StandardNormal);
            self.particles.push(Pose::new(
                pose.x + std_xy * dx,
                pose.y + std_xy * dy,
                wrap_angle(pose.theta + std_theta * dt),
            ));
        }
        self.weights = vec![1.0 / n as f64; n];
        self.reset_averages();
    }

    /// `M_max` particles uniform over the free space of `field` (global localization).
    pub fn init_uniform(&mut self, field: &MapField) {
        let n = self.params.max_particles.max(1);
        self.particles.clear();
        for _ in 0..n {
            let p = field.random_free_pose(&mut self.rng);
            self.particles.push(p);
        }
        self.weights = vec![1.0 / n as f64; n];
        self.reset_averages();
    }

    /// Forgets the fit averages (a new initialization or a change of likelihood is not a
    /// kidnapping); the next update starts them at its fit.
    pub fn reset_averages(&mut self) {
        self.w_slow = 0.0;
        self.w_fast = 0.0;
        self.fit_updates = 0;
    }

    /// Sets the fit averages back to values taken before an update whose fit is no evidence
    /// (the localizer's updates without odometry).
    pub fn restore_averages(&mut self, averages: FitAverages) {
        self.w_fast = averages.w_fast;
        self.w_slow = averages.w_slow;
        self.fit_updates = averages.updates;
    }

    /// The fit averages `w_fast`, `w_slow` and how many updates they hold.
    pub fn fit_averages(&self) -> FitAverages {
        FitAverages {
            w_fast: self.w_fast,
            w_slow: self.w_slow,
            updates: self.fit_updates,
        }
    }

    fn bin_key(&self, p: &Pose) -> u64 {
        let ix = (p.x / self.params.bin_xy_m).floor() as i64;
        let iy = (p.y / self.params.bin_xy_m).floor() as i64;
        let t = p.theta.rem_euclid(std::f64::consts::TAU);
        let it = ((t / std::f64::consts::TAU * self.n_theta as f64) as i64).min(self.n_theta - 1);
        pack_bin(ix, iy, it)
    }

    /// One step of algorithm 4.1 for odometry increment `u` and the prepared scan `scan`;
    /// `gamma` is the exponent on the summed log likelihood (1 for independent beams).
    /// At least `min_injection` of the draws are random poses (the localizer asks for some while
    /// lost).
    pub fn update(
        &mut self,
        u: &OdometryIncrement,
        scan: &PreparedScan,
        field: &MapField,
        gamma: f64,
        min_injection: f64,
    ) -> UpdateStats {
        let sd = self.params.noise.std_devs(u);
        let max = self.params.max_injection;
        self.update_with(u, sd, scan, field, gamma, min_injection, max, true)
    }

    /// [`ParticleFilter::update`] with the motion noise given as standard deviations of
    /// (rot1, trans, rot2) instead of from the odometry increment (the localizer widens them
    /// while the odometry is implausible), the injected fraction capped at `max_injection`, and
    /// `kld_counts_injected` telling whether the bins of random particles count towards `k`.
    /// While tracking they should not: a few hundred random particles occupy a few hundred
    /// bins and would drive `M` to `M_max` for a set that is in fact compact; the stop test then
    /// counts the drawn particles only. While lost or localizing globally they should (the
    /// set must grow to search).
    #[allow(clippy::too_many_arguments)]
    pub fn update_with(
        &mut self,
        u: &OdometryIncrement,
        sd: (f64, f64, f64),
        scan: &PreparedScan,
        field: &MapField,
        gamma: f64,
        min_injection: f64,
        max_injection: f64,
        kld_counts_injected: bool,
    ) -> UpdateStats {
        if self.particles.is_empty() {
            return UpdateStats::default();
        }
        let p = self.params;
        // Cumulative weights of the previous set for drawing by weight.
        self.cdf.clear();
        let mut acc = 0.0;
        for w in &self.weights {
            acc += w;
            self.cdf.push(acc);
        }
        let total = acc;
        // Table 8.3 line 12: inject with probability max(0, 1 - w_fast / w_slow).
        let ratio = if self.w_slow > 0.0 {
            1.0 - self.w_fast / self.w_slow
        } else {
            0.0
        };
        let inject = ratio
            .max(min_injection)
            .clamp(0.0, max_injection.min(p.max_injection));
        self.bins.clear();
        self.next.clear();
        self.next_log.clear();
        self.next_random.clear();
        let mut mx = p.min_particles.max(1);
        let mut injected = 0usize;
        loop {
            let random = inject > 0.0 && self.rng.random::<f64>() < inject;
            let pose = if random {
                injected += 1;
                field.random_free_pose(&mut self.rng)
            } else {
                let r = self.rng.random::<f64>() * total;
                let j = self
                    .cdf
                    .partition_point(|&c| c < r)
                    .min(self.particles.len() - 1);
                sample_motion_model_odometry(&self.particles[j], u, sd, &mut self.rng)
            };
            let lw = scan.log_score(field, &pose);
            let key = self.bin_key(&pose);
            self.next.push(pose);
            self.next_log.push(lw);
            self.next_random.push(random);
            let counted = !random || kld_counts_injected;
            if counted && self.bins.insert(key) && self.bins.len() > 1 {
                // M_x(k) (algorithm 4.1), clamped to [M_min, M_max]; k = 1 keeps M_min.
                mx = kld_sample_bound(
                    self.bins.len(),
                    p.kld_epsilon,
                    self.z,
                    p.min_particles.max(1),
                    p.max_particles,
                );
            }
            let m = self.next.len();
            let drawn = if kld_counts_injected { m } else { m - injected };
            if m >= p.max_particles.max(1) || drawn >= mx {
                break;
            }
        }
        // Weights: w_i ∝ exp(gamma * sum ln q), normalized via the largest log score.
        let nb = scan.len().max(1) as f64;
        let max_log = self
            .next_log
            .iter()
            .cloned()
            .fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        let mut fit = 0.0;
        self.weights.clear();
        for (&lw, &random) in self.next_log.iter().zip(&self.next_random) {
            let w = (gamma * (lw - max_log)).exp();
            sum += w;
            // The fit of the drawn particles only: random ones fit badly by construction, and
            // counting them would lower w_fast, which injects more (a runaway to M_max).
            if !random {
                fit += (lw / nb).exp();
            }
            self.weights.push(w);
        }
        for w in &mut self.weights {
            *w /= sum;
        }
        std::mem::swap(&mut self.particles, &mut self.next);
        let m = self.particles.len();
        fit /= (m - injected).max(1) as f64;
        // Augmented MCL, table 8.3 lines 9-10, as running means over the first 1/alpha
        // updates since a reset: with alpha_slow = 0.001 a plain average started at the first
        // fit would stay that one fit for a whole mission, and the fit varies from place to
        // place (0.6 to 0.97 in the simulated flat), so the lost test would depend on where
        // the localizer happened to start.
        if !scan.is_empty() {
            self.fit_updates += 1;
            let n = self.fit_updates as f64;
            self.w_slow += p.alpha_slow.max(1.0 / n) * (fit - self.w_slow);
            self.w_fast += p.alpha_fast.max(1.0 / n) * (fit - self.w_fast);
        }
        UpdateStats {
            particles: m,
            bins: self.bins.len(),
            injected,
            fit,
            w_fast: self.w_fast,
            w_slow: self.w_slow,
        }
    }

    /// Applies an odometry increment to every particle without weighting (used between
    /// measurement updates only by tests; the service propagates the estimate instead).
    pub fn predict(&mut self, u: &OdometryIncrement) {
        let sd = self.params.noise.std_devs(u);
        for i in 0..self.particles.len() {
            self.particles[i] =
                sample_motion_model_odometry(&self.particles[i], u, sd, &mut self.rng);
        }
    }

    /// The weighted mean and covariance of the dominant cluster. Clusters are connected groups
    /// of occupied histogram bins (26-neighbourhood, heading wrapping around).
    pub fn estimate(&self) -> Estimate {
        let n = self.particles.len();
        if n == 0 {
            return Estimate::default();
        }
        let bxy = self.params.bin_xy_m;
        let nt = self.n_theta;
        let coords = |p: &Pose| -> (i64, i64, i64) {
            let t = p.theta.rem_euclid(std::f64::consts::TAU);
            (
                (p.x / bxy).floor() as i64,
                (p.y / bxy).floor() as i64,
                ((t / std::f64::consts::TAU * nt as f64) as i64).min(nt - 1),
            )
        };
        let mut index: BinMap<(i64, i64, i64), usize> =
            BinMap::with_capacity_and_hasher(n.min(65536), Default::default());
        let mut bin_of = Vec::with_capacity(n);
        let mut bins: Vec<(i64, i64, i64)> = Vec::new();
        for p in &self.particles {
            let c = coords(p);
            let id = *index.entry(c).or_insert_with(|| {
                bins.push(c);
                bins.len() - 1
            });
            bin_of.push(id);
        }
        // Union-find over neighbouring bins.
        let mut parent: Vec<usize> = (0..bins.len()).collect();
        fn find(parent: &mut [usize], mut a: usize) -> usize {
            while parent[a] != a {
                parent[a] = parent[parent[a]];
                a = parent[a];
            }
            a
        }
        for (b, &(x, y, t)) in bins.iter().enumerate() {
            for dx in -1..=1 {
                for dy in -1..=1 {
                    for dt in -1..=1 {
                        if dx == 0 && dy == 0 && dt == 0 {
                            continue;
                        }
                        let key = (x + dx, y + dy, (t + dt).rem_euclid(nt));
                        if let Some(&o) = index.get(&key) {
                            let (ra, rb) = (find(&mut parent, b), find(&mut parent, o));
                            if ra != rb {
                                parent[ra.max(rb)] = ra.min(rb);
                            }
                        }
                    }
                }
            }
        }
        let mut cluster_w: BinMap<usize, f64> = BinMap::default();
        let roots: Vec<usize> = (0..bins.len()).map(|b| find(&mut parent, b)).collect();
        for (i, &b) in bin_of.iter().enumerate() {
            *cluster_w.entry(roots[b]).or_insert(0.0) += self.weights[i];
        }
        let (&best, &best_w) = cluster_w
            .iter()
            .max_by(|a, b| {
                a.1.partial_cmp(b.1)
                    .unwrap_or(std::cmp::Ordering::Equal)
                    .then(b.0.cmp(a.0))
            })
            .expect("at least one cluster");
        // Weighted mean (circular for the heading), then covariance about it.
        let (mut sx, mut sy, mut ss, mut sc, mut sw) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for (i, p) in self.particles.iter().enumerate() {
            if roots[bin_of[i]] == best {
                let w = self.weights[i];
                sx += w * p.x;
                sy += w * p.y;
                ss += w * p.theta.sin();
                sc += w * p.theta.cos();
                sw += w;
            }
        }
        let mean = Pose::new(sx / sw, sy / sw, ss.atan2(sc));
        let mut cov = [0.0; 9];
        for (i, p) in self.particles.iter().enumerate() {
            if roots[bin_of[i]] == best {
                let w = self.weights[i] / sw;
                let d = [p.x - mean.x, p.y - mean.y, wrap_angle(p.theta - mean.theta)];
                for r in 0..3 {
                    for c in 0..3 {
                        cov[r * 3 + c] += w * d[r] * d[c];
                    }
                }
            }
        }
        Estimate {
            pose: mean,
            covariance: cov,
            cluster_weight: best_w,
            clusters: cluster_w.len(),
        }
    }
}
