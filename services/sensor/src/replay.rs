//! Replay of recorded laser logs: CARMEN text logs (`FLASER` and `ODOM` lines, plain or gzip)
//! and the BreezySLAM `.dat` format (URG-04LX scans with wheel encoder ticks).
//!
//! [`RecordedLog::load`] reads a whole log into time-ordered [`LogRecord`]s; [`Replayer`] hands
//! them out at the recorded pace scaled by a speed factor (speed 0: no pacing), optionally
//! looping, driven by a clock the caller passes in (so tests run on a virtual clock).
//!
//! CARMEN: `FLASER n r1..rn x y theta odom_x odom_y odom_theta timestamp host logger_timestamp`
//! (ranges in metres, 180 beams over 180 degrees for the Intel log) and
//! `ODOM x y theta tv rv accel timestamp host logger_timestamp`; lines starting with `#`,
//! `PARAM` or anything else carry no measurement and are skipped. The `timestamp` field (the
//! sensor-side time) is used.
//!
//! BreezySLAM `.dat`: one scan a line; field 0 time in microseconds, fields 2 and 3 cumulative
//! left and right encoder ticks, fields 24..705 the 682 ranges in mm (the last token is not a
//! range); values below 20 mm are error codes. Odometry is dead-reckoned from the ticks with the
//! publishers' constants (configurable, see [`ReplayConfig`]).

use serde::Deserialize;
use shared_types::carmen;
use shared_types::{LaserScan, Odometry, SCAN_CAPACITY};
use std::io::BufRead;
use std::path::Path;

/// `[sensor.replay]` configuration.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ReplayConfig {
    /// Log to replay, relative to the config file (`--backend replay:LOG` overrides). Default "".
    pub log: String,
    /// Pace factor: 1 = recorded pace, 2 = twice as fast, 0 = no pacing. Default 1.
    pub speed: f64,
    /// Start again from the beginning at the end of the log. Default false.
    pub r#loop: bool,
    /// With speed 0, the gap between two records, ms (the publisher cannot see its consumers'
    /// queues, so this bounds the rate). Default 2.
    pub fast_gap_ms: f64,
    /// CARMEN `FLASER`: field of view, degrees; the beams' angles follow the shared rule
    /// ([`shared_types::carmen::beam_angles`]: first at -fov/2). Default 180.
    pub carmen_fov_deg: f64,
    /// CARMEN: longest valid range, m (the Intel log's SICK reports 81.83 m for no return).
    /// Default 50.
    pub carmen_range_max_m: f64,
    /// `.dat`: longest valid range, m (the data's publishers treated 4000 mm and beyond as no
    /// detection). Default 4.0.
    pub dat_range_max_m: f64,
    /// `.dat`: encoder ticks per wheel revolution (wheel degrees = ticks x 180 / 2000).
    /// Default 4000.
    pub dat_ticks_per_rev: f64,
    /// `.dat`: forward travel per radian of (left + right) wheel angle, m (77 mm).
    /// Default 0.077.
    pub dat_forward_m_per_rad: f64,
    /// `.dat`: heading change per unit of (right - left) wheel angle (77 / 165). Default 0.4667.
    pub dat_heading_gain: f64,
    /// `.dat`: added to each odometry reading's time, s. The encoders on a line appear to
    /// lead its scan by about 0.1-0.15 s (see the test on the scans' rotation). Default 0.
    pub dat_odometry_shift_s: f64,
}

impl Default for ReplayConfig {
    fn default() -> Self {
        Self {
            log: String::new(),
            speed: 1.0,
            r#loop: false,
            fast_gap_ms: 2.0,
            carmen_fov_deg: 180.0,
            carmen_range_max_m: 50.0,
            dat_range_max_m: 4.0,
            dat_ticks_per_rev: 4000.0,
            dat_forward_m_per_rad: 0.077,
            dat_heading_gain: 77.0 / 165.0,
            dat_odometry_shift_s: 0.0,
        }
    }
}

