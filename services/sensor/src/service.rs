//! The service around the three backends: the config checks of `run` and `check-config`, the
//! backend selection, and per backend the state of the publishing loop and its Health report
//! ([`UrgStream`], [`SimScanner`], [`ReplayRun`]); the offline commands `dump` and `check`. No
//! topics here: `main.rs` hands over the messages and publishes what these answer.

use crate::counters as c;
use crate::replay::{LogRecord, RecordedLog, Replayer};
use crate::sim::SimLaser;
use crate::urg::{UrgConfig, UrgDriver, UrgScan, UrgStats, UrgStatsSnapshot};
use crate::{check_capture, Backend, SensorConfig};
use anyhow::Context;
use shared_types::map::GridMap;
use shared_types::msg::ServiceState;
use shared_types::{LaserScan, TruthPose, WorldFault};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::{mpsc, Arc};
use std::time::Duration;
use wheelchair_runtime::cli::{check_ok_line, config_name, load_checked};
use wheelchair_runtime::config::{load_section, resolve, ConfigError};
use wheelchair_runtime::{Runtime, UsageError};

/// The section's name in a config file.
pub const SECTION: &str = "sensor";

/// A usage error about the config at `path` (`msg` starts with the key), worded like a
/// [`load_checked`] error.
fn config_error(path: Option<&Path>, msg: &str) -> anyhow::Error {
    UsageError(format!("config {}: [{SECTION}] {msg}", config_name(path))).into()
}

impl SensorConfig {
    /// The backend to run: `flag` (`--backend`) when given, else the config's `backend`
    /// (`Err` is `"backend: why"`).
    pub fn select_backend(&self, flag: Option<Backend>) -> Result<Backend, String> {
        match flag {
            Some(b) => Ok(b),
            None => self
                .backend
                .parse::<Backend>()
                .map_err(|e| format!("backend: {e}")),
        }
    }

    /// Checks the values serde cannot, for every backend's subsection (`Err` is
    /// `"key: why"`, the key dotted below `[sensor]`).
    pub fn validate(&self) -> Result<(), String> {
        self.sim.validate().map_err(|e| format!("sim: {e}"))?;
        self.replay
            .validate()
            .map_err(|(key, why)| format!("replay.{key}: {why}"))?;
        self.urg
            .validate()
            .map_err(|(key, why)| format!("urg.{key}: {why}"))?;
        Ok(())
    }

    /// The sim backend's world map, resolved against `path` (`Err` is `"sim.map: why"`).
    pub fn world_map(&self, path: Option<&Path>) -> Result<GridMap, String> {
        if self.sim.map.is_empty() {
            return Err("sim.map: the sim backend needs a world map".into());
        }
        let p = resolve(path, &self.sim.map);
        GridMap::load_yaml(&p).map_err(|e| format!("sim.map: {}: {e}", p.display()))
    }

    /// What `check-config` checks: the configured backend, every value, and that the
    /// backend's files load (the sim's world map, the replay's log when the config names one).
    pub fn check(&self, path: Option<&Path>) -> Result<(), String> {
        let backend = self.select_backend(None)?;
        self.validate()?;
        match backend {
            Backend::Sim => {
                self.world_map(path)?;
            }
            Backend::Replay(None) if !self.replay.log.is_empty() => {
                RecordedLog::load(&resolve(path, &self.replay.log), &self.replay)
                    .map_err(|e| format!("replay.log: {e}"))?;
            }
            _ => {}
        }
        Ok(())
    }
}

/// `check-config`: the line to print for the config at `path`, or the one-line error naming
/// the file and key (exit code 2).
pub fn check_config(path: &Path) -> Result<String, ConfigError> {
    let cfg = load_checked(Some(path), SECTION, |c: &SensorConfig| c.check(Some(path)))?;
    Ok(check_ok_line(
        path,
        SECTION,
        &format!("backend {}", cfg.backend),
    ))
}

