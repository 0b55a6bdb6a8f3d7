//! The controller's configuration: section `[controller]` of the robot's TOML file.
//!
//! Every tunable lives here with its unit and default; `services/controller/config.toml` is the
//! documented fragment the deploy configs are assembled from. Unknown keys are an error.

use serde::Deserialize;
use shared_types::masks::{SpeedMask, SpeedUnit};
use wheelchair_model::ChairParams;

/// Why a configuration was refused by [`ControllerConfig::validate`].
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("controller.{key}: {reason}")]
pub struct ConfigError {
    /// The offending key.
    pub key: &'static str,
    /// What is wrong with its value.
    pub reason: String,
}

/// Section `[controller]`.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ControllerConfig {
    /// Control loop rate, Hz (default 50). The loop also recomputes at once on each new pose.
    pub rate_hz: f64,

    // --- reference and velocity profile -------------------------------------------------
    /// Largest speed of the reference point along the path, m/s (default 0.5).
    pub max_speed_m_s: f64,
    /// Largest tangential acceleration of the reference, m/s^2 (default 0.3).
    pub max_accel_m_s2: f64,
    /// Largest tangential deceleration of the reference, used before curves and to come to
    /// rest at the goal, m/s^2 (default 0.3).
    pub max_decel_m_s2: f64,
    /// Largest centripetal acceleration in curves, v^2 * curvature, m/s^2 (default 0.25).
    pub max_lateral_accel_m_s2: f64,
    /// Largest yaw rate the reference may ask for in a curve, v * curvature, rad/s (default 0.8).
    pub max_yaw_rate_rad_s: f64,
    /// Speed the reference keeps at the very end of the path so it arrives in finite time,
    /// m/s (default 0.03).
    pub creep_speed_m_s: f64,
    /// Spacing the planner's path is resampled at before smoothing, m (default 0.05).
    pub path_resample_m: f64,
    /// A speed mask (nav2's costmap-filter format, `mode: scale`: limit = `speed_mask_base` +
    /// `speed_mask_multiplier` x the cell's value 0..100, 0 = no limit), relative to the config
    /// file; the reference slows down before each zone and keeps the limit while any part of
    /// the chair from P_l back to the axle is inside. Default "": none.
    pub speed_mask: String,
    /// See `speed_mask` (default 100, nav2's tutorial value).
    pub speed_mask_base: f64,
    /// See `speed_mask` (default -1: a cell of value 25 allows 75 %).
    pub speed_mask_multiplier: f64,
    /// `percent` (of `max_speed_m_s`) or `m_s` (default "percent").
    pub speed_mask_unit: String,
    /// Passes of endpoint-preserving Laplacian smoothing over the resampled path; rounds the
    /// grid planner's corners so the spline has bounded curvature (default 8).
    pub path_smoothing_passes: u32,
    /// The reference waits (decelerates to rest) while the tracking error of P_l exceeds this,
    /// so it never runs away from a chair that is held back, m (default 0.4).
    pub max_tracking_error_m: f64,
    /// Whether the axle centre, rather than P_l, follows the planner's path (default true).
    /// P_l then tracks the path moved d + L ahead along its tangent
    /// ([`crate::curve::Curve::shifted_forward`]), back onto the path over its last
    /// 2 (d + L), so P_l still comes to rest on the goal. False tracks the whole path with P_l
    /// itself (the seed's eq. 7.25-7.26 with y_ref on the path): the axle cuts every bend
    /// towards its inside.
    pub axle_on_path: bool,

    // --- input-output linearization -----------------------------------------------------
    /// L: distance of the controlled point P_l ahead of the centre of mass, m (default 0.15).
    /// P_l is d + L ahead of the axle centre (eq. 7.22); d comes from the chair model.
    pub lookahead_l_m: f64,
    /// The two closed-loop poles of each decoupled output channel, 1/s (both negative;
    /// default [-2.5, -3.0]). K_p = p1 * p2, K_d = -(p1 + p2).
    pub poles: [f64; 2],
    /// Largest wheel-speed set-point magnitude, rad/s (default 4.5). Both wheels are scaled
    /// together when one exceeds it, so the path curvature is kept.
    pub max_wheel_speed_rad_s: f64,
    /// Lag of the actuator's wheel-speed loops, s (default 0.2 = 2 / ω_n for the actuator's
    /// critically damped loop at ω_n = 10 rad/s). The set-point leads the integrated η by
    /// lag * η̇ to make up for it; 0 sends the integrated η as it is.
    pub actuator_lag_s: f64,
    /// Largest backward speed of the axle centre, m/s (default 0.05): the laser looks forward
    /// only, so reversing is limited to the small corrections the linearization asks for.
    pub max_reverse_speed_m_s: f64,

    // --- safety ---------------------------------------------------------------------------
    /// Command zero when the newest localizer pose is older than this, ms (default 300; 1 to
    /// 1000).
    pub pose_timeout_ms: u64,
    /// Command zero when the newest scan is older than this, ms (default 500; 1 to 2000).
    pub scan_timeout_ms: u64,
    /// A scan in which fewer than this fraction of the beams within ±60° of ahead returned
    /// anything (a distance, or no echo within range) is blind: a covered window, error codes,
    /// non-finite angles (default 0.02; 0.005 to 0.5). The URG-04LX reports "no echo" as an
    /// error code too, so in a real room that fraction dips to 0.03 (exp1.dat); a covered
    /// laser gives 0.
    pub blind_min_fraction: f64,
    /// Consecutive blind scans that count as an obstacle in the direction of travel (default 3,
    /// 0.3 s at 10 Hz; 1 to 10).
    pub blind_scans: u32,
    /// Odometry kept for carrying a delayed pose forward, s (default 2.0).
    pub odometry_buffer_s: f64,
    /// Goal reached when P_l is this close to the path's goal, m (default 0.10).
    pub goal_tolerance_m: f64,
    /// Deceleration assumed for the stopping distance v^2 / (2 a), m/s^2 (default 0.5).
    pub braking_decel_m_s2: f64,
    /// Clearance kept in front of the chair on top of the braking distance, m (default 0.20).
    pub stop_margin_m: f64,
    /// Distance from the axle centre to the chair's front edge, m (default 0.35: the
    /// simulated chair's 0.30 m footprint radius plus its bumper).
    pub chair_front_m: f64,
    /// Half the width of the swept corridor before `side_margin_m`, m (default 0.20, the
    /// planner's robot radius). Keep it within the clearance the planner promises (robot radius
    /// plus its dilation margin), or the chair stops beside walls the planner considers clear.
    pub chair_half_width_m: f64,
    /// Extra lateral clearance of the swept corridor, m (default 0.05).
    pub side_margin_m: f64,
    /// Largest yaw rate of a turn on the spot when the corridor ahead is blocked but the
    /// chair's turning circle is clear and the path leaves to the side, rad/s (default 0.4;
    /// 0 = never turn, stop).
    pub pivot_rate_rad_s: f64,
    /// Turn on the spot only when the path ahead is more than this off the heading, rad
    /// (default 0.2); facing the path and blocked is a stop.
    pub pivot_heading_error_rad: f64,
    /// Moving off from rest with the path ahead more than this off the heading, the chair
    /// first turns on the spot to face it (when its turning circle is clear), rad (default
    /// 0.785 = 45 degrees; 3.15 or more = never, move off along an arc).
    pub align_first_rad: f64,
    /// Laser position ahead of the axle centre in the base frame, m (default 0.145, the
    /// sensor's default mounting).
    pub laser_x_m: f64,
    /// Laser position left of the axle centre, m (default 0.0).
    pub laser_y_m: f64,
    /// Laser yaw in the base frame, rad (default 0.0).
    pub laser_yaw_rad: f64,

    /// The chair's geometry (table `[controller.chair]`, the model's `ChairParams`; default
    /// the model's default chair). The controller uses the wheel radius and half axle width
    /// (wheel speeds) and the centre-of-mass offset d (P_l sits d + L ahead of the axle); the
    /// same values as `[actuator.chair]` and, in simulation, `[world.chair]`.
    pub chair: ChairParams,
}

