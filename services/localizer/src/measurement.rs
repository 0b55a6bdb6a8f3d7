//! Measurement models: how well a scan fits the map from a particle's pose.
//!
//! * **Likelihood field** (Thrun, Burgard and Fox, table 6.3; the default): each beam endpoint is
//!   scored by its distance `d` to the nearest occupied cell, `p = z_hit N(d; 0, sigma_hit) +
//!   z_rand / z_max`. The distances come from the exact Euclidean distance transform of the map
//!   (`shared_types::geometry::obstacle_distance_m`), computed once per map; the per-cell log
//!   score is tabulated too, so scoring a beam is one table lookup. Invalid readings and
//!   max-range readings (no return) carry no endpoint and are skipped.
//! * **Beam model** (table 6.1; for comparison): the expected range is ray cast in the map
//!   (`shared_types::geometry::raycast`) and the measured range is scored by the mixture of a
//!   Gaussian hit, an exponential short reading, a max-range spike and a uniform random reading.
//!   It costs one ray cast per beam and particle.
//!
//! Scores are reported relative to a perfect hit (`q = p / p(d = 0)`, so `0 < q <= 1`), which
//! makes the per-beam geometric mean `exp(mean ln q)` an absolute fit quality that the augmented
//! MCL averages compare across scans with different beam counts.

use crate::pose::Pose;
use rand::Rng;
use shared_types::geometry::{obstacle_distance_m, raycast, squared_distance_transform};
use shared_types::map::GridMap;

/// Which measurement model weights the particles (`model` in the config, `--model` of `eval`).
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize, serde::Serialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// Likelihood field over the distance transform (fast, smooth; the default).
    LikelihoodField,
    /// Ray-cast beam model (slow; for comparison).
    Beam,
}

/// Parameters of the measurement models.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MeasurementParams {
    /// Model used to weight particles.
    pub kind: ModelKind,
    /// Beams scored per scan, spread evenly over the usable beams (0 = all).
    pub beams: usize,
    /// Std of a hit around the true range / the nearest obstacle, m (tracking).
    pub sigma_hit_m: f64,
    /// The same during global localization and while lost (coarse: sparse particles need a
    /// smooth likelihood), m.
    pub global_sigma_hit_m: f64,
    /// Mixture weight of a hit.
    pub z_hit: f64,
    /// Mixture weight of a uniformly random reading.
    pub z_rand: f64,
    /// Beam model: mixture weight of an unexpected short reading.
    pub z_short: f64,
    /// Beam model: mixture weight of a max-range reading.
    pub z_max: f64,
    /// Beam model: rate of the short-reading exponential, 1/m.
    pub lambda_short: f64,
    /// Distances beyond this are clipped in the likelihood field, m.
    pub max_dist_m: f64,
    /// Exponent applied to the summed log score before weighting (1 = independent beams;
    /// below 1 flattens an over-confident product of correlated beams).
    pub weight_exponent: f64,
    /// Likelihood field: interpolate bilinearly between cells instead of the nearest cell.
    pub interpolate: bool,
    /// Range noise that grows with the range, as a fraction of the reading: a beam of range
    /// `r` is scored with `sigma = sqrt(sigma_hit^2 + (f r)^2)` while tracking (the URG-04LX:
    /// 3 % of the reading beyond 1 m, seed table 2.3). Without it, the far beams of a long hall
    /// fit badly at the true pose and the fit dips where there is nothing wrong.
    pub range_noise_fraction: f64,
}

impl Default for MeasurementParams {
    fn default() -> Self {
        Self {
            kind: ModelKind::LikelihoodField,
            beams: 60,
            sigma_hit_m: 0.1,
            global_sigma_hit_m: 0.3,
            z_hit: 0.9,
            z_rand: 0.1,
            z_short: 0.05,
            z_max: 0.05,
            lambda_short: 0.5,
            max_dist_m: 2.0,
            weight_exponent: 1.0,
            interpolate: true,
            range_noise_fraction: 0.0,
        }
    }
}

