//! The `[localizer]` configuration section. Every field has a default; unknown keys are an error.

use crate::filter::FilterParams;
use crate::measurement::{MeasurementParams, ModelKind};
use crate::motion::MotionNoise;
use serde::Deserialize;
use std::path::Path;

/// `[localizer]` section of the robot or simulation config.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct LocalizerConfig {
    /// Static map (map_server YAML), relative to the config file. Default: none, use the
    /// mapper's `grid` topic.
    pub map: Option<String>,
    /// Known start pose `[x m, y m, theta rad]` in the map frame. Default: none (global
    /// localization, unless a pose is restored).
    pub initial_pose: Option<[f64; 3]>,
    /// Spread of the initial / restored particle cloud `[xy std m, heading std rad]`.
    /// Default `[0.2, 0.1]`.
    pub initial_std: [f64; 2],
    /// Laser pose in the base frame `[x m, y m, theta rad]`. Default `[0, 0, 0]`.
    pub laser_offset: [f64; 3],
    /// `M_min`, fewest particles per update. Default 100.
    pub min_particles: usize,
    /// `M_max`, most particles per update and size of a global initialization. Default 30000.
    pub max_particles: usize,
    /// Particles of a cloud around a known or restored pose. Default 1000.
    pub pose_particles: usize,
    /// KLD error bound epsilon (algorithm 4.1). Default 0.05.
    pub kld_epsilon: f64,
    /// KLD confidence delta; `z_{1-delta}` is its standard-normal upper quantile. Default 0.01.
    pub kld_delta: f64,
    /// Histogram bin edge in x and y, m. Default 0.5.
    pub bin_xy_m: f64,
    /// Histogram bin edge in heading, degrees. Default 10.
    pub bin_theta_deg: f64,
    /// Odometry motion-model noise `[alpha1 rad²/rad², alpha2 rad²/m², alpha3 m²/m²,
    /// alpha4 m²/rad²]`. Default `[0.05, 0.05, 0.05, 0.05]`.
    pub odom_alpha: [f64; 4],
    /// Odometry faster than this is implausible (a frozen or garbled wheel odometry), m/s.
    /// Default 2.0 (the chair's top speed is 1.6 m/s).
    pub odom_max_speed_m_s: f64,
    /// ... or turning faster than this, rad/s. Default 4.0.
    pub odom_max_rate_rad_s: f64,
    /// While the odometry is implausible, scans update the filter with zero motion and this
    /// much noise per second since the last update: `[m/s, rad/s]`. Default `[0.5, 1.0]`.
    pub odom_fallback_std: [f64; 2],
    /// A scan newer than the newest odometry reading extrapolates it with its velocities for
    /// at most this long, s. Default 0.1.
    pub odom_extrapolate_s: f64,
    /// Measurement model: `likelihood_field` or `beam`. Default `likelihood_field`.
    pub model: ModelKind,
    /// Beams scored per scan, spread evenly over the usable beams; 0 = all. Default 60.
    pub beams: usize,
    /// Std of a hit while tracking, m. Default 0.1.
    pub sigma_hit_m: f64,
    /// Std of a hit during global localization and while lost (a smooth likelihood for sparse
    /// particles), m. Default 0.3.
    pub global_sigma_hit_m: f64,
    /// Mixture weight of a hit. Default 0.9.
    pub z_hit: f64,
    /// Mixture weight of a random reading. Default 0.1.
    pub z_rand: f64,
    /// Beam model: weight of a short reading. Default 0.05.
    pub z_short: f64,
    /// Beam model: weight of a max-range reading. Default 0.05.
    pub z_max: f64,
    /// Beam model: rate of short readings, 1/m. Default 0.5.
    pub lambda_short: f64,
    /// Likelihood field: distances are clipped here, m. Default 2.0.
    pub max_dist_m: f64,
    /// Exponent on the summed log likelihood while tracking (1 = independent beams; the beams of
    /// one scan are not independent, and 0.5 tracks better on the real Intel data). Default 1.0.
    pub weight_exponent: f64,
    /// The same during global localization and while lost: below 1 it flattens the weights so
    /// that look-alike places survive until the robot has seen what tells them apart, instead of
    /// the set collapsing onto the best of sparse particles after one scan. Default 0.1.
    pub global_weight_exponent: f64,
    /// Likelihood field: interpolate bilinearly between cells. Default true.
    pub interpolate: bool,
    /// Range noise growing with the range, as a fraction of the reading: a beam of range `r`
    /// is scored with `sqrt(sigma_hit_m^2 + (f r)^2)` while tracking. Default 0.03 (the
    /// URG-04LX's 3 % beyond 1 m, seed table 2.3; the simulated sensor uses the same).
    pub range_noise_fraction: f64,
    /// Run a filter update after this much travel, m. Default 0.05 (every scan at 0.5 m/s).
    pub update_min_d_m: f64,
    /// ... or this much rotation, rad. Default 0.1.
    pub update_min_a_rad: f64,
    /// ... or when this long passed since the last update while scans keep coming, s: the
    /// scans are checked against the pose even when the odometry says the chair stands (a
    /// frozen encoder must not leave a fresh, "tracking" pose of a chair that moves). Default
    /// 1; in (0, 5].
    pub update_max_interval_s: f64,
    /// Long-term fit average smoothing (augmented MCL). Default 0.001.
    pub alpha_slow: f64,
    /// Short-term fit average smoothing (augmented MCL). Default 0.2 (a kidnapping is noticed
    /// within about 20 updates).
    pub alpha_fast: f64,
    /// Largest fraction of random particles injected per update. Default 0.5.
    pub max_injection: f64,
    /// Fraction of random particles injected per update at least while lost. Default 0.1.
    pub lost_injection: f64,
    /// Converged when the dominant cluster holds at least this share of the weight. Default 0.9.
    pub converged_weight: f64,
    /// ... and its position std is at most this, m. Default 0.3.
    pub converged_std_m: f64,
    /// ... and its heading std is at most this, rad. Default 0.2.
    pub converged_std_rad: f64,
    /// Lost when the short-term fit falls below this share of the long-term fit. Default 0.6.
    pub lost_fit_ratio: f64,
    /// Lost when the short-term fit (per-beam geometric-mean likelihood relative to a perfect
    /// hit, 0..1, with `sigma_hit_m`) falls below this. Default 0.5: the simulated building fits
    /// at 0.8 to 0.95 at the true pose and 0.25 to 0.5 at a look-alike place. A real map fits
    /// worse (the Intel lab at about 0.3 in a map built from other scans, people walking by):
    /// set it to about half of `wheelchair-localizer eval`'s `mean_fit` for the building.
    pub lost_fit_min: f64,
    /// File that keeps the last tracked pose across restarts (JSON, written atomically about
    /// once a second), relative to the config file. Default: none (the history-1 `pose` topic
    /// alone restores it).
    pub state_file: Option<String>,
    /// A restored pose older than this is ignored, s. Default 600.
    pub restore_max_age_s: f64,
    /// Write the state file at most this often while tracking, s. Default 0.2: a restart
    /// carries the saved pose forward by the odometry since, so a fresh record matters little,
    /// but when the actuator restarted too (a new odom frame) the record is used as it is.
    pub state_save_period_s: f64,
    /// Rebuild the likelihood field from the mapper's grid at most this often, s. Default 5.
    pub grid_rebuild_s: f64,
    /// Input silence after which the service reports degraded, s. Default 0.5.
    pub input_timeout_s: f64,
    /// Seed of the filter's random generator. Default 1.
    pub seed: u64,
}

