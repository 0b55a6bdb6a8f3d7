//! `wheelchair-sensor`: publishes laser scans from a URG-04LX, a simulated laser, or a log.
//! Thin wiring; the algorithms live in the library (see its crate doc).

use anyhow::Context;
use clap::{Parser, Subcommand};
use shared_types::map::GridMap;
use shared_types::msg::ServiceState;
use shared_types::time::monotonic_ns;
use shared_types::{topics, LaserScan, TruthPose};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use wheelchair_runtime::config::{load_section, resolve};
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, UsageError, Wake};
use wheelchair_sensor::counters as c;
use wheelchair_sensor::replay::{LogRecord, RecordedLog, Replayer};
use wheelchair_sensor::sim::SimLaser;
use wheelchair_sensor::urg::{UrgConfig, UrgDriver, UrgScan};
use wheelchair_sensor::{check_capture, Backend, SensorConfig};

const SERVICE: &str = "sensor";

/// Laser sensor service: Hokuyo URG-04LX over SCIP 2.0, a simulated laser, or log replay.
#[derive(Parser)]
#[command(name = "wheelchair-sensor", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Publish LaserScan on the scan topic (and Odometry when replaying a log that has it).
    Run {
        /// Config file with a [sensor] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Backend: urg[:DEVICE] (real sensor), sim (ray cast at the true pose), replay:LOG.
        #[arg(long)]
        backend: Option<Backend>,
        /// Replay pace factor (1 = as recorded, 0 = unpaced); overrides [sensor.replay] speed.
        #[arg(long)]
        speed: Option<f64>,
        /// Replay: start again at the end of the log.
        #[arg(long = "loop")]
        looped: bool,
    },
    /// Check a config file: exit 0, or 2 with one line naming the file and key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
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
    match cli.cmd {
        Cmd::Run {
            config,
            backend,
            speed,
            looped,
        } => {
            let cfg = load_config(config.as_deref())?;
            let backend = match backend {
                Some(b) => b,
                None => cfg
                    .backend
                    .parse::<Backend>()
                    .map_err(|e| config_error(config.as_deref(), "backend", &e))?,
            };
            run(cfg, config.as_deref(), backend, speed, looped)
        }
        Cmd::CheckConfig { config } => {
            let cfg = load_config(Some(&config))?;
            validate(&cfg, Some(&config))?;
            println!(
                "{}: [sensor] ok (backend {})",
                config.display(),
                cfg.backend
            );
            Ok(())
        }
        Cmd::Dump { port, config, json } => dump(&port, config.as_deref(), json),
        Cmd::Check { file, json } => {
            let bytes =
                std::fs::read(&file).map_err(|e| UsageError(format!("{}: {e}", file.display())))?;
            let c = check_capture(&bytes)
                .map_err(|e| UsageError(format!("{}: {e}", file.display())))?;
            if json {
                println!("{}", serde_json::to_string(&c)?);
            } else {
                println!(
                    "{}: {} ranges ({} chars each), {} invalid, {} checksum errors, timestamp {} ms",
                    c.command, c.ranges, c.encoding_chars, c.invalid, c.checksum_errors, c.timestamp_ms
                );
            }
            Ok(())
        }
    }
}

fn config_error(path: Option<&Path>, key: &str, msg: &str) -> anyhow::Error {
    let file = path.map_or("<defaults>".to_string(), |p| p.display().to_string());
    UsageError(format!("config {file}: [sensor] {key}: {msg}")).into()
}

fn load_config(path: Option<&Path>) -> anyhow::Result<SensorConfig> {
    Ok(load_section::<SensorConfig>(path, SERVICE)?)
}