/// Entries of the tabulated `ln q(d)` curve over `d^2` in `[0, max_dist^2]`.
const CURVE_LEN: usize = 4096;

/// The map as the filter sees it: the grid, the signed distance to the nearest obstacle surface,
/// the tabulated likelihood curve and the list of free cells (for uniform sampling).
///
/// A laser beam ends on the *surface* of an obstacle, which is the boundary of an occupied cell,
/// half a cell before its centre (the ray caster returns the entry distance too). Scoring the
/// endpoint against the distance between cell centres would pull every particle half a cell
/// towards the walls it sees, a bias of 2.5 cm at 5 cm cells. So the field holds
/// `d_occupied - res/2` in non-occupied cells and `-(d_non_occupied - res/2)` inside obstacles:
/// interpolated bilinearly it is zero on the cell boundary, where the likelihood peaks.
pub struct MapField {
    /// The occupancy grid.
    pub map: GridMap,
    /// Signed distance from each cell centre to the nearest obstacle surface, m (negative inside
    /// obstacles; clipped to `[-max_dist_m, max_dist_m]`), from
    /// `shared_types::geometry::obstacle_distance_m` and `squared_distance_transform`.
    pub distance_m: Vec<f32>,
    /// `ln q` over `d^2`, `CURVE_LEN` entries up to `max_dist_m^2`: `[fine, coarse]`, for
    /// `sigma_hit_m` (tracking) and `global_sigma_hit_m` (global localization, lost).
    curve: [Vec<f32>; 2],
    /// Table index per unit of `d^2`.
    curve_scale: f32,
    /// `ln q` of an endpoint outside the map (the random-reading floor at `max_dist_m`).
    log_q_outside: [f32; 2],
    /// Maximum range the table was built for, m.
    table_range_max_m: f64,
    /// The coarse `-ln q` of each cell (nearest cell, no interpolation), quantized to
    /// `coarse_step` per code: global localization scores tens of thousands of particles, and
    /// one byte per cell keeps the table in cache. The coarse sigma (0.3 m) is six cells wide,
    /// so neither the quantization (< 0.01 per beam) nor the missing interpolation matter.
    coarse_code: Vec<u8>,
    coarse_step: f32,
    coarse_code_outside: u8,
    /// Indices of free cells.
    free_cells: Vec<u32>,
    params: MeasurementParams,
    inv_res: f64,
}

/// Errors building a [`MapField`].
#[derive(Debug, thiserror::Error)]
pub enum FieldError {
    /// The map has no free cell, so there is nowhere to put particles.
    #[error("the map has no free cell")]
    NoFreeSpace,
    /// The map has no occupied cell, so nothing can be matched.
    #[error("the map has no occupied cell")]
    NoObstacles,
    /// The worker thread building the field panicked.
    #[error("building the likelihood field failed")]
    BuildFailed,
}

impl FieldError {
    /// Whether the grid was blank (no free or no occupied cell): a map still to be built, not
    /// a broken one.
    pub fn is_blank(&self) -> bool {
        matches!(self, Self::NoFreeSpace | Self::NoObstacles)
    }
}

impl MapField {
    /// Precomputes the signed distance field and the likelihood curve of `map`.
    pub fn new(map: GridMap, params: MeasurementParams) -> Result<Self, FieldError> {
        let free_cells: Vec<u32> = map
            .cells
            .iter()
            .enumerate()
            .filter(|(_, &v)| GridMap::is_free_value(v))
            .map(|(k, _)| k as u32)
            .collect();
        if free_cells.is_empty() {
            return Err(FieldError::NoFreeSpace);
        }
        if !map.cells.iter().any(|&v| GridMap::is_occupied_value(v)) {
            return Err(FieldError::NoObstacles);
        }
        let max_d = params.max_dist_m as f32;
        let half = 0.5 * map.resolution as f32;
        let res = map.resolution as f32;
        let outside = obstacle_distance_m(&map);
        let inside = squared_distance_transform(map.width, map.height, |k| {
            !GridMap::is_occupied_value(map.cells[k])
        });
        let distance_m: Vec<f32> = (0..map.cells.len())
            .map(|k| {
                let d = if GridMap::is_occupied_value(map.cells[k]) {
                    -(inside[k].sqrt() * res - half)
                } else {
                    outside[k] - half
                };
                d.clamp(-max_d, max_d)
            })
            .collect();
        let inv_res = 1.0 / map.resolution;
        let mut f = Self {
            map,
            distance_m,
            curve: [Vec::new(), Vec::new()],
            curve_scale: 0.0,
            log_q_outside: [0.0; 2],
            table_range_max_m: 0.0,
            coarse_code: Vec::new(),
            coarse_step: 1.0,
            coarse_code_outside: 0,
            free_cells,
            params,
            inv_res,
        };
        f.build_table(5.6);
        Ok(f)
    }