impl Default for LocalizerConfig {
    fn default() -> Self {
        let f = FilterParams::default();
        let m = MeasurementParams::default();
        Self {
            map: None,
            initial_pose: None,
            initial_std: [0.2, 0.1],
            laser_offset: [0.0; 3],
            min_particles: f.min_particles,
            max_particles: f.max_particles,
            pose_particles: 1000,
            kld_epsilon: f.kld_epsilon,
            kld_delta: f.kld_delta,
            bin_xy_m: f.bin_xy_m,
            bin_theta_deg: f.bin_theta_rad.to_degrees(),
            odom_alpha: [
                f.noise.alpha1,
                f.noise.alpha2,
                f.noise.alpha3,
                f.noise.alpha4,
            ],
            odom_max_speed_m_s: 2.0,
            odom_max_rate_rad_s: 4.0,
            odom_fallback_std: [0.5, 1.0],
            odom_extrapolate_s: 0.1,
            model: m.kind,
            beams: m.beams,
            sigma_hit_m: m.sigma_hit_m,
            global_sigma_hit_m: m.global_sigma_hit_m,
            z_hit: m.z_hit,
            z_rand: m.z_rand,
            z_short: m.z_short,
            z_max: m.z_max,
            lambda_short: m.lambda_short,
            max_dist_m: m.max_dist_m,
            weight_exponent: m.weight_exponent,
            global_weight_exponent: 0.1,
            interpolate: m.interpolate,
            range_noise_fraction: 0.0,
            update_min_d_m: 0.05,
            update_min_a_rad: 0.1,
            update_max_interval_s: 1.0,
            alpha_slow: f.alpha_slow,
            alpha_fast: f.alpha_fast,
            max_injection: f.max_injection,
            lost_injection: 0.1,
            converged_weight: 0.9,
            converged_std_m: 0.3,
            converged_std_rad: 0.2,
            lost_fit_ratio: 0.6,
            lost_fit_min: 0.5,
            state_file: None,
            restore_max_age_s: 600.0,
            state_save_period_s: 0.2,
            grid_rebuild_s: 5.0,
            input_timeout_s: 0.5,
            seed: 1,
        }
    }
}