impl ReplayConfig {
    /// Checks the ranges serde cannot (a NaN gap, a negative pace, a field of view of 0).
    /// `Err((key, why))`.
    pub fn validate(&self) -> Result<(), (&'static str, String)> {
        let check = |key: &'static str, v: f64, ok: bool, why: &str| {
            if v.is_finite() && ok {
                Ok(())
            } else {
                Err((key, format!("{v}: {why}")))
            }
        };
        check(
            "speed",
            self.speed,
            self.speed >= 0.0 && self.speed <= 1000.0,
            "must be in [0, 1000]",
        )?;
        check(
            "fast_gap_ms",
            self.fast_gap_ms,
            (0.1..=1000.0).contains(&self.fast_gap_ms),
            "must be in [0.1, 1000] ms",
        )?;
        check(
            "carmen_fov_deg",
            self.carmen_fov_deg,
            self.carmen_fov_deg > 0.0 && self.carmen_fov_deg <= 360.0,
            "must be in (0, 360]",
        )?;
        for (key, v) in [
            ("carmen_range_max_m", self.carmen_range_max_m),
            ("dat_range_max_m", self.dat_range_max_m),
            ("dat_ticks_per_rev", self.dat_ticks_per_rev),
            ("dat_forward_m_per_rad", self.dat_forward_m_per_rad),
            ("dat_heading_gain", self.dat_heading_gain),
        ] {
            check(key, v, v > 0.0, "must be positive")?;
        }
        check(
            "dat_odometry_shift_s",
            self.dat_odometry_shift_s,
            self.dat_odometry_shift_s.abs() <= 10.0,
            "must be within ±10 s",
        )?;
        Ok(())
    }
}

/// Errors reading a log.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The log.
        path: String,
        /// The OS error.
        source: std::io::Error,
    },
    /// A measurement line could not be parsed.
    #[error("{path}:{line}: {reason}")]
    Parse {
        /// The log.
        path: String,
        /// 1-based line number.
        line: usize,
        /// What was wrong.
        reason: String,
    },
    /// The log holds no scan.
    #[error("{0}: no laser scan in the log")]
    Empty(String),
}

/// One recorded scan.
#[derive(Clone, Debug, PartialEq)]
pub struct LogScan {
    /// Recorded time, s.
    pub time_s: f64,
    /// Ranges, mm ([`shared_types::RANGE_INVALID`] for error codes).
    pub ranges_mm: Vec<u16>,
    /// Angle of beam 0, rad.
    pub angle_min: f32,
    /// Angle between beams, rad.
    pub angle_increment: f32,
    /// Shortest valid range, m.
    pub range_min_m: f32,
    /// Longest valid range, m.
    pub range_max_m: f32,
    /// Scan period, s.
    pub scan_time_s: f32,
}

impl LogScan {
    /// Fills a [`LaserScan`] (not the header, which the publisher stamps).
    pub fn fill(&self, msg: &mut LaserScan) {
        let n = self.ranges_mm.len().min(SCAN_CAPACITY);
        msg.ranges_mm[..n].copy_from_slice(&self.ranges_mm[..n]);
        msg.count = n as u32;
        msg.angle_min = self.angle_min;
        msg.angle_increment = self.angle_increment;
        msg.range_min_m = self.range_min_m;
        msg.range_max_m = self.range_max_m;
        msg.scan_time_s = self.scan_time_s;
    }
}

/// One recorded odometry reading.
#[derive(Clone, Debug, PartialEq)]
pub struct LogOdom {
    /// Recorded time, s.
    pub time_s: f64,
    /// Pose in the odom frame, m and rad.
    pub x: f64,
    /// See `x`.
    pub y: f64,
    /// See `x`.
    pub theta: f64,
    /// Linear velocity, m/s.
    pub v: f64,
    /// Angular velocity, rad/s.
    pub omega: f64,
    /// Accumulated wheel angles (left, right), rad (0 where the log has none).
    pub wheel_angle: [f64; 2],
}

impl LogOdom {
    /// Fills an [`Odometry`] (not the header).
    pub fn fill(&self, msg: &mut Odometry) {
        msg.x = self.x;
        msg.y = self.y;
        msg.theta = self.theta;
        msg.v = self.v;
        msg.omega = self.omega;
        msg.wheel_angle = self.wheel_angle;
    }
}