    /// The parameters the field was built with.
    pub fn params(&self) -> &MeasurementParams {
        &self.params
    }

    /// Number of free cells.
    pub fn free_cell_count(&self) -> usize {
        self.free_cells.len()
    }

    /// Ratio of the random-reading density to the peak hit density, `z_rand / z_max` expressed
    /// in units of `z_hit N(0; sigma)`.
    fn floor_ratio(&self, range_max_m: f64, sigma: f64) -> f64 {
        let p = &self.params;
        let peak = p.z_hit / ((2.0 * std::f64::consts::PI).sqrt() * sigma);
        (p.z_rand / range_max_m.max(0.1)) / peak
    }

    /// (Re)builds the `ln q` curve for a sensor with maximum range `range_max_m` (the random
    /// component's density depends on it): `q(d) = (exp(-d^2 / 2 sigma^2) + f) / (1 + f)` with
    /// `f = (z_rand / z_max) / (z_hit N(0; sigma))`, table 6.3 relative to a perfect hit.
    fn build_table(&mut self, range_max_m: f64) {
        let dmax2 = self.params.max_dist_m * self.params.max_dist_m;
        for (c, sigma) in [self.params.sigma_hit_m, self.params.global_sigma_hit_m]
            .into_iter()
            .enumerate()
        {
            let floor = self.floor_ratio(range_max_m, sigma);
            let s2 = 2.0 * sigma * sigma;
            let norm = (1.0 + floor).ln();
            let lq = |d2: f64| (((-d2 / s2).exp() + floor).ln() - norm) as f32;
            self.curve[c] = (0..=CURVE_LEN)
                .map(|k| lq(k as f64 / CURVE_LEN as f64 * dmax2))
                .collect();
            self.log_q_outside[c] = lq(dmax2);
        }
        self.curve_scale = (CURVE_LEN as f64 / dmax2) as f32;
        self.table_range_max_m = range_max_m;
        // The coarse per-cell codes: -ln q in [0, -ln q(max_dist)] over 255 steps.
        let lo = self.log_q_outside[1].min(-1e-6);
        self.coarse_step = -lo / 255.0;
        let inv = 1.0 / self.coarse_step;
        let code = |lq: f32| ((-lq * inv).round().clamp(0.0, 255.0)) as u8;
        self.coarse_code_outside = code(self.log_q_outside[1]);
        let mut codes = std::mem::take(&mut self.coarse_code);
        codes.clear();
        codes.extend(self.distance_m.iter().map(|&d| code(self.curve_at(d, 1))));
        self.coarse_code = codes;
    }

    /// `ln q` of a signed distance on curve `c` (0 fine, 1 coarse).
    #[inline]
    fn curve_at(&self, d: f32, c: usize) -> f32 {
        let k = ((d * d * self.curve_scale) as usize).min(CURVE_LEN);
        self.curve[c][k]
    }

    /// The maximum range the likelihood table was last built for, m.
    pub fn table_range_max(&self) -> f64 {
        self.table_range_max_m
    }

    /// Makes sure the table matches the sensor's maximum range.
    pub fn ensure_range(&mut self, range_max_m: f64) {
        if (range_max_m - self.table_range_max_m).abs() > 1e-6 {
            self.build_table(range_max_m);
        }
    }