/// `run`'s config: the section at `path` (defaults without one) with the values checked, and
/// the backend `flag` or the config selects. The backend's files are checked when it opens
/// ([`open_backend`]).
pub fn load_for_run(
    path: Option<&Path>,
    flag: Option<Backend>,
) -> Result<(SensorConfig, Backend), ConfigError> {
    let mut backend = None;
    let cfg = load_checked(path, SECTION, |c: &SensorConfig| {
        backend = Some(c.select_backend(flag)?);
        c.validate()
    })?;
    Ok((cfg, backend.expect("set by the check that passed")))
}

/// `run`'s own options. Global on the command line, so that they follow `run` beside the
/// shared `--config`; another command refuses them ([`RunOptions::refuse`]).
#[derive(Clone, Debug, Default, PartialEq, clap::Args)]
pub struct RunOptions {
    /// run: backend urg[:DEVICE] (real sensor), sim (ray cast at the true pose), replay:LOG.
    #[arg(long, global = true)]
    pub backend: Option<Backend>,
    /// run: replay pace factor (1 = as recorded, 0 = unpaced); overrides [sensor.replay] speed.
    #[arg(long, global = true)]
    pub speed: Option<f64>,
    /// run: replay starts again at the end of the log.
    #[arg(long = "loop", global = true)]
    pub looped: bool,
}

impl RunOptions {
    /// Loads the config at `path` for `run` ([`load_for_run`]) and opens the backend these
    /// options select ([`open_backend`]).
    pub fn open(&self, path: Option<&Path>) -> anyhow::Result<Source> {
        let (cfg, backend) = load_for_run(path, self.backend.clone())?;
        open_backend(&cfg, path, backend, self.speed, self.looped)
    }

    /// For a command other than `run`: a usage error when any of these options was given.
    pub fn refuse(&self) -> Result<(), UsageError> {
        if *self == Self::default() {
            Ok(())
        } else {
            Err(UsageError(
                "--backend, --speed and --loop are options of run".into(),
            ))
        }
    }
}

/// A backend ready to run.
pub enum Source {
    /// The real sensor with its link settings (the device from `--backend urg:DEVICE` or the
    /// config).
    Urg(UrgConfig),
    /// The simulated laser in the world map (boxed: it holds the map and the laser state).
    Sim(Box<SimScanner>),
    /// A loaded log.
    Replay(ReplayRun),
}

/// Opens `backend` for `cfg` (read from `path`): the URG's device, the sim's world map, the
/// replay's log (`log`, else the config's) at `speed` (else the config's), looping with
/// `looped` or the config's `loop`. A missing or bad file or value is a usage error.
pub fn open_backend(
    cfg: &SensorConfig,
    path: Option<&Path>,
    backend: Backend,
    speed: Option<f64>,
    looped: bool,
) -> anyhow::Result<Source> {
    match backend {
        Backend::Urg(device) => {
            let mut urg = cfg.urg.clone();
            if let Some(d) = device {
                urg.device = d;
            }
            Ok(Source::Urg(urg))
        }
        Backend::Sim => {
            let map = cfg.world_map(path).map_err(|e| config_error(path, &e))?;
            let laser = SimLaser::new(map, cfg.sim.clone())
                .map_err(|e| config_error(path, &format!("sim: {e}")))?;
            Ok(Source::Sim(Box::new(SimScanner::new(laser))))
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
            let fast_gap_ms = cfg.replay.fast_gap_ms;
            let replayer = Replayer::new(log, speed, looped || cfg.replay.r#loop, fast_gap_ms);
            Ok(Source::Replay(ReplayRun::new(replayer, fast_gap_ms)))
        }
    }
}

/// What a loop iteration reports in Health; a part left `None` stays as it was.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Report {
    /// `(slot, value)` of the counters to set (see [`crate::counters`]).
    pub counters: Vec<(usize, u64)>,
    pub errors: Option<u64>,
    pub state: Option<ServiceState>,
    pub text: Option<String>,
}

