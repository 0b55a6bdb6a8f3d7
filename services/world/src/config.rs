//! The `[world]` config section (see `services/world/config.toml` for the documented fragment).

use serde::Deserialize;
use shared_types::map::{GridMap, MapError};
use std::path::{Path, PathBuf};
use wheelchair_model::{ChairParams, SlipParams};

/// Settings of the simulated world. Every field has a default; unknown keys are an error.
#[derive(Debug, Clone, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// World map (map_server YAML naming a PGM), relative to the config file. Default "" = an
    /// empty, obstacle-free world (clearance stays infinite).
    pub map: PathBuf,
    /// Start pose `[x m, y m, θ rad]` of the axle centre in the map frame. Default [0, 0, 0].
    pub start: [f64; 3],
    /// Physics substep rate, Hz (>= 1000). Default 1000: the plant is integrated in 1 ms RK2 substeps.
    pub physics_rate_hz: f64,
    /// Wake-up interval of the loop, ms (the process also wakes on every MotorDrive). Default 2.
    pub wake_period_ms: f64,
    /// Period of the simulated input board's EncoderTicks, ms. Default 2 (the seed's 500 Hz read).
    pub encoder_period_ms: f64,
    /// TruthPose rate, Hz. Default 100.
    pub truth_rate_hz: f64,
    /// RunVerdict rate, Hz. Default 10.
    pub verdict_rate_hz: f64,
    /// Motor boards' own watchdog: voltage drops to 0 when no MotorDrive came for this long, ms.
    /// Default 100.
    pub board_watchdog_ms: f64,
    /// The boards' output limit, V (commands beyond are clamped). Default 12.
    pub voltage_limit_v: f64,
    /// Radius of the disc footprint around the axle centre used for clearance and collisions, m.
    /// Default 0.30: it covers the drive wheels (b = 0.26 m plus half a 50 mm tyre) and the seat.
    /// The planner's robot radius (0.20 m) is smaller; set this to 0.20 to judge exactly the
    /// planner's promise instead of the chair's body.
    pub footprint_radius_m: f64,
    /// Gaussian read noise of each encoder, ticks (std, not accumulating). Default 0.
    pub encoder_noise_ticks: f64,
    /// Seed of every random process (slip, encoder noise). Default 1.
    pub seed: u64,
    /// When the loop falls further behind real time than this (stopped process, overloaded
    /// host), s, the simulation skips the gap instead of racing to catch up. Default 0.5.
    pub max_lag_s: f64,
    /// Where to write the true trajectory as CSV (t_s,x,y,theta,v,omega) on shutdown, relative to
    /// the config file. Default "" = do not write.
    pub trajectory_csv: PathBuf,
    /// The chair: geometry, masses, drive train, motors (see `wheelchair_model::ChairParams`).
    pub chair: ChairParams,
    /// Wheel slip (see `wheelchair_model::SlipParams`). Default: no slip.
    pub slip: SlipParams,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self {
            map: PathBuf::new(),
            start: [0.0; 3],
            physics_rate_hz: 1000.0,
            wake_period_ms: 2.0,
            encoder_period_ms: 2.0,
            truth_rate_hz: 100.0,
            verdict_rate_hz: 10.0,
            board_watchdog_ms: 100.0,
            voltage_limit_v: 12.0,
            footprint_radius_m: 0.30,
            encoder_noise_ticks: 0.0,
            seed: 1,
            max_lag_s: 0.5,
            trajectory_csv: PathBuf::new(),
            chair: ChairParams::default(),
            slip: SlipParams::default(),
        }
    }
}

/// A config value out of range: names the key (the checked load adds the file and section).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{key} = {value}: {why}")]
pub struct ConfigRangeError {
    /// The offending key, e.g. `physics_rate_hz` or `chair.mass_kg`.
    pub key: String,
    /// Its value.
    pub value: f64,
    /// The valid range.
    pub why: String,
}