    /// `ln q` of a world point from the distance of the cell it falls in (the floor outside the
    /// map).
    #[inline]
    pub fn log_q_at(&self, x: f64, y: f64, c: usize) -> f32 {
        let fi = (x - self.map.origin_x) * self.inv_res;
        let fj = (y - self.map.origin_y) * self.inv_res;
        if fi >= 0.0 && fj >= 0.0 {
            let (i, j) = (fi as usize, fj as usize);
            if i < self.map.width as usize && j < self.map.height as usize {
                return self.curve_at(self.distance_m[j * self.map.width as usize + i], c);
            }
        }
        self.log_q_outside[c]
    }

    /// `ln q` of a world point with the signed distance interpolated bilinearly between the
    /// four nearest cell centres (zero on the obstacle surface, no half-cell quantization).
    #[inline]
    pub fn log_q_interpolated(&self, x: f64, y: f64, c: usize) -> f32 {
        let fi = (x - self.map.origin_x) * self.inv_res - 0.5;
        let fj = (y - self.map.origin_y) * self.inv_res - 0.5;
        let (w, h) = (self.map.width as usize, self.map.height as usize);
        if fi >= 0.0 && fj >= 0.0 {
            let (i, j) = (fi as usize, fj as usize);
            if i + 1 < w && j + 1 < h {
                let (u, v) = ((fi - i as f64) as f32, (fj - j as f64) as f32);
                let k = j * w + i;
                let t = &self.distance_m;
                let a = t[k] + u * (t[k + 1] - t[k]);
                let b = t[k + w] + u * (t[k + w + 1] - t[k + w]);
                return self.curve_at(a + v * (b - a), c);
            }
        }
        self.log_q_at(x, y, c)
    }

    /// Whether a world point lies in a free cell.
    pub fn is_free(&self, x: f64, y: f64) -> bool {
        self.map
            .cell_of(x, y)
            .is_some_and(|(i, j)| GridMap::is_free_value(self.map.get(i, j)))
    }

    /// A pose drawn uniformly over free space and heading (global localization, injection).
    pub fn random_free_pose<R: Rng + ?Sized>(&self, rng: &mut R) -> Pose {
        let k = self.free_cells[rng.random_range(0..self.free_cells.len())] as usize;
        let w = self.map.width as usize;
        let res = self.map.resolution;
        let x = self.map.origin_x + ((k % w) as f64 + rng.random::<f64>()) * res;
        let y = self.map.origin_y + ((k / w) as f64 + rng.random::<f64>()) * res;
        let theta = rng.random_range(-std::f64::consts::PI..std::f64::consts::PI);
        Pose::new(x, y, theta)
    }
}

/// One beam of a prepared scan in the robot's base frame.
#[derive(Clone, Copy, Debug)]
struct BaseBeam {
    /// Beam direction in the base frame, rad (beam model).
    angle: f64,
    /// Measured range, m, or `f64::INFINITY` for a max-range reading (beam model only).
    range: f64,
}

/// A scan reduced to the beams the model scores, transformed into the base frame once per
/// update instead of once per particle.
#[derive(Clone, Debug, Default)]
pub struct PreparedScan {
    beams: Vec<BaseBeam>,
    /// The likelihood field's view of the beams, as flat f32 arrays: endpoint in the base
    /// frame (m) and the factor `sigma_hit / sigma(r)` that scales a distance before the lookup.
    ex: Vec<f32>,
    ey: Vec<f32>,
    scale: Vec<f32>,
    /// Laser origin in the base frame (beam model).
    laser: Pose,
    /// Score with the coarse likelihood (global localization, lost) instead of the fine one.
    pub coarse: bool,
    /// The sensor's maximum range, m.
    pub range_max_m: f64,
}

