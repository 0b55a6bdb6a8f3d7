//! Laser sensor service of the wheelchair: publishes `LaserScan` on `topics::SCAN` at 10 Hz from
//! one of three backends.
//!
//! * `urg` ([`urg`], on [`scip`]): a Hokuyo URG-04LX over USB or RS-232, SCIP 2.0, MD stream,
//!   sensor timestamps mapped to host `CLOCK_MONOTONIC`, bad scans dropped and counted,
//!   reconnection with back-off.
//! * `sim` ([`sim`]): ray casting in the world map at the true pose (`topics::TRUTH_POSE` from
//!   `wheelchair-world`), with the URG-04LX geometry, noise and invalid beams, seeded.
//! * `replay` ([`replay`]): CARMEN logs (plain or gzip) and BreezySLAM `.dat` logs at the
//!   recorded pace (or faster), also publishing `Odometry` on `topics::ODOMETRY` where the log
//!   has it.
//!
//! Every `LaserScan` fills `angle_min`, `angle_increment`, `range_min_m`, `range_max_m`,
//! `scan_time_s`, `count`, and its header stamp is the measurement time.
//!
//! Run: `wheelchair-sensor run [--config FILE] [--backend urg[:DEVICE]|sim|replay:LOG]`; check a
//! config: `wheelchair-sensor check-config --config FILE`; read a sensor once:
//! `wheelchair-sensor dump --port /dev/ttyACM0`; decode a capture of reply bytes:
//! `wheelchair-sensor check FILE --json`. Configuration: section `[sensor]` with `[sensor.urg]`,
//! `[sensor.sim]`, `[sensor.replay]` (see `services/sensor/config.toml`).
//!
//! Health counters (`health/sensor`), the same slots for every backend:
//!
//! | slot | meaning |
//! |---|---|
//! | 0 | scans published |
//! | 1 | urg: scans dropped for a checksum error |
//! | 2 | scans dropped: urg any bad scan (checksum, malformed, error status); sim ticks without a fresh true pose |
//! | 3 | urg: reconnects after a lost session; replay: completed passes through the log |
//! | 4 | urg: scan timeouts (no good scan for `scan_timeout_ms`); sim: times the true pose went stale |
//! | 5 | urg: serial I/O errors (device vanished) |
//! | 6 | replay: odometry messages published; urg: malformed scans |
//! | 7 | urg: failed connection attempts |
//!
//! [`service`] holds what the service does around the backends (config checks, backend
//! selection, each loop's state and Health report, the `dump` and `check` commands); `main.rs`
//! only moves messages between the topics and it.
//!
//! `Health::errors` is the sum of the error counters (slots 2, 4, 5, 7 for urg; 2 for sim).

pub mod emulator;
pub mod replay;
pub mod scip;
pub mod service;
pub mod sim;
pub mod urg;

use serde::Deserialize;

/// Health counter slots, see the crate doc.
pub mod counters {
    /// Scans published.
    pub const SCANS: usize = 0;
    /// URG scans dropped for a checksum error.
    pub const CHECKSUM_ERRORS: usize = 1;
    /// Scans dropped (any reason).
    pub const DROPPED: usize = 2;
    /// URG reconnects; replay passes.
    pub const RECONNECTS: usize = 3;
    /// URG scan timeouts; sim stale-pose events.
    pub const TIMEOUTS: usize = 4;
    /// URG serial I/O errors.
    pub const IO_ERRORS: usize = 5;
    /// Replay odometry published; URG malformed scans.
    pub const ODOMETRY_OR_MALFORMED: usize = 6;
    /// URG failed connection attempts.
    pub const CONNECT_FAILURES: usize = 7;
}

/// The `[sensor]` section.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SensorConfig {
    /// Backend: `urg`, `sim` or `replay` (`--backend` overrides). Default `sim`.
    pub backend: String,
    /// `[sensor.urg]`: the real sensor.
    pub urg: urg::UrgConfig,
    /// `[sensor.sim]`: the simulated laser.
    pub sim: sim::SimConfig,
    /// `[sensor.replay]`: log replay.
    pub replay: replay::ReplayConfig,
}

impl Default for SensorConfig {
    fn default() -> Self {
        Self {
            backend: "sim".into(),
            urg: urg::UrgConfig::default(),
            sim: sim::SimConfig::default(),
            replay: replay::ReplayConfig::default(),
        }
    }
}