impl WorldConfig {
    /// Checks ranges beyond what serde checks (rates, periods, the chair and slip parameters).
    pub fn validate(&self) -> Result<(), ConfigRangeError> {
        let bad = |key: &str, value: f64, why: &str| ConfigRangeError {
            key: key.into(),
            value,
            why: why.into(),
        };
        let positive = [
            ("wake_period_ms", self.wake_period_ms),
            ("encoder_period_ms", self.encoder_period_ms),
            ("truth_rate_hz", self.truth_rate_hz),
            ("verdict_rate_hz", self.verdict_rate_hz),
            ("board_watchdog_ms", self.board_watchdog_ms),
            ("voltage_limit_v", self.voltage_limit_v),
            ("max_lag_s", self.max_lag_s),
        ];
        for (k, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(k, v, "must be finite and > 0"));
            }
        }
        if !(self.physics_rate_hz.is_finite() && self.physics_rate_hz >= 1000.0) {
            return Err(bad(
                "physics_rate_hz",
                self.physics_rate_hz,
                "must be >= 1000",
            ));
        }
        if !(self.footprint_radius_m.is_finite() && self.footprint_radius_m >= 0.0) {
            return Err(bad(
                "footprint_radius_m",
                self.footprint_radius_m,
                "must be finite and >= 0",
            ));
        }
        if !(self.encoder_noise_ticks.is_finite() && self.encoder_noise_ticks >= 0.0) {
            return Err(bad(
                "encoder_noise_ticks",
                self.encoder_noise_ticks,
                "must be finite and >= 0",
            ));
        }
        for (i, v) in self.start.iter().enumerate() {
            if !v.is_finite() {
                return Err(bad(&format!("start[{i}]"), *v, "must be finite"));
            }
        }
        let model = |prefix: &str, e: wheelchair_model::ModelError| match e {
            wheelchair_model::ModelError::InvalidParameter { name, value, why } => {
                bad(&format!("{prefix}{name}"), value, why)
            }
            other => bad(prefix.trim_end_matches('.'), f64::NAN, &other.to_string()),
        };
        self.chair.validate().map_err(|e| model("chair.", e))?;
        self.slip.validate().map_err(|e| model("", e))?;
        Ok(())
    }

    /// The world map named by `map`, relative to the config file `config`; `None` for the
    /// empty world (`map = ""`).
    pub fn load_map(&self, config: Option<&Path>) -> Result<Option<GridMap>, MapError> {
        if self.map.as_os_str().is_empty() {
            return Ok(None);
        }
        let p = wheelchair_runtime::config::resolve(config, &self.map);
        GridMap::load_yaml(&p).map(Some)
    }

    /// What `check-config` says about a valid config and its `map`: the map's size (or the
    /// empty world) and the footprint.
    pub fn check_summary(&self, map: Option<&GridMap>) -> String {
        let m = map.map_or("empty world".to_string(), |m| {
            format!("map {}x{}", m.width, m.height)
        });
        format!("{m}, footprint {} m", self.footprint_radius_m)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_fragment_parses_to_defaults() {
        WorldConfig::default().validate().unwrap();
        // The documented fragment must carry every key with its default value.
        let text = include_str!("../config.toml");
        let root: toml::Table = text.parse().unwrap();
        let cfg: WorldConfig = root["world"].clone().try_into().unwrap();
        assert_eq!(cfg, WorldConfig::default());
    }

    #[test]
    fn out_of_range_values_name_the_key() {
        let c = WorldConfig {
            physics_rate_hz: 500.0,
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "physics_rate_hz");
        let mut c = WorldConfig::default();
        c.chair.mass_kg = -1.0;
        assert_eq!(c.validate().unwrap_err().key, "chair.mass_kg");
        let mut c = WorldConfig::default();
        c.slip.std = 0.9;
        assert_eq!(c.validate().unwrap_err().key, "slip.std");
    }

    #[test]
    fn a_range_error_reads_key_value_and_range() {
        let c = WorldConfig {
            physics_rate_hz: 500.0,
            ..Default::default()
        };
        assert_eq!(
            c.validate().unwrap_err().to_string(),
            "physics_rate_hz = 500: must be >= 1000"
        );
    }

    #[test]
    fn no_map_is_the_empty_world_and_a_map_loads_beside_the_config() {
        let cfg = WorldConfig::default();
        assert_eq!(cfg.load_map(None).unwrap(), None);
        assert_eq!(cfg.check_summary(None), "empty world, footprint 0.3 m");
        let dir = tempfile::tempdir().unwrap();
        let map = GridMap::unknown(3, 2, 0.05, 0.0, 0.0);
        map.save_yaml(dir.path().join("w.yaml")).unwrap();
        let cfg = WorldConfig {
            map: "w.yaml".into(),
            ..Default::default()
        };
        let loaded = cfg
            .load_map(Some(&dir.path().join("robot.toml")))
            .unwrap()
            .expect("a map");
        assert_eq!((loaded.width, loaded.height), (3, 2));
        assert_eq!(cfg.check_summary(Some(&loaded)), "map 3x2, footprint 0.3 m");
        // Not beside the working directory's robot.toml.
        assert!(cfg
            .load_map(Some(Path::new("/nonexistent/robot.toml")))
            .is_err());
    }

    #[test]
    fn unknown_keys_are_rejected() {
        let root: toml::Table = "[world]\nphysics_rate = 2000\n".parse().unwrap();
        let r: Result<WorldConfig, _> = root["world"].clone().try_into();
        assert!(r.unwrap_err().to_string().contains("physics_rate"));
        let root: toml::Table = "[world.chair]\nmass = 2\n".parse().unwrap();
        let r: Result<WorldConfig, _> =
            toml::Value::Table(root["world"].as_table().unwrap().clone()).try_into();
        assert!(r.is_err());
    }
}
