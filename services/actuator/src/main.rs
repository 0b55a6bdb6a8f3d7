//! `wheelchair-actuator`: the wheel-speed loop between the controller's wheel commands and the
//! motor boards (serial, or the simulated ones in `wheelchair-world`). Thin wiring; the loop, the
//! deadman, the take-over and the board protocol live in the library (see its crate doc).

use clap::{Parser, Subcommand};
use shared_types::time::monotonic_ns;
use shared_types::{topics, WheelCommand};
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_actuator::config::ActuatorConfig;
use wheelchair_actuator::service::{self, SERVICE};
use wheelchair_actuator::{design_report, Backend};
use wheelchair_runtime::cli::{check_ok_line, load_checked, ServiceCmd};
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, UsageError, Wake};

/// Wheel-speed loop of the wheelchair: PI per wheel, deadman, odometry, motor boards.
#[derive(Parser)]
#[command(name = "wheelchair-actuator", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// For `run`: backend serial[:DEVICE] (the motor boards) or sim (wheelchair-world's boards
    /// over MotorDrive / EncoderTicks). Default: [actuator] backend.
    #[arg(long, global = true)]
    backend: Option<Backend>,
}

#[derive(Subcommand)]
enum Cmd {
    #[command(flatten)]
    Service(ServiceCmd),
    /// Commissioning and tests: publish a constant WheelCommand at 50 Hz until SIGTERM/SIGINT
    /// (a stand-in for the controller, e.g. to jog the wheels on a stand).
    Jog {
        /// Left and right wheel speed, rad/s, e.g. `--omega 1.0,1.0`.
        #[arg(
            long,
            value_delimiter = ',',
            allow_hyphen_values = true,
            required = true
        )]
        omega: Vec<f64>,
        /// Publication rate, Hz.
        #[arg(long, default_value_t = 50.0)]
        rate_hz: f64,
    },
    /// Print the PI design: the seed's (open-loop poles, Kp, Ti, period, and rise and settling
    /// times measured on a simulated step of the discretized loop) and the gains the loop runs.
    Design {
        /// Config file for [actuator.chair] (default: the seed's motor, the default chair).
        #[arg(long)]
        config: Option<std::path::PathBuf>,
        /// Print JSON: {"open_loop_poles", "kp", "ti_s", "sample_period_s", "rise_time_s",
        /// "settling_time_s", ..., "loop": {...}}.
        #[arg(long)]
        json: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit_code(
        "wheelchair-actuator",
        match cli.cmd {
            Cmd::Service(ServiceCmd::Run { config }) => {
                load(config.as_deref()).and_then(|cfg| service::run(&cfg, cli.backend))
            }
            Cmd::Service(ServiceCmd::CheckConfig { config }) => load(Some(&config)).map(|cfg| {
                let summary = format!("backend {}", cfg.backend);
                println!("{}", check_ok_line(&config, SERVICE, &summary));
            }),
            Cmd::Design { config, json } => design(config.as_deref(), json),
            Cmd::Jog { omega, rate_hz } => jog(&omega, rate_hz),
        },
    )
}

/// The `[actuator]` section of `path` (defaults without one), every key checked.
fn load(path: Option<&Path>) -> anyhow::Result<ActuatorConfig> {
    Ok(load_checked(path, SERVICE, ActuatorConfig::validate)?)
}

fn jog(omega: &[f64], rate_hz: f64) -> anyhow::Result<()> {
    let [l, r] = omega else {
        return Err(UsageError("--omega takes two speeds: LEFT,RIGHT".into()).into());
    };
    if !(rate_hz.is_finite() && rate_hz > 0.0 && rate_hz <= 1000.0) {
        return Err(UsageError(format!("--rate-hz {rate_hz}: must be in (0, 1000]")).into());
    }
    let rt = Runtime::new("actuator_jog")?;
    let out = rt.publisher(&topics::WHEEL_COMMAND)?;
    let cmd = WheelCommand {
        omega: [*l, *r],
        ..Default::default()
    };
    rt.run(
        Cycle::every(Duration::from_secs_f64(1.0 / rate_hz)),
        |wake| {
            if wake == Wake::Tick {
                out.send_copy(None, monotonic_ns(), &cmd)?;
            }
            Ok(Flow::Continue)
        },
    )
}

fn design(path: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let r = design_report(&load(path)?)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&r)?);
    } else {
        println!("{}", r.text());
    }
    Ok(())
}