/// A measurement from a log.
#[derive(Clone, Debug, PartialEq)]
pub enum LogRecord {
    /// A laser scan.
    Scan(LogScan),
    /// An odometry reading.
    Odom(LogOdom),
}

impl LogRecord {
    /// Recorded time, s.
    pub fn time_s(&self) -> f64 {
        match self {
            Self::Scan(s) => s.time_s,
            Self::Odom(o) => o.time_s,
        }
    }
}

/// A whole log, in time order.
#[derive(Clone, Debug, Default)]
pub struct RecordedLog {
    /// The records, sorted by time (stable: file order among equal times).
    pub records: Vec<LogRecord>,
}

impl RecordedLog {
    /// Loads a log: `.dat` files as BreezySLAM, anything else as CARMEN (gzip detected by its
    /// magic bytes).
    pub fn load(path: &Path, cfg: &ReplayConfig) -> Result<Self, ReplayError> {
        let name = path.display().to_string();
        let reader = carmen::open(path).map_err(|e| match e {
            carmen::CarmenError::Io { source, .. } => ReplayError::Io {
                path: name.clone(),
                source,
            },
            other => ReplayError::Parse {
                path: name.clone(),
                line: 0,
                reason: other.to_string(),
            },
        })?;
        let log = if path.extension().is_some_and(|e| e == "dat") {
            Self::parse_dat(reader, cfg, &name)?
        } else {
            Self::parse_carmen(reader, cfg, &name)?
        };
        if log.scan_count() == 0 {
            return Err(ReplayError::Empty(name));
        }
        Ok(log)
    }

    /// Parses a CARMEN log.
    pub fn parse_carmen(
        reader: impl BufRead,
        cfg: &ReplayConfig,
        name: &str,
    ) -> Result<Self, ReplayError> {
        let mut records = Vec::new();
        for (k, line) in reader.lines().enumerate() {
            let line = line.map_err(|source| ReplayError::Io {
                path: name.into(),
                source,
            })?;
            let perr = |reason: &str| ReplayError::Parse {
                path: name.into(),
                line: k + 1,
                reason: reason.into(),
            };
            match carmen::parse_line(&line).map_err(|r| perr(&r))? {
                Some(carmen::Record::Flaser(f)) => {
                    let ranges_mm = f
                        .ranges_m
                        .iter()
                        .map(|&r| ((r as f64 * 1000.0).round().clamp(0.0, u16::MAX as f64)) as u16)
                        .collect();
                    let (angle_min, step) =
                        carmen::beam_angles(f.ranges_m.len(), cfg.carmen_fov_deg.to_radians());
                    records.push(LogRecord::Scan(LogScan {
                        time_s: f.timestamp_s,
                        ranges_mm,
                        angle_min: angle_min as f32,
                        angle_increment: step as f32,
                        range_min_m: 0.0,
                        range_max_m: cfg.carmen_range_max_m as f32,
                        scan_time_s: 0.0,
                    }));
                }
                Some(carmen::Record::Odom(o)) => {
                    records.push(LogRecord::Odom(LogOdom {
                        x: o.pose[0],
                        y: o.pose[1],
                        theta: o.pose[2],
                        v: o.tv,
                        omega: o.rv,
                        time_s: o.timestamp_s,
                        wheel_angle: [0.0; 2],
                    }));
                }
                None => {}
            }
        }
        records.sort_by(|a, b| a.time_s().total_cmp(&b.time_s()));
        let mut log = Self { records };
        log.fill_scan_times();
        Ok(log)
    }