/// A configuration value that is out of range: names the key and why.
#[derive(Debug, thiserror::Error)]
#[error("[localizer] {key}: {reason}")]
pub struct ConfigError {
    pub key: &'static str,
    pub reason: String,
}

/// `v > 0`, false for NaN (so a NaN in the config is refused, not accepted).
fn positive(v: f64) -> bool {
    v > 0.0
}

/// The section's name in a config file.
pub const SECTION: &str = "localizer";

impl LocalizerConfig {
    /// Reads the `[localizer]` section of the config at `path` (built-in defaults without one)
    /// and validates it: an error names the file, the section and the key (exit code 2).
    pub fn load(path: Option<&Path>) -> Result<Self, wheelchair_runtime::config::ConfigError> {
        wheelchair_runtime::cli::load_checked(path, SECTION, |c: &Self| {
            c.validate().map_err(|e| format!("{}: {}", e.key, e.reason))
        })
    }

    /// Checks ranges that serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key, reason: &str| {
            Err(ConfigError {
                key,
                reason: reason.to_string(),
            })
        };
        if self.min_particles == 0 || self.min_particles > self.max_particles {
            return bad(
                "min_particles",
                "must be at least 1 and at most max_particles",
            );
        }
        if !positive(self.kld_epsilon) {
            return bad("kld_epsilon", "must be positive");
        }
        if !(self.kld_delta > 0.0 && self.kld_delta < 1.0) {
            return bad("kld_delta", "must be in (0, 1)");
        }
        if !positive(self.bin_xy_m) {
            return bad("bin_xy_m", "must be positive");
        }
        if !(self.bin_theta_deg > 0.0 && self.bin_theta_deg <= 360.0) {
            return bad("bin_theta_deg", "must be in (0, 360]");
        }
        if self
            .odom_alpha
            .iter()
            .any(|a| !(a.is_finite() && *a >= 0.0))
        {
            return bad("odom_alpha", "all four must be finite and >= 0");
        }
        if !(positive(self.odom_max_speed_m_s) && positive(self.odom_max_rate_rad_s)) {
            return bad("odom_max_speed_m_s", "odometry limits must be positive");
        }
        if self
            .odom_fallback_std
            .iter()
            .any(|a| !(a.is_finite() && *a >= 0.0))
        {
            return bad("odom_fallback_std", "both must be finite and >= 0");
        }
        if !(self.odom_extrapolate_s >= 0.0 && self.odom_extrapolate_s <= 1.0) {
            return bad("odom_extrapolate_s", "must be in [0, 1]");
        }
        if !(positive(self.sigma_hit_m) && positive(self.global_sigma_hit_m)) {
            return bad("sigma_hit_m", "must be positive");
        }
        if !positive(self.z_hit) || self.z_rand < 0.0 || self.z_short < 0.0 || self.z_max < 0.0 {
            return bad("z_hit", "mixture weights must be >= 0 and z_hit > 0");
        }
        if !positive(self.max_dist_m) {
            return bad("max_dist_m", "must be positive");
        }
        if !(self.range_noise_fraction >= 0.0 && self.range_noise_fraction < 1.0) {
            return bad("range_noise_fraction", "must be in [0, 1)");
        }
        if !positive(self.weight_exponent) {
            return bad("weight_exponent", "must be positive");
        }
        if !positive(self.global_weight_exponent) {
            return bad("global_weight_exponent", "must be positive");
        }
        if self.update_min_d_m < 0.0 || self.update_min_a_rad < 0.0 {
            return bad("update_min_d_m", "update thresholds must be >= 0");
        }
        if !(self.update_max_interval_s > 0.0 && self.update_max_interval_s <= 5.0) {
            return bad(
                "update_max_interval_s",
                "must be in (0, 5]: a standing chair's scans must still be checked",
            );
        }
        if !(0.0..=1.0).contains(&self.alpha_slow) || !(0.0..=1.0).contains(&self.alpha_fast) {
            return bad("alpha_fast", "alpha_slow and alpha_fast must be in [0, 1]");
        }
        if !(0.0..=1.0).contains(&self.max_injection) || !(0.0..=1.0).contains(&self.lost_injection)
        {
            return bad("max_injection", "must be in [0, 1]");
        }
        if self
            .initial_std
            .iter()
            .any(|s| !(s.is_finite() && *s >= 0.0))
        {
            return bad("initial_std", "must be finite and >= 0");
        }
        if let Some(p) = self.initial_pose {
            if p.iter().any(|v| !v.is_finite()) {
                return bad("initial_pose", "must be three finite numbers");
            }
        }
        Ok(())
    }

    /// The filter parameters this config describes.
    pub fn filter_params(&self) -> FilterParams {
        FilterParams {
            min_particles: self.min_particles,
            max_particles: self.max_particles,
            kld_epsilon: self.kld_epsilon,
            kld_delta: self.kld_delta,
            bin_xy_m: self.bin_xy_m,
            bin_theta_rad: self.bin_theta_deg.to_radians(),
            noise: MotionNoise::from_array(self.odom_alpha),
            alpha_slow: self.alpha_slow,
            alpha_fast: self.alpha_fast,
            max_injection: self.max_injection,
        }
    }

    /// The measurement parameters this config describes.
    pub fn measurement_params(&self) -> MeasurementParams {
        MeasurementParams {
            kind: self.model,
            beams: self.beams,
            sigma_hit_m: self.sigma_hit_m,
            global_sigma_hit_m: self.global_sigma_hit_m,
            z_hit: self.z_hit,
            z_rand: self.z_rand,
            z_short: self.z_short,
            z_max: self.z_max,
            lambda_short: self.lambda_short,
            max_dist_m: self.max_dist_m,
            weight_exponent: self.weight_exponent,
            interpolate: self.interpolate,
            range_noise_fraction: self.range_noise_fraction,
        }
    }
}
