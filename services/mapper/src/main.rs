//! `wheelchair-mapper`: the occupancy grid service. Thin wiring; the algorithms live in the
//! library (see its crate doc, and [`wheelchair_mapper::service`] for the start map, the saves
//! and the Health counters).
//!
//! Subscribes `scan` (LaserScan) and `pose` (PoseEstimate); publishes `grid` (OccupancyGrid)
//! at `publish_hz`. Saves the map every `save_interval_s`, on SIGUSR1 and on SIGTERM/SIGINT.

use clap::{Parser, Subcommand};
use shared_types::time::monotonic_ns;
use shared_types::{topics, Header};
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_mapper::build::BuildArgs;
use wheelchair_mapper::service::{self, MapSaver, StartError};
use wheelchair_mapper::{Mapper, MapperConfig};
use wheelchair_runtime::cli::{check_ok_line, load_checked, ServiceCmd};
use wheelchair_runtime::config::resolve;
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
    #[command(flatten)]
    Service(ServiceCmd),
    /// Build a map offline from a CARMEN log with poses (FLASER lines; .gz accepted) and
    /// write it as map_server PGM + YAML; prints how many beam endpoints land on walls.
    Build(BuildArgs),
}

fn main() -> ExitCode {
    exit_code("wheelchair-mapper", dispatch(Cli::parse().cmd))
}

fn dispatch(cmd: Cmd) -> anyhow::Result<()> {
    let load = |p: Option<&Path>| load_checked(p, SERVICE, MapperConfig::validate);
    match cmd {
        Cmd::Service(ServiceCmd::Run { config }) => {
            run(load(config.as_deref())?, config.as_deref())
        }
        Cmd::Service(ServiceCmd::CheckConfig { config }) => {
            let mode = format!("mode {:?}", load(Some(&config))?.mode);
            println!("{}", check_ok_line(&config, SERVICE, &mode));
            Ok(())
        }
        Cmd::Build(args) => {
            let cfg = load(args.config.as_deref())?;
            let line = args.run(&cfg).map_err(|e| exit_kind(e.is_bad_input(), e))?;
            println!("{line}");
            Ok(())
        }
    }
}

/// `e` as an error of exit code 2 (bad input) or 1.
fn exit_kind(bad_input: bool, e: impl std::error::Error + Send + Sync + 'static) -> anyhow::Error {
    if bad_input {
        UsageError(e.to_string()).into()
    } else {
        e.into()
    }
}

fn run(cfg: MapperConfig, config: Option<&Path>) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let mut signal_installed = false;
    let mut saver = MapSaver::new(resolve(config, &cfg.save_path));
    let map = service::initial_map(&cfg, config, saver.path())
        .map_err(|e| exit_kind(matches!(e, StartError::Prior { .. }), e))?;
    let mut mapper = Mapper::new(&cfg, map);
    let scans = rt.subscriber(&topics::SCAN)?;
    let poses = rt.subscriber(&topics::POSE)?;
    let grid_out = rt.publisher(&topics::GRID)?;
    let period = Duration::from_secs_f64(1.0 / cfg.publish_hz);
    let silent = Duration::from_secs(1);
    let mut last_scan: Option<Header> = None;
    let mut silent_inputs = [false; 2];
    rt.set_text(&service::start_text(cfg.mode, mapper.map()));
    loop {
        let cycle = Cycle::every(period)
            .input(&scans, Some(silent))
            .input(&poses, Some(silent));
        rt.run(cycle, |wake| {
            if !signal_installed {
                service::install_save_signal();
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
                        saver.save(&mut mapper, "periodic", monotonic_ns());
                    }
                }
            }
            if service::take_save_request() {
                saver.save(&mut mapper, "requested", monotonic_ns());
            }
            let counters = service::health_counters(&mapper, &saver);
            for (i, v) in counters.into_iter().enumerate() {
                rt.set_counter(i, v);
            }
            rt.set_errors(saver.failures + scans.errors() + poses.errors());
            rt.set_state(service::service_state(silent_inputs, &saver));
            Ok(Flow::Continue)
        })?;
        // The loop ends on SIGINT/SIGTERM, or is interrupted by SIGUSR1 (save, then go on).
        if service::take_save_request() {
            saver.save(&mut mapper, "requested", monotonic_ns());
            continue;
        }
        break;
    }
    if mapper.unsaved() {
        saver.save(&mut mapper, "shutdown", monotonic_ns());
    }
    Ok(())
}