/// Checks values and that the selected backend's files load.
fn validate(cfg: &SensorConfig, path: Option<&Path>) -> anyhow::Result<()> {
    let backend = cfg
        .backend
        .parse::<Backend>()
        .map_err(|e| config_error(path, "backend", &e))?;
    cfg.sim
        .validate()
        .map_err(|e| config_error(path, "sim", &e.to_string()))?;
    cfg.replay
        .validate()
        .map_err(|(key, why)| config_error(path, &format!("replay.{key}"), &why))?;
    cfg.urg
        .validate()
        .map_err(|(key, why)| config_error(path, &format!("urg.{key}"), &why))?;
    match backend {
        Backend::Sim => {
            load_map(cfg, path)?;
        }
        Backend::Replay(None) if !cfg.replay.log.is_empty() => {
            RecordedLog::load(&resolve(path, &cfg.replay.log), &cfg.replay)
                .map_err(|e| config_error(path, "replay.log", &e.to_string()))?;
        }
        _ => {}
    }
    Ok(())
}

fn load_map(cfg: &SensorConfig, path: Option<&Path>) -> anyhow::Result<GridMap> {
    if cfg.sim.map.is_empty() {
        return Err(config_error(
            path,
            "sim.map",
            "the sim backend needs a world map",
        ));
    }
    let p = resolve(path, &cfg.sim.map);
    GridMap::load_yaml(&p)
        .map_err(|e| config_error(path, "sim.map", &format!("{}: {e}", p.display())))
}

fn run(
    cfg: SensorConfig,
    path: Option<&Path>,
    backend: Backend,
    speed: Option<f64>,
    looped: bool,
) -> anyhow::Result<()> {
    validate(
        &SensorConfig {
            backend: "urg".into(), // the chosen backend's files are checked below
            ..cfg.clone()
        },
        path,
    )?;
    match backend {
        Backend::Urg(device) => {
            let mut urg = cfg.urg.clone();
            if let Some(d) = device {
                urg.device = d;
            }
            run_urg(urg)
        }
        Backend::Sim => {
            let map = load_map(&cfg, path)?;
            run_sim(
                SimLaser::new(map, cfg.sim.clone())
                    .map_err(|e| config_error(path, "sim", &e.to_string()))?,
                &cfg,
            )
        }
        Backend::Replay(log) => {
            let log_path = match log {
                Some(l) => PathBuf::from(l),
                None if !cfg.replay.log.is_empty() => resolve(path, &cfg.replay.log),
                None => {
                    return Err(UsageError(
                        "replay needs a log: --backend replay:LOG or [sensor.replay] log".into(),
                    )
                    .into())
                }
            };
            let speed = speed.unwrap_or(cfg.replay.speed);
            if !(speed >= 0.0 && speed.is_finite()) {
                return Err(UsageError(format!("--speed {speed}: must be 0 or positive")).into());
            }
            let log =
                RecordedLog::load(&log_path, &cfg.replay).map_err(|e| UsageError(e.to_string()))?;
            let replayer = Replayer::new(
                log,
                speed,
                looped || cfg.replay.r#loop,
                cfg.replay.fast_gap_ms,
            );
            run_replay(replayer, cfg.replay.fast_gap_ms)
        }
    }
}

fn run_urg(cfg: UrgConfig) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let scans_out = rt.publisher(&topics::SCAN)?;
    rt.set_state(ServiceState::Starting);
    rt.set_text(&format!("urg: connecting to {}", cfg.device));
    let device = cfg.device.clone();
    let stale = Duration::from_millis(cfg.scan_timeout_ms.max(200));
    let mut driver = UrgDriver::new(cfg);
    let stats = driver.stats();
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = mpsc::sync_channel::<UrgScan>(8);
    let worker = {
        let stop = stop.clone();
        std::thread::Builder::new()
            .name("urg".into())
            .spawn(move || {
                driver.run(&stop, |s| {
                    // A full queue means the publishing loop is stuck: drop, never block the
                    // serial reader.
                    let _ = tx.try_send(s);
                })
            })
            .context("cannot start the URG thread")?
    };
    let mut published = 0u64;
    let mut last_scan_ns = 0u64;
    let result = rt.run(Cycle::every(Duration::from_millis(5)), |_wake| {
        while let Ok(scan) = rx.try_recv() {
            scans_out.publish(None, scan.stamp_ns, |m: &mut LaserScan| scan.fill(m))?;
            published += 1;
            last_scan_ns = monotonic_ns();
        }
        let st = stats.snapshot();
        rt.set_counter(c::SCANS, published);
        rt.set_counter(c::CHECKSUM_ERRORS, st.checksum_errors);
        rt.set_counter(c::DROPPED, st.dropped);
        rt.set_counter(c::RECONNECTS, st.reconnects);
        rt.set_counter(c::TIMEOUTS, st.timeouts);
        rt.set_counter(c::IO_ERRORS, st.io_errors);
        rt.set_counter(c::ODOMETRY_OR_MALFORMED, st.malformed);
        rt.set_counter(c::CONNECT_FAILURES, st.connect_failures);
        rt.set_errors(st.dropped + st.timeouts + st.io_errors + st.connect_failures);
        let fresh = last_scan_ns != 0 && monotonic_ns() - last_scan_ns < stale.as_nanos() as u64;
        rt.set_state(if fresh {
            ServiceState::Running
        } else {
            ServiceState::Degraded
        });
        rt.set_text(&if fresh {
            format!("urg {device}: streaming at {} bit/s", st.baud)
        } else {
            format!("urg {device}: no scans ({} reconnects)", st.reconnects)
        });
        Ok(Flow::Continue)
    });
    stop.store(true, Ordering::Relaxed);
    let _ = worker.join();
    result
}

