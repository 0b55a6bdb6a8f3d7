//! A minimal reader of CARMEN log `FLASER` lines, for building maps from corrected logs.
//!
//! `FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp`:
//! `n` ranges in metres over 180 degrees (beam `i` at `-pi/2 + i * pi / n`), then the laser's
//! pose (corrected in the `*-corrected.log` files) and the odometry pose. Every other line
//! type is ignored. `.gz` files are decompressed on the fly.

use crate::insert::Pose2;
use shared_types::{LaserScan, SCAN_CAPACITY};
use std::io::{BufRead, BufReader, Read};
use std::path::{Path, PathBuf};

/// A CARMEN `FLASER` record.
#[derive(Clone, Debug, PartialEq)]
pub struct FlaserRecord {
    /// Ranges in metres.
    pub ranges_m: Vec<f32>,
    /// The laser's pose in the map frame (corrected logs) or the odometry frame.
    pub pose: Pose2,
    /// `ipc_timestamp`, seconds.
    pub timestamp_s: f64,
}

/// Errors reading a CARMEN log; each names the file and line.
#[derive(Debug, thiserror::Error)]
pub enum CarmenError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: bad FLASER line: {reason}")]
    Line {
        path: PathBuf,
        line: usize,
        reason: String,
    },
}

/// Readings at or above this are "no return" (SICK LMS max-range codes are 81.9 m; nothing
/// real in an indoor log is that far).
pub const NO_RETURN_M: f32 = 50.0;

impl FlaserRecord {
    /// Parses one `FLASER` line (without the trailing newline).
    pub fn parse(line: &str) -> Result<Self, String> {
        let mut f = line.split_ascii_whitespace();
        if f.next() != Some("FLASER") {
            return Err("does not start with FLASER".into());
        }
        let num = |s: Option<&str>, what: &str| -> Result<f64, String> {
            let s = s.ok_or_else(|| format!("missing {what}"))?;
            s.parse::<f64>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| format!("{what} {s:?} is not a number"))
        };
        let n = num(f.next(), "beam count")?;
        if n < 1.0 || n > SCAN_CAPACITY as f64 || n.fract() != 0.0 {
            return Err(format!("beam count {n} is not in 1..={SCAN_CAPACITY}"));
        }
        let ranges_m = (0..n as usize)
            .map(|i| num(f.next(), &format!("range {i}")).map(|r| r as f32))
            .collect::<Result<Vec<_>, _>>()?;
        let x = num(f.next(), "x")?;
        let y = num(f.next(), "y")?;
        let theta = num(f.next(), "theta")?;
        for what in ["odom_x", "odom_y", "odom_theta"] {
            num(f.next(), what)?;
        }
        let timestamp_s = num(f.next(), "ipc_timestamp")?;
        Ok(Self {
            ranges_m,
            pose: Pose2::new(x, y, theta),
            timestamp_s,
        })
    }

    /// The record as a [`LaserScan`] in the laser frame (ranges in mm, saturating; readings at
    /// or above [`NO_RETURN_M`] read as max range).
    pub fn to_scan(&self) -> LaserScan {
        let mut s: LaserScan = bytemuck::Zeroable::zeroed();
        let n = self.ranges_m.len();
        s.count = n as u32;
        s.angle_min = -std::f32::consts::FRAC_PI_2;
        s.angle_increment = std::f32::consts::PI / n as f32;
        s.range_min_m = 0.01;
        s.range_max_m = NO_RETURN_M;
        s.scan_time_s = 0.0;
        s.header.stamp_ns = (self.timestamp_s.max(0.0) * 1e9) as u64;
        for (d, &r) in s.ranges_mm.iter_mut().zip(&self.ranges_m) {
            *d = if r <= 0.0 {
                shared_types::RANGE_INVALID
            } else if r >= NO_RETURN_M {
                u16::MAX
            } else {
                (r * 1000.0).round().min(u16::MAX as f32) as u16
            };
        }
        s
    }
}

/// Reads every `FLASER` record of a CARMEN log (plain or `.gz`).
pub fn read_flaser(path: &Path) -> Result<Vec<FlaserRecord>, CarmenError> {
    let io = |source| CarmenError::Io {
        path: path.to_owned(),
        source,
    };
    let file = std::fs::File::open(path).map_err(io)?;
    let reader: Box<dyn Read> = if path.extension().is_some_and(|e| e == "gz") {
        Box::new(flate2::read::GzDecoder::new(file))
    } else {
        Box::new(file)
    };
    let mut out = Vec::new();
    for (k, line) in BufReader::new(reader).lines().enumerate() {
        let line = line.map_err(io)?;
        if line.starts_with("FLASER ") {
            out.push(
                FlaserRecord::parse(&line).map_err(|reason| CarmenError::Line {
                    path: path.to_owned(),
                    line: k + 1,
                    reason,
                })?,
            );
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_a_flaser_line_and_converts_to_a_scan() {
        let mut line = String::from("FLASER 4 1.5 0.0 81.83 2.25");
        line.push_str(" 0.6 -0.03 -0.35 0.6 -0.03 -0.35 32.9068 pippo 32.9068");
        let r = FlaserRecord::parse(&line).unwrap();
        assert_eq!(r.ranges_m, vec![1.5, 0.0, 81.83, 2.25]);
        assert_eq!(r.pose, Pose2::new(0.6, -0.03, -0.35));
        assert!((r.timestamp_s - 32.9068).abs() < 1e-9);
        let s = r.to_scan();
        assert_eq!(s.ranges(), &[1500, 0, u16::MAX, 2250]);
        assert_eq!(s.range_m(2), None, "no return");
        assert!((s.angle(2) - 0.0).abs() < 1e-6, "beam n/2 points forward");
        assert!(FlaserRecord::parse("FLASER 3 1 2")
            .unwrap_err()
            .contains("range 2"));
    }

    #[test]
    fn reads_the_intel_log() {
        let p = Path::new(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/data/intel-corrected.log.gz"
        ));
        let recs = read_flaser(p).unwrap();
        // tests/data/README.md: 910 FLASER lines, 180 beams each.
        assert_eq!(recs.len(), 910);
        assert!(recs.iter().all(|r| r.ranges_m.len() == 180));
    }
}