impl Default for ControllerConfig {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            max_speed_m_s: 0.5,
            max_accel_m_s2: 0.3,
            max_decel_m_s2: 0.3,
            max_lateral_accel_m_s2: 0.25,
            max_yaw_rate_rad_s: 0.8,
            creep_speed_m_s: 0.03,
            speed_mask: String::new(),
            speed_mask_base: 100.0,
            speed_mask_multiplier: -1.0,
            speed_mask_unit: "percent".into(),
            path_resample_m: 0.05,
            path_smoothing_passes: 8,
            max_tracking_error_m: 0.4,
            axle_on_path: true,
            lookahead_l_m: 0.15,
            poles: [-2.5, -3.0],
            max_wheel_speed_rad_s: 4.5,
            actuator_lag_s: 0.0,
            max_reverse_speed_m_s: 0.05,
            pose_timeout_ms: 300,
            scan_timeout_ms: 500,
            blind_min_fraction: 0.02,
            blind_scans: 3,
            odometry_buffer_s: 2.0,
            goal_tolerance_m: 0.10,
            braking_decel_m_s2: 0.5,
            stop_margin_m: 0.20,
            chair_front_m: 0.35,
            chair_half_width_m: 0.20,
            side_margin_m: 0.05,
            pivot_rate_rad_s: 0.4,
            pivot_heading_error_rad: 0.2,
            align_first_rad: 0.785,
            laser_x_m: 0.145,
            laser_y_m: 0.0,
            laser_yaw_rad: 0.0,
            chair: ChairParams::default(),
        }
    }
}