/// A scan in metres: `ranges[i]` at `angle_min + i * angle_increment` in the laser frame;
/// a non-finite or non-positive value or one below `range_min_m` is invalid, one at or above
/// `range_max_m` is a max-range reading (no return).
#[derive(Clone, Debug, Default)]
pub struct ScanBeams {
    pub angle_min: f64,
    pub angle_increment: f64,
    pub range_min_m: f64,
    pub range_max_m: f64,
    pub ranges: Vec<f32>,
}

impl ScanBeams {
    /// From a wire [`shared_types::LaserScan`] (millimetres; `RANGE_INVALID` marks invalid).
    pub fn from_laser_scan(scan: &shared_types::LaserScan) -> Self {
        let mut b = Self::default();
        b.fill_from(scan);
        b
    }

    /// Refills this buffer from a wire scan without reallocating.
    pub fn fill_from(&mut self, scan: &shared_types::LaserScan) {
        self.angle_min = scan.angle_min as f64;
        self.angle_increment = scan.angle_increment as f64;
        self.range_min_m = scan.range_min_m as f64;
        self.range_max_m = scan.range_max_m as f64;
        self.ranges.clear();
        self.ranges.extend(scan.ranges().iter().map(|&r| {
            if r == shared_types::RANGE_INVALID {
                f32::NAN
            } else {
                r as f32 * 1e-3
            }
        }));
    }

    /// Classifies beam `i`: `Some(Some(r))` a return at `r`, `Some(None)` a max-range reading,
    /// `None` invalid.
    pub fn reading(&self, i: usize) -> Option<Option<f64>> {
        let r = *self.ranges.get(i)? as f64;
        if !r.is_finite() || r <= 0.0 || r < self.range_min_m {
            None
        } else if r >= self.range_max_m - 1e-3 {
            // Within a millimetre of the maximum (f32 rounding of the wire value): no return.
            Some(None)
        } else {
            Some(Some(r))
        }
    }
}

impl PreparedScan {
    /// Selects `params.beams` beams evenly among the usable ones (returns only for the
    /// likelihood field, returns and max-range readings for the beam model) and transforms them
    /// through the laser mount `mount` (laser pose in the base frame).
    pub fn prepare(&mut self, scan: &ScanBeams, mount: &Pose, params: &MeasurementParams) {
        self.beams.clear();
        self.ex.clear();
        self.ey.clear();
        self.scale.clear();
        self.laser = *mount;
        self.range_max_m = scan.range_max_m;
        let usable: Vec<(usize, Option<f64>)> = (0..scan.ranges.len())
            .filter_map(|i| {
                let r = scan.reading(i)?;
                (r.is_some() || params.kind == ModelKind::Beam).then_some((i, r))
            })
            .collect();
        let n = usable.len();
        let take = if params.beams == 0 {
            n
        } else {
            params.beams.min(n)
        };
        for k in 0..take {
            // Evenly spread, centred in each stride.
            let (i, r) = usable[(k * n + n / 2) / take.max(1)];
            let a = scan.angle_min + i as f64 * scan.angle_increment;
            let range = r.unwrap_or(f64::INFINITY);
            let (s, c) = a.sin_cos();
            let (ex, ey) = if range.is_finite() {
                let e = mount.compose(Pose::new(range * c, range * s, 0.0));
                (e.x, e.y)
            } else {
                (0.0, 0.0)
            };
            self.beams.push(BaseBeam {
                angle: mount.theta + a,
                range,
            });
            let sigma = params.sigma_hit_m;
            let grown = if range.is_finite() {
                sigma.hypot(params.range_noise_fraction * range)
            } else {
                sigma
            };
            self.ex.push(ex as f32);
            self.ey.push(ey as f32);
            self.scale.push((sigma / grown) as f32);
        }
    }

    /// Number of beams scored.
    pub fn len(&self) -> usize {
        self.beams.len()
    }

    /// Whether no beam is usable (then the scan carries no information).
    pub fn is_empty(&self) -> bool {
        self.beams.is_empty()
    }

