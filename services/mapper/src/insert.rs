//! The inverse sensor model and scan insertion by exact grid traversal.
//!
//! For each beam of a scan taken at laser pose `(x, y, theta)` in the map frame:
//!
//! * invalid readings ([`RANGE_INVALID`] or below `range_min_m`) are skipped;
//! * a hit at range `r` is evidence of occupancy at the hit, spread over a lobe on the sensor's
//!   side of it whose width grows with range: the URG's accuracy is a fraction (3%) of the
//!   reading, so `sigma = max(accuracy * r, resolution / 2)` and the cells from
//!   `r - lobe_sigmas * sigma` to the hit get `w * logit(p_hit)` with
//!   `w = exp(-(r - t)^2 / (2 sigma^2))`, `t` the cell centre's distance along the beam;
//! * the cells the beam crosses before the lobe are evidence of free space, `logit(p_miss)`;
//! * a max-range reading (no return) clears free space up to `max_range_clear_m`;
//! * nothing beyond the hit changes.
//!
//! Cells come from [`shared_types::geometry::traverse`], the exact Amanatides-Woo traversal:
//! every cell a beam crosses, no gaps. A cell is updated at most once per scan, with priority
//! hit > lobe > free (all hits first, then the lobes, then the free rays), so a wall cell that
//! one beam hits and another grazes is not cleared by the grazing beam in the same scan.

use crate::grid::OccupancyMap;
use crate::logodds::{logit, quantize};
use shared_types::geometry::traverse;
use shared_types::map::GridMap;
use shared_types::{LaserScan, RANGE_INVALID};

/// The laser's pose: the workspace's SE(2) type.
pub use shared_types::geometry::Pose2;

/// Angle wrapping into (−π, π]: the workspace's one definition.
pub use shared_types::geometry::wrap_angle;

/// Parameters of the inverse sensor model.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SensorModel {
    /// Inverse sensor model at a hit, `p(occupied | hit)`.
    pub p_hit: f32,
    /// Inverse sensor model of a crossed cell, `p(occupied | beam passed)`.
    pub p_miss: f32,
    /// Range accuracy as a fraction of the reading (URG-04LX: 0.03).
    pub range_accuracy: f32,
    /// Length of the occupied lobe before the hit, in standard deviations.
    pub lobe_sigmas: f32,
    /// How far a max-range (no return) reading clears free space, metres.
    pub max_range_clear_m: f32,
    /// Hits beyond this range are used only as free space up to `max_range_clear_m` (far
    /// readings carry most of the pose's angular error), metres.
    pub max_hit_range_m: f32,
}

impl Default for SensorModel {
    fn default() -> Self {
        Self {
            p_hit: 0.7,
            p_miss: 0.35,
            range_accuracy: 0.03,
            lobe_sigmas: 2.0,
            max_range_clear_m: 3.0,
            max_hit_range_m: f32::INFINITY,
        }
    }
}

/// What one scan insertion did (for the Health counters).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct InsertStats {
    /// Beams used as hits.
    pub hits: u32,
    /// Max-range beams used to clear free space.
    pub max_range: u32,
    /// Invalid beams skipped.
    pub invalid: u32,
    /// Cells updated (each at most once).
    pub cells_updated: u32,
    /// Cells the traversal offered that were already updated in this scan.
    pub cells_deduplicated: u32,
}

#[derive(Clone, Copy, Debug)]
enum BeamKind {
    Hit,
    MaxRange,
}

#[derive(Clone, Copy, Debug)]
struct Beam {
    c: f64,
    s: f64,
    /// Range of the hit, or the clearing distance for a max-range beam, metres.
    r: f64,
    kind: BeamKind,
}

/// Inserts scans into an [`OccupancyMap`]; owns the per-scan scratch buffers so inserting
/// allocates nothing once warm.
#[derive(Clone, Debug)]
pub struct ScanInserter {
    pub model: SensorModel,
    l_hit: f32,
    l_miss: i32,
    beams: Vec<Beam>,
    /// Cached beam directions in the laser frame: (angle_min, increment, count) -> (cos, sin).
    dirs_key: (f32, f32, u32),
    dirs: Vec<(f64, f64)>,
}

impl ScanInserter {
    /// An inserter for one sensor model.
    pub fn new(model: SensorModel) -> Self {
        Self {
            model,
            l_hit: logit(model.p_hit),
            l_miss: quantize(logit(model.p_miss)) as i32,
            beams: Vec::new(),
            dirs_key: (f32::NAN, f32::NAN, 0),
            dirs: Vec::new(),
        }
    }

    /// The world box `(x0, y0, x1, y1)` the scan at `laser` can touch (for growing the grid).
    pub fn reach(&mut self, scan: &LaserScan, laser: &Pose2) -> (f64, f64, f64, f64) {
        self.prepare(scan, laser);
        let mut b = (laser.x, laser.y, laser.x, laser.y);
        for beam in &self.beams {
            let (ex, ey) = (laser.x + beam.c * beam.r, laser.y + beam.s * beam.r);
            b = (b.0.min(ex), b.1.min(ey), b.2.max(ex), b.3.max(ey));
        }
        b
    }