    /// Parses a BreezySLAM `.dat` log, dead-reckoning odometry from the encoder ticks.
    pub fn parse_dat(
        reader: impl BufRead,
        cfg: &ReplayConfig,
        name: &str,
    ) -> Result<Self, ReplayError> {
        const FIRST_RANGE: usize = 24;
        const BEAMS: usize = 682;
        let step = std::f64::consts::TAU / 1024.0;
        let mut records = Vec::new();
        let mut pose = (0.0f64, 0.0f64, 0.0f64);
        let mut prev: Option<(f64, [f64; 2])> = None;
        let rad_per_tick = std::f64::consts::TAU / cfg.dat_ticks_per_rev;
        for (k, line) in reader.lines().enumerate() {
            let line = line.map_err(|source| ReplayError::Io {
                path: name.into(),
                source,
            })?;
            let f: Vec<&str> = line.split_whitespace().collect();
            if f.is_empty() {
                continue;
            }
            let perr = |reason: String| ReplayError::Parse {
                path: name.into(),
                line: k + 1,
                reason,
            };
            if f.len() < FIRST_RANGE + BEAMS {
                return Err(perr(format!(
                    "{} fields, a scan line needs {}",
                    f.len(),
                    FIRST_RANGE + BEAMS
                )));
            }
            let num = |i: usize| -> Result<f64, ReplayError> {
                f[i].parse::<f64>()
                    .ok()
                    .filter(|v| v.is_finite())
                    .ok_or_else(|| perr(format!("field {i} is not a number")))
            };
            let time_s = num(0)? * 1e-6;
            let wheels = [num(2)? * rad_per_tick, num(3)? * rad_per_tick];
            let mut ranges_mm = Vec::with_capacity(BEAMS);
            for i in 0..BEAMS {
                let r = num(FIRST_RANGE + i)?;
                ranges_mm.push(crate::scip::range_from_raw(r.clamp(0.0, 1e6) as u32));
            }
            let (v, omega) = match prev {
                Some((t0, w0)) => {
                    let (dl, dr) = (wheels[0] - w0[0], wheels[1] - w0[1]);
                    let ds = cfg.dat_forward_m_per_rad * (dl + dr);
                    let dth = cfg.dat_heading_gain * (dr - dl);
                    // midpoint integration of the unicycle
                    let mid = pose.2 + dth / 2.0;
                    pose.0 += ds * mid.cos();
                    pose.1 += ds * mid.sin();
                    pose.2 += dth;
                    let dt = time_s - t0;
                    if dt > 0.0 {
                        (ds / dt, dth / dt)
                    } else {
                        (0.0, 0.0)
                    }
                }
                None => (0.0, 0.0),
            };
            prev = Some((time_s, wheels));
            records.push(LogRecord::Odom(LogOdom {
                time_s: time_s + cfg.dat_odometry_shift_s,
                x: pose.0,
                y: pose.1,
                theta: pose.2,
                v,
                omega,
                wheel_angle: wheels,
            }));
            records.push(LogRecord::Scan(LogScan {
                time_s,
                ranges_mm,
                angle_min: ((44.0 - 384.0) * step) as f32,
                angle_increment: step as f32,
                range_min_m: 0.02,
                range_max_m: cfg.dat_range_max_m as f32,
                scan_time_s: 0.1,
            }));
        }
        if cfg.dat_odometry_shift_s != 0.0 {
            records.sort_by(|a, b| a.time_s().total_cmp(&b.time_s()));
        }
        Ok(Self { records })
    }

    /// Sets each scan's `scan_time_s` to the median spacing of the log's scans (CARMEN does
    /// not record it).
    fn fill_scan_times(&mut self) {
        let times: Vec<f64> = self.scans().map(|s| s.time_s).collect();
        let mut d: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
        if d.is_empty() {
            return;
        }
        d.sort_by(f64::total_cmp);
        let median = d[d.len() / 2] as f32;
        for r in &mut self.records {
            if let LogRecord::Scan(s) = r {
                s.scan_time_s = median;
            }
        }
    }

    /// The scans, in order.
    pub fn scans(&self) -> impl Iterator<Item = &LogScan> {
        self.records.iter().filter_map(|r| match r {
            LogRecord::Scan(s) => Some(s),
            _ => None,
        })
    }

    /// Number of scans.
    pub fn scan_count(&self) -> usize {
        self.scans().count()
    }