impl ControllerConfig {
    /// What `check-config` says about a valid config: where P_l is and the poles.
    pub fn summary(&self) -> String {
        format!(
            "P_l {:.3} m ahead of the axle, poles {:?}",
            self.chair.com_offset_m + self.lookahead_l_m,
            self.poles
        )
    }

    /// Proportional gain K_p = p1 * p2 of each output channel, 1/s^2.
    pub fn kp(&self) -> f64 {
        self.poles[0] * self.poles[1]
    }

    /// Derivative gain K_d = -(p1 + p2) of each output channel, 1/s.
    pub fn kd(&self) -> f64 {
        -(self.poles[0] + self.poles[1])
    }

    /// The speed mask `speed_mask` names (relative to the config file at `config`), loaded;
    /// `None` when none is set. Assumes a validated config.
    pub fn load_speed_mask(
        &self,
        config: Option<&std::path::Path>,
    ) -> Result<Option<SpeedMask>, ConfigError> {
        if self.speed_mask.is_empty() {
            return Ok(None);
        }
        let path = wheelchair_runtime::config::resolve(config, &self.speed_mask);
        let unit = self.speed_mask_unit.parse().map_err(|reason| ConfigError {
            key: "speed_mask_unit",
            reason,
        })?;
        SpeedMask::load(
            &path,
            self.speed_mask_base,
            self.speed_mask_multiplier,
            unit,
        )
        .map(Some)
        .map_err(|e| ConfigError {
            key: "speed_mask",
            reason: e.to_string(),
        })
    }