    /// Classifies the beams and computes their map-frame directions.
    fn prepare(&mut self, scan: &LaserScan, laser: &Pose2) -> InsertStats {
        let n = scan.ranges().len();
        let key = (scan.angle_min, scan.angle_increment, n as u32);
        if key != self.dirs_key {
            self.dirs = (0..n)
                .map(|i| {
                    let (s, c) = (scan.angle(i) as f64).sin_cos();
                    (c, s)
                })
                .collect();
            self.dirs_key = key;
        }
        let (st, ct) = laser.theta.sin_cos();
        let mut stats = InsertStats::default();
        self.beams.clear();
        let m = &self.model;
        for (i, &mm) in scan.ranges().iter().enumerate() {
            let r = mm as f32 * 1e-3;
            if mm == RANGE_INVALID || r < scan.range_min_m {
                stats.invalid += 1;
                continue;
            }
            let (bc, bs) = self.dirs[i];
            let (c, s) = (ct * bc - st * bs, st * bc + ct * bs);
            if r >= scan.range_max_m || r > m.max_hit_range_m {
                if m.max_range_clear_m > 0.0 {
                    let clear = m.max_range_clear_m.min(r);
                    self.beams.push(Beam {
                        c,
                        s,
                        r: clear as f64,
                        kind: BeamKind::MaxRange,
                    });
                    stats.max_range += 1;
                } else {
                    stats.invalid += 1;
                }
            } else {
                self.beams.push(Beam {
                    c,
                    s,
                    r: r as f64,
                    kind: BeamKind::Hit,
                });
                stats.hits += 1;
            }
        }
        stats
    }

    /// Inserts one scan taken at laser pose `laser` (map frame; mounting offset already
    /// applied) into `map`, updating every touched cell once (eq. 3.2 per cell). The map is
    /// not grown here; see [`OccupancyMap::ensure_contains`] and [`ScanInserter::reach`].
    pub fn insert(
        &mut self,
        map: &mut OccupancyMap,
        scan: &LaserScan,
        laser: &Pose2,
    ) -> InsertStats {
        let mut stats = self.prepare(scan, laser);
        map.begin_scan();
        let (ox, oy) = (laser.x, laser.y);
        let res = map.view.resolution;
        let half = res * 0.5;
        let l_hit_q = quantize(self.l_hit) as i32;
        let mut updated = 0u32;
        let mut offered = 0u32;

        // Pass 1: the hit cells, full evidence.
        for b in &self.beams {
            if let BeamKind::Hit = b.kind {
                if let Some((i, j)) = map.view.cell_of(ox + b.c * b.r, oy + b.s * b.r) {
                    offered += 1;
                    updated += map.update(map.view.index(i, j), l_hit_q) as u32;
                }
            }
        }

        // The traversal needs only the grid's geometry; a cell-less copy of it lets the visit
        // closure update the grid directly (no per-ray buffer).
        let geometry = GridMap {
            cells: Vec::new(),
            ..*map.geometry()
        };
        let w = geometry.width as usize;
        let (gx, gy) = (geometry.origin_x, geometry.origin_y);

        // Pass 2: the lobes before the hits, Gaussian-weighted evidence.
        let (acc, k_sig) = (
            self.model.range_accuracy as f64,
            self.model.lobe_sigmas as f64,
        );
        for b in &self.beams {
            if let BeamKind::Hit = b.kind {
                let sigma = (acc * b.r).max(half);
                let t0 = (b.r - k_sig * sigma).max(0.0);
                let inv2s2 = 1.0 / (2.0 * sigma * sigma);
                traverse(
                    &geometry,
                    ox + b.c * t0,
                    oy + b.s * t0,
                    ox + b.c * b.r,
                    oy + b.s * b.r,
                    |i, j| {
                        offered += 1;
                        let k = j as usize * w + i as usize;
                        if map.stamp[k] != map.scan_id {
                            let cx = gx + (i as f64 + 0.5) * res;
                            let cy = gy + (j as f64 + 0.5) * res;
                            let d = b.r - ((cx - ox) * b.c + (cy - oy) * b.s);
                            let weight = (-(d * d) * inv2s2).exp();
                            let delta = (weight as f32 * l_hit_q as f32).round() as i32;
                            updated += map.update(k, delta.max(1)) as u32;
                        }
                        true
                    },
                );
            }
        }

        // Pass 3: the free space before each lobe (or up to the clearing distance).
        let l_miss = self.l_miss;
        for b in &self.beams {
            let end = match b.kind {
                BeamKind::Hit => {
                    let sigma = (acc * b.r).max(half);
                    (b.r - k_sig * sigma).max(0.0)
                }
                BeamKind::MaxRange => b.r,
            };
            if end <= 0.0 {
                continue;
            }
            traverse(&geometry, ox, oy, ox + b.c * end, oy + b.s * end, |i, j| {
                offered += 1;
                updated += map.update(j as usize * w + i as usize, l_miss) as u32;
                true
            });
        }

        stats.cells_updated = updated;
        stats.cells_deduplicated = offered - updated;
        if updated > 0 {
            map.bump_version();
        }
        stats
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mounting_offset_composes_like_a_rigid_transform() {
        let robot = Pose2::new(1.0, 2.0, std::f64::consts::FRAC_PI_2);
        let laser = robot.compose(Pose2::new(0.3, 0.0, 0.0));
        assert!((laser.x - 1.0).abs() < 1e-12 && (laser.y - 2.3).abs() < 1e-12);
        assert!((laser.theta - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert!((wrap_angle(3.0 * std::f64::consts::PI) - std::f64::consts::PI).abs() < 1e-12);
    }
}