/// The true pose `t` carried forward to `now_ns` along its arc (constant v and ω over the gap,
/// eq. 6.10 integrated exactly).
fn extrapolate(t: &TruthPose, now_ns: u64) -> (f64, f64, f64) {
    let dt = now_ns.saturating_sub(t.header.stamp_ns) as f64 * 1e-9;
    let dth = t.omega * dt;
    let (dx, dy) = if dth.abs() < 1e-9 {
        (t.v * dt * t.theta.cos(), t.v * dt * t.theta.sin())
    } else {
        let r = t.v / t.omega;
        (
            r * ((t.theta + dth).sin() - t.theta.sin()),
            -r * ((t.theta + dth).cos() - t.theta.cos()),
        )
    };
    (t.x + dx, t.y + dy, t.theta + dth)
}

fn run_sim(mut laser: SimLaser, cfg: &SensorConfig) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let truth_in = rt.subscriber(&topics::TRUTH_POSE)?;
    let faults = rt.subscriber(&topics::WORLD_FAULT)?;
    let scans_out = rt.publisher(&topics::SCAN)?;
    let period = Duration::from_secs_f64(1.0 / cfg.sim.rate_hz);
    let mut blind = false;
    let max_age = cfg.sim.max_pose_age_ms * 1_000_000;
    let mut truth: Option<TruthPose> = None;
    let (mut published, mut dropped, mut stale_events) = (0u64, 0u64, 0u64);
    let mut was_fresh = false;
    rt.set_text("sim: waiting for the true pose");
    rt.run(Cycle::every(period).input(&truth_in, None), |wake| {
        if let Some(t) = truth_in.latest()? {
            truth = Some(*t);
        }
        if let Some(f) = faults.latest()? {
            blind = f.blind_laser != 0;
            tracing::warn!(blind, "injected fault: laser covered");
        }
        if wake != Wake::Tick {
            return Ok(Flow::Continue);
        }
        let now = monotonic_ns();
        let fresh = truth.filter(|t| now.saturating_sub(t.header.stamp_ns) <= max_age);
        match fresh {
            Some(t) => {
                // The laser measures now: carry the latest true pose (at most one world
                // period old) forward to now with its own speeds, so the scan's stamp is
                // its measurement time and its age is the pipeline's, not the world's
                // publishing period.
                let (x, y, theta) = extrapolate(&t, now);
                scans_out.publish(None, now, |m: &mut LaserScan| {
                    laser.scan(x, y, theta, now, m);
                    if blind {
                        m.ranges_mm[..m.count as usize].fill(shared_types::RANGE_INVALID);
                    }
                })?;
                published += 1;
                rt.set_state(ServiceState::Running);
                rt.set_text("sim: scanning at the true pose");
            }
            None => {
                dropped += 1;
                if was_fresh {
                    stale_events += 1;
                }
                rt.set_state(ServiceState::Degraded);
                rt.set_text("sim: no fresh true pose, no scan");
            }
        }
        was_fresh = fresh.is_some();
        rt.set_counter(c::SCANS, published);
        rt.set_counter(c::DROPPED, dropped);
        rt.set_counter(c::TIMEOUTS, stale_events);
        rt.set_errors(dropped);
        Ok(Flow::Continue)
    })
}

