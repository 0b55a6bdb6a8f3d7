//! `wheelchair-world`: the simulated chair, motor boards and building. Thin wiring around
//! [`wheelchair_world::World`]; see the crate doc for topics and Health counters.

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared_types::map::GridMap;
use shared_types::time::monotonic_ns;
use shared_types::{topics, EncoderTicks, RunVerdict, TruthPose};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_runtime::config::{load_section, resolve};
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, UsageError, Wake};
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
    /// Run the world: subscribe MotorDrive, publish EncoderTicks, TruthPose and RunVerdict.
    Run {
        /// Config file with a [world] section (default: built-in defaults, empty world).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file (and that its map loads): exit 0, or 2 with one line naming the key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
    /// Offline: hold constant voltages for a while (no IPC) and print the final true state and
    /// verdict as JSON.
    Drive {
        /// Config file with a [world] section.
        #[arg(long)]
        config: Option<PathBuf>,
        /// Left,right armature voltage, V.
        #[arg(
            long,
            value_delimiter = ',',
            allow_hyphen_values = true,
            required = true
        )]
        volts: Vec<f64>,
        /// Simulated duration, s.
        #[arg(long, default_value_t = 5.0)]
        seconds: f64,
    },
}

fn main() -> ExitCode {
    exit_code("wheelchair-world", dispatch(Cli::parse()))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Run { config } => {
            let (cfg, map) = load(config.as_deref())?;
            run(cfg, map, config.as_deref())
        }
        Cmd::CheckConfig { config } => {
            let (cfg, map) = load(Some(&config))?;
            let m = map.map_or("empty world".to_string(), |m| {
                format!("map {}x{}", m.width, m.height)
            });
            println!(
                "{}: [world] ok ({m}, footprint {} m)",
                config.display(),
                cfg.footprint_radius_m
            );
            Ok(())
        }
        Cmd::Drive {
            config,
            volts,
            seconds,
        } => {
            let (cfg, map) = load(config.as_deref())?;
            if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
                return Err(
                    UsageError(format!("--seconds {seconds}: must be in (0, 3600]")).into(),
                );
            }
            let v: [f64; 2] = volts
                .as_slice()
                .try_into()
                .map_err(|_| UsageError(format!("--volts: need LEFT,RIGHT, got {volts:?}")))?;
            let mut w = World::new(&cfg, map.as_ref(), 0).map_err(|e| UsageError(e.to_string()))?;
            let step = 2_000_000u64;
            let n = (seconds * 1e9 / step as f64).round() as u64;
            for k in 1..=n {
                // Re-send the command every 20 ms like a live actuator, so the watchdog holds.
                if k % 10 == 0 {
                    w.on_drive(v, k * step);
                } else if k == 1 {
                    w.on_drive(v, step);
                } else {
                    w.advance_to(k * step);
                }
            }
            let t = w.truth(n * step);
            let d = w.verdict(n * step);
            let json = serde_json::json!({
                "x": t.x, "y": t.y, "theta": t.theta, "v": t.v, "omega": t.omega,
                "wheel_speed": t.wheel_speed, "currents": w.plant().currents(),
                "sim_time_s": d.sim_time_s, "distance_m": d.distance_m,
                "min_clearance_m": finite_or_null(d.min_clearance_m), "collisions": d.collisions,
            });
            println!("{json}");
            Ok(())
        }
    }
}

fn finite_or_null(x: f64) -> serde_json::Value {
    if x.is_finite() {
        serde_json::json!(x)
    } else {
        serde_json::Value::Null
    }
}

/// Loads and validates the `[world]` section and its map.
fn load(path: Option<&Path>) -> anyhow::Result<(WorldConfig, Option<GridMap>)> {
    let cfg: WorldConfig = load_section(path, SERVICE)?;
    let file = path.map_or("<defaults>".to_string(), |p| p.display().to_string());
    cfg.validate()
        .map_err(|e| UsageError(format!("config {file}: {e}")))?;
    let map = if cfg.map.as_os_str().is_empty() {
        None
    } else {
        let p = resolve(path, &cfg.map);
        Some(
            GridMap::load_yaml(&p)
                .map_err(|e| UsageError(format!("config {file}: [world] map: {e}")))?,
        )
    };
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
            truth_out.publish(None, t.stamp_ns, |m: &mut TruthPose| {
                m.x = t.x;
                m.y = t.y;
                m.theta = t.theta;
                m.v = t.v;
                m.omega = t.omega;
                m.wheel_speed = t.wheel_speed;
            })?;
        }
        if let Some(v) = due.verdict {
            verdict_out.publish(None, v.stamp_ns, |m: &mut RunVerdict| {
                m.sim_time_s = v.sim_time_s;
                m.distance_m = v.distance_m;
                m.min_clearance_m = v.min_clearance_m;
                m.collisions = v.collisions;
                m.in_collision = v.in_collision as u8;
                m._pad = [0; 3];
            })?;
        }
        Ok(())
    };

    rt.run(Cycle::every(wake).input(&drive, None), |w| {
        while let Some(f) = faults.take()? {
            let freeze = f.freeze_encoder.map(|v| v != 0);
            tracing::warn!(?freeze, "injected fault: frozen encoders");
            world.set_frozen_encoders(freeze);
        }
        match w {
            Wake::Input(_) => {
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
            Wake::Tick | Wake::Silent(_) => {}
        }
        let due = world.advance_to(monotonic_ns());
        publish(due)?;
        let now = monotonic_ns();
        if now.saturating_sub(last_text_ns) >= 100_000_000 {
            last_text_ns = now;
            let c = world.counters();
            for (i, v) in [
                c.drive_commands,
                c.drive_rejected,
                c.watchdog_trips,
                c.encoder_reads,
                c.truth_poses,
                c.substeps,
                c.collisions,
                c.lag_skips,
            ]
            .into_iter()
            .enumerate()
            {
                rt.set_counter(i, v);
            }
            rt.set_errors(c.drive_rejected + c.lag_skips);
            let t = world.truth(now);
            let clr = world.judge().min_clearance_m();
            rt.set_text(&format!(
                "x {:.2} y {:.2} th {:.2} clr {:.2} col {}",
                t.x, t.y, t.theta, clr, c.collisions
            ));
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
