//! Simulated URG-04LX: ray casting in the world map at the chair's true pose.
//!
//! Geometry of the real sensor: 682 beams from step 44 to 725 of 1024 per revolution
//! (0.3515625 degree apart), step 384 straight ahead, 20 mm to 5.6 m, one scan per 100 ms.
//! Each beam is cast with [`shared_types::geometry::raycast`] (exact grid traversal, so no ray
//! slips through a wall at a diagonal) from the laser's pose, which is the true pose of the axle
//! centre composed with the configured mount offset. A beam that hits nothing within range
//! reads `range_max` (5600 mm, "no return"). Range noise is Gaussian with a standard deviation
//! of `noise_fraction` of the reading (3 %, seed table 2.3); a configurable fraction of beams
//! reads invalid, as the real sensor's error codes do. Seeded, so a run is reproducible.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::Deserialize;
use shared_types::geometry::raycast;
use shared_types::map::GridMap;
use shared_types::{LaserScan, RANGE_INVALID, SCAN_CAPACITY};

/// `[sensor.sim]` configuration.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// World map (map_server YAML), relative to the config file. Default `""` (required for
    /// the sim backend).
    pub map: String,
    /// First measured step. Default 44.
    pub first_step: u32,
    /// Last measured step. Default 725.
    pub last_step: u32,
    /// Step looking straight ahead. Default 384.
    pub front_step: u32,
    /// Steps per revolution. Default 1024.
    pub steps_per_revolution: u32,
    /// Shortest valid range, m. Default 0.02.
    pub range_min_m: f64,
    /// Longest range, m; beyond it "no return". Default 5.6.
    pub range_max_m: f64,
    /// Range noise standard deviation as a fraction of the reading. Default 0.03.
    pub noise_fraction: f64,
    /// Fraction of beams that read invalid (error code), 0..1. Default 0.01.
    pub invalid_fraction: f64,
    /// Scans per second, Hz. Default 10.
    pub rate_hz: f64,
    /// Noise seed. Default 1.
    pub seed: u64,
    /// Laser position ahead of the axle centre, m. Default 0.145.
    pub mount_x_m: f64,
    /// Laser position left of the axle centre, m. Default 0.
    pub mount_y_m: f64,
    /// Laser yaw relative to the chair, rad. Default 0.
    pub mount_yaw_rad: f64,
    /// A true pose older than this is stale: no scan is published, ms. Default 300.
    pub max_pose_age_ms: u64,
}

impl Default for SimConfig {
    fn default() -> Self {
        Self {
            map: String::new(),
            first_step: 44,
            last_step: 725,
            front_step: 384,
            steps_per_revolution: 1024,
            range_min_m: 0.02,
            range_max_m: 5.6,
            noise_fraction: 0.03,
            invalid_fraction: 0.01,
            rate_hz: 10.0,
            seed: 1,
            mount_x_m: 0.145,
            mount_y_m: 0.0,
            mount_yaw_rad: 0.0,
            max_pose_age_ms: 300,
        }
    }
}

/// Errors of a simulated-laser configuration.
#[derive(Debug, thiserror::Error)]
pub enum SimError {
    /// A value is out of range.
    #[error("sensor.sim.{key}: {reason}")]
    Invalid {
        /// The key.
        key: &'static str,
        /// Why.
        reason: String,
    },
}