fn run_replay(mut replayer: Replayer, fast_gap_ms: f64) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let scans_out = rt.publisher(&topics::SCAN)?;
    let odom_out = rt.publisher(&topics::ODOMETRY)?;
    let tick = Duration::from_secs_f64((fast_gap_ms * 1e-3).clamp(0.0005, 0.005));
    let (mut scans, mut odoms) = (0u64, 0u64);
    rt.set_text(&format!(
        "replay: {} scans, {} odometry, {:.1} s",
        replayer.log().scan_count(),
        replayer.log().odom_count(),
        replayer.log().duration_s()
    ));
    rt.run(Cycle::every(tick), |_wake| {
        while let Some((rec, stamp)) = replayer.next_due(monotonic_ns()) {
            match rec {
                LogRecord::Scan(s) => {
                    scans_out.publish(None, stamp, |m: &mut LaserScan| s.fill(m))?;
                    scans += 1;
                }
                LogRecord::Odom(o) => {
                    odom_out.publish(None, stamp, |m| o.fill(m))?;
                    odoms += 1;
                }
            }
        }
        rt.set_counter(c::SCANS, scans);
        rt.set_counter(c::RECONNECTS, replayer.passes);
        rt.set_counter(c::ODOMETRY_OR_MALFORMED, odoms);
        if replayer.finished() {
            rt.set_text("replay: end of log");
            tracing::info!(scans, odometry = odoms, "replay finished");
            return Ok(Flow::Stop);
        }
        Ok(Flow::Continue)
    })
}

fn dump(port: &str, config: Option<&Path>, json: bool) -> anyhow::Result<()> {
    let mut cfg = load_config(config)?.urg;
    cfg.device = port.to_string();
    let mut driver = UrgDriver::new(cfg);
    driver
        .connect(false)
        .with_context(|| format!("cannot talk to a URG on {port}"))?;
    let scan = driver.grab().context("GD scan failed")?;
    let v = driver.version().clone();
    let p = driver.params().clone();
    if json {
        let out = serde_json::json!({
            "vendor": v.vendor, "product": v.product, "firmware": v.firmware,
            "protocol": v.protocol, "serial": v.serial, "bad_sum_lines": v.bad_sum_lines,
            "model": p.model, "dmin_mm": p.dmin_mm, "dmax_mm": p.dmax_mm, "ares": p.ares,
            "amin": p.amin, "amax": p.amax, "afrt": p.afrt, "scan_rpm": p.scan_rpm,
            "timestamp_ms": scan.sensor_ms, "ranges_mm": scan.ranges_mm, "invalid": scan.invalid,
        });
        println!("{out}");
    } else {
        println!("vendor    {}", v.vendor);
        println!("product   {}", v.product);
        println!("firmware  {}", v.firmware);
        println!("protocol  {}", v.protocol);
        println!("serial    {}", v.serial);
        if !v.bad_sum_lines.is_empty() {
            println!("warning   VV lines with a wrong sum: {:?}", v.bad_sum_lines);
        }
        println!(
            "params    {} DMIN {} mm DMAX {} mm ARES {} AMIN {} AMAX {} AFRT {} SCAN {} rpm",
            p.model, p.dmin_mm, p.dmax_mm, p.ares, p.amin, p.amax, p.afrt, p.scan_rpm
        );
        println!(
            "scan      {} ranges, {} invalid, sensor time {} ms",
            scan.ranges_mm.len(),
            scan.invalid,
            scan.sensor_ms
        );
        let text: Vec<String> = scan.ranges_mm.iter().map(|r| r.to_string()).collect();
        println!("ranges_mm {}", text.join(" "));
    }
    Ok(())
}
