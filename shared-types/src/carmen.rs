//! The one reader of CARMEN text logs (`FLASER` and `ODOM` lines, plain or gzip), used by the
//! mapper (maps from corrected logs), the localizer (offline evaluation) and the sensor's replay.
//!
//! `FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp`:
//! `n` ranges in metres, the laser's pose (the corrected trajectory in `*-corrected` logs), the
//! robot's raw odometry, time stamps. `ODOM x y theta tv rv accel ipc_timestamp host
//! logger_timestamp`. Lines of any other type (`#`, `PARAM`, ...) carry no measurement and are
//! skipped. A file is gzip when it starts with gzip's magic bytes, whatever its name.
//!
//! CARMEN does not store the beams' angles. [`beam_angles`] is the one rule every reader uses:
//! the beams are `fov / (n - 1)` apart from `-fov / 2` to `+fov / 2`, both ends included, for
//! an odd count (181, 361: 1 or 0.5 degree steps), and `fov / n` apart from `-fov / 2` for an
//! even count (180, 360: the same steps, the last beam one step short of `+fov / 2`). It is
//! chosen by measurement: projected from their corrected poses, the endpoints of each of the
//! four logs in `tests/data` hit the fewest distinct 5 cm cells (the sharpest walls) with this
//! rule, 7-12 % fewer than with the other uniform rule for that log's count
//! (`cargo run --release -p shared-types --example beam_rule`: Intel 180 beams 26 436 cells
//! against 28 665, Freiburg 101 360 beams 15 048 against 17 130, Seattle 361 beams 9 490
//! against 10 199, Orebro 181 beams 17 979 against 19 471).

use crate::msg::{LaserScan, RANGE_INVALID, SCAN_CAPACITY};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// Readings at or above this are "no return" (the SICK LMS's 81.83 m code; nothing real in an
/// indoor log is that far), m.
pub const NO_RETURN_M: f32 = 50.0;

/// The field of view CARMEN logs of these robots sweep (their SICK LMS), degrees.
pub const DEFAULT_FOV_DEG: f64 = 180.0;

/// One `FLASER` record.
#[derive(Clone, Debug, PartialEq)]
pub struct Flaser {
    /// Ranges, m, in beam order (counter-clockwise).
    pub ranges_m: Vec<f32>,
    /// The laser's pose `[x m, y m, theta rad]` (the reference pose in a corrected log).
    pub pose: [f64; 3],
    /// The robot's raw odometry pose when the scan was taken.
    pub odom: [f64; 3],
    /// `ipc_timestamp`, s.
    pub timestamp_s: f64,
}

/// One `ODOM` record.
#[derive(Clone, Debug, PartialEq)]
pub struct Odom {
    /// Odometry pose `[x m, y m, theta rad]`.
    pub pose: [f64; 3],
    /// Translational velocity, m/s.
    pub tv: f64,
    /// Rotational velocity, rad/s.
    pub rv: f64,
    /// `ipc_timestamp`, s.
    pub timestamp_s: f64,
}

/// A measurement line of a log.
#[derive(Clone, Debug, PartialEq)]
pub enum Record {
    Flaser(Flaser),
    Odom(Odom),
}

/// Errors reading a log; each names the file (and the line).
#[derive(Debug, thiserror::Error)]
pub enum CarmenError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {reason}")]
    Parse {
        path: PathBuf,
        line: usize,
        reason: String,
    },
}

/// The first beam's angle and the step between beams, rad, for `n` beams over `fov_rad` (see
/// the module documentation for why odd and even counts differ).
pub fn beam_angles(n: usize, fov_rad: f64) -> (f64, f64) {
    let step = if n % 2 == 1 && n > 1 {
        fov_rad / (n - 1) as f64
    } else {
        fov_rad / n.max(1) as f64
    };
    (-fov_rad / 2.0, step)
}

