//! `wheelchair-world`: the simulated chair, motor boards and building. Thin wiring around
//! [`wheelchair_world::World`]; see the crate doc for topics and Health counters.

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared_types::map::GridMap;
use shared_types::time::monotonic_ns;
use shared_types::{topics, EncoderTicks, RunVerdict, TruthPose};
use std::path::Path;
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_runtime::cli::{check_ok_line, config_name, load_checked, ServiceCmd};
use wheelchair_runtime::config::resolve;
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, UsageError, Wake};
use wheelchair_world::offline::DriveArgs;
use wheelchair_world::sim::Due;
use wheelchair_world::{World, WorldConfig};

const SERVICE: &str = "world";

/// The simulated world: chair dynamics and motors (RK2 at >= 1 kHz), the two motor boards
/// (MotorDrive in, EncoderTicks out, 100 ms watchdog), the world map, and the run's verdict
/// (TruthPose 100 Hz, RunVerdict 10 Hz: clearance, collisions).
#[derive(Parser)]
#[command(name = "wheelchair-world", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    #[command(flatten)]
    Service(ServiceCmd),
    /// Offline: hold constant voltages for a while (no IPC) and print the final true state and
    /// verdict as JSON.
    Drive(DriveArgs),
}

fn main() -> ExitCode {
    exit_code("wheelchair-world", dispatch(Cli::parse().cmd))
}

fn dispatch(cmd: Cmd) -> anyhow::Result<()> {
    match cmd {
        Cmd::Service(ServiceCmd::Run { config }) => {
            let (cfg, map) = load(config.as_deref())?;
            run(cfg, map, config.as_deref())
        }
        Cmd::Service(ServiceCmd::CheckConfig { config }) => {
            let (cfg, map) = load(Some(&config))?;
            let summary = cfg.check_summary(map.as_ref());
            println!("{}", check_ok_line(&config, SERVICE, &summary));
            Ok(())
        }
        Cmd::Drive(args) => {
            let (cfg, map) = load(args.config.as_deref())?;
            let json = args
                .run(&cfg, map.as_ref())
                .map_err(|e| UsageError(e.to_string()))?;
            println!("{json}");
            Ok(())
        }
    }
}

/// Loads and validates the `[world]` section and its map.
fn load(path: Option<&Path>) -> anyhow::Result<(WorldConfig, Option<GridMap>)> {
    let cfg = load_checked(path, SERVICE, WorldConfig::validate)?;
    let map = cfg
        .load_map(path)
        .map_err(|e| UsageError(format!("config {}: [world] map: {e}", config_name(path))))?;
    Ok((cfg, map))
}

fn run(cfg: WorldConfig, map: Option<GridMap>, config_path: Option<&Path>) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let drive = rt.subscriber(&topics::MOTOR_DRIVE)?;
    let faults = rt.subscriber(&topics::WORLD_FAULT)?;
    let ticks_out = rt.publisher(&topics::ENCODER_TICKS)?;
    let truth_out = rt.publisher(&topics::TRUTH_POSE)?;
    let verdict_out = rt.publisher(&topics::RUN_VERDICT)?;
    let mut world =
        World::new(&cfg, map.as_ref(), monotonic_ns()).map_err(|e| UsageError(e.to_string()))?;
    tracing::info!(
        map = %cfg.map.display(), x = cfg.start[0], y = cfg.start[1], theta = cfg.start[2],
        footprint_m = cfg.footprint_radius_m, "world started"
    );
    let wake = Duration::from_secs_f64(cfg.wake_period_ms * 1e-3);
    let mut last_text_ns = 0u64;

    // Every output is a root reading of the (simulated) world: no origin, so a causal chain
    // ticks -> actuator -> MotorDrive -> ticks never loops back onto an old origin.
    let publish = |due: Due| -> anyhow::Result<()> {
        if let Some((counter, stamp)) = due.encoder {
            ticks_out.publish(None, stamp, |m: &mut EncoderTicks| {
                m.counter = counter;
                m._pad = [0; 6];
            })?;
        }
        if let Some(t) = due.truth {
            truth_out.publish(None, t.stamp_ns, |m: &mut TruthPose| t.write_to(m))?;
        }
        if let Some(v) = due.verdict {
            verdict_out.publish(None, v.stamp_ns, |m: &mut RunVerdict| v.write_to(m))?;
        }
        Ok(())
    };

    rt.run(Cycle::every(wake).input(&drive, None), |w| {
        while let Some(f) = faults.take()? {
            let freeze = f.freeze_encoder.map(|v| v != 0);
            tracing::warn!(?freeze, "injected fault: frozen encoders");
            world.set_frozen_encoders(freeze);
        }
        if let Wake::Input(_) = w {
            while let Some(cmd) = drive.take()? {
                // The command took effect when it was sent (same host clock), unless the world
                // already integrated past that instant; never later than now.
                let at = cmd.header().sent_ns.min(monotonic_ns());
                // Voltages and brakes both change at `at` (the plant first runs up to it).
                let due = world.on_drive(cmd.voltage, at);
                world.set_brake_request(cmd.brake != 0);
                publish(due)?;
            }
        }
        publish(world.advance_to(monotonic_ns()))?;
        let now = monotonic_ns();
        if now.saturating_sub(last_text_ns) >= 100_000_000 {
            last_text_ns = now;
            let c = world.counters();
            for (i, v) in c.health().into_iter().enumerate() {
                rt.set_counter(i, v);
            }
            rt.set_errors(c.errors());
            rt.set_text(&world.status_text(now));
        }
        Ok(Flow::Continue)
    })?;

    if !cfg.trajectory_csv.as_os_str().is_empty() {
        let p = resolve(config_path, &cfg.trajectory_csv);
        std::fs::write(&p, world.judge().trajectory_csv())
            .with_context(|| format!("writing trajectory {}", p.display()))?;
        tracing::info!(path = %p.display(), samples = world.judge().trajectory().len(), "trajectory written");
    }
    Ok(())
}
