//! `wheelchair-mapper`: the occupancy grid service. Thin wiring; the algorithms live in the
//! library (see its crate doc).
//!
//! Subscribes `scan` (LaserScan) and `pose` (PoseEstimate); publishes `grid` (OccupancyGrid)
//! at `publish_hz`. Saves the map every `save_interval_s`, on SIGUSR1 and on SIGTERM/SIGINT.
//!
//! Health counters: 0 scans fused, 1 scans dropped (no pose near their stamp, a lost pose, or
//! the wait queue full), 2 cells updated by the last fused scan, 3 grid version, 4 known
//! (observed) cells, 5 saves completed, 6 saves failed, 7 times the grid grew or shifted.
//! `errors` = failed saves + receive errors.

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared_types::map::GridMap;
use shared_types::msg::ServiceState;
use shared_types::time::monotonic_ns;
use shared_types::{topics, Header};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Duration;
use wheelchair_mapper::build::{build_from_log, endpoint_hit_fraction, write_png};
use wheelchair_mapper::{persist, Mapper, MapperConfig, Mode, OccupancyMap};
use wheelchair_runtime::config::{load_section, resolve, ConfigError};
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, UsageError, Wake};

const SERVICE: &str = "mapper";

/// Occupancy grid mapper: recursive Bayes update (eq. 3.2) of a log-odds grid from laser scans
/// at the localizer's pose; mapping mode (build and keep a map across restarts) or navigation
/// mode (a static map plus live obstacles).
#[derive(Parser)]
#[command(name = "wheelchair-mapper", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Subscribe scan + pose, publish grid. SIGUSR1 saves the map now; SIGTERM saves and exits.
    Run {
        /// Config file with a [mapper] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file: exit 0, or 2 with one line naming the file and key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
    /// Build a map offline from a CARMEN log with poses (FLASER lines; .gz accepted) and
    /// write it as map_server PGM + YAML; prints how many beam endpoints land on walls.
    Build {
        /// The CARMEN log (e.g. a *-corrected.log.gz).
        #[arg(long)]
        log: PathBuf,
        /// Output YAML path; the PGM is written beside it.
        #[arg(long)]
        out: PathBuf,
        /// Also write a grey PNG of the map (black occupied, white free, grey unknown).
        #[arg(long)]
        png: Option<PathBuf>,
        /// Config file with a [mapper] section for the sensor model (default: built-in).
        #[arg(long)]
        config: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit_code("wheelchair-mapper", dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Run { config } => {
            let cfg = load_config(config.as_deref())?;
            run(cfg, config.as_deref())
        }
        Cmd::CheckConfig { config } => {
            let cfg = load_config(Some(&config))?;
            println!("{}: [mapper] ok (mode {:?})", config.display(), cfg.mode);
            Ok(())
        }
        Cmd::Build {
            log,
            out,
            png,
            config,
        } => build(&log, &out, png.as_deref(), config.as_deref()),
    }
}

/// Loads and validates the `[mapper]` section; errors name the file and key (exit 2).
fn load_config(path: Option<&Path>) -> anyhow::Result<MapperConfig> {
    let cfg: MapperConfig = load_section(path, SERVICE)?;
    cfg.validate().map_err(|e| {
        let file = path.map_or("built-in defaults".into(), |p| p.display().to_string());
        ConfigError(format!("config {file}: section [mapper]: {e}"))
    })?;
    Ok(cfg)
}

fn build(log: &Path, out: &Path, png: Option<&Path>, config: Option<&Path>) -> anyhow::Result<()> {
    let cfg = load_config(config)?;
    let (mapper, records) = build_from_log(log, &cfg).map_err(|e| UsageError(e.to_string()))?;
    let map = mapper.map().view();
    map.save_yaml(out)?;
    if let Some(png) = png {
        write_png(map, png)?;
    }
    let (on, total) = endpoint_hit_fraction(map, &records);
    let occupied = map
        .cells
        .iter()
        .filter(|&&v| GridMap::is_occupied_value(v))
        .count();
    println!(
        "{}: {} scans, {} x {} cells at {} m, {} occupied; {on} of {total} beam endpoints on occupied cells ({:.1}%)",
        out.display(),
        records.len(),
        map.width,
        map.height,
        map.resolution,
        occupied,
        100.0 * on as f64 / total.max(1) as f64
    );
    Ok(())
}

/// Set by SIGUSR1: save the map now.
static SAVE_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigusr1(_: libc::c_int) {
    SAVE_REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the SIGUSR1 handler. Called from inside the loop: iceoryx2 claims every non-fatal
/// signal (SIGUSR1 included) the first time its WaitSet waits, so ours must come after that.
/// The signal interrupts the WaitSet, `run` returns, the map is saved and the loop re-entered.
fn install_save_signal() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(
            libc::SIGUSR1,
            on_sigusr1 as extern "C" fn(libc::c_int) as libc::sighandler_t,
        );
    }
}

