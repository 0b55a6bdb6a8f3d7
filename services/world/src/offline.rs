//! The offline `drive` tool: hold constant voltages for a while on a virtual clock (no IPC)
//! and report the final true state and verdict as JSON.

use crate::config::WorldConfig;
use crate::sim::World;
use shared_types::map::GridMap;
use std::path::PathBuf;

/// The options of the `drive` subcommand (`wheelchair-world drive --help`).
#[derive(Clone, Debug, PartialEq, clap::Args)]
pub struct DriveArgs {
    /// Config file with a `[world]` section.
    #[arg(long, help = "Config file with a [world] section")]
    pub config: Option<PathBuf>,
    /// Left,right armature voltage, V.
    #[arg(
        long,
        value_delimiter = ',',
        allow_hyphen_values = true,
        required = true
    )]
    pub volts: Vec<f64>,
    /// Simulated duration, s.
    #[arg(long, default_value_t = 5.0)]
    pub seconds: f64,
}

/// Why a drive cannot run (all bad input, exit code 2).
#[derive(Debug, thiserror::Error)]
pub enum DriveError {
    /// `--seconds` out of range.
    #[error("--seconds {0}: must be in (0, 3600]")]
    Seconds(f64),
    /// `--volts` is not two values.
    #[error("--volts: need LEFT,RIGHT, got {0:?}")]
    Volts(Vec<f64>),
    /// The chair model refused its parameters.
    #[error(transparent)]
    Model(#[from] wheelchair_model::ModelError),
}

/// Simulation step of the drive, ns.
const STEP_NS: u64 = 2_000_000;

impl DriveArgs {
    /// Drives the world of `cfg` and `map` from t = 0 at the voltages for the duration, the
    /// command re-sent every 20 ms like a live actuator so the board watchdog holds, and
    /// returns the final state: `x`, `y`, `theta`, `v`, `omega`, `wheel_speed`, `currents`,
    /// `sim_time_s`, `distance_m`, `min_clearance_m` (null while infinite), `collisions`.
    pub fn run(
        &self,
        cfg: &WorldConfig,
        map: Option<&GridMap>,
    ) -> Result<serde_json::Value, DriveError> {
        let seconds = self.seconds;
        if !(seconds.is_finite() && seconds > 0.0 && seconds <= 3600.0) {
            return Err(DriveError::Seconds(seconds));
        }
        let v: [f64; 2] = self
            .volts
            .as_slice()
            .try_into()
            .map_err(|_| DriveError::Volts(self.volts.clone()))?;
        let mut w = World::new(cfg, map, 0)?;
        let n = (seconds * 1e9 / STEP_NS as f64).round() as u64;
        for k in 1..=n {
            if k % 10 == 0 {
                w.on_drive(v, k * STEP_NS);
            } else if k == 1 {
                w.on_drive(v, STEP_NS);
            } else {
                w.advance_to(k * STEP_NS);
            }
        }
        let t = w.truth(n * STEP_NS);
        let d = w.verdict(n * STEP_NS);
        Ok(serde_json::json!({
            "x": t.x, "y": t.y, "theta": t.theta, "v": t.v, "omega": t.omega,
            "wheel_speed": t.wheel_speed, "currents": w.plant().currents(),
            "sim_time_s": d.sim_time_s, "distance_m": d.distance_m,
            "min_clearance_m": finite_or_null(d.min_clearance_m), "collisions": d.collisions,
        }))
    }
}

/// `x` as a JSON number, or null when it is not finite (JSON has no infinity).
pub fn finite_or_null(x: f64) -> serde_json::Value {
    if x.is_finite() {
        serde_json::json!(x)
    } else {
        serde_json::Value::Null
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn args(volts: &[f64], seconds: f64) -> DriveArgs {
        DriveArgs {
            config: None,
            volts: volts.to_vec(),
            seconds,
        }
    }

    #[test]
    fn equal_volts_drive_straight_ahead_in_the_empty_world() {
        let j = args(&[6.0, 6.0], 2.0)
            .run(&WorldConfig::default(), None)
            .unwrap();
        assert!(j["x"].as_f64().unwrap() > 0.1, "{j}");
        assert!(j["y"].as_f64().unwrap().abs() < 0.05, "{j}");
        assert!(
            (j["sim_time_s"].as_f64().unwrap() - 2.0).abs() < 1e-6,
            "{j}"
        );
        assert_eq!(j["min_clearance_m"], serde_json::Value::Null);
        assert_eq!(j["collisions"], 0);
    }

    #[test]
    fn the_duration_and_the_volts_are_checked() {
        let cfg = WorldConfig::default();
        for s in [0.0, -1.0, 3601.0, f64::NAN] {
            assert!(matches!(
                args(&[1.0, 1.0], s).run(&cfg, None),
                Err(DriveError::Seconds(_))
            ));
        }
        let e = args(&[1.0], 1.0).run(&cfg, None).unwrap_err();
        assert_eq!(e.to_string(), "--volts: need LEFT,RIGHT, got [1.0]");
    }

    #[test]
    fn infinity_is_null_in_json() {
        assert_eq!(finite_or_null(f64::INFINITY), serde_json::Value::Null);
        assert_eq!(finite_or_null(1.5), serde_json::json!(1.5));
    }
}
