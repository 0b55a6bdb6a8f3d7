//! A minimal reader of CARMEN text logs (`FLASER` lines), plain or gzip-compressed, for the
//! offline evaluation on logs with reference poses such as the corrected Intel Research Lab log.
//!
//! `FLASER n r_1 .. r_n x y theta odom_x odom_y odom_theta ipc_timestamp host logger_timestamp`:
//! `n` ranges in metres over 180 degrees counter-clockwise from -90 degrees, then the laser
//! pose (here the corrected reference pose), the robot's raw odometry and time stamps.

use crate::measurement::ScanBeams;
use crate::pose::Pose;
use std::io::Read;
use std::path::Path;

/// One `FLASER` record.
#[derive(Clone, Debug, PartialEq)]
pub struct CarmenScan {
    /// Ranges, m.
    pub ranges: Vec<f32>,
    /// Pose of the laser (the reference pose in a corrected log).
    pub pose: Pose,
    /// The robot's raw odometry when the scan was taken.
    pub odom: Pose,
    /// IPC time stamp, s.
    pub timestamp: f64,
}

/// Errors reading a log: each names the file and line.
#[derive(Debug, thiserror::Error)]
pub enum CarmenError {
    #[error("{path}: {source}")]
    Io {
        path: String,
        source: std::io::Error,
    },
    #[error("{path}:{line}: {reason}")]
    Parse {
        path: String,
        line: usize,
        reason: String,
    },
}

/// Ranges at or above this read as no return (the SICK's 81.83 m "no echo" value).
pub const NO_RETURN_M: f64 = 50.0;

impl CarmenScan {
    /// The scan as beams for the filter: 180 degrees from -90 degrees, 1 degree apart for 180
    /// or 181 ranges (generally `pi / n` apart for `n` ranges).
    pub fn beams(&self) -> ScanBeams {
        let n = self.ranges.len().max(1);
        let fov = std::f64::consts::PI;
        let inc = if n == 181 {
            fov / 180.0
        } else {
            fov / n as f64
        };
        ScanBeams {
            angle_min: -std::f64::consts::FRAC_PI_2,
            angle_increment: inc,
            range_min_m: 0.01,
            range_max_m: NO_RETURN_M,
            ranges: self.ranges.clone(),
        }
    }
}

/// Parses the `FLASER` lines of a CARMEN log (other lines are ignored).
pub fn parse(text: &str, path: &str) -> Result<Vec<CarmenScan>, CarmenError> {
    let mut out = Vec::new();
    for (ln, line) in text.lines().enumerate() {
        let mut it = line.split_ascii_whitespace();
        if it.next() != Some("FLASER") {
            continue;
        }
        let err = |reason: String| CarmenError::Parse {
            path: path.to_string(),
            line: ln + 1,
            reason,
        };
        let fields: Vec<&str> = it.collect();
        let n: usize = fields
            .first()
            .and_then(|s| s.parse().ok())
            .ok_or_else(|| err("FLASER without a range count".into()))?;
        if fields.len() < 1 + n + 7 {
            return Err(err(format!(
                "FLASER with {n} ranges needs {} fields, has {}",
                n + 8,
                fields.len()
            )));
        }
        let num = |k: usize| -> Result<f64, CarmenError> {
            fields[k]
                .parse::<f64>()
                .map_err(|_| err(format!("field {} ({:?}) is not a number", k + 1, fields[k])))
        };
        let mut ranges = Vec::with_capacity(n);
        for k in 1..=n {
            ranges.push(num(k)? as f32);
        }
        let b = 1 + n;
        out.push(CarmenScan {
            ranges,
            pose: Pose::new(num(b)?, num(b + 1)?, num(b + 2)?),
            odom: Pose::new(num(b + 3)?, num(b + 4)?, num(b + 5)?),
            timestamp: num(b + 6)?,
        });
    }
    Ok(out)
}

/// Reads and parses a log file, gunzipping it when it starts with the gzip magic bytes.
pub fn read_log(path: impl AsRef<Path>) -> Result<Vec<CarmenScan>, CarmenError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let io = |source| CarmenError::Io {
        path: name.clone(),
        source,
    };
    let bytes = std::fs::read(path).map_err(io)?;
    let text = if bytes.starts_with(&[0x1f, 0x8b]) {
        let mut s = String::new();
        flate2::read::GzDecoder::new(&bytes[..])
            .read_to_string(&mut s)
            .map_err(io)?;
        s
    } else {
        String::from_utf8(bytes)
            .map_err(|e| io(std::io::Error::new(std::io::ErrorKind::InvalidData, e)))?
    };
    parse(&text, &name)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_flaser_and_names_bad_lines() {
        let text = "# comment\nODOM 0 0 0 0 0 0 1 h 1\nFLASER 3 1.0 2.5 81.83 0.5 -0.25 0.1 0 0 0 12.5 host 12.5\n";
        let s = parse(text, "x.log").unwrap();
        assert_eq!(s.len(), 1);
        assert_eq!(s[0].ranges, vec![1.0, 2.5, 81.83]);
        assert_eq!(s[0].pose, Pose::new(0.5, -0.25, 0.1));
        assert_eq!(s[0].timestamp, 12.5);
        let b = s[0].beams();
        assert_eq!(b.reading(2), Some(None), "81.83 m is no return");
        let e = parse("FLASER 3 1 2\n", "y.log").unwrap_err().to_string();
        assert!(e.starts_with("y.log:1:"), "{e}");
        let e = parse("FLASER 1 x 0 0 0 0 0 0 1 h 1\n", "z.log")
            .unwrap_err()
            .to_string();
        assert!(e.contains("not a number"), "{e}");
    }

    #[test]
    fn reads_the_intel_log() {
        let p = concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../tests/data/intel-corrected.log.gz"
        );
        let s = read_log(p).unwrap();
        // tests/data/README.md: 910 FLASER lines of 180 beams.
        assert_eq!(s.len(), 910);
        assert!(s.iter().all(|x| x.ranges.len() == 180));
    }
}
