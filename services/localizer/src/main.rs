//! `wheelchair-localizer`: KLD-sampling Monte Carlo localization. Thin wiring; the algorithm
//! and the service logic live in the library (see its crate doc, which also documents the
//! Health counters).
//!
//! Subscribes `scan` (LaserScan), `odom` (Odometry) and, without a static map, `grid`
//! (OccupancyGrid); publishes `pose` (PoseEstimate, history 1) for every scan. On start it
//! restores the last pose from the `pose` topic's history (a sample sent before this process
//! started) or from the optional state file, so a restart does not start global localization.

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared_types::msg::ServiceState;
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_localizer::config::SECTION;
use wheelchair_localizer::eval::EvalCommand;
use wheelchair_localizer::service::{check_config, newest, LocalizerService};
use wheelchair_localizer::LocalizerConfig;
use wheelchair_runtime::cli::ServiceCmd;
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, Wake};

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
    /// `run`: subscribe scan + odom (+ grid without a static map), publish pose for every
    /// scan; `check-config`: also loads the static map the config names.
    #[command(flatten)]
    Service(ServiceCmd),
    /// Run the localizer offline on a CARMEN log with reference poses (FLASER lines; .gz
    /// accepted). Odometry is the reference pose increments plus seeded motion-model noise;
    /// prints position and heading RMSE, the largest error, the mean particle count and the
    /// update time against the reference poses.
    Eval(EvalCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit_code("wheelchair-localizer", dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Service(ServiceCmd::Run { config }) => {
            let cfg = LocalizerConfig::load(config.as_deref())?;
            run(cfg, config.as_deref())
        }
        Cmd::Service(ServiceCmd::CheckConfig { config }) => {
            println!("{}", check_config(&config)?);
            Ok(())
        }
        Cmd::Eval(eval) => {
            println!("{}", eval.run()?);
            Ok(())
        }
    }
}

fn run(cfg: LocalizerConfig, config: Option<&Path>) -> anyhow::Result<()> {
    let rt = Runtime::new(SECTION)?;
    let mut svc = LocalizerService::start(&cfg, config, monotonic_ns())?;
    // Subscribe to our own topic before publishing: a history sample sent before this process
    // started is the pose of the localizer we replace.
    let restore = rt.subscriber(&topics::POSE)?;
    let scans = rt.subscriber(&topics::SCAN)?;
    let odom = rt.subscriber(&topics::ODOMETRY)?;
    let grid = rt.subscriber(&topics::GRID)?;
    let hand = rt.subscriber(&topics::INITIAL_POSE)?;
    let pose_out = rt.publisher(&topics::POSE)?;
    let timeout = svc.input_timeout();
    rt.set_state(ServiceState::Starting);
    rt.set_text(svc.start_text());
    rt.run(
        Cycle::every(Duration::from_millis(200))
            .input(&scans, Some(timeout))
            .input(&odom, Some(timeout))
            .input(&grid, None)
            .input(&restore, None)
            .input(&hand, None),
        |wake| {
            let now = monotonic_ns();
            svc.poll_field();
            match wake {
                Wake::Input(k @ (0 | 1)) => {
                    if k == 0 {
                        svc.scans_arrived();
                    } else {
                        svc.odometry_arrived();
                    }
                    // Odometry first: a reading that arrived with the scan is usually the one
                    // just before its stamp, which the interpolation needs.
                    while let Some(o) = odom.take()? {
                        svc.on_odometry(&o);
                    }
                    if k == 0 {
                        svc.carry_restore();
                        let (scan, dropped) = newest(|| scans.take())?;
                        if let Some(s) = scan {
                            if let Some(out) = svc.on_scan(&s, dropped, now) {
                                let stamp = s.header().stamp_ns;
                                pose_out.publish(Some(s.header()), stamp, |m| out.fill(m))?;
                            }
                        }
                    }
                }
                Wake::Input(2) => {
                    if let Some(g) = grid.latest()? {
                        svc.on_grid(&g, now);
                    }
                }
                Wake::Input(4) => {
                    while let Some(p) = hand.take()? {
                        // Refusals are logged and counted by the service.
                        let _ = svc.on_hand_pose(&p);
                    }
                }
                Wake::Input(_) => {
                    while let Some(p) = restore.take()? {
                        svc.on_topic_pose(&p, now);
                    }
                    svc.end_topic_restore();
                }
                Wake::Silent(k) => svc.input_silent(k),
                Wake::Tick => {}
            }
            let report = svc.report(scans.errors() + odom.errors());
            for (i, v) in report.counters.into_iter().enumerate() {
                rt.set_counter(i, v);
            }
            rt.set_errors(report.errors);
            rt.set_state(report.state);
            rt.set_text(&report.text);
            Ok(Flow::Continue)
        },
    )
    .context("localizer loop")?;
    Ok(())
}