/// The map to start from: mapping mode reloads the saved map (log-odds first, else PGM + YAML),
/// else the prior, else blank; navigation mode starts from the static map.
fn initial_map(
    cfg: &MapperConfig,
    config: Option<&Path>,
    save_path: &Path,
) -> anyhow::Result<OccupancyMap> {
    let clamp = cfg.clamp();
    let prior = |p: &str| -> anyhow::Result<OccupancyMap> {
        let path = resolve(config, p);
        let map = GridMap::load_yaml(&path)
            .and_then(|m| m.check_capacity().map(|_| m))
            .map_err(|e| UsageError(format!("prior_map {}: {e}", path.display())))?;
        Ok(OccupancyMap::from_prior(map, clamp.clone()))
    };
    if cfg.mode == Mode::Navigation {
        let p = cfg
            .prior_map
            .as_deref()
            .expect("validated: navigation has a prior map");
        let mut map = prior(p)?;
        map.explain_near_prior(cfg.prior_explains_m);
        return Ok(map);
    }
    match persist::load(save_path, &clamp) {
        Ok(Some(m)) => {
            tracing::info!(path = %save_path.display(), known = m.known_cells(), "reloaded saved map");
            return Ok(m);
        }
        Ok(None) => {}
        Err(e) => {
            // Never overwrite a map we could not read: move it aside, then fall back.
            let bad = persist::logodds_path(save_path).with_extension("lodds.bad");
            tracing::error!(
                "{e}; moving it to {} and starting from the PGM or prior",
                bad.display()
            );
            std::fs::rename(persist::logodds_path(save_path), &bad)
                .with_context(|| format!("cannot move aside {}", save_path.display()))?;
            if let Ok(Some(m)) = persist::load(save_path, &clamp) {
                return Ok(m);
            }
        }
    }
    match cfg.prior_map.as_deref() {
        Some(p) => prior(p),
        None => Ok(OccupancyMap::blank(cfg.resolution_m, clamp)),
    }
}

fn run(cfg: MapperConfig, config: Option<&Path>) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let mut signal_installed = false;
    let save_path = resolve(config, &cfg.save_path);
    let map = initial_map(&cfg, config, &save_path)?;
    let mut mapper = Mapper::new(&cfg, map);
    let scans = rt.subscriber(&topics::SCAN)?;
    let poses = rt.subscriber(&topics::POSE)?;
    let grid_out = rt.publisher(&topics::GRID)?;
    let period = Duration::from_secs_f64(1.0 / cfg.publish_hz);
    let silent = Duration::from_secs(1);
    let mut saves = 0u64;
    let mut save_errors = 0u64;
    let mut last_scan: Option<Header> = None;
    let mut silent_inputs = [false; 2];
    let save = |mapper: &mut Mapper, why: &str, saves: &mut u64, errors: &mut u64| {
        if mapper.mode() != Mode::Mapping {
            return;
        }
        let now = monotonic_ns();
        match persist::save(mapper.map(), &save_path) {
            Ok(()) => {
                mapper.mark_saved(now);
                *saves += 1;
                tracing::info!(path = %save_path.display(), why, version = mapper.map().version(), "map saved");
            }
            Err(e) => {
                *errors += 1;
                tracing::error!("map save ({why}) failed: {e}");
            }
        }
    };
    rt.set_text(&format!(
        "{:?}, {} known cells",
        cfg.mode,
        mapper.map().known_cells()
    ));
    loop {
        rt.run(
            Cycle::every(period)
                .input(&scans, Some(silent))
                .input(&poses, Some(silent)),
            |wake| {
                if !signal_installed {
                    install_save_signal();
                    signal_installed = true;
                }
                let now = monotonic_ns();
                match wake {
                    Wake::Input(0) => {
                        silent_inputs[0] = false;
                        while let Some(s) = scans.take()? {
                            if mapper.on_scan(&s, now) > 0 || last_scan.is_none() {
                                last_scan = Some(*s.header());
                            }
                        }
                    }
                    Wake::Input(_) => {
                        silent_inputs[1] = false;
                        while let Some(p) = poses.take()? {
                            mapper.on_pose(&p);
                        }
                        mapper.process_pending(now);
                    }
                    Wake::Silent(k) => silent_inputs[k.min(1)] = true,
                    Wake::Tick => {
                        mapper.process_pending(now);
                        let stamp = last_scan.map_or(now, |h| h.stamp_ns);
                        grid_out.publish(last_scan.as_ref(), stamp, |g| mapper.write_grid(g))?;
                        if mapper.save_due(now) {
                            save(&mut mapper, "periodic", &mut saves, &mut save_errors);
                        }
                    }
                }
                if SAVE_REQUESTED.swap(false, Ordering::SeqCst) {
                    save(&mut mapper, "requested", &mut saves, &mut save_errors);
                }
                let c = mapper.counters();
                let m = mapper.map();
                for (i, v) in [
                    c.scans_inserted,
                    c.scans_dropped,
                    c.cells_last_scan,
                    m.version(),
                    m.known_cells() as u64,
                    saves,
                    save_errors,
                    m.growths(),
                ]
                .into_iter()
                .enumerate()
                {
                    rt.set_counter(i, v);
                }
                rt.set_errors(save_errors + scans.errors() + poses.errors());
                let degraded = silent_inputs.iter().any(|&s| s) || save_errors > 0;
                rt.set_state(if degraded {
                    ServiceState::Degraded
                } else {
                    ServiceState::Running
                });
                Ok(Flow::Continue)
            },
        )?;
        // The loop ends on SIGINT/SIGTERM, or is interrupted by SIGUSR1 (save, then go on).
        if SAVE_REQUESTED.swap(false, Ordering::SeqCst) {
            save(&mut mapper, "requested", &mut saves, &mut save_errors);
            continue;
        }
        break;
    }
    if mapper.unsaved() {
        save(&mut mapper, "shutdown", &mut saves, &mut save_errors);
    }
    Ok(())
}