impl Flaser {
    /// The record as a wire [`LaserScan`] in the laser frame over `fov_rad` (ranges in mm,
    /// saturating; 0 or negative reads as invalid, [`NO_RETURN_M`] or more as no return, `u16::MAX`).
    pub fn to_scan(&self, fov_rad: f64) -> LaserScan {
        let mut s: LaserScan = bytemuck::Zeroable::zeroed();
        let n = self.ranges_m.len().min(SCAN_CAPACITY);
        let (angle_min, step) = beam_angles(self.ranges_m.len(), fov_rad);
        s.count = n as u32;
        s.angle_min = angle_min as f32;
        s.angle_increment = step as f32;
        s.range_min_m = 0.01;
        s.range_max_m = NO_RETURN_M;
        s.header.stamp_ns = (self.timestamp_s.max(0.0) * 1e9) as u64;
        for (d, &r) in s.ranges_mm.iter_mut().zip(&self.ranges_m) {
            *d = if r.is_nan() || r <= 0.0 {
                RANGE_INVALID
            } else if r >= NO_RETURN_M {
                u16::MAX
            } else {
                (r * 1000.0).round().min(u16::MAX as f32) as u16
            };
        }
        s
    }
}

/// Parses one line: `Ok(None)` for a line that is not a measurement.
pub fn parse_line(line: &str) -> Result<Option<Record>, String> {
    let f: Vec<&str> = line.split_ascii_whitespace().collect();
    let num = |i: usize, what: &str| -> Result<f64, String> {
        let s = f
            .get(i)
            .ok_or_else(|| format!("missing {what} (field {i})"))?;
        s.parse::<f64>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("{what} (field {i}) {s:?} is not a number"))
    };
    match f.first().copied() {
        Some("FLASER") => {
            let n = num(1, "beam count")?;
            if !(1.0..=SCAN_CAPACITY as f64).contains(&n) || n.fract() != 0.0 {
                return Err(format!("beam count {n} is not in 1..={SCAN_CAPACITY}"));
            }
            let n = n as usize;
            let ranges_m = (0..n)
                .map(|i| num(2 + i, "range").map(|r| r as f32))
                .collect::<Result<Vec<_>, _>>()?;
            let b = 2 + n;
            Ok(Some(Record::Flaser(Flaser {
                ranges_m,
                pose: [num(b, "x")?, num(b + 1, "y")?, num(b + 2, "theta")?],
                odom: [
                    num(b + 3, "odom_x")?,
                    num(b + 4, "odom_y")?,
                    num(b + 5, "odom_theta")?,
                ],
                timestamp_s: num(b + 6, "ipc_timestamp")?,
            })))
        }
        Some("ODOM") => Ok(Some(Record::Odom(Odom {
            pose: [num(1, "x")?, num(2, "y")?, num(3, "theta")?],
            tv: num(4, "tv")?,
            rv: num(5, "rv")?,
            timestamp_s: num(7, "ipc_timestamp")?,
        }))),
        _ => Ok(None),
    }
}

/// Opens a log for reading lines, gunzipping it when it starts with gzip's magic bytes.
pub fn open(path: &Path) -> Result<Box<dyn BufRead>, CarmenError> {
    let io = |source| CarmenError::Io {
        path: path.to_owned(),
        source,
    };
    let mut f = std::fs::File::open(path).map_err(io)?;
    let mut magic = [0u8; 2];
    let got = f.read(&mut magic).map_err(io)?;
    let head = std::io::Cursor::new(magic[..got].to_vec());
    let whole = head.chain(f);
    Ok(if got == 2 && magic == [0x1f, 0x8b] {
        Box::new(BufReader::new(flate2::read::MultiGzDecoder::new(whole)))
    } else {
        Box::new(BufReader::new(whole))
    })
}

/// Every measurement record of a log, in file order (`name` for error messages).
pub fn parse(reader: impl BufRead, name: &Path) -> Result<Vec<Record>, CarmenError> {
    let mut out = Vec::new();
    for (k, line) in reader.lines().enumerate() {
        let line = line.map_err(|source| CarmenError::Io {
            path: name.to_owned(),
            source,
        })?;
        match parse_line(&line) {
            Ok(Some(r)) => out.push(r),
            Ok(None) => {}
            Err(reason) => {
                return Err(CarmenError::Parse {
                    path: name.to_owned(),
                    line: k + 1,
                    reason,
                })
            }
        }
    }
    Ok(out)
}

