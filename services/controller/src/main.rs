//! `wheelchair-controller`: path tracking by input-output feedback linearization, with the
//! safety stops. Thin wiring around [`wheelchair_controller::Controller`] (see the crate doc).

use clap::{Parser, Subcommand};
use shared_types::msg::{ServiceState, WheelCommand};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_controller::track::TrackArgs;
use wheelchair_controller::{Controller, ControllerConfig, WheelCommandOut};
use wheelchair_runtime::cli::{check_ok_line, load_checked, ServiceCmd};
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
    #[command(flatten)]
    Service(ServiceCmd),
    /// Track a reference path offline against the simulated chair (wheelchair-model's dynamics,
    /// DC motors and PI wheel-speed loops in the loop) and print the tracking figures of P_l.
    Track(TrackArgs),
}

fn main() -> ExitCode {
    exit_code("wheelchair-controller", dispatch(Cli::parse().cmd))
}

fn dispatch(cmd: Cmd) -> anyhow::Result<()> {
    match cmd {
        Cmd::Service(ServiceCmd::Run { config }) => run(config.as_deref()),
        Cmd::Service(ServiceCmd::CheckConfig { config }) => {
            let cfg = load(Some(&config))?;
            cfg.load_speed_mask(Some(&config)).map_err(|e| {
                UsageError(format!("config {}: [controller] {e}", config.display()))
            })?;
            println!("{}", check_ok_line(&config, SERVICE, &cfg.summary()));
            Ok(())
        }
        Cmd::Track(args) => {
            let cfg = load(args.config.as_deref())?;
            let r = args.run(cfg).map_err(|e| UsageError(e.to_string()))?;
            if args.json {
                println!("{}", serde_json::to_string(&r)?);
            } else {
                println!("{}", r.summary(&args.reference));
            }
            Ok(())
        }
    }
}

fn load(path: Option<&Path>) -> anyhow::Result<ControllerConfig> {
    Ok(load_checked(path, SERVICE, ControllerConfig::validate)?)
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
    if let Some(mask) = cfg
        .load_speed_mask(config)
        .map_err(|e| UsageError(format!("[controller] {e}")))?
    {
        ctl = ctl.with_speed_zones(mask);
    }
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
    publish(&out, &WheelCommandOut::shutdown_stop())?;
    rt.publish_health()?;
    Ok(())
}
