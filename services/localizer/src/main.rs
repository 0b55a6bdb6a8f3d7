//! `wheelchair-localizer`: KLD-sampling Monte Carlo localization. Thin wiring; the algorithm
//! lives in the library (see its crate doc, which also documents the Health counters).
//!
//! Subscribes `scan` (LaserScan), `odom` (Odometry) and, without a static map, `grid`
//! (OccupancyGrid); publishes `pose` (PoseEstimate, history 1) for every scan. On start it
//! restores the last pose from the `pose` topic's history (a sample sent before this process
//! started) or from the optional state file, so a restart does not start global localization.

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared_types::map::{GridMap, MapError};
use shared_types::msg::ServiceState;
use shared_types::time::monotonic_ns;
use shared_types::{topics, PoseStatus};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_localizer::eval::{evaluate, EvalOptions, ScanSelection};
use wheelchair_localizer::measurement::ModelKind;
use wheelchair_localizer::state::{topic_pose_restorable, SavedPose, StateSaver};
use wheelchair_localizer::{FieldBuilder, Localizer, LocalizerConfig, Pose};
use wheelchair_runtime::config::{load_section, resolve, ConfigError};
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, UsageError, Wake};

const SERVICE: &str = "localizer";

/// Monte Carlo localization with KLD-sampling (the seed's algorithm 4.1): tracks the chair's
/// pose in the map from laser scans and wheel odometry, localizes globally when the pose is
/// unknown and recovers when kidnapped.
#[derive(Parser)]
#[command(name = "wheelchair-localizer", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Subscribe scan + odom (+ grid without a static map), publish pose for every scan.
    Run {
        /// Config file with a [localizer] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file (and the static map it names): exit 0, or 2 with one line naming the
    /// file and key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
    /// Run the localizer offline on a CARMEN log with reference poses (FLASER lines; .gz
    /// accepted). Odometry is the reference pose increments plus seeded motion-model noise;
    /// prints position and heading RMSE, the largest error, the mean particle count and the
    /// update time against the reference poses.
    Eval {
        /// The map (map_server YAML).
        #[arg(long)]
        map: PathBuf,
        /// The CARMEN log with reference poses.
        #[arg(long)]
        log: PathBuf,
        /// Which scans to run on, by index in the log (map from even, evaluate on odd).
        #[arg(long, value_enum, default_value = "all")]
        scans: ScanSelection,
        /// Odometry noise alpha1,alpha2,alpha3,alpha4 added to the reference increments.
        #[arg(long, value_delimiter = ',', default_values_t = [0.0, 0.0, 0.0, 0.0])]
        odom_noise: Vec<f64>,
        /// Seed of the odometry noise and the filter.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Start without the first reference pose (global localization).
        #[arg(long)]
        global: bool,
        /// Config file with a [localizer] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Override `beams` (beams scored per scan, 0 = all).
        #[arg(long)]
        beams: Option<usize>,
        /// Override `model`.
        #[arg(long, value_enum)]
        model: Option<Model>,
        /// Print the result as one JSON object.
        #[arg(long)]
        json: bool,
    },
}

/// Measurement model on the command line.
#[derive(Clone, Copy, Debug, clap::ValueEnum)]
enum Model {
    LikelihoodField,
    Beam,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit_code("wheelchair-localizer", dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Run { config } => {
            let cfg = load_config(config.as_deref())?;
            run(cfg, config.as_deref())
        }
        Cmd::CheckConfig { config } => {
            let cfg = load_config(Some(&config))?;
            if let Some(m) = &cfg.map {
                load_map(&config_key_path(Some(&config), m))?;
            }
            println!(
                "{}: [localizer] ok (map {}, {} model, {} beams)",
                config.display(),
                cfg.map.as_deref().unwrap_or("from the grid topic"),
                match cfg.model {
                    ModelKind::LikelihoodField => "likelihood field",
                    ModelKind::Beam => "beam",
                },
                cfg.beams
            );
            Ok(())
        }
        Cmd::Eval {
            map,
            log,
            scans,
            odom_noise,
            seed,
            global,
            config,
            beams,
            model,
            json,
        } => {
            let mut cfg = load_config(config.as_deref())?;
            if let Some(b) = beams {
                cfg.beams = b;
            }
            if let Some(m) = model {
                cfg.model = match m {
                    Model::LikelihoodField => ModelKind::LikelihoodField,
                    Model::Beam => ModelKind::Beam,
                };
            }
            let grid = load_map(&map)?;
            let records =
                shared_types::carmen::read_flaser(&log).map_err(|e| UsageError(e.to_string()))?;
            if records.is_empty() {
                return Err(UsageError(format!("{}: no FLASER lines", log.display())).into());
            }
            let noise: [f64; 4] = odom_noise.as_slice().try_into().map_err(|_| {
                UsageError(format!(
                    "--odom-noise takes 4 comma-separated values, got {}",
                    odom_noise.len()
                ))
            })?;
            let opts = EvalOptions {
                scans,
                odom_noise: noise,
                seed,
                global,
            };
            let r = evaluate(grid, &records, &cfg, &opts)
                .map_err(|e| UsageError(format!("{}: {e}", map.display())))?;
            if json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!(
                    "{} scans: position RMSE {:.3} m, heading RMSE {:.2} deg, max error {:.3} m, {:.0} particles, update {:.0} us p50 / {:.0} us p99, tracking {:.0} %",
                    r.scans, r.rmse_m, r.rmse_deg, r.max_error_m, r.mean_particles, r.update_us_p50, r.update_us_p99, 100.0 * r.tracking_fraction
                );
            }
            Ok(())
        }
    }
}