impl SimConfig {
    /// Checks the values (one error naming the key).
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |key, reason: &str| {
            Err(SimError::Invalid {
                key,
                reason: reason.into(),
            })
        };
        if self.steps_per_revolution == 0 {
            return bad("steps_per_revolution", "must be positive");
        }
        if self.last_step < self.first_step {
            return bad("last_step", "must not be below first_step");
        }
        if (self.last_step - self.first_step + 1) as usize > SCAN_CAPACITY {
            return bad("last_step", "more beams than a LaserScan holds");
        }
        if !(self.range_max_m > self.range_min_m && self.range_max_m <= 65.0) {
            return bad("range_max_m", "must exceed range_min_m and be at most 65 m");
        }
        if !(0.0..=1.0).contains(&self.invalid_fraction) {
            return bad("invalid_fraction", "must be within 0..1");
        }
        if !(0.0..1.0).contains(&self.noise_fraction) {
            return bad("noise_fraction", "must be within 0..1");
        }
        if !(self.rate_hz > 0.0 && self.rate_hz <= 100.0) {
            return bad("rate_hz", "must be within (0, 100]");
        }
        Ok(())
    }

    /// Number of beams.
    pub fn beams(&self) -> usize {
        (self.last_step.saturating_sub(self.first_step) + 1) as usize
    }

    /// Angle between beams, rad.
    pub fn increment(&self) -> f64 {
        std::f64::consts::TAU / self.steps_per_revolution as f64
    }

    /// Angle of beam 0 relative to the laser's forward axis, rad.
    pub fn angle_min(&self) -> f64 {
        (self.first_step as f64 - self.front_step as f64) * self.increment()
    }
}

/// Whether a map cell stops the laser: occupied, or unknown (the world ends there).
pub fn blocks_laser(v: u8) -> bool {
    GridMap::is_occupied_value(v) || v == shared_types::CELL_UNKNOWN
}

/// The simulated laser.
pub struct SimLaser {
    cfg: SimConfig,
    map: GridMap,
    rng: ChaCha8Rng,
}

impl SimLaser {
    /// A laser in `map` (the configuration must [`SimConfig::validate`]).
    pub fn new(map: GridMap, cfg: SimConfig) -> Result<Self, SimError> {
        cfg.validate()?;
        let rng = ChaCha8Rng::seed_from_u64(cfg.seed);
        Ok(Self { cfg, map, rng })
    }

    /// The configuration.
    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// The exact, noiseless range of every beam from the chair pose `(x, y, theta)` in metres
    /// (`range_max` where nothing is hit).
    pub fn true_ranges(&self, x: f64, y: f64, theta: f64) -> Vec<f64> {
        let c = &self.cfg;
        let (s, co) = theta.sin_cos();
        let lx = x + co * c.mount_x_m - s * c.mount_y_m;
        let ly = y + s * c.mount_x_m + co * c.mount_y_m;
        let lt = theta + c.mount_yaw_rad;
        (0..c.beams())
            .map(|i| {
                let a = lt + c.angle_min() + i as f64 * c.increment();
                raycast(&self.map, lx, ly, a, c.range_max_m, blocks_laser)
            })
            .collect()
    }