    /// Number of odometry readings.
    pub fn odom_count(&self) -> usize {
        self.records.len() - self.scan_count()
    }

    /// Time from the first to the last record, s.
    pub fn duration_s(&self) -> f64 {
        match (self.records.first(), self.records.last()) {
            (Some(a), Some(b)) => b.time_s() - a.time_s(),
            _ => 0.0,
        }
    }
}

/// Hands out a log's records at the recorded pace on a caller-supplied clock.
///
/// Record `k` is due at `start + (t_k - t_0) / speed` (host ns); with speed 0 one record is
/// due every `fast_gap_ms`. With `looped`, the log starts again one median scan period after
/// its last record, forever.
#[derive(Debug)]
pub struct Replayer {
    log: RecordedLog,
    speed: f64,
    looped: bool,
    fast_gap_ns: u64,
    next: usize,
    start_ns: Option<u64>,
    /// Host time of the previous fast (speed 0) record.
    last_fast_ns: u64,
    /// Completed passes through the log.
    pub passes: u64,
    /// Records handed out.
    pub emitted: u64,
}

impl Replayer {
    /// A replayer over `log`; the first call to [`Replayer::next_due`] starts the clock.
    pub fn new(log: RecordedLog, speed: f64, looped: bool, fast_gap_ms: f64) -> Self {
        Self {
            log,
            speed: speed.max(0.0),
            looped,
            fast_gap_ns: (fast_gap_ms.max(0.0) * 1e6) as u64,
            next: 0,
            start_ns: None,
            last_fast_ns: 0,
            passes: 0,
            emitted: 0,
        }
    }

    /// The log.
    pub fn log(&self) -> &RecordedLog {
        &self.log
    }

    /// Whether every record has been handed out (never, when looping).
    pub fn finished(&self) -> bool {
        !self.looped && self.next >= self.log.records.len()
    }

    fn t0(&self) -> f64 {
        self.log.records.first().map_or(0.0, |r| r.time_s())
    }

    fn pass_length_s(&self) -> f64 {
        let period = self.log.scans().next().map_or(0.1, |s| {
            if s.scan_time_s > 0.0 {
                s.scan_time_s as f64
            } else {
                0.1
            }
        });
        self.log.duration_s() + period
    }

    /// Host time at which record `k` of the current pass is due.
    fn due_ns(&self, k: usize) -> u64 {
        let start = self.start_ns.unwrap_or(0);
        if self.speed == 0.0 {
            return self.last_fast_ns + self.fast_gap_ns;
        }
        let rel =
            self.log.records[k].time_s() - self.t0() + self.passes as f64 * self.pass_length_s();
        start + (rel.max(0.0) / self.speed * 1e9) as u64
    }

    /// The next record if it is due at `now_ns`, with the host time it was due (use it as the
    /// header stamp: it keeps the recorded spacing whatever the wake-up jitter).
    pub fn next_due(&mut self, now_ns: u64) -> Option<(LogRecord, u64)> {
        if self.start_ns.is_none() {
            self.start_ns = Some(now_ns);
            self.last_fast_ns = now_ns.saturating_sub(self.fast_gap_ns);
        }
        if self.next >= self.log.records.len() {
            if !self.looped || self.log.records.is_empty() {
                return None;
            }
            self.next = 0;
            self.passes += 1;
        }
        let due = self.due_ns(self.next);
        if due > now_ns {
            return None;
        }
        let rec = self.log.records[self.next].clone();
        self.next += 1;
        self.emitted += 1;
        if self.speed == 0.0 {
            self.last_fast_ns = now_ns;
            return Some((rec, now_ns));
        }
        Some((rec, due))
    }

    /// Host time the next record is due (`None` when finished), for sleeping until then.
    pub fn next_wake_ns(&self) -> Option<u64> {
        if self.finished() || self.log.records.is_empty() {
            return None;
        }
        self.start_ns?;
        if self.next >= self.log.records.len() {
            return Some(self.start_ns.unwrap_or(0)); // loop restart is due now-ish
        }
        Some(self.due_ns(self.next))
    }
}

#[cfg(test)]
mod tests;