/// Loads and validates the `[localizer]` section; errors name the file and key (exit 2).
fn load_config(path: Option<&Path>) -> anyhow::Result<LocalizerConfig> {
    let cfg: LocalizerConfig = load_section(path, SERVICE)?;
    cfg.validate().map_err(|e| {
        let file = path.map_or("built-in defaults".into(), |p| p.display().to_string());
        ConfigError(format!("config {file}: {e}"))
    })?;
    Ok(cfg)
}

fn config_key_path(config: Option<&Path>, p: &str) -> PathBuf {
    resolve(config, p)
}

/// Loads a map file; a bad file is a usage error naming it.
fn load_map(path: &Path) -> anyhow::Result<GridMap> {
    let map = GridMap::load_yaml(path).map_err(|e| UsageError(format!("[localizer] map: {e}")))?;
    Ok(map)
}

/// The status published, for the Health counter.
fn status_code(s: PoseStatus) -> u64 {
    s as u8 as u64
}

fn run(cfg: LocalizerConfig, config: Option<&Path>) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let start_ns = monotonic_ns();
    let mut loc = Localizer::new(&cfg);
    let mut map_errors = 0u64;
    if let Some(p) = &cfg.map {
        let path = config_key_path(config, p);
        let map = load_map(&path)?;
        loc.set_map(map)
            .map_err(|e| UsageError(format!("[localizer] map {}: {e}", path.display())))?;
        tracing::info!(map = %path.display(), "static map loaded");
    }
    let state_path = cfg
        .state_file
        .as_deref()
        .map(|p| config_key_path(config, p));
    let saver = state_path.clone().map(StateSaver::spawn);
    let (sxy, st) = (cfg.initial_std[0], cfg.initial_std[1]);
    // Restore, first from the state file (the topic's history, if any, is newer and wins below).
    // A record with odometry waits for the first odometry reading and is carried forward by it.
    let mut pending_restore: Option<SavedPose> = None;
    if let Some(p) = &state_path {
        match SavedPose::load(p) {
            Ok(Some(s)) if s.usable(cfg.restore_max_age_s).is_ok() => {
                tracing::info!(
                    x = s.x,
                    y = s.y,
                    theta = s.theta,
                    "pose restored from the state file"
                );
                loc.set_pose(s.pose(), sxy, st);
                if s.odom.is_some() {
                    pending_restore = Some(s);
                }
            }
            Ok(Some(s)) => {
                let why = s.usable(cfg.restore_max_age_s).unwrap_err();
                tracing::info!("state file {}: {why}; not restoring", p.display());
            }
            Ok(None) => {}
            Err(e) => tracing::warn!("{e}; not restoring"),
        }
    }
    // Subscribe to our own topic before publishing: a history sample sent before this process
    // started is the pose of the localizer we replace.
    let restore = rt.subscriber(&topics::POSE)?;
    let scans = rt.subscriber(&topics::SCAN)?;
    let odom = rt.subscriber(&topics::ODOMETRY)?;
    let grid = rt.subscriber(&topics::GRID)?;
    let pose_out = rt.publisher(&topics::POSE)?;
    let timeout = Duration::from_secs_f64(cfg.input_timeout_s.max(0.05));
    let mut silent = [false; 2];
    let mut restoring = true;
    let mut last_grid_version: Option<u64> = None;
    let mut builder = FieldBuilder::default();
    let mut scans_dropped = 0u64;
    let mut last_rebuild_ns = 0u64;
    let mut last_save_ns = 0u64;
    // The newest odometry reading: (sequence, x, y, theta) in the odom frame.
    let mut last_odom: Option<(u64, [f64; 3])> = None;
    let mut last_update_us = 0u64;
    let mut last_status: Option<PoseStatus> = None;
    let mut last_status_log_ns = 0u64;
    let restore_max_age_ns = (cfg.restore_max_age_s * 1e9) as u64;
    let save_period_ns = (cfg.state_save_period_s * 1e9) as u64;
    rt.set_state(ServiceState::Starting);
    rt.set_text(if cfg.map.is_some() {
        "static map"
    } else {
        "waiting for the grid"
    });
    rt.run(
        Cycle::every(Duration::from_millis(200))
            .input(&scans, Some(timeout))
            .input(&odom, Some(timeout))
            .input(&grid, None)
            .input(&restore, None),
        |wake| {
            let now = monotonic_ns();
            if let Some((version, built)) = builder.poll() {
                match built {
                    Ok(field) => {
                        loc.set_field(field);
                        tracing::info!(version, "map from the grid topic");
                    }
                    Err(e) if e.is_blank() => {
                        if !loc.mapping_from_blank() {
                            tracing::info!(
                                version,
                                "grid version {version}: {e}: a blank start; the pose is the \
                                 initial pose carried by the odometry until the map has walls"
                            );
                        }
                        loc.set_blank_map();
                    }
                    Err(e) => {
                        map_errors += 1;
                        tracing::warn!("grid version {version}: {e}");
                    }
                }
            }
            match wake {
                Wake::Input(0) => {
                    silent[0] = false;
                    restoring = false;
                    // Odometry first: a reading that arrived with the scan is usually the one
                    // just before its stamp, which the interpolation needs.
                    while let Some(o) = odom.take()? {
                        last_odom = Some((o.header().seq, [o.x, o.y, o.theta]));
                        loc.on_odometry_msg(&o);
                    }
                    if let (Some(saved), Some((seq, o))) = (pending_restore, last_odom) {
                        let p = saved.carried_to(seq, o);
                        tracing::info!(
                            x = p.x,
                            y = p.y,
                            theta = p.theta,
                            "restored pose carried forward by the odometry since the save"
                        );
                        loc.set_pose(p, sxy, st);
                        pending_restore = None;
                    }
                    // Only the newest of several queued scans: when an update fell behind
                    // (a global update under load), working through the backlog would block
                    // the loop (and Health) for several updates, for poses already stale.
                    let mut newest = None;
                    while let Some(s) = scans.take()? {
                        if newest.replace(s).is_some() {
                            scans_dropped += 1;
                        }
                    }
                    if let Some(s) = newest {
                        let t0 = monotonic_ns();
                        let out = loc.on_scan(&s);
                        if let Some(out) = &out {
                            // Why the status is what it is: on every change, and every 5 s
                            // while not tracking.
                            let changed = last_status != Some(out.status);
                            let due = out.status != PoseStatus::Tracking
                                && now.saturating_sub(last_status_log_ns) >= 5_000_000_000;
                            if out.update.is_some() && (changed || due) {
                                let d = loc.last_decision();
                                tracing::info!(
                                    status = out.status.name(),
                                    x = out.pose.x,
                                    y = out.pose.y,
                                    theta = out.pose.theta,
                                    particles = out.particles,
                                    cluster_weight = d.cluster_weight,
                                    position_std_m = d.position_std_m,
                                    heading_std_rad = d.heading_std_rad,
                                    converged = d.converged,
                                    fit = d.fit,
                                    fit_needed = d.fit_needed,
                                    recover_streak = d.recover_streak,
                                    "pose status"
                                );
                                last_status = Some(out.status);
                                last_status_log_ns = now;
                            }
                        }
                        if let Some(out) = out {
                            if out.update.is_some() {
                                last_update_us = (monotonic_ns() - t0) / 1000;
                            }
                            pose_out.publish(Some(s.header()), s.header().stamp_ns, |m| {
                                m.x = out.pose.x;
                                m.y = out.pose.y;
                                m.theta = out.pose.theta;
                                m.covariance = out.covariance;
                                m.status = out.status as u8;
                                m._pad = [0; 3];
                                m.particles = out.particles as u32;
                            })?;
                            if out.status == PoseStatus::Tracking {
                                if let Some(saver) = &saver {
                                    if now.saturating_sub(last_save_ns) >= save_period_ns {
                                        last_save_ns = now;
                                        let mut rec = SavedPose::now(out.pose);
                                        if let Some((seq, o)) = last_odom {
                                            rec = rec.with_odom(seq, o);
                                        }
                                        saver.offer(rec);
                                    }
                                }
                            }
                        }
                    }
                }
                Wake::Input(1) => {
                    silent[1] = false;
                    while let Some(o) = odom.take()? {
                        last_odom = Some((o.header().seq, [o.x, o.y, o.theta]));
                        loc.on_odometry_msg(&o);
                    }
                }
                Wake::Input(2) => {
                    if let Some(g) = grid.latest()? {
                        let changed = last_grid_version != Some(g.version);
                        // A blank start takes the first grid with walls at once.
                        let due = now.saturating_sub(last_rebuild_ns) as f64
                            >= cfg.grid_rebuild_s * 1e9
                            || last_grid_version.is_none()
                            || loc.mapping_from_blank();
                        if cfg.map.is_none() && changed && due && !builder.busy() {
                            last_grid_version = Some(g.version);
                            last_rebuild_ns = now;
                            // Built on a worker thread; installed by the poll below. A
                            // malformed grid is logged and never used.
                            match GridMap::from_msg(&g) {
                                Ok(map) => {
                                    builder.start(g.version, map, loc.measurement_params());
                                }
                                Err(MapError::Empty) => {
                                    if !loc.mapping_from_blank() {
                                        tracing::info!(
                                            version = g.version,
                                            "the grid is empty: a blank start; the pose is the \
                                             initial pose carried by the odometry until the \
                                             map has walls"
                                        );
                                    }
                                    loc.set_blank_map();
                                }
                                Err(e) => tracing::warn!(version = g.version, "{e}"),
                            }
                        }
                    }
                }
                Wake::Input(_) => {
                    while let Some(p) = restore.take()? {
                        if restoring && topic_pose_restorable(&p, start_ns, now, restore_max_age_ns)
                        {
                            tracing::info!(
                                x = p.x,
                                y = p.y,
                                theta = p.theta,
                                "pose restored from the pose topic"
                            );
                            loc.set_pose(Pose::new(p.x, p.y, p.theta), sxy, st);
                        }
                    }
                    restoring = false;
                }
                Wake::Silent(k) => silent[k.min(1)] = true,
                Wake::Tick => {}
            }
            let c = loc.counters();
            for (i, v) in [
                c.scans,
                c.updates,
                loc.filter().len() as u64,
                c.odometry,
                status_code(loc.status()),
                c.injected,
                last_update_us,
                c.lost_events,
            ]
            .into_iter()
            .enumerate()
            {
                rt.set_counter(i, v);
            }
            rt.set_errors(
                c.scans_skipped
                    + c.scans_without_odometry
                    + c.odometry_implausible
                    + map_errors
                    + saver.as_ref().map_or(0, StateSaver::errors)
                    + scans.errors()
                    + odom.errors(),
            );
            // Waiting for a map is degraded, not starting: the loop runs and answers, it has
            // no pose to give yet (Starting would read as a start that never finishes, and the
            // supervisor kills a service that stays in it).
            let degraded = silent.iter().any(|&s| s) || loc.status() != PoseStatus::Tracking;
            rt.set_state(if degraded {
                ServiceState::Degraded
            } else {
                ServiceState::Running
            });
            let st = loc.last_update();
            let status = if loc.mapping_from_blank() {
                "mapping from a blank grid (pose from odometry)"
            } else if loc.field().is_none() {
                "waiting for a map"
            } else {
                loc.status().name()
            };
            rt.set_text(&format!(
                "{} {} particles fit {:.2} dropped {} no-odom {}",
                status,
                loc.filter().len(),
                st.w_fast,
                scans_dropped,
                c.scans_without_odometry_motion
            ));
            Ok(Flow::Continue)
        },
    )
    .context("localizer loop")?;
    Ok(())
}
