//! `wheelchair-sensor`: publishes laser scans from a URG-04LX, a simulated laser, or a log.
//! Thin wiring; the algorithms and the service logic live in the library (see its crate doc).

use clap::{Parser, Subcommand};
use shared_types::msg::ServiceState;
use shared_types::time::monotonic_ns;
use shared_types::{topics, LaserScan};
use std::path::PathBuf;
use std::process::ExitCode;
use wheelchair_runtime::cli::ServiceCmd;
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, Wake};
use wheelchair_sensor::replay::LogRecord;
use wheelchair_sensor::service::{
    self as svc, ReplayRun, RunOptions, SimScanner, Source, UrgStream,
};
use wheelchair_sensor::urg::UrgConfig;

/// Laser sensor service: Hokuyo URG-04LX over SCIP 2.0, a simulated laser, or log replay.
/// `run` publishes LaserScan on the scan topic (and Odometry when replaying a log that has it).
#[derive(Parser)]
#[command(name = "wheelchair-sensor", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    #[command(flatten)]
    run: RunOptions,
}

#[derive(Subcommand)]
enum Cmd {
    #[command(flatten)]
    Service(ServiceCmd),
    /// Connect to a real sensor, print its identity (VV, PP) and one scan (GD).
    Dump {
        /// Serial device, e.g. /dev/ttyACM0.
        #[arg(long)]
        port: String,
        /// Config file for the [sensor.urg] link settings.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print JSON instead of text.
        #[arg(long)]
        json: bool,
    },
    /// Decode a capture of SCIP reply bytes (e.g. a GD or MD reply) and summarise it.
    Check {
        /// The capture file.
        file: PathBuf,
        /// Print {"command", "encoding_chars", "ranges", "invalid", "checksum_errors",
        /// "timestamp_ms"} as JSON.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit_code("wheelchair-sensor", dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    if !matches!(cli.cmd, Cmd::Service(ServiceCmd::Run { .. })) {
        cli.run.refuse()?;
    }
    let out = match cli.cmd {
        Cmd::Service(ServiceCmd::Run { config }) => {
            return match cli.run.open(config.as_deref())? {
                Source::Urg(urg) => run_urg(urg),
                Source::Sim(sim) => run_sim(*sim),
                Source::Replay(replay) => run_replay(replay),
            }
        }
        Cmd::Service(ServiceCmd::CheckConfig { config }) => svc::check_config(&config)?,
        Cmd::Dump { port, config, json } => svc::dump(&port, config.as_deref(), json)?,
        Cmd::Check { file, json } => svc::check_file(&file, json)?,
    };
    println!("{out}");
    Ok(())
}

fn run_urg(cfg: UrgConfig) -> anyhow::Result<()> {
    let rt = Runtime::new(svc::SECTION)?;
    let scans_out = rt.publisher(&topics::SCAN)?;
    rt.set_state(ServiceState::Starting);
    rt.set_text(&UrgStream::connecting_text(&cfg));
    let mut urg = UrgStream::spawn(cfg)?;
    rt.run(Cycle::every(std::time::Duration::from_millis(5)), |_wake| {
        while let Some(scan) = urg.next_scan() {
            scans_out.publish(None, scan.stamp_ns, |m: &mut LaserScan| scan.fill(m))?;
            urg.published(monotonic_ns());
        }
        urg.report(monotonic_ns()).apply(&rt);
        Ok(Flow::Continue)
    })
    // Dropping `urg` stops the driver thread and waits for it.
}

fn run_sim(mut sim: SimScanner) -> anyhow::Result<()> {
    let rt = Runtime::new(svc::SECTION)?;
    let truth_in = rt.subscriber(&topics::TRUTH_POSE)?;
    let faults = rt.subscriber(&topics::WORLD_FAULT)?;
    let scans_out = rt.publisher(&topics::SCAN)?;
    rt.set_text("sim: waiting for the true pose");
    rt.run(Cycle::every(sim.period()).input(&truth_in, None), |wake| {
        if let Some(t) = truth_in.latest()? {
            sim.on_truth(&t);
        }
        if let Some(f) = faults.latest()? {
            sim.on_fault(&f);
        }
        if wake != Wake::Tick {
            return Ok(Flow::Continue);
        }
        let now = monotonic_ns();
        if let Some(pose) = sim.tick(now) {
            scans_out.publish(None, now, |m: &mut LaserScan| sim.scan(pose, now, m))?;
        }
        sim.report().apply(&rt);
        Ok(Flow::Continue)
    })
}

fn run_replay(mut replay: ReplayRun) -> anyhow::Result<()> {
    let rt = Runtime::new(svc::SECTION)?;
    let scans_out = rt.publisher(&topics::SCAN)?;
    let odom_out = rt.publisher(&topics::ODOMETRY)?;
    rt.set_text(&replay.start_text());
    rt.run(Cycle::every(replay.tick()), |_wake| {
        while let Some((rec, stamp)) = replay.next_due(monotonic_ns()) {
            match rec {
                LogRecord::Scan(s) => scans_out.publish(None, stamp, |m| s.fill(m))?,
                LogRecord::Odom(o) => odom_out.publish(None, stamp, |m| o.fill(m))?,
            }
        }
        replay.report().apply(&rt);
        Ok(if replay.finished() {
            Flow::Stop
        } else {
            Flow::Continue
        })
    })
}