    /// One noisy scan from the chair pose into `msg` (ranges, geometry, header stamp
    /// `stamp_ns` = the time of the true pose).
    pub fn scan(&mut self, x: f64, y: f64, theta: f64, stamp_ns: u64, msg: &mut LaserScan) {
        let truth = self.true_ranges(x, y, theta);
        let c = &self.cfg;
        let max_mm = (c.range_max_m * 1000.0).round() as u16;
        for (slot, &r) in msg.ranges_mm.iter_mut().zip(&truth) {
            *slot = if c.invalid_fraction > 0.0 && self.rng.random::<f64>() < c.invalid_fraction {
                RANGE_INVALID
            } else if r >= c.range_max_m {
                max_mm // no return within range
            } else {
                let n: f64 = StandardNormal.sample(&mut self.rng);
                let noisy = r * (1.0 + c.noise_fraction * n);
                if noisy < c.range_min_m {
                    RANGE_INVALID // the real sensor reports an error code this close
                } else {
                    ((noisy * 1000.0).round() as u16).min(max_mm)
                }
            };
        }
        msg.count = truth.len() as u32;
        msg.angle_min = c.angle_min() as f32;
        msg.angle_increment = c.increment() as f32;
        msg.range_min_m = c.range_min_m as f32;
        msg.range_max_m = c.range_max_m as f32;
        msg.scan_time_s = (1.0 / c.rate_hz) as f32;
        msg.header.stamp_ns = stamp_ns;
        msg.header.origin_stamp_ns = stamp_ns;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::CELL_MAX;

    /// A 6 m x 4 m room at 5 cm: walls one cell thick on the border, free inside; origin at
    /// (0, 0).
    fn room() -> GridMap {
        GridMap::walled_room(120, 80, 0.05)
    }

    fn zeroed_scan() -> Box<LaserScan> {
        bytemuck::allocation::zeroed_box()
    }

    /// Exact distance from (x, y) along `a` to the inner faces of the room's walls
    /// (x = 0.05, x = 5.95, y = 0.05, y = 3.95).
    fn room_distance(x: f64, y: f64, a: f64) -> f64 {
        let (s, c) = a.sin_cos();
        let mut d = f64::INFINITY;
        if c > 1e-12 {
            d = d.min((5.95 - x) / c);
        }
        if c < -1e-12 {
            d = d.min((0.05 - x) / c);
        }
        if s > 1e-12 {
            d = d.min((3.95 - y) / s);
        }
        if s < -1e-12 {
            d = d.min((0.05 - y) / s);
        }
        d
    }

    #[test]
    fn urg_geometry_is_the_datasheet() {
        let c = SimConfig::default();
        assert_eq!(c.beams(), 682);
        assert!((c.increment().to_degrees() - 0.3515625).abs() < 1e-12);
        // beam 340 is step 384: straight ahead
        assert!((c.angle_min() + 340.0 * c.increment()).abs() < 1e-12);
    }

    #[test]
    fn noiseless_ranges_match_the_room_geometry() {
        let cfg = SimConfig {
            mount_x_m: 0.0,
            ..SimConfig::default()
        };
        let laser = SimLaser::new(room(), cfg.clone()).unwrap();
        let (x, y, th) = (2.0, 1.5, 0.3);
        let r = laser.true_ranges(x, y, th);
        let mut checked = 0;
        for (i, &ri) in r.iter().enumerate() {
            let a = th + cfg.angle_min() + i as f64 * cfg.increment();
            let exact = room_distance(x, y, a).min(cfg.range_max_m);
            // raycast returns the entry into the wall cell, which is the inner face: exact up
            // to floating point.
            assert!((ri - exact).abs() < 1e-6, "beam {i}: {ri} vs {exact}");
            checked += 1;
        }
        assert_eq!(checked, 682);
    }

    #[test]
    fn noisy_ranges_stay_within_the_noise() {
        let cfg = SimConfig {
            invalid_fraction: 0.0,
            mount_x_m: 0.0,
            ..SimConfig::default()
        };
        let mut laser = SimLaser::new(room(), cfg.clone()).unwrap();
        let (x, y, th) = (3.0, 2.0, -0.7);
        let truth = laser.true_ranges(x, y, th);
        let mut msg = zeroed_scan();
        let mut z = Vec::new();
        for _ in 0..20 {
            laser.scan(x, y, th, 7, &mut msg);
            assert_eq!(msg.count, 682);
            assert_eq!(msg.header.stamp_ns, 7);
            for (k, &t) in truth.iter().enumerate() {
                if t < cfg.range_max_m * 0.9 {
                    let m = msg.ranges_mm[k] as f64 * 1e-3;
                    z.push((m - t) / (cfg.noise_fraction * t));
                }
            }
        }
        // Normalised errors: mean ~0, standard deviation ~1 (13 000 samples: 5 % tolerance
        // covers the sampling error and the 0.5 mm quantisation).
        let n = z.len() as f64;
        let mean = z.iter().sum::<f64>() / n;
        let sd = (z.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n).sqrt();
        assert!(n > 10_000.0);
        assert!(mean.abs() < 0.05, "mean {mean}");
        assert!((sd - 1.0).abs() < 0.05, "sd {sd}");
        assert!(z.iter().all(|v| v.abs() < 6.0));
    }

    #[test]
    fn invalid_fraction_is_honoured_and_seeded() {
        let cfg = SimConfig {
            invalid_fraction: 0.2,
            ..SimConfig::default()
        };
        let mut a = SimLaser::new(room(), cfg.clone()).unwrap();
        let mut b = SimLaser::new(room(), cfg).unwrap();
        let (mut ma, mut mb) = (zeroed_scan(), zeroed_scan());
        let mut invalid = 0;
        for _ in 0..10 {
            a.scan(3.0, 2.0, 0.0, 0, &mut ma);
            b.scan(3.0, 2.0, 0.0, 0, &mut mb);
            assert_eq!(ma.ranges(), mb.ranges(), "same seed, same scan");
            invalid += ma.ranges().iter().filter(|&&r| r == RANGE_INVALID).count();
        }
        let frac = invalid as f64 / 6820.0;
        // binomial sd = sqrt(0.2*0.8/6820) = 0.005: 4 sd
        assert!((frac - 0.2).abs() < 0.02, "{frac}");
    }

    #[test]
    fn no_ray_slips_through_a_diagonal_wall() {
        // A one-cell-thick staircase wall along x = y (cells (k, k) occupied): 8-connected
        // cells only, the classic case where a sampled ray passes between two corners.
        let (w, h) = (100u32, 100u32);
        let mut m = GridMap::unknown(w, h, 0.05, 0.0, 0.0);
        m.cells.fill(0);
        for k in 0..w {
            let idx = m.index(k, k);
            m.cells[idx] = CELL_MAX;
        }
        let cfg = SimConfig {
            mount_x_m: 0.0,
            invalid_fraction: 0.0,
            range_max_m: 5.6,
            ..SimConfig::default()
        };
        let laser = SimLaser::new(m, cfg.clone()).unwrap();
        // From below-right of the diagonal (y < x), every beam that points across the
        // diagonal must stop at it.
        let (x, y) = (3.0, 1.0);
        let mut checked = 0;
        for th in [0.5f64, 1.2, 2.0, 2.6] {
            let r = laser.true_ranges(x, y, th);
            for (i, &ri) in r.iter().enumerate() {
                let a = th + cfg.angle_min() + i as f64 * cfg.increment();
                let (s, c) = a.sin_cos();
                // Where the ray meets the line y = x, if it does inside the map and in range.
                if s - c <= 1e-9 {
                    continue;
                }
                let t = (x - y) / (s - c);
                let (cx, cy) = (x + c * t, y + s * t);
                if t >= cfg.range_max_m || !(0.0..5.0).contains(&cx) || !(0.0..5.0).contains(&cy) {
                    continue;
                }
                checked += 1;
                // The wall cells straddle the line: the ray stops at most one cell diagonal
                // past the line, never beyond.
                assert!(
                    ri <= t + 0.05 * std::f64::consts::SQRT_2 + 1e-9,
                    "beam {i} at {a:.3} rad went {ri:.3} m, past the wall at {t:.3} m"
                );
            }
        }
        assert!(checked > 1000, "only {checked} beams crossed the diagonal");
    }

    #[test]
    fn mount_offset_moves_the_ray_origin() {
        let cfg = SimConfig {
            mount_x_m: 0.5,
            invalid_fraction: 0.0,
            ..SimConfig::default()
        };
        let laser = SimLaser::new(room(), cfg).unwrap();
        // facing +x from x=2: the laser sits at x=2.5, so straight ahead reads 5.95-2.5
        let r = laser.true_ranges(2.0, 2.0, 0.0);
        assert!((r[340] - 3.45).abs() < 1e-6, "{}", r[340]);
    }

    #[test]
    fn bad_config_names_the_key() {
        let cfg = SimConfig {
            invalid_fraction: 2.0,
            ..SimConfig::default()
        };
        let e = SimLaser::new(room(), cfg).err().unwrap().to_string();
        assert!(e.contains("invalid_fraction"), "{e}");
    }
}