/// Every record of the log at `path`.
pub fn read_log(path: &Path) -> Result<Vec<Record>, CarmenError> {
    parse(open(path)?, path)
}

/// The `FLASER` records of the log at `path`.
pub fn read_flaser(path: &Path) -> Result<Vec<Flaser>, CarmenError> {
    Ok(read_log(path)?
        .into_iter()
        .filter_map(|r| match r {
            Record::Flaser(f) => Some(f),
            Record::Odom(_) => None,
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_both_record_types_and_names_bad_lines() {
        let text = "# comment\nPARAM x 1\nODOM 1 2 0.5 0.3 0.1 0 12.0 h 12.0\n\
                    FLASER 3 1.0 2.5 81.83 0.5 -0.25 0.1 9 9 9 12.5 host 12.5\n";
        let r = parse(text.as_bytes(), Path::new("x.log")).unwrap();
        assert_eq!(r.len(), 2);
        let Record::Flaser(f) = &r[1] else {
            panic!("{r:?}")
        };
        assert_eq!(f.ranges_m, vec![1.0, 2.5, 81.83]);
        assert_eq!(f.pose, [0.5, -0.25, 0.1]);
        assert_eq!(f.odom, [9.0, 9.0, 9.0]);
        assert_eq!(f.timestamp_s, 12.5);
        assert_eq!(
            r[0],
            Record::Odom(Odom {
                pose: [1.0, 2.0, 0.5],
                tv: 0.3,
                rv: 0.1,
                timestamp_s: 12.0
            })
        );
        let s = f.to_scan(std::f64::consts::PI);
        assert_eq!(
            &s.ranges_mm[..3],
            &[1000, 2500, u16::MAX],
            "81.83 m is no return"
        );
        let e = parse("FLASER 3 1 2\n".as_bytes(), Path::new("y.log")).unwrap_err();
        assert!(e.to_string().starts_with("y.log:1:"), "{e}");
        let e = parse(
            "FLASER 1 x 0 0 0 0 0 0 1 h 1\n".as_bytes(),
            Path::new("z.log"),
        )
        .unwrap_err();
        assert!(e.to_string().contains("not a number"), "{e}");
        let e = parse("FLASER 2000 1\n".as_bytes(), Path::new("w.log")).unwrap_err();
        assert!(e.to_string().contains("beam count"), "{e}");
    }

    #[test]
    fn odd_counts_span_the_whole_field_even_counts_step_by_fov_over_n() {
        let pi = std::f64::consts::PI;
        for (n, step_deg) in [(180, 1.0), (181, 1.0), (360, 0.5), (361, 0.5)] {
            let (min, step) = beam_angles(n, pi);
            assert!((min + pi / 2.0).abs() < 1e-12);
            assert!((step.to_degrees() - step_deg).abs() < 1e-12, "{n}: {step}");
        }
        // Odd: the last beam looks at +90 degrees, the middle one straight ahead.
        let (min, step) = beam_angles(181, pi);
        assert!((min + 180.0 * step - pi / 2.0).abs() < 1e-12);
        assert!((min + 90.0 * step).abs() < 1e-12);
    }

    #[test]
    fn reads_the_intel_log_gzipped_by_its_magic_bytes() {
        let p = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../tests/data/intel-corrected.log.gz"
        ));
        let r = read_log(p).unwrap();
        let scans = r.iter().filter(|r| matches!(r, Record::Flaser(_))).count();
        // tests/data/README.md: 910 FLASER lines of 180 beams, 14541 ODOM lines.
        assert_eq!(scans, 910);
        assert_eq!(r.len() - scans, 14541);
        assert!(read_flaser(p)
            .unwrap()
            .iter()
            .all(|f| f.ranges_m.len() == 180));
    }
}
