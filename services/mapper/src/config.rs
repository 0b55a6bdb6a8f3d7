//! The `[mapper]` configuration section (see `services/mapper/config.toml`).

use crate::insert::{Pose2, SensorModel};
use crate::logodds::Clamp;
use serde::Deserialize;

/// What the mapper does with scans.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Mode {
    /// Build a map: start blank (or from `prior_map`, or from the map saved at `save_path`),
    /// fuse each scan at the localizer's pose, save periodically.
    #[default]
    Mapping,
    /// Keep a static map (`prior_map`, required) as the prior; live scans add and clear
    /// obstacles. Nothing is saved: a restart starts again from the static map.
    Navigation,
}

/// `[mapper]` section. Every key is optional; unknown keys are an error.
#[derive(Clone, Debug, PartialEq, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapperConfig {
    /// `mapping` or `navigation`. Default `mapping`.
    pub mode: Mode,
    /// Cell edge of a blank map, metres (a loaded map keeps its own). Default 0.05.
    pub resolution_m: f64,
    /// PGM + YAML prior: optional in mapping mode, the static map in navigation mode. Relative
    /// to the config file's directory. Default none.
    pub prior_map: Option<String>,
    /// Where mapping mode saves (`<stem>.yaml`, `.pgm`, `.lodds`) and reloads from on restart;
    /// relative to the config file's directory. Default `live_map.yaml`.
    pub save_path: String,
    /// Period of the atomic background save, seconds (a killed mapper loses at most this).
    /// Default 10.
    pub save_interval_s: f64,
    /// Save early when the observed area grew by this fraction since the last save, so a kill
    /// while exploring loses at most this share of the map (0 disables). Default 0.02.
    pub save_growth_fraction: f64,
    /// Shortest time between two saves triggered by growth, seconds. Default 0.5.
    pub save_min_gap_s: f64,
    /// Grid publication rate, Hz. Default 2.
    pub publish_hz: f64,
    /// Inverse sensor model at a hit, probability. Default 0.7.
    pub p_hit: f32,
    /// Inverse sensor model of a cell a beam crossed, probability. Default 0.35.
    pub p_miss: f32,
    /// Lower clamp of a cell's occupancy probability. Default 0.12.
    pub p_min: f32,
    /// Upper clamp of a cell's occupancy probability. Default 0.97.
    pub p_max: f32,
    /// Range accuracy as a fraction of the reading (URG-04LX: 3%). Default 0.03.
    pub range_accuracy: f32,
    /// Length of the occupied lobe before a hit, in standard deviations. Default 2.
    pub lobe_sigmas: f32,
    /// How far a max-range (no return) reading clears free space, metres. Default 3.0.
    pub max_range_clear_m: f32,
    /// Hits farther than this only clear free space up to `max_range_clear_m`, metres.
    /// Default 30 (beyond the URG's 5.6 m: every hit counts).
    pub max_hit_range_m: f32,
    /// Navigation mode: hits within this distance of a prior obstacle are that obstacle (range
    /// noise), not a new one, and are not painted in, metres. Default 0 (off).
    pub prior_explains_m: f64,
    /// Laser position in the base frame (x forward), metres. Default 0.
    pub laser_x_m: f64,
    /// Laser position in the base frame (y left), metres. Default 0.
    pub laser_y_m: f64,
    /// Laser yaw in the base frame, radians. Default 0.
    pub laser_yaw_rad: f64,
    /// Largest gap between a scan's stamp and the pose used for it when no pose pair brackets
    /// the scan, seconds. Default 0.1.
    pub pose_tolerance_s: f64,
    /// How long a scan waits for a pose at least as new as itself before the nearest older
    /// pose is used (or the scan dropped), seconds. Default 0.3.
    pub pose_wait_s: f64,
    /// Skip scans whose pose the localizer reports as `lost` or still searching (`global`).
    /// Default true.
    pub skip_lost_poses: bool,
    /// Extra room added around the needed region each time the grid grows, metres. Default 5.
    pub growth_margin_m: f64,
    /// Widest the grid may grow, cells (capped at the message capacity 2048). Default 2048.
    pub max_width_cells: u32,
    /// Tallest the grid may grow, cells (capped at the message capacity 2048). Default 2048.
    pub max_height_cells: u32,
}

impl Default for MapperConfig {
    fn default() -> Self {
        Self {
            mode: Mode::Mapping,
            resolution_m: 0.05,
            prior_map: None,
            save_path: "live_map.yaml".into(),
            save_interval_s: 10.0,
            save_growth_fraction: 0.02,
            save_min_gap_s: 0.5,
            publish_hz: 2.0,
            p_hit: 0.7,
            p_miss: 0.35,
            p_min: 0.12,
            p_max: 0.97,
            range_accuracy: 0.03,
            lobe_sigmas: 2.0,
            max_range_clear_m: 3.0,
            max_hit_range_m: 30.0,
            prior_explains_m: 0.0,
            laser_x_m: 0.0,
            laser_y_m: 0.0,
            laser_yaw_rad: 0.0,
            pose_tolerance_s: 0.1,
            pose_wait_s: 0.3,
            skip_lost_poses: true,
            growth_margin_m: 5.0,
            max_width_cells: shared_types::GRID_MAX_WIDTH,
            max_height_cells: shared_types::GRID_MAX_HEIGHT,
        }
    }
}

