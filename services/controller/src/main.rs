//! `wheelchair-controller`: path tracking by input-output feedback linearization, with the
//! safety stops. Thin wiring around [`wheelchair_controller::Controller`] (see the crate doc).

use clap::{Parser, Subcommand};
use shared_types::msg::{ServiceState, WheelCommand};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_controller::track::{read_path_file, track, SeedPath, TrackSettings};
use wheelchair_controller::{Controller, ControllerConfig, WheelCommandOut};
use wheelchair_runtime::config::load_section;
use wheelchair_runtime::{exit_code, Cycle, Flow, Publisher, Runtime, UsageError, Wake};

const SERVICE: &str = "controller";

/// Path tracking for the wheelchair: path, pose, odometry, scan and stop requests in; wheel-speed
/// set-points out (50 Hz, and at once on each new pose). Commands zero when the pose is stale,
/// the localizer is lost, there is no valid path, an obstacle is inside the stopping distance,
/// or the rider pressed stop.
#[derive(Parser)]
#[command(name = "wheelchair-controller", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the controller on the pipeline's topics (path, pose, odom, scan, stop -> wheel_command).
    Run {
        /// Config file with a [controller] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file: exit 0, or 2 with one line naming the file and key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
    /// Track a reference path offline against the simulated chair (wheelchair-model's dynamics,
    /// DC motors and PI wheel-speed loops in the loop) and print the tracking figures of P_l.
    Track {
        /// `line`, `cosine`, `exponential` (the seed's paths, ch. 13.1) or a file of `x y` lines
        /// in metres.
        #[arg(long)]
        reference: String,
        /// Config file with a [controller] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Age of each localizer pose when it reaches the controller, ms.
        #[arg(long, default_value_t = 100.0)]
        pose_latency_ms: f64,
        /// Print JSON: {"mse_cm2", "max_error_m", "max_wheel_speed_rad_s", "duration_s",
        /// "goal_reached", "max_heading_error_rad", "max_axle_off_path_m",
        /// "rms_axle_off_path_m", "final_heading_error_rad", ...}.
        #[arg(long)]
        json: bool,
        /// Track as the service does by default (`axle_on_path = true`: P_l follows the path
        /// moved d + L ahead, the axle centre the path) instead of the seed's formulation (P_l
        /// on the path), which the seed's figure of merit, the MSE of P_l, is defined for.
        /// `track` sets `axle_on_path` from this flag, whatever the config file says.
        #[arg(long)]
        axle_on_path: bool,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    exit_code(
        "wheelchair-controller",
        match cli.cmd {
            Cmd::Run { config } => run(config.as_deref()),
            Cmd::CheckConfig { config } => load(Some(&config)).map(|cfg| {
                println!(
                    "{}: [controller] ok (P_l {:.3} m ahead of the axle, poles {:?})",
                    config.display(),
                    cfg.chair.com_offset_m + cfg.lookahead_l_m,
                    cfg.poles
                );
            }),
            Cmd::Track {
                reference,
                config,
                pose_latency_ms,
                json,
                axle_on_path,
            } => offline(
                &reference,
                config.as_deref(),
                pose_latency_ms,
                json,
                axle_on_path,
            ),
        },
    )
}

fn load(path: Option<&Path>) -> anyhow::Result<ControllerConfig> {
    let cfg: ControllerConfig = load_section(path, SERVICE)?;
    let name = path.map_or("<defaults>".to_string(), |p| p.display().to_string());
    cfg.validate()
        .map_err(|e| UsageError(format!("config {name}: {e}")))?;
    Ok(cfg)
}

fn offline(
    reference: &str,
    config: Option<&Path>,
    latency_ms: f64,
    json: bool,
    axle_on_path: bool,
) -> anyhow::Result<()> {
    let mut cfg = load(config)?;
    cfg.axle_on_path = axle_on_path;
    let points = match SeedPath::from_name(reference) {
        Some(p) => p.points(),
        None => read_path_file(Path::new(reference)).map_err(|e| UsageError(e.to_string()))?,
    };
    if !(latency_ms.is_finite() && latency_ms >= 0.0) {
        return Err(UsageError(format!("--pose-latency-ms {latency_ms}: must be >= 0")).into());
    }
    let settings = TrackSettings {
        pose_latency_s: latency_ms * 1e-3,
        ..Default::default()
    };
    let r = track(&points, &cfg, &cfg.chair, &settings).map_err(|e| UsageError(e.to_string()))?;
    if json {
        println!("{}", serde_json::to_string(&r)?);
    } else {
        println!(
            "{reference}: MSE {:.3} cm^2, max error {:.3} m (P_l), axle off the path {:.3} m RMS, \
             {:.3} m max, max wheel speed {:.2} rad/s, {:.1} s, goal {}",
            r.mse_cm2,
            r.max_error_m,
            r.rms_axle_off_path_m,
            r.max_axle_off_path_m,
            r.max_wheel_speed_rad_s,
            r.duration_s,
            if r.goal_reached {
                "reached"
            } else {
                "NOT reached"
            }
        );
    }
    Ok(())
}

fn publish(out: &Publisher<WheelCommand>, cmd: &WheelCommandOut) -> anyhow::Result<()> {
    out.publish(cmd.origin.as_ref(), monotonic_ns(), |m| {
        m.omega = cmd.omega;
        m.stop = cmd.stop as u8;
        m._pad = [0; 7];
    })
}

fn report(rt: &Runtime, ctl: &Controller) {
    for (i, v) in ctl.counters().iter().enumerate() {
        rt.set_counter(i, *v);
    }
    rt.set_flags(ctl.flags());
    rt.set_errors(ctl.refused_inputs());
    rt.set_text(&ctl.status_text());
    rt.set_state(if ctl.degraded() {
        ServiceState::Degraded
    } else {
        ServiceState::Running
    });
}

fn run(config: Option<&Path>) -> anyhow::Result<()> {
    let cfg = load(config)?;
    let mut ctl = Controller::new(cfg.clone(), cfg.chair).map_err(|e| UsageError(e.to_string()))?;
    let rt = Runtime::new(SERVICE)?;
    let poses = rt.subscriber(&topics::POSE)?;
    let odometry = rt.subscriber(&topics::ODOMETRY)?;
    let paths = rt.subscriber(&topics::PATH)?;
    let scans = rt.subscriber(&topics::SCAN)?;
    let stops = rt.subscriber(&topics::STOP)?;
    let out = rt.publisher(&topics::WHEEL_COMMAND)?;
    let period = Duration::from_secs_f64(1.0 / cfg.rate_hz);
    let pose_deadline = Duration::from_millis(cfg.pose_timeout_ms);
    // Input 0 is the pose: a new pose recomputes at once; its silence is reported (and the
    // tick stops the chair on the stale pose anyway).
    let cycle = Cycle::every(period)
        .input(&poses, Some(pose_deadline))
        .input(&stops, None)
        .input(&paths, None)
        .input(&odometry, None)
        .input(&scans, None);
    rt.run(cycle, |wake| {
        let mut stop_changed = false;
        while let Some(s) = stops.take()? {
            ctl.on_stop(&s);
            stop_changed = true;
        }
        if let Some(p) = paths.latest()? {
            ctl.on_path(&p);
        }
        if let Some(s) = scans.latest()? {
            ctl.on_scan(&s);
        }
        while let Some(o) = odometry.take()? {
            ctl.on_odometry(&o);
        }
        let mut new_pose = false;
        while let Some(p) = poses.take()? {
            ctl.on_pose(&p);
            new_pose = true;
        }
        if let Wake::Silent(0) = wake {
            tracing::warn!("no pose for {} ms", cfg.pose_timeout_ms);
        }
        // The 50 Hz tick, a new pose (immediate recomputation) and a stop request (honoured
        // at once) each produce a command; other inputs only update the state.
        if matches!(wake, Wake::Tick) || new_pose || stop_changed {
            let cmd = ctl.tick(monotonic_ns());
            publish(&out, &cmd)?;
        }
        report(&rt, &ctl);
        Ok(Flow::Continue)
    })?;
    // SIGINT/SIGTERM: leave the wheels with an explicit stop.
    rt.set_state(ServiceState::Stopping);
    let stop = WheelCommandOut {
        omega: [0.0; 2],
        stop: true,
        reason: None,
        origin: None,
        eta: [0.0; 2],
        tracking_error_m: 0.0,
    };
    publish(&out, &stop)?;
    rt.publish_health()?;
    Ok(())
}
