//! Hokuyo URG-04LX driver over a serial port (USB CDC-ACM or RS-232), built on [`crate::scip`].
//!
//! [`UrgDriver::run`] connects (laser off with `QT`; `SCIP2.0` if the sensor still speaks SCIP
//! 1.1; `VV` identity; `PP` geometry; on RS-232 `SS` to the fastest bit rate the sensor takes;
//! `BM` laser on; `MD` endless stream), then hands every good scan to a callback with its sensor
//! timestamp mapped to host `CLOCK_MONOTONIC` ([`ClockSync`]). A scan with a bad sum is dropped
//! and counted; a malformed or error-status scan too. When no good scan arrives for
//! `scan_timeout_ms`, when errors repeat, or when the device vanishes, the driver drops the
//! port and reconnects with a doubling back-off. It never panics and never gives up: a wheelchair
//! whose laser comes back should get its scans back.
//!
//! Counters live in [`UrgStats`] (atomics, shared with the publishing thread for `Health`).

use crate::scip::{
    decode_scan, parse_reply, Command, Reply, ReplySplitter, ScanKind, ScipError, SensorParams,
    TimestampUnwrapper, VersionInfo,
};
use serde::Deserialize;
use shared_types::time::monotonic_ns;
use shared_types::LaserScan;
use std::collections::VecDeque;
use std::io::{self, Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

/// How the sensor is attached.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
#[serde(rename_all = "lowercase")]
pub enum LinkKind {
    /// `/dev/ttyACM*` and `/dev/serial/by-id/*Hokuyo*` are USB; anything else RS-232.
    #[default]
    Auto,
    /// USB CDC-ACM: the bit rate is meaningless, no `SS`.
    Usb,
    /// RS-232: start at `baud`, then `SS` to the fastest of `baud_rates`.
    Rs232,
}

/// `[sensor.urg]` configuration.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct UrgConfig {
    /// Serial device. Default `/dev/ttyACM0`.
    pub device: String,
    /// Link kind: `auto`, `usb` or `rs232`. Default `auto`.
    pub link: LinkKind,
    /// Bit rate the port opens at, bit/s (the URG-04LX powers up at 19200 on RS-232).
    /// Default 19200.
    pub baud: u32,
    /// RS-232 bit rates to try with `SS`, fastest first, bit/s. A full MD scan takes over 1 s
    /// at 19200 and about 180 ms at 115200. Default [115200, 57600, 38400].
    pub baud_rates: Vec<u32>,
    /// Read timeout of one port read, ms. Default 50.
    pub read_timeout_ms: u64,
    /// Time to wait for the reply to a command, ms. Default 1000.
    pub reply_timeout_ms: u64,
    /// No good scan for this long means the sensor is gone: reconnect, ms. Default 1000.
    pub scan_timeout_ms: u64,
    /// Bad scans in a row before reconnecting. Default 10.
    pub max_consecutive_errors: u32,
    /// First reconnect delay, ms; doubles on each failure. Default 100.
    pub backoff_initial_ms: u64,
    /// Longest reconnect delay, ms. Default 2000.
    pub backoff_max_ms: u64,
    /// Scans kept by the clock-offset estimator (minimum delay over this window). Default 50.
    pub clock_window: usize,
}

impl Default for UrgConfig {
    fn default() -> Self {
        Self {
            device: "/dev/ttyACM0".into(),
            link: LinkKind::Auto,
            baud: 19200,
            baud_rates: vec![115_200, 57_600, 38_400],
            read_timeout_ms: 50,
            reply_timeout_ms: 1000,
            scan_timeout_ms: 1000,
            max_consecutive_errors: 10,
            backoff_initial_ms: 100,
            backoff_max_ms: 2000,
            clock_window: 50,
        }
    }
}