    /// Checks ranges that serde cannot: positive rates and limits, stable poles.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let positive: [(&'static str, f64); 15] = [
            ("rate_hz", self.rate_hz),
            ("max_speed_m_s", self.max_speed_m_s),
            ("max_accel_m_s2", self.max_accel_m_s2),
            ("max_decel_m_s2", self.max_decel_m_s2),
            ("max_lateral_accel_m_s2", self.max_lateral_accel_m_s2),
            ("max_yaw_rate_rad_s", self.max_yaw_rate_rad_s),
            ("path_resample_m", self.path_resample_m),
            ("max_tracking_error_m", self.max_tracking_error_m),
            ("max_wheel_speed_rad_s", self.max_wheel_speed_rad_s),
            ("odometry_buffer_s", self.odometry_buffer_s),
            ("goal_tolerance_m", self.goal_tolerance_m),
            ("braking_decel_m_s2", self.braking_decel_m_s2),
            ("chair_half_width_m", self.chair_half_width_m),
            ("pivot_heading_error_rad", self.pivot_heading_error_rad),
            ("align_first_rad", self.align_first_rad),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return Err(ConfigError {
                    key,
                    reason: format!("must be a positive number, got {v}"),
                });
            }
        }
        let non_negative: [(&'static str, f64); 8] = [
            ("actuator_lag_s", self.actuator_lag_s),
            ("creep_speed_m_s", self.creep_speed_m_s),
            ("lookahead_l_m", self.lookahead_l_m),
            ("max_reverse_speed_m_s", self.max_reverse_speed_m_s),
            ("stop_margin_m", self.stop_margin_m),
            ("chair_front_m", self.chair_front_m),
            ("side_margin_m", self.side_margin_m),
            ("pivot_rate_rad_s", self.pivot_rate_rad_s),
        ];
        for (key, v) in non_negative {
            if !(v.is_finite() && v >= 0.0) {
                return Err(ConfigError {
                    key,
                    reason: format!("must be zero or positive, got {v}"),
                });
            }
        }
        for (key, v) in [
            ("laser_x_m", self.laser_x_m),
            ("laser_y_m", self.laser_y_m),
            ("laser_yaw_rad", self.laser_yaw_rad),
        ] {
            if !v.is_finite() {
                return Err(ConfigError {
                    key,
                    reason: format!("must be finite, got {v}"),
                });
            }
        }
        if !self.poles.iter().all(|p| p.is_finite() && *p < 0.0) {
            return Err(ConfigError {
                key: "poles",
                reason: format!("both poles must be negative (stable), got {:?}", self.poles),
            });
        }
        for (key, v) in [
            ("speed_mask_base", self.speed_mask_base),
            ("speed_mask_multiplier", self.speed_mask_multiplier),
        ] {
            if !v.is_finite() {
                return Err(ConfigError {
                    key,
                    reason: format!("{v} is not finite"),
                });
            }
        }
        self.speed_mask_unit
            .parse::<SpeedUnit>()
            .map_err(|reason| ConfigError {
                key: "speed_mask_unit",
                reason,
            })?;
        if self.creep_speed_m_s > self.max_speed_m_s {
            return Err(ConfigError {
                key: "creep_speed_m_s",
                reason: "must not exceed max_speed_m_s".into(),
            });
        }
        self.chair.validate().map_err(|e| ConfigError {
            key: "chair",
            reason: e.to_string(),
        })?;
        // Both are safety checks: 0 would switch the scan check off, and a huge value wraps
        // when turned into nanoseconds (or never fires).
        for (key, v, hi) in [
            ("pose_timeout_ms", self.pose_timeout_ms, 1000),
            ("scan_timeout_ms", self.scan_timeout_ms, 2000),
        ] {
            if !(1..=hi).contains(&v) {
                return Err(ConfigError {
                    key,
                    reason: format!("{v} ms is outside 1..={hi}"),
                });
            }
        }
        // The blind-laser check: neither bound may switch it off.
        if !(0.005..=0.5).contains(&self.blind_min_fraction) {
            return Err(ConfigError {
                key: "blind_min_fraction",
                reason: format!("{} is outside 0.005..=0.5", self.blind_min_fraction),
            });
        }
        if !(1..=10).contains(&self.blind_scans) {
            return Err(ConfigError {
                key: "blind_scans",
                reason: format!("{} is outside 1..=10", self.blind_scans),
            });
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_check_summary_places_p_l_and_gives_the_poles() {
        let cfg = ControllerConfig::default();
        let s = cfg.summary();
        let d = cfg.chair.com_offset_m + cfg.lookahead_l_m;
        assert!(
            s.starts_with(&format!("P_l {d:.3} m ahead of the axle")),
            "{s}"
        );
        assert!(s.ends_with(&format!("poles {:?}", cfg.poles)), "{s}");
    }

    #[test]
    fn defaults_validate_and_gains_follow_the_poles() {
        let c = ControllerConfig::default();
        c.validate().unwrap();
        // (s + 2.5)(s + 3) = s^2 + 5.5 s + 7.5
        assert!((c.kp() - 7.5).abs() < 1e-12);
        assert!((c.kd() - 5.5).abs() < 1e-12);
    }

    #[test]
    fn the_documented_fragment_is_the_defaults() {
        let text = include_str!("../config.toml");
        let root: toml::Table = text.parse().unwrap();
        let cfg: ControllerConfig = root["controller"].clone().try_into().unwrap();
        assert_eq!(cfg, ControllerConfig::default());
    }

    #[test]
    fn unstable_poles_and_unknown_keys_are_refused() {
        let c = ControllerConfig {
            poles: [1.0, -2.0],
            ..Default::default()
        };
        assert_eq!(c.validate().unwrap_err().key, "poles");
        for (c, key) in [
            (
                ControllerConfig {
                    scan_timeout_ms: 0,
                    ..Default::default()
                },
                "scan_timeout_ms",
            ),
            (
                ControllerConfig {
                    pose_timeout_ms: i64::MAX as u64,
                    ..Default::default()
                },
                "pose_timeout_ms",
            ),
        ] {
            assert_eq!(c.validate().unwrap_err().key, key);
        }
        let e = toml::from_str::<ControllerConfig>("max_sped_m_s = 1.0").unwrap_err();
        assert!(e.to_string().contains("max_sped_m_s"), "{e}");
    }
}
