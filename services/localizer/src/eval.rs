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
use std::path::PathBuf;
use std::time::Instant;
use wheelchair_runtime::UsageError;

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

/// The `eval` subcommand: run the localizer offline on a CARMEN log with reference poses
/// (FLASER lines; .gz accepted). Odometry is the reference pose increments plus seeded
/// motion-model noise; prints position and heading RMSE, the largest error, the mean particle
/// count and the update time against the reference poses.
#[derive(Clone, Debug, PartialEq, clap::Args)]
pub struct EvalCommand {
    /// The map (map_server YAML).
    #[arg(long)]
    pub map: PathBuf,
    /// The CARMEN log with reference poses.
    #[arg(long)]
    pub log: PathBuf,
    /// Which scans to run on, by index in the log (map from even, evaluate on odd).
    #[arg(long, value_enum, default_value = "all")]
    pub scans: ScanSelection,
    /// Odometry noise alpha1,alpha2,alpha3,alpha4 added to the reference increments.
    #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0, 0.0, 0.0])]
    pub odom_noise: Vec<f64>,
    /// Seed of the odometry noise and the filter.
    #[arg(long, default_value_t = 1)]
    pub seed: u64,
    /// Start without the first reference pose (global localization).
    #[arg(long)]
    pub global: bool,
    /// Config file with a [localizer] section (default: built-in defaults).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Override `beams` (beams scored per scan, 0 = all).
    #[arg(long)]
    pub beams: Option<usize>,
    /// Override `model`.
    #[arg(long, value_enum)]
    pub model: Option<crate::measurement::ModelKind>,
    /// Print the result as one JSON object.
    #[arg(long)]
    pub json: bool,
}

impl EvalCommand {
    /// The configuration the run uses: the config file's section with the command line's
    /// `--beams` and `--model` over it.
    pub fn config(&self) -> anyhow::Result<LocalizerConfig> {
        let mut cfg = LocalizerConfig::load(self.config.as_deref())?;
        if let Some(b) = self.beams {
            cfg.beams = b;
        }
        if let Some(m) = self.model {
            cfg.model = m;
        }
        Ok(cfg)
    }

    /// The run's options; `--odom-noise` must have exactly four values (a usage error names
    /// how many it got).
    pub fn options(&self) -> Result<EvalOptions, UsageError> {
        let noise: [f64; 4] = self.odom_noise.as_slice().try_into().map_err(|_| {
            UsageError(format!(
                "--odom-noise takes 4 comma-separated values, got {}",
                self.odom_noise.len()
            ))
        })?;
        Ok(EvalOptions {
            scans: self.scans,
            odom_noise: noise,
            seed: self.seed,
            global: self.global,
        })
    }

    /// Loads the config, the map and the log, runs the evaluation and returns what the command
    /// prints: one JSON object with `--json`, else one summary line. A bad map, log or option
    /// is a usage error naming it.
    pub fn run(&self) -> anyhow::Result<String> {
        let cfg = self.config()?;
        let grid = crate::service::load_map(&self.map)?;
        let records =
            shared_types::carmen::read_flaser(&self.log).map_err(|e| UsageError(e.to_string()))?;
        if records.is_empty() {
            return Err(UsageError(format!("{}: no FLASER lines", self.log.display())).into());
        }
        let opts = self.options()?;
        let r = evaluate(grid, &records, &cfg, &opts)
            .map_err(|e| UsageError(format!("{}: {e}", self.map.display())))?;
        Ok(if self.json {
            serde_json::to_string(&r)?
        } else {
            r.summary()
        })
    }
}

impl EvalReport {
    /// The one-line text summary `eval` prints without `--json`.
    pub fn summary(&self) -> String {
        format!(
            "{} scans: position RMSE {:.3} m, heading RMSE {:.2} deg, max error {:.3} m, {:.0} particles, update {:.0} us p50 / {:.0} us p99, tracking {:.0} %",
            self.scans,
            self.rmse_m,
            self.rmse_deg,
            self.max_error_m,
            self.mean_particles,
            self.update_us_p50,
            self.update_us_p99,
            100.0 * self.tracking_fraction
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        eval: EvalCommand,
    }

    fn parse(args: &[&str]) -> EvalCommand {
        let mut all = vec!["eval", "--map", "m.yaml", "--log", "l.log"];
        all.extend_from_slice(args);
        Cli::try_parse_from(all).unwrap().eval
    }

    #[test]
    fn options_take_exactly_four_noise_values() {
        let c = parse(&["--odom-noise", "0.1,0.2,0.3,0.4", "--seed", "7", "--global"]);
        assert_eq!(
            c.options().unwrap(),
            EvalOptions {
                scans: ScanSelection::All,
                odom_noise: [0.1, 0.2, 0.3, 0.4],
                seed: 7,
                global: true,
            }
        );
        assert_eq!(parse(&[]).options().unwrap().odom_noise, [0.0; 4]);
        let e = parse(&["--odom-noise", "0.1,0.2"]).options().unwrap_err();
        assert_eq!(
            e.to_string(),
            "--odom-noise takes 4 comma-separated values, got 2"
        );
    }

    #[test]
    fn command_line_overrides_beams_and_model_of_the_config() {
        let c = parse(&["--beams", "12", "--model", "beam", "--scans", "odd"]);
        let cfg = c.config().unwrap();
        assert_eq!(
            (cfg.beams, cfg.model),
            (12, crate::measurement::ModelKind::Beam)
        );
        assert_eq!(c.scans, ScanSelection::Odd);
        let d = parse(&["--model", "likelihood-field"]).config().unwrap();
        assert_eq!(
            (d.beams, d.model),
            (
                LocalizerConfig::default().beams,
                crate::measurement::ModelKind::LikelihoodField
            )
        );
    }

    #[test]
    fn a_missing_map_or_a_log_without_scans_is_a_usage_error() {
        let dir = tempfile::tempdir().unwrap();
        let c = parse(&[]);
        let e = c.run().unwrap_err();
        assert!(e.is::<UsageError>(), "{e:#}");
        assert!(e.to_string().starts_with("[localizer] map:"), "{e:#}");
        // A real map and a log without FLASER lines.
        let log = dir.path().join("empty.log");
        std::fs::write(&log, "# a comment\n").unwrap();
        let c = EvalCommand {
            map: concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/tb3_map.yaml").into(),
            log: log.clone(),
            ..c
        };
        let e = c.run().unwrap_err();
        assert!(e.is::<UsageError>(), "{e:#}");
        assert_eq!(e.to_string(), format!("{}: no FLASER lines", log.display()));
    }
}