impl MapperConfig {
    /// Checks value ranges; the error names the key.
    pub fn validate(&self) -> Result<(), String> {
        let prob = |k: &str, v: f32| {
            if v > 0.0 && v < 1.0 {
                Ok(())
            } else {
                Err(format!("{k} = {v} must be in (0, 1)"))
            }
        };
        prob("p_hit", self.p_hit)?;
        prob("p_miss", self.p_miss)?;
        prob("p_min", self.p_min)?;
        prob("p_max", self.p_max)?;
        if self.p_hit <= 0.5 {
            return Err(format!("p_hit = {} must be above 0.5", self.p_hit));
        }
        if self.p_miss >= 0.5 {
            return Err(format!("p_miss = {} must be below 0.5", self.p_miss));
        }
        if !(self.p_min < 0.5 && self.p_max > 0.5) {
            return Err(format!(
                "p_min = {} must be below 0.5 and p_max = {} above it",
                self.p_min, self.p_max
            ));
        }
        let pos = |k: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("{k} = {v} must be a positive number"))
            }
        };
        pos("resolution_m", self.resolution_m)?;
        pos("save_interval_s", self.save_interval_s)?;
        pos("publish_hz", self.publish_hz)?;
        pos("pose_tolerance_s", self.pose_tolerance_s)?;
        pos("max_hit_range_m", self.max_hit_range_m as f64)?;
        if !(self.prior_explains_m.is_finite() && (0.0..=1.0).contains(&self.prior_explains_m)) {
            return Err(format!(
                "prior_explains_m = {} must be 0 to 1 m",
                self.prior_explains_m
            ));
        }
        let nonneg = |k: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(format!("{k} = {v} must be zero or positive"))
            }
        };
        nonneg("range_accuracy", self.range_accuracy as f64)?;
        nonneg("lobe_sigmas", self.lobe_sigmas as f64)?;
        nonneg("max_range_clear_m", self.max_range_clear_m as f64)?;
        nonneg("pose_wait_s", self.pose_wait_s)?;
        nonneg("save_growth_fraction", self.save_growth_fraction)?;
        nonneg("save_min_gap_s", self.save_min_gap_s)?;
        nonneg("growth_margin_m", self.growth_margin_m)?;
        for (k, v) in [("laser_x_m", self.laser_x_m), ("laser_y_m", self.laser_y_m)] {
            if !v.is_finite() {
                return Err(format!("{k} = {v} must be finite"));
            }
        }
        if !self.laser_yaw_rad.is_finite() {
            return Err("laser_yaw_rad must be finite".into());
        }
        if self.max_width_cells == 0 || self.max_height_cells == 0 {
            return Err("max_width_cells and max_height_cells must be at least 1".into());
        }
        if self.mode == Mode::Navigation && self.prior_map.is_none() {
            return Err("mode = \"navigation\" needs prior_map (the static map)".into());
        }
        Ok(())
    }

    /// The inverse sensor model these keys describe.
    pub fn sensor_model(&self) -> SensorModel {
        SensorModel {
            p_hit: self.p_hit,
            p_miss: self.p_miss,
            range_accuracy: self.range_accuracy,
            lobe_sigmas: self.lobe_sigmas,
            max_range_clear_m: self.max_range_clear_m,
            max_hit_range_m: self.max_hit_range_m,
        }
    }

    /// The clamp these keys describe.
    pub fn clamp(&self) -> Clamp {
        Clamp::new(self.p_min, self.p_max)
    }

    /// The laser's mounting pose in the base frame.
    pub fn laser_offset(&self) -> Pose2 {
        Pose2::new(self.laser_x_m, self.laser_y_m, self.laser_yaw_rad)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_valid_and_bad_values_name_their_key() {
        assert_eq!(MapperConfig::default().validate(), Ok(()));
        let c = MapperConfig {
            p_hit: 0.4,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().contains("p_hit"));
        let c = MapperConfig {
            mode: Mode::Navigation,
            ..Default::default()
        };
        assert!(c.validate().unwrap_err().contains("prior_map"));
        let e = toml::from_str::<MapperConfig>("bogus = 1")
            .unwrap_err()
            .to_string();
        assert!(e.contains("bogus"), "{e}");
        let c: MapperConfig =
            toml::from_str("mode = \"navigation\"\nprior_map = \"m.yaml\"").unwrap();
        assert_eq!(c.mode, Mode::Navigation);
    }
}