impl Report {
    /// Writes the report into the service's Health.
    pub fn apply(&self, rt: &Runtime) {
        for &(i, v) in &self.counters {
            rt.set_counter(i, v);
        }
        if let Some(e) = self.errors {
            rt.set_errors(e);
        }
        if let Some(s) = self.state {
            rt.set_state(s);
        }
        if let Some(t) = &self.text {
            rt.set_text(t);
        }
    }
}

/// The URG driver on its own thread, streaming scans to the publishing loop through a short
/// queue: a full queue (a stuck loop) drops scans, never blocks the serial reader. Dropping
/// the stream stops the thread and waits for it (the laser is switched off).
pub struct UrgStream {
    device: String,
    stale_ns: u64,
    stats: Arc<UrgStats>,
    stop: Arc<AtomicBool>,
    rx: mpsc::Receiver<UrgScan>,
    worker: Option<std::thread::JoinHandle<()>>,
    published: u64,
    last_scan_ns: u64,
}

impl UrgStream {
    /// The Health text while connecting to `cfg`'s device.
    pub fn connecting_text(cfg: &UrgConfig) -> String {
        format!("urg: connecting to {}", cfg.device)
    }

    /// Starts the driver thread.
    pub fn spawn(cfg: UrgConfig) -> anyhow::Result<Self> {
        let device = cfg.device.clone();
        let stale_ns = Duration::from_millis(cfg.scan_timeout_ms.max(200)).as_nanos() as u64;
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
                        let _ = tx.try_send(s);
                    })
                })
                .context("cannot start the URG thread")?
        };
        Ok(Self {
            device,
            stale_ns,
            stats,
            stop,
            rx,
            worker: Some(worker),
            published: 0,
            last_scan_ns: 0,
        })
    }

    /// The next queued scan.
    pub fn next_scan(&self) -> Option<UrgScan> {
        self.rx.try_recv().ok()
    }

    /// A scan was published at `now_ns`.
    pub fn published(&mut self, now_ns: u64) {
        self.published += 1;
        self.last_scan_ns = now_ns;
    }

    /// The Health report at `now_ns`.
    pub fn report(&self, now_ns: u64) -> Report {
        urg_report(
            &self.stats.snapshot(),
            &self.device,
            self.published,
            self.last_scan_ns != 0 && now_ns - self.last_scan_ns < self.stale_ns,
        )
    }
}

impl Drop for UrgStream {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(w) = self.worker.take() {
            let _ = w.join();
        }
    }
}

/// The URG backend's Health: every driver counter, the errors (dropped scans, timeouts, I/O
/// errors, failed connections), running while scans are `fresh`.
pub fn urg_report(st: &UrgStatsSnapshot, device: &str, published: u64, fresh: bool) -> Report {
    Report {
        counters: vec![
            (c::SCANS, published),
            (c::CHECKSUM_ERRORS, st.checksum_errors),
            (c::DROPPED, st.dropped),
            (c::RECONNECTS, st.reconnects),
            (c::TIMEOUTS, st.timeouts),
            (c::IO_ERRORS, st.io_errors),
            (c::ODOMETRY_OR_MALFORMED, st.malformed),
            (c::CONNECT_FAILURES, st.connect_failures),
        ],
        errors: Some(st.dropped + st.timeouts + st.io_errors + st.connect_failures),
        state: Some(if fresh {
            ServiceState::Running
        } else {
            ServiceState::Degraded
        }),
        text: Some(if fresh {
            format!("urg {device}: streaming at {} bit/s", st.baud)
        } else {
            format!("urg {device}: no scans ({} reconnects)", st.reconnects)
        }),
    }
}