impl UrgConfig {
    /// Checks the ranges serde cannot: every timeout and count that a value of 0 (or a huge
    /// one) would switch off. `Err((key, why))`.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let within = |key: &'static str, v: u64, lo: u64, hi: u64| {
            if (lo..=hi).contains(&v) {
                Ok(())
            } else {
                Err((key, format!("{v} is outside {lo}..={hi}")))
            }
        };
        // A read that never times out blocks the loop; one of 0 ms makes every read fail.
        within("read_timeout_ms", self.read_timeout_ms, 1, 1000)?;
        within("reply_timeout_ms", self.reply_timeout_ms, 1, 10_000)?;
        // The sensor is declared gone (and the controller stops on stale scans) within this.
        within("scan_timeout_ms", self.scan_timeout_ms, 100, 5000)?;
        // 0 would never reconnect however many bad scans came.
        within(
            "max_consecutive_errors",
            self.max_consecutive_errors as u64,
            1,
            1000,
        )?;
        within("backoff_initial_ms", self.backoff_initial_ms, 1, 60_000)?;
        within(
            "backoff_max_ms",
            self.backoff_max_ms,
            self.backoff_initial_ms,
            60_000,
        )?;
        within("clock_window", self.clock_window as u64, 1, 10_000)?;
        if self.baud == 0 || self.baud_rates.contains(&0) {
            return Err(("baud", "bit rates must be positive".into()));
        }
        Ok(())
    }

    /// Whether the link is RS-232 (explicitly, or by the device name when `auto`).
    pub fn is_rs232(&self) -> bool {
        match self.link {
            LinkKind::Usb => false,
            LinkKind::Rs232 => true,
            LinkKind::Auto => !(self.device.contains("ttyACM") || self.device.contains("Hokuyo")),
        }
    }
}