    /// Summed `ln q` of all scored beams seen from `pose`.
    pub fn log_score(&self, field: &MapField, pose: &Pose) -> f64 {
        match field.params.kind {
            ModelKind::LikelihoodField => self.likelihood_field(field, pose),
            ModelKind::Beam => self.beam_model(field, pose),
        }
    }

    /// Table 6.3: one lookup per beam endpoint. The endpoints are moved into the grid's cell
    /// coordinates with one rotation per particle (its sine and cosine computed once, scaled
    /// by the inverse resolution) and f32 arithmetic; the coarse likelihood reads one byte per
    /// beam, the fine one interpolates the distance and looks the scaled distance up.
    fn likelihood_field(&self, field: &MapField, pose: &Pose) -> f64 {
        let m = &field.map;
        let inv = field.inv_res;
        let (s, c) = pose.theta.sin_cos();
        let (s, c) = ((s * inv) as f32, (c * inv) as f32);
        let (w, h) = (m.width as usize, m.height as usize);
        if self.coarse {
            let ox = ((pose.x - m.origin_x) * inv) as f32;
            let oy = ((pose.y - m.origin_y) * inv) as f32;
            let codes = &field.coarse_code;
            let outside = field.coarse_code_outside as u32;
            let mut sum = 0u32;
            for (&ex, &ey) in self.ex.iter().zip(&self.ey) {
                let fx = ox + c * ex - s * ey;
                let fy = oy + s * ex + c * ey;
                // Negative and NaN coordinates saturate to 0 / fail the compare below.
                let (i, j) = (fx as usize, fy as usize);
                sum += if fx >= 0.0 && fy >= 0.0 && i < w && j < h {
                    codes[j * w + i] as u32
                } else {
                    outside
                };
            }
            return -(sum as f64) * field.coarse_step as f64;
        }
        let mut sum = 0f32;
        if field.params.interpolate {
            // Cell centres at integer coordinates for the bilinear weights.
            let ox = ((pose.x - m.origin_x) * inv - 0.5) as f32;
            let oy = ((pose.y - m.origin_y) * inv - 0.5) as f32;
            let t = &field.distance_m;
            for ((&ex, &ey), &k) in self.ex.iter().zip(&self.ey).zip(&self.scale) {
                let fx = ox + c * ex - s * ey;
                let fy = oy + s * ex + c * ey;
                let (i, j) = (fx as usize, fy as usize);
                sum += if fx >= 0.0 && fy >= 0.0 && i + 1 < w && j + 1 < h {
                    let (u, v) = (fx - i as f32, fy - j as f32);
                    let q = j * w + i;
                    let a = t[q] + u * (t[q + 1] - t[q]);
                    let b = t[q + w] + u * (t[q + w + 1] - t[q + w]);
                    field.curve_at((a + v * (b - a)) * k, 0)
                } else {
                    field.log_q_outside[0]
                };
            }
        } else {
            let ox = ((pose.x - m.origin_x) * inv) as f32;
            let oy = ((pose.y - m.origin_y) * inv) as f32;
            for ((&ex, &ey), &k) in self.ex.iter().zip(&self.ey).zip(&self.scale) {
                let fx = ox + c * ex - s * ey;
                let fy = oy + s * ex + c * ey;
                let (i, j) = (fx as usize, fy as usize);
                sum += if fx >= 0.0 && fy >= 0.0 && i < w && j < h {
                    field.curve_at(field.distance_m[j * w + i] * k, 0)
                } else {
                    field.log_q_outside[0]
                };
            }
        }
        sum as f64
    }