/// A backend choice with its argument, from `--backend NAME[:ARG]` or the config.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Backend {
    /// The real sensor, optionally on another device than the config's.
    Urg(Option<String>),
    /// The simulated laser.
    Sim,
    /// Log replay, optionally of another log than the config's.
    Replay(Option<String>),
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        let (name, arg) = match s.split_once(':') {
            Some((n, a)) => (n, Some(a.to_string()).filter(|a| !a.is_empty())),
            None => (s, None),
        };
        match (name, arg) {
            ("urg", a) => Ok(Self::Urg(a)),
            ("sim", None) => Ok(Self::Sim),
            ("sim", Some(_)) => Err("backend sim takes no argument".into()),
            ("replay", a) => Ok(Self::Replay(a)),
            _ => Err(format!(
                "unknown backend {s:?}: use urg[:DEVICE], sim or replay:LOG"
            )),
        }
    }
}

/// Summary of a decoded capture, as `wheelchair-sensor check --json` prints it.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct CaptureCheck {
    /// The command the reply echoes (e.g. `GD0044072501`).
    pub command: String,
    /// Characters per range (2 or 3).
    pub encoding_chars: usize,
    /// Ranges decoded.
    pub ranges: usize,
    /// Ranges that are error codes (< 20 mm).
    pub invalid: u32,
    /// Lines whose sum did not match.
    pub checksum_errors: u32,
    /// Sensor timestamp, ms (24-bit).
    pub timestamp_ms: u32,
}

/// Decodes the first scan reply in `bytes` (a capture of what a URG sent).
pub fn check_capture(bytes: &[u8]) -> Result<CaptureCheck, scip::ScipError> {
    let mut replies = Vec::new();
    let mut s = scip::ReplySplitter::new();
    s.push(bytes, |r| replies.push(r));
    if s.is_mid_reply() {
        // A capture may lack the final empty line.
        s.push(b"\n\n", |r| replies.push(r));
    }
    let mut last_err = scip::ScipError::Truncated("no reply in the capture");
    for lines in replies {
        match scip::parse_reply(&lines).and_then(|r| scip::decode_scan(&r)) {
            Ok(scan) => {
                return Ok(CaptureCheck {
                    command: String::from_utf8_lossy(&lines[0]).into_owned(),
                    encoding_chars: scan.kind.encoding_chars(),
                    ranges: scan.ranges_mm.len(),
                    invalid: scan.invalid,
                    checksum_errors: scan.checksum_errors,
                    timestamp_ms: scan.timestamp_ms,
                })
            }
            Err(e) => last_err = e,
        }
    }
    Err(last_err)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backends_parse() {
        assert_eq!("sim".parse::<Backend>(), Ok(Backend::Sim));
        assert_eq!("urg".parse::<Backend>(), Ok(Backend::Urg(None)));
        assert_eq!(
            "urg:/dev/ttyACM1".parse::<Backend>(),
            Ok(Backend::Urg(Some("/dev/ttyACM1".into())))
        );
        assert_eq!(
            "replay:a.log".parse::<Backend>(),
            Ok(Backend::Replay(Some("a.log".into())))
        );
        assert!("laser".parse::<Backend>().is_err());
    }

    #[test]
    fn capture_check_reports_the_real_scan() {
        let bytes = std::fs::read(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/data/urg04lx_gd_scan.bin"
        ))
        .unwrap();
        let c = check_capture(&bytes).unwrap();
        assert_eq!(
            c,
            CaptureCheck {
                command: "GD0044072501".into(),
                encoding_chars: 3,
                ranges: 682,
                invalid: 0,
                checksum_errors: 0,
                timestamp_ms: 4_106_836,
            }
        );
    }

    #[test]
    fn config_fragment_parses_and_unknown_keys_fail() {
        let text =
            std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config.toml")).unwrap();
        let c: SensorConfig = wheelchair_runtime::config::parse_section(&text, "sensor").unwrap();
        assert_eq!(
            c,
            SensorConfig {
                sim: sim::SimConfig {
                    map: c.sim.map.clone(),
                    ..Default::default()
                },
                replay: replay::ReplayConfig {
                    log: c.replay.log.clone(),
                    ..Default::default()
                },
                ..SensorConfig::default()
            },
            "the fragment documents the defaults"
        );
        let e = wheelchair_runtime::config::parse_section::<SensorConfig>(
            "[sensor.urg]\nbaudrate = 1\n",
            "sensor",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("baudrate"), "{e}");
    }
}