/// Driver errors; every one leads to a reconnect, none ends the driver.
#[derive(Debug, thiserror::Error)]
pub enum UrgError {
    /// The device could not be opened.
    #[error("cannot open {device}: {reason}")]
    Open {
        /// Device path.
        device: String,
        /// What the OS said.
        reason: String,
    },
    /// Reading or writing the port failed (device unplugged).
    #[error("serial I/O: {0}")]
    Io(#[from] io::Error),
    /// No reply to a command in time.
    #[error("no reply to {0}")]
    NoReply(String),
    /// The reply was wrong.
    #[error(transparent)]
    Protocol(#[from] ScipError),
    /// No good scan for the configured time.
    #[error("no good scan for {0} ms")]
    Silent(u64),
    /// Too many bad scans in a row.
    #[error("{0} bad scans in a row")]
    TooManyErrors(u32),
}

/// Counters of the driver, shared between threads. They only grow.
#[derive(Debug, Default)]
pub struct UrgStats {
    /// Good scans delivered.
    pub scans: AtomicU64,
    /// Scans dropped because a line's sum did not match.
    pub checksum_errors: AtomicU64,
    /// Scans dropped because they were truncated or malformed.
    pub malformed: AtomicU64,
    /// Scans dropped because the sensor sent an error status.
    pub status_errors: AtomicU64,
    /// All scans dropped (the sum of the three above).
    pub dropped: AtomicU64,
    /// Times no good scan arrived within `scan_timeout_ms`.
    pub timeouts: AtomicU64,
    /// Serial I/O errors (device vanished).
    pub io_errors: AtomicU64,
    /// Established sessions lost and reconnected.
    pub reconnects: AtomicU64,
    /// Failed connection attempts (open or handshake).
    pub connect_failures: AtomicU64,
    /// VV replies accepted despite a wrong sum (a known URG-04LX firmware quirk).
    pub vv_sum_warnings: AtomicU64,
    /// Bit rate in use, bit/s (0 before the first connection).
    pub baud: AtomicU64,
}

/// A plain copy of [`UrgStats`].
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct UrgStatsSnapshot {
    /// See [`UrgStats::scans`].
    pub scans: u64,
    /// See [`UrgStats::checksum_errors`].
    pub checksum_errors: u64,
    /// See [`UrgStats::malformed`].
    pub malformed: u64,
    /// See [`UrgStats::status_errors`].
    pub status_errors: u64,
    /// See [`UrgStats::dropped`].
    pub dropped: u64,
    /// See [`UrgStats::timeouts`].
    pub timeouts: u64,
    /// See [`UrgStats::io_errors`].
    pub io_errors: u64,
    /// See [`UrgStats::reconnects`].
    pub reconnects: u64,
    /// See [`UrgStats::connect_failures`].
    pub connect_failures: u64,
    /// See [`UrgStats::vv_sum_warnings`].
    pub vv_sum_warnings: u64,
    /// See [`UrgStats::baud`].
    pub baud: u64,
}

impl UrgStats {
    /// Reads every counter.
    pub fn snapshot(&self) -> UrgStatsSnapshot {
        let g = |a: &AtomicU64| a.load(Ordering::Relaxed);
        UrgStatsSnapshot {
            scans: g(&self.scans),
            checksum_errors: g(&self.checksum_errors),
            malformed: g(&self.malformed),
            status_errors: g(&self.status_errors),
            dropped: g(&self.dropped),
            timeouts: g(&self.timeouts),
            io_errors: g(&self.io_errors),
            reconnects: g(&self.reconnects),
            connect_failures: g(&self.connect_failures),
            vv_sum_warnings: g(&self.vv_sum_warnings),
            baud: g(&self.baud),
        }
    }
    fn inc(a: &AtomicU64) {
        a.fetch_add(1, Ordering::Relaxed);
    }
}

/// Maps the sensor's millisecond clock to host monotonic time.
///
/// Each scan gives one sample `offset = host_receive_ns - sensor_ms * 1e6`. Transport only ever
/// adds delay, so the smallest offset over a sliding window is the best estimate of the true
/// offset (it tracks slow drift between the two clocks as old samples leave the window).
/// `stamp = sensor_ms * 1e6 + offset`, never later than the receive time.
#[derive(Clone, Debug)]
pub struct ClockSync {
    window: VecDeque<i128>,
    cap: usize,
}

impl ClockSync {
    /// An estimator over the last `window` samples (at least 1).
    pub fn new(window: usize) -> Self {
        Self {
            window: VecDeque::new(),
            cap: window.max(1),
        }
    }
    /// Forgets every sample (a reconnected sensor may have restarted its clock).
    pub fn reset(&mut self) {
        self.window.clear();
    }
    /// Adds a sample and returns the host time of the measurement.
    pub fn stamp(&mut self, sensor_ms: u64, host_rx_ns: u64) -> u64 {
        let sensor_ns = sensor_ms as i128 * 1_000_000;
        if self.window.len() == self.cap {
            self.window.pop_front();
        }
        self.window.push_back(host_rx_ns as i128 - sensor_ns);
        let offset = self.window.iter().copied().min().unwrap_or(0);
        (sensor_ns + offset).clamp(0, host_rx_ns as i128) as u64
    }
    /// The current offset estimate, ns (host minus sensor).
    pub fn offset_ns(&self) -> Option<i128> {
        self.window.iter().copied().min()
    }
}

/// One good scan from the sensor.
#[derive(Clone, Debug, PartialEq)]
pub struct UrgScan {
    /// Host monotonic time of the measurement (sensor timestamp mapped by [`ClockSync`]), ns.
    pub stamp_ns: u64,
    /// Host monotonic time the scan's last byte was read, ns.
    pub received_ns: u64,
    /// Sensor timestamp, unwrapped past the 24-bit wrap, ms.
    pub sensor_ms: u64,
    /// Ranges, mm; error codes are [`shared_types::RANGE_INVALID`].
    pub ranges_mm: Vec<u16>,
    /// How many ranges are invalid.
    pub invalid: u32,
    /// Angle of the first beam, rad.
    pub angle_min: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Shortest valid range (DMIN), m.
    pub range_min_m: f32,
    /// Longest valid range (DMAX), m.
    pub range_max_m: f32,
    /// Time of one revolution, s.
    pub scan_time_s: f32,
}

impl UrgScan {
    /// Fills a [`LaserScan`] message (everything but the header's sequence and send time; the
    /// header stamp is the measurement time).
    pub fn fill(&self, msg: &mut LaserScan) {
        msg.header.stamp_ns = self.stamp_ns;
        msg.header.origin_stamp_ns = self.stamp_ns;
        msg.angle_min = self.angle_min;
        msg.angle_increment = self.angle_increment;
        msg.range_min_m = self.range_min_m;
        msg.range_max_m = self.range_max_m;
        msg.scan_time_s = self.scan_time_s;
        let n = self.ranges_mm.len().min(shared_types::SCAN_CAPACITY);
        msg.count = n as u32;
        msg.ranges_mm[..n].copy_from_slice(&self.ranges_mm[..n]);
    }
}

/// Opens the serial port at `baud` with the given read timeout.
pub fn open_serial(
    device: &str,
    baud: u32,
    timeout: Duration,
) -> Result<Box<dyn serialport::SerialPort>, UrgError> {
    serialport::new(device, baud)
        .timeout(timeout)
        .open()
        .map_err(|e| UrgError::Open {
            device: device.to_string(),
            reason: e.to_string(),
        })
}

/// How the driver gets a port: the real device path, or (in tests) an emulator's current one.
pub type PortOpener =
    Box<dyn FnMut(&UrgConfig) -> Result<Box<dyn serialport::SerialPort>, UrgError> + Send>;

/// The URG driver. See the module doc.
pub struct UrgDriver {
    cfg: UrgConfig,
    opener: PortOpener,
    port: Option<Box<dyn serialport::SerialPort>>,
    splitter: ReplySplitter,
    unwrapper: TimestampUnwrapper,
    clock: ClockSync,
    stats: Arc<UrgStats>,
    /// Geometry from PP of the current session.
    params: SensorParams,
    /// Identity from VV of the current session.
    version: VersionInfo,
    pending: VecDeque<Reply>,
    last_good: Instant,
    consecutive_errors: u32,
    backoff_ms: u64,
    had_session: bool,
}

impl UrgDriver {
    /// A driver for the configured device.
    pub fn new(cfg: UrgConfig) -> Self {
        let opener: PortOpener = Box::new(|c: &UrgConfig| {
            open_serial(&c.device, c.baud, Duration::from_millis(c.read_timeout_ms))
        });
        Self::with_opener(cfg, opener)
    }

    /// A driver that gets its port from `opener` (emulators, tests).
    pub fn with_opener(cfg: UrgConfig, opener: PortOpener) -> Self {
        let clock = ClockSync::new(cfg.clock_window);
        let backoff_ms = cfg.backoff_initial_ms;
        Self {
            cfg,
            opener,
            port: None,
            splitter: ReplySplitter::new(),
            unwrapper: TimestampUnwrapper::new(),
            clock,
            stats: Arc::new(UrgStats::default()),
            params: SensorParams::URG_04LX,
            version: VersionInfo::default(),
            pending: VecDeque::new(),
            last_good: Instant::now(),
            consecutive_errors: 0,
            backoff_ms,
            had_session: false,
        }
    }

    /// The shared counters.
    pub fn stats(&self) -> Arc<UrgStats> {
        self.stats.clone()
    }

    /// Identity of the connected sensor (empty before the first connection).
    pub fn version(&self) -> &VersionInfo {
        &self.version
    }

    /// Geometry of the connected sensor (datasheet values before the first connection).
    pub fn params(&self) -> &SensorParams {
        &self.params
    }

    /// Whether a session is open.
    pub fn is_connected(&self) -> bool {
        self.port.is_some()
    }

    fn port(&mut self) -> Result<&mut Box<dyn serialport::SerialPort>, UrgError> {
        self.port
            .as_mut()
            .ok_or_else(|| UrgError::Io(io::Error::new(io::ErrorKind::NotConnected, "no port")))
    }

    /// Reads once (up to the read timeout) and splits what arrived into replies.
    fn read_some(&mut self) -> Result<usize, UrgError> {
        let mut buf = [0u8; 4096];
        let n = match self.port()?.read(&mut buf) {
            Ok(0) => {
                return Err(UrgError::Io(io::Error::new(
                    io::ErrorKind::UnexpectedEof,
                    "port closed",
                )))
            }
            Ok(n) => n,
            Err(e)
                if e.kind() == io::ErrorKind::TimedOut || e.kind() == io::ErrorKind::WouldBlock =>
            {
                return Ok(0)
            }
            Err(e) if e.kind() == io::ErrorKind::Interrupted => return Ok(0),
            Err(e) => return Err(e.into()),
        };
        let mut replies = Vec::new();
        self.splitter.push(&buf[..n], |lines| replies.push(lines));
        for lines in replies {
            match parse_reply(&lines) {
                Ok(r) => self.pending.push_back(r),
                Err(_) => self.note_bad_scan(BadScan::Malformed),
            }
        }
        Ok(n)
    }

    /// Sends `cmd` and waits for the reply that echoes it, skipping anything else (stale stream
    /// data from before a reconnect).
    fn request(&mut self, cmd: &Command) -> Result<Reply, UrgError> {
        let bytes = cmd.encode();
        let echo = &bytes[..bytes.len() - 1];
        let port = self.port()?;
        port.write_all(&bytes)?;
        port.flush()?;
        let deadline = Instant::now() + Duration::from_millis(self.cfg.reply_timeout_ms);
        loop {
            while let Some(r) = self.pending.pop_front() {
                if r.echo == echo {
                    return Ok(r);
                }
            }
            if Instant::now() >= deadline {
                return Err(UrgError::NoReply(
                    String::from_utf8_lossy(echo).into_owned(),
                ));
            }
            self.read_some()?;
        }
    }

    /// Opens the port and brings the sensor to SCIP 2.0 with the laser on, reading VV and PP.
    /// With `stream`, starts the endless MD stream.
    pub fn connect(&mut self, stream: bool) -> Result<(), UrgError> {
        self.port = None;
        let port = (self.opener)(&self.cfg)?;
        let _ = port.clear(serialport::ClearBuffer::All);
        self.port = Some(port);
        self.splitter.clear();
        self.pending.clear();
        self.unwrapper.reset();
        self.clock.reset();
        let rs232 = self.cfg.is_rs232();
        let mut baud = self.cfg.baud;

        // Laser off (also stops a stream left running by a previous session). A sensor that
        // answers in SCIP 1.1 (one-character status) or not at all is switched to SCIP 2.0.
        let mut candidates = vec![self.cfg.baud];
        if rs232 {
            candidates.extend(self.cfg.baud_rates.iter().copied().filter(|&b| b != baud));
        }
        let mut in_scip2 = false;
        'rates: for &b in &candidates {
            if b != baud {
                self.port()?.set_baud_rate(b).map_err(io::Error::from)?;
                baud = b;
            }
            for _ in 0..2 {
                match self.request(&Command::LaserOff) {
                    Ok(r) if !r.status.is_scip1() => {
                        in_scip2 = true;
                        break 'rates;
                    }
                    Ok(_) | Err(UrgError::NoReply(_)) => {
                        tracing::info!("sensor not in SCIP 2.0 at {b} bit/s, sending SCIP2.0");
                        let _ = self.request(&Command::Scip2);
                    }
                    Err(e) => return Err(e),
                }
            }
        }
        if !in_scip2 {
            return Err(UrgError::NoReply(
                "QT (sensor silent at every bit rate)".into(),
            ));
        }

        let vv = self.request(&Command::Version)?;
        self.version = VersionInfo::parse(&vv)?;
        if !self.version.bad_sum_lines.is_empty() {
            UrgStats::inc(&self.stats.vv_sum_warnings);
            tracing::warn!(
                lines = ?self.version.bad_sum_lines,
                "VV reply has lines with a wrong sum (known URG-04LX firmware quirk); accepted"
            );
        }
        let pp = self.request(&Command::Parameters)?;
        self.params = SensorParams::parse(&pp)?;

        if rs232 {
            let mut rates = self.cfg.baud_rates.clone();
            rates.sort_unstable_by(|a, b| b.cmp(a));
            for b in rates.into_iter().filter(|&b| b > baud) {
                let r = self.request(&Command::SetBaud(b))?;
                if r.status.is_ok() || &r.status.code == b"03" {
                    self.port()?.set_baud_rate(b).map_err(io::Error::from)?;
                    baud = b;
                    tracing::info!("RS-232 link switched to {b} bit/s");
                    break;
                }
            }
        }
        self.stats.baud.store(baud as u64, Ordering::Relaxed);

        let bm = self.request(&Command::LaserOn)?;
        if !(bm.status.is_ok() || &bm.status.code == b"02") {
            return Err(ScipError::Status {
                command: "BM".into(),
                status: bm.status,
            }
            .into());
        }
        if stream {
            let md = self.request(&self.md_command())?;
            if !md.status.is_ok() {
                return Err(ScipError::Status {
                    command: md.echo_str(),
                    status: md.status,
                }
                .into());
            }
        }
        self.last_good = Instant::now();
        self.consecutive_errors = 0;
        tracing::info!(
            product = %self.version.product,
            serial = %self.version.serial,
            firmware = %self.version.firmware,
            steps = format!("{}..{}", self.params.amin, self.params.amax),
            "URG connected"
        );
        Ok(())
    }

    fn md_command(&self) -> Command {
        Command::Scan {
            kind: ScanKind::Md,
            start: self.params.amin as u16,
            end: self.params.amax as u16,
            cluster: 1,
            interval: 0,
            count: 0,
        }
    }

    /// One GD scan (for `dump`); the sensor must be connected without a stream.
    pub fn grab(&mut self) -> Result<UrgScan, UrgError> {
        let cmd = Command::Scan {
            kind: ScanKind::Gd,
            start: self.params.amin as u16,
            end: self.params.amax as u16,
            cluster: 1,
            interval: 0,
            count: 0,
        };
        let r = self.request(&cmd)?;
        let rx = monotonic_ns();
        let s = decode_scan(&r)?;
        if s.checksum_errors > 0 {
            return Err(ScipError::Checksum {
                command: r.echo_str(),
                line: 0,
            }
            .into());
        }
        Ok(self.make_scan(&s, rx))
    }

    fn make_scan(&mut self, s: &crate::scip::ScanReply, rx: u64) -> UrgScan {
        let sensor_ms = self.unwrapper.unwrap(s.timestamp_ms);
        let stamp_ns = self.clock.stamp(sensor_ms, rx);
        let p = &self.params;
        UrgScan {
            stamp_ns,
            received_ns: rx,
            sensor_ms,
            ranges_mm: s.ranges_mm.clone(),
            invalid: s.invalid,
            angle_min: p.step_angle(s.start as u32) as f32,
            angle_increment: (p.step_increment() * s.cluster as f64) as f32,
            range_min_m: (p.dmin_mm as f64 * 1e-3) as f32,
            range_max_m: (p.dmax_mm as f64 * 1e-3) as f32,
            scan_time_s: p.scan_period_s() as f32,
        }
    }

    fn note_bad_scan(&mut self, kind: BadScan) {
        let s = &self.stats;
        UrgStats::inc(match kind {
            BadScan::Checksum => &s.checksum_errors,
            BadScan::Malformed => &s.malformed,
            BadScan::Status => &s.status_errors,
        });
        UrgStats::inc(&s.dropped);
        self.consecutive_errors += 1;
    }

    /// Reads what the stream delivered within one read timeout and returns its good scans.
    pub fn poll(&mut self) -> Result<Vec<UrgScan>, UrgError> {
        self.read_some()?;
        let rx = monotonic_ns();
        let mut out = Vec::new();
        while let Some(r) = self.pending.pop_front() {
            if !r.answers(b"MD") {
                continue; // late reply to an earlier command
            }
            match decode_scan(&r) {
                Ok(s) if s.checksum_errors > 0 => self.note_bad_scan(BadScan::Checksum),
                Ok(s) if s.ranges_mm.len() > shared_types::SCAN_CAPACITY => {
                    self.note_bad_scan(BadScan::Malformed)
                }
                Ok(s) => {
                    self.consecutive_errors = 0;
                    self.last_good = Instant::now();
                    self.backoff_ms = self.cfg.backoff_initial_ms;
                    UrgStats::inc(&self.stats.scans);
                    out.push(self.make_scan(&s, rx));
                }
                Err(ScipError::Status { status, .. }) if status.is_ok() => {} // the MD ack
                Err(ScipError::Status { status, .. }) => {
                    tracing::warn!("sensor status {status}");
                    self.note_bad_scan(BadScan::Status)
                }
                Err(_) => self.note_bad_scan(BadScan::Malformed),
            }
        }
        if self.consecutive_errors >= self.cfg.max_consecutive_errors {
            return Err(UrgError::TooManyErrors(self.consecutive_errors));
        }
        let silent = self.last_good.elapsed();
        if silent > Duration::from_millis(self.cfg.scan_timeout_ms) {
            UrgStats::inc(&self.stats.timeouts);
            return Err(UrgError::Silent(silent.as_millis() as u64));
        }
        Ok(out)
    }

    /// Runs until `stop` is set: connects, streams, reconnects with back-off, and calls
    /// `on_scan` for every good scan. Never returns an error: every failure is logged, counted
    /// and followed by a reconnect.
    pub fn run(&mut self, stop: &AtomicBool, mut on_scan: impl FnMut(UrgScan)) {
        while !stop.load(Ordering::Relaxed) {
            if self.port.is_none() {
                match self.connect(true) {
                    Ok(()) => {
                        if self.had_session {
                            UrgStats::inc(&self.stats.reconnects);
                        }
                        self.had_session = true;
                    }
                    Err(e) => {
                        self.port = None;
                        UrgStats::inc(&self.stats.connect_failures);
                        tracing::warn!(
                            "URG connect failed: {e}; retrying in {} ms",
                            self.backoff_ms
                        );
                        sleep_unless_stopped(Duration::from_millis(self.backoff_ms), stop);
                        self.backoff_ms = (self.backoff_ms * 2).min(self.cfg.backoff_max_ms);
                        continue;
                    }
                }
            }
            match self.poll() {
                Ok(scans) => scans.into_iter().for_each(&mut on_scan),
                Err(e) => {
                    if matches!(e, UrgError::Io(_)) {
                        UrgStats::inc(&self.stats.io_errors);
                    }
                    tracing::warn!("URG session lost: {e}; reconnecting");
                    self.port = None;
                }
            }
        }
        // Best effort: leave the laser off.
        if self.port.is_some() {
            let _ = self.port().and_then(|p| {
                p.write_all(&Command::LaserOff.encode())
                    .map_err(UrgError::from)
            });
        }
    }
}

#[derive(Clone, Copy)]
enum BadScan {
    Checksum,
    Malformed,
    Status,
}

fn sleep_unless_stopped(d: Duration, stop: &AtomicBool) {
    let end = Instant::now() + d;
    while !stop.load(Ordering::Relaxed) {
        let now = Instant::now();
        if now >= end {
            return;
        }
        std::thread::sleep((end - now).min(Duration::from_millis(20)));
    }
}

#[cfg(test)]
mod tests;
