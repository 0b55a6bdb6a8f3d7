//! Offline evaluation on a log with reference poses (`wheelchair-localizer eval`): odometry is
//! derived from the reference pose increments plus seeded motion-model noise, the localizer runs
//! on the selected scans, and its published poses are compared with the reference.

use crate::config::LocalizerConfig;
use crate::localizer::Localizer;
use crate::measurement::ScanBeams;
use crate::motion::{perturb, MotionNoise, OdometryIncrement};
use crate::pose::{wrap_angle, Pose};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use shared_types::carmen::{Flaser, DEFAULT_FOV_DEG};
use shared_types::map::GridMap;
use shared_types::PoseStatus;
use std::time::Instant;

/// Which scans of the log to run on (by 0-based index in the log).
#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
pub enum ScanSelection {
    All,
    Odd,
    Even,
}

impl ScanSelection {
    /// Whether scan `i` is selected.
    pub fn includes(self, i: usize) -> bool {
        match self {
            Self::All => true,
            Self::Odd => i % 2 == 1,
            Self::Even => i.is_multiple_of(2),
        }
    }
}

/// Options of one evaluation run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct EvalOptions {
    pub scans: ScanSelection,
    /// Noise added to the reference increments to make the odometry (`alpha1..alpha4`).
    pub odom_noise: [f64; 4],
    pub seed: u64,
    /// Start without an initial pose (global localization).
    pub global: bool,
}

/// An error above this counts as divergence, m.
pub const DIVERGED_M: f64 = 1.0;

/// What the evaluation measured (the `--json` output).
#[derive(Clone, Debug, Default, PartialEq, serde::Serialize)]
pub struct EvalReport {
    /// Scans evaluated.
    pub scans: usize,
    /// Position RMSE against the reference, m.
    pub rmse_m: f64,
    /// Heading RMSE against the reference, degrees.
    pub rmse_deg: f64,
    /// Largest position error, m.
    pub max_error_m: f64,
    /// Mean particle count over the filter updates.
    pub mean_particles: f64,
    /// Median and 99th percentile duration of one filter update, microseconds.
    pub update_us_p50: f64,
    pub update_us_p99: f64,
    /// Filter updates run.
    pub updates: usize,
    /// Scans whose error exceeded [`DIVERGED_M`].
    pub diverged_scans: usize,
    /// Share of scans with status tracking.
    pub tracking_fraction: f64,
    /// Mean per-beam fit of the updates (0..1; see `UpdateStats::fit`).
    pub mean_fit: f64,
}

/// The reference pose of a record (the laser's, which these logs' corrected poses are).
pub fn reference_pose(f: &Flaser) -> Pose {
    Pose::new(f.pose[0], f.pose[1], f.pose[2])
}

/// A record's scan as the filter's beams, over the logs' 180 degrees by the shared rule
/// ([`shared_types::carmen::beam_angles`]), through the wire scan the live service gets.
pub fn beams_of(f: &Flaser) -> ScanBeams {
    ScanBeams::from_laser_scan(&f.to_scan(DEFAULT_FOV_DEG.to_radians()))
}

/// Runs the localizer over `log` in `map`.
pub fn evaluate(
    map: GridMap,
    log: &[Flaser],
    cfg: &LocalizerConfig,
    opts: &EvalOptions,
) -> Result<EvalReport, crate::measurement::FieldError> {
    let scans: Vec<&Flaser> = log
        .iter()
        .enumerate()
        .filter(|(i, _)| opts.scans.includes(*i))
        .map(|(_, s)| s)
        .collect();
    let mut cfg = cfg.clone();
    cfg.initial_pose = match (opts.global, scans.first()) {
        (false, Some(s)) => Some(s.pose),
        _ => None,
    };
    cfg.seed = opts.seed;
    let mut loc = Localizer::new(&cfg);
    loc.set_map(map)?;
    let noise = MotionNoise::from_array(opts.odom_noise);
    let mut rng = ChaCha8Rng::seed_from_u64(opts.seed ^ 0x0D0_5EED);
    let mut odom = scans.first().map(|s| reference_pose(s)).unwrap_or_default();
    let mut prev: Option<Pose> = None;
    let (mut se_pos, mut se_ang, mut max_err) = (0.0, 0.0, 0.0f64);
    let mut durations = Vec::new();
    let mut particles = 0usize;
    let mut fit_sum = 0.0;
    let (mut diverged, mut tracking) = (0usize, 0usize);
    for s in &scans {
        let truth = reference_pose(s);
        if let Some(p) = prev {
            let u = OdometryIncrement::between(&p, &truth);
            odom = perturb(&odom, &u, &noise, &mut rng);
        }
        prev = Some(truth);
        let beams = beams_of(s);
        let t0 = Instant::now();
        let Some(out) = loc.on_beams(&beams, odom) else {
            continue;
        };
        if let Some(u) = out.update {
            durations.push(t0.elapsed().as_secs_f64() * 1e6);
            particles += out.particles;
            fit_sum += u.fit;
        }
        let e = out.pose.distance(truth);
        let a = wrap_angle(out.pose.theta - truth.theta);
        se_pos += e * e;
        se_ang += a * a;
        max_err = max_err.max(e);
        diverged += (e > DIVERGED_M) as usize;
        tracking += (out.status == PoseStatus::Tracking) as usize;
    }
    let n = scans.len().max(1) as f64;
    durations.sort_by(|a, b| a.total_cmp(b));
    let pct = |q: f64| -> f64 {
        if durations.is_empty() {
            0.0
        } else {
            durations[((durations.len() - 1) as f64 * q).round() as usize]
        }
    };
    Ok(EvalReport {
        scans: scans.len(),
        rmse_m: (se_pos / n).sqrt(),
        rmse_deg: (se_ang / n).sqrt().to_degrees(),
        max_error_m: max_err,
        mean_particles: particles as f64 / durations.len().max(1) as f64,
        update_us_p50: pct(0.5),
        update_us_p99: pct(0.99),
        updates: durations.len(),
        diverged_scans: diverged,
        tracking_fraction: tracking as f64 / n,
        mean_fit: fit_sum / durations.len().max(1) as f64,
    })
}