    /// Table 6.1: the four-component mixture against a ray-cast expected range.
    fn beam_model(&self, field: &MapField, pose: &Pose) -> f64 {
        let p = &field.params;
        let sigma = if self.coarse {
            p.global_sigma_hit_m
        } else {
            p.sigma_hit_m
        };
        let zmax = self.range_max_m.max(0.1);
        let lo = pose.compose(self.laser);
        let norm_hit = 1.0 / ((2.0 * std::f64::consts::PI).sqrt() * sigma);
        let rand = p.z_rand / zmax;
        let peak = p.z_hit * norm_hit + rand;
        let mut sum = 0.0;
        for b in &self.beams {
            let expected = raycast(
                &field.map,
                lo.x,
                lo.y,
                pose.theta + b.angle,
                zmax,
                GridMap::is_occupied_value,
            );
            let mut prob = rand;
            if b.range.is_finite() {
                let e = b.range - expected;
                prob += p.z_hit * norm_hit * (-e * e / (2.0 * sigma * sigma)).exp();
                if b.range < expected {
                    let eta = 1.0 / (1.0 - (-p.lambda_short * expected).exp()).max(1e-9);
                    prob += p.z_short * eta * p.lambda_short * (-p.lambda_short * b.range).exp();
                }
            } else {
                // A max-range reading: the spike, and a hit when nothing is in range.
                prob += p.z_max;
                if expected >= zmax - 1e-6 {
                    prob += p.z_hit * norm_hit;
                }
            }
            sum += (prob / peak).min(1.0).ln();
        }
        sum
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 5 m x 4 m room with walls one cell thick, free inside.
    pub(crate) fn room() -> GridMap {
        GridMap::walled_room(100, 80, 0.05)
    }

    fn scan_from(map: &GridMap, pose: &Pose, n: usize) -> ScanBeams {
        let inc = std::f64::consts::TAU / n as f64;
        ScanBeams {
            angle_min: -std::f64::consts::PI,
            angle_increment: inc,
            range_min_m: 0.02,
            range_max_m: 5.6,
            ranges: (0..n)
                .map(|i| {
                    let a = pose.theta - std::f64::consts::PI + i as f64 * inc;
                    raycast(map, pose.x, pose.y, a, 5.6, GridMap::is_occupied_value) as f32
                })
                .collect(),
        }
    }

    #[test]
    fn true_pose_scores_best_in_both_models() {
        let truth = Pose::new(1.7, 1.3, 0.4);
        for kind in [ModelKind::LikelihoodField, ModelKind::Beam] {
            let params = MeasurementParams {
                kind,
                beams: 36,
                ..Default::default()
            };
            let field = MapField::new(room(), params).unwrap();
            let scan = scan_from(&field.map, &truth, 360);
            let mut prep = PreparedScan::default();
            prep.prepare(&scan, &Pose::default(), &params);
            assert_eq!(prep.len(), 36);
            let best = prep.log_score(&field, &truth);
            for off in [
                Pose::new(0.2, 0.0, 0.0),
                Pose::new(0.0, -0.2, 0.0),
                Pose::new(0.0, 0.0, 0.1),
            ] {
                let p = Pose::new(truth.x + off.x, truth.y + off.y, truth.theta + off.theta);
                let s = prep.log_score(&field, &p);
                assert!(
                    s < best - 1.0,
                    "{kind:?}: {off:?} scores {s} vs truth {best}"
                );
            }
            // Scores are relative to a perfect hit, so never positive.
            assert!(best <= 1e-6, "{best}");
        }
    }

    #[test]
    fn invalid_and_max_range_beams_are_skipped_by_the_likelihood_field() {
        let params = MeasurementParams {
            beams: 0,
            ..Default::default()
        };
        let scan = ScanBeams {
            angle_min: 0.0,
            angle_increment: 0.1,
            range_min_m: 0.02,
            range_max_m: 5.6,
            ranges: vec![f32::NAN, 0.0, 0.01, 5.6, 9.0, 1.0, f32::INFINITY],
        };
        let mut prep = PreparedScan::default();
        prep.prepare(&scan, &Pose::default(), &params);
        assert_eq!(prep.len(), 1, "only the 1.0 m return is an endpoint");
        let beam = MeasurementParams {
            kind: ModelKind::Beam,
            beams: 0,
            ..Default::default()
        };
        prep.prepare(&scan, &Pose::default(), &beam);
        // 5.6 and 9.0 are max-range readings; an infinite range is invalid.
        assert_eq!(
            prep.len(),
            3,
            "the beam model also scores the two max-range readings"
        );
    }
}