/// The true pose `t` carried forward to `now_ns` along its arc (constant v and ω over the gap,
/// eq. 6.10 integrated exactly): the laser measures now, the world published up to one period
/// earlier.
pub fn extrapolate(t: &TruthPose, now_ns: u64) -> (f64, f64, f64) {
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

/// The sim backend's loop state: the latest true pose, the injected laser fault, and the
/// counters. A scan is made only at a true pose at most `max_pose_age_ms` old (a stale pose
/// would put the laser where the chair is not).
pub struct SimScanner {
    laser: SimLaser,
    max_age_ns: u64,
    truth: Option<TruthPose>,
    blind: bool,
    published: u64,
    dropped: u64,
    stale_events: u64,
    was_fresh: bool,
}

impl SimScanner {
    /// The loop state for `laser`.
    pub fn new(laser: SimLaser) -> Self {
        let max_age_ns = laser.config().max_pose_age_ms * 1_000_000;
        Self {
            laser,
            max_age_ns,
            truth: None,
            blind: false,
            published: 0,
            dropped: 0,
            stale_events: 0,
            was_fresh: false,
        }
    }

    /// The scan period (`rate_hz`).
    pub fn period(&self) -> Duration {
        Duration::from_secs_f64(1.0 / self.laser.config().rate_hz)
    }

    /// The newest true pose.
    pub fn on_truth(&mut self, t: &TruthPose) {
        self.truth = Some(*t);
    }

    /// The newest world fault: a covered laser reads every beam as invalid.
    pub fn on_fault(&mut self, f: &WorldFault) {
        self.blind = f.blind_laser != 0;
        tracing::warn!(blind = self.blind, "injected fault: laser covered");
    }

    /// A scan tick at `now_ns`: the pose to scan at (the fresh true pose extrapolated to now),
    /// or `None` (counted as dropped) without a fresh one.
    pub fn tick(&mut self, now_ns: u64) -> Option<(f64, f64, f64)> {
        let fresh = self
            .truth
            .filter(|t| now_ns.saturating_sub(t.header.stamp_ns) <= self.max_age_ns);
        if fresh.is_none() {
            self.dropped += 1;
            if self.was_fresh {
                self.stale_events += 1;
            }
        }
        self.was_fresh = fresh.is_some();
        fresh.map(|t| extrapolate(&t, now_ns))
    }

    /// Fills `m` with the scan at `pose`, measured at `now_ns` (all invalid while blind).
    pub fn scan(&mut self, pose: (f64, f64, f64), now_ns: u64, m: &mut LaserScan) {
        let (x, y, theta) = pose;
        self.laser.scan(x, y, theta, now_ns, m);
        if self.blind {
            m.ranges_mm[..m.count as usize].fill(shared_types::RANGE_INVALID);
        }
        self.published += 1;
    }

    /// The Health report after a tick: running while scanning at a fresh true pose.
    pub fn report(&self) -> Report {
        let (state, text) = if self.was_fresh {
            (ServiceState::Running, "sim: scanning at the true pose")
        } else {
            (ServiceState::Degraded, "sim: no fresh true pose, no scan")
        };
        Report {
            counters: vec![
                (c::SCANS, self.published),
                (c::DROPPED, self.dropped),
                (c::TIMEOUTS, self.stale_events),
            ],
            errors: Some(self.dropped),
            state: Some(state),
            text: Some(text.into()),
        }
    }
}

/// The replay backend's loop state: the replayer and what it published.
pub struct ReplayRun {
    replayer: Replayer,
    fast_gap_ms: f64,
    scans: u64,
    odoms: u64,
}

impl ReplayRun {
    /// The loop state for `replayer` (`fast_gap_ms`: the gap below which records go out
    /// together, which also sets the loop's tick).
    pub fn new(replayer: Replayer, fast_gap_ms: f64) -> Self {
        Self {
            replayer,
            fast_gap_ms,
            scans: 0,
            odoms: 0,
        }
    }

    /// The loop's tick: the fast gap, within 0.5..5 ms.
    pub fn tick(&self) -> Duration {
        Duration::from_secs_f64((self.fast_gap_ms * 1e-3).clamp(0.0005, 0.005))
    }

    /// The Health text at the start: what the log holds.
    pub fn start_text(&self) -> String {
        let log = self.replayer.log();
        format!(
            "replay: {} scans, {} odometry, {:.1} s",
            log.scan_count(),
            log.odom_count(),
            log.duration_s()
        )
    }

    /// The next record due at `now_ns` with its stamp, counted as published.
    pub fn next_due(&mut self, now_ns: u64) -> Option<(LogRecord, u64)> {
        let (rec, stamp) = self.replayer.next_due(now_ns)?;
        match rec {
            LogRecord::Scan(_) => self.scans += 1,
            LogRecord::Odom(_) => self.odoms += 1,
        }
        Some((rec, stamp))
    }

    /// Whether the log is over (not looping): logs the totals once it is.
    pub fn finished(&self) -> bool {
        let done = self.replayer.finished();
        if done {
            tracing::info!(scans = self.scans, odometry = self.odoms, "replay finished");
        }
        done
    }

    /// The Health report: scans, passes and odometry published, and the end of the log.
    pub fn report(&self) -> Report {
        Report {
            counters: vec![
                (c::SCANS, self.scans),
                (c::RECONNECTS, self.replayer.passes),
                (c::ODOMETRY_OR_MALFORMED, self.odoms),
            ],
            text: self
                .replayer
                .finished()
                .then(|| "replay: end of log".to_string()),
            ..Report::default()
        }
    }
}

/// `check FILE`: decodes a capture of SCIP reply bytes and returns the summary to print, one
/// JSON object with `json`. An unreadable or undecodable file is a usage error naming it.
pub fn check_file(file: &Path, json: bool) -> anyhow::Result<String> {
    let bytes = std::fs::read(file).map_err(|e| UsageError(format!("{}: {e}", file.display())))?;
    let c = check_capture(&bytes).map_err(|e| UsageError(format!("{}: {e}", file.display())))?;
    Ok(if json {
        serde_json::to_string(&c)?
    } else {
        format!(
            "{}: {} ranges ({} chars each), {} invalid, {} checksum errors, timestamp {} ms",
            c.command, c.ranges, c.encoding_chars, c.invalid, c.checksum_errors, c.timestamp_ms
        )
    })
}

/// `dump`: connects to the URG on `port` with the `[sensor.urg]` link settings of the config
/// at `config`, and returns its identity (VV, PP) and one GD scan as text, or one JSON object
/// with `json`.
pub fn dump(port: &str, config: Option<&Path>, json: bool) -> anyhow::Result<String> {
    let mut cfg = load_section::<SensorConfig>(config, SECTION)?.urg;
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
        return Ok(out.to_string());
    }
    let mut lines = vec![
        format!("vendor    {}", v.vendor),
        format!("product   {}", v.product),
        format!("firmware  {}", v.firmware),
        format!("protocol  {}", v.protocol),
        format!("serial    {}", v.serial),
    ];
    if !v.bad_sum_lines.is_empty() {
        lines.push(format!(
            "warning   VV lines with a wrong sum: {:?}",
            v.bad_sum_lines
        ));
    }
    lines.push(format!(
        "params    {} DMIN {} mm DMAX {} mm ARES {} AMIN {} AMAX {} AFRT {} SCAN {} rpm",
        p.model, p.dmin_mm, p.dmax_mm, p.ares, p.amin, p.amax, p.afrt, p.scan_rpm
    ));
    lines.push(format!(
        "scan      {} ranges, {} invalid, sensor time {} ms",
        scan.ranges_mm.len(),
        scan.invalid,
        scan.sensor_ms
    ));
    let text: Vec<String> = scan.ranges_mm.iter().map(|r| r.to_string()).collect();
    lines.push(format!("ranges_mm {}", text.join(" ")));
    Ok(lines.join("\n"))
}

#[cfg(test)]
mod tests;
