//! Configuration space: the cells where the robot's centre may be.
//!
//! An obstacle cell is an occupied cell, an unknown one (when configured) or any cell outside
//! the map. Obstacles are dilated by an exact Euclidean disk computed with
//! [`squared_distance_transform`] (the seed's dilation, ch. 12), not by a square.
//!
//! Safety margin. Clearance is measured the physical way: from a point to the nearest obstacle
//! cell taken as a square of side `resolution` (the wall is somewhere inside that cell). A cell
//! is free when its centre lies at least `radius + sqrt(2) * resolution` from every obstacle cell
//! centre. The centre-to-square distance is then at least `radius + resolution / sqrt(2)`, and
//! every point of a free cell's square lies within `resolution / sqrt(2)` of its centre, so
//! *every point inside a free cell* has clearance >= `radius`. Any path whose segments cross only
//! free cells is therefore safe by construction; path extraction and smoothing only ever check
//! "does this segment cross only free cells", which is exact and cheap.

use shared_types::geometry::{squared_distance_transform, traverse};
use shared_types::map::GridMap;
use shared_types::msg::CELL_MAX;

/// Cell value in [`ConfigSpace::grid`] for a free cell.
pub const FREE: u8 = 0;
/// Cell value in [`ConfigSpace::grid`] for a blocked cell (obstacle or within the dilation).
pub const BLOCKED: u8 = CELL_MAX;

/// The dilated configuration space of one map.
#[derive(Clone, Debug)]
pub struct ConfigSpace {
    /// Same geometry as the source map; cells are [`FREE`] or [`BLOCKED`]. Kept as a
    /// [`GridMap`] so the shared ray traversal applies to it directly.
    pub grid: GridMap,
    /// 1 where the source cell itself is an obstacle (occupied, or unknown when configured).
    pub obstacle: Vec<u8>,
    /// Distance from each cell centre to the nearest obstacle cell centre (map border
    /// included), in cells.
    pub clearance_cells: Vec<f32>,
    /// Robot radius the space was dilated by, metres.
    pub robot_radius_m: f64,
    /// Dilation actually applied to obstacle cell centres, in cells
    /// (`robot_radius_m / resolution + sqrt(2)`).
    pub dilation_cells: f64,
}

impl ConfigSpace {
    /// Builds the configuration space of `map` for a robot of radius `robot_radius_m`.
    /// `unknown_is_obstacle` makes never-observed cells obstacles. Cells outside the map are
    /// always obstacles (the robot must not plan off the map).
    pub fn build(map: &GridMap, robot_radius_m: f64, unknown_is_obstacle: bool) -> Self {
        let (w, h) = (map.width as usize, map.height as usize);
        let obstacle: Vec<u8> = map
            .cells
            .iter()
            .map(|&v| {
                // Occupied, or never observed (when unknown counts as an obstacle). A cell
                // observed but undecided (between the thresholds) is not unknown.
                let blocked = GridMap::is_occupied_value(v)
                    || (unknown_is_obstacle && v == shared_types::CELL_UNKNOWN);
                blocked as u8
            })
            .collect();
        // Distance transform on a grid padded by one ring of obstacle cells: the map border.
        let (pw, ph) = (w + 2, h + 2);
        let padded = squared_distance_transform(pw as u32, ph as u32, |k| {
            let (i, j) = (k % pw, k / pw);
            if i == 0 || j == 0 || i == pw - 1 || j == ph - 1 {
                return true;
            }
            obstacle[(j - 1) * w + (i - 1)] != 0
        });
        let res = map.resolution;
        let dilation_cells = robot_radius_m / res + std::f64::consts::SQRT_2;
        let limit2 = (dilation_cells * dilation_cells) as f32;
        let mut clearance_cells = vec![0f32; w * h];
        let mut grid = GridMap::unknown(map.width, map.height, res, map.origin_x, map.origin_y);
        for j in 0..h {
            for i in 0..w {
                let d2 = padded[(j + 1) * pw + (i + 1)];
                let k = j * w + i;
                clearance_cells[k] = d2.sqrt();
                grid.cells[k] = if d2 >= limit2 { FREE } else { BLOCKED };
            }
        }
        Self {
            grid,
            obstacle,
            clearance_cells,
            robot_radius_m,
            dilation_cells,
        }
    }

    /// Width in cells.
    pub fn width(&self) -> u32 {
        self.grid.width
    }

    /// Height in cells.
    pub fn height(&self) -> u32 {
        self.grid.height
    }

    /// Whether cell `(i, j)` is free; cells outside the map are not.
    pub fn is_free(&self, i: i64, j: i64) -> bool {
        i >= 0
            && j >= 0
            && i < self.grid.width as i64
            && j < self.grid.height as i64
            && self.grid.cells[j as usize * self.grid.width as usize + i as usize] == FREE
    }

    /// Whether the world point lies in a free cell.
    pub fn is_free_point(&self, x: f64, y: f64) -> bool {
        match self.grid.cell_of(x, y) {
            Some((i, j)) => self.is_free(i as i64, j as i64),
            None => false,
        }
    }

    /// Whether the straight segment from `a` to `b` crosses only free cells (exact grid
    /// traversal), which by the module's margin argument keeps clearance >= the robot radius.
    pub fn segment_is_free(&self, a: [f64; 2], b: [f64; 2]) -> bool {
        if !self.is_free_point(a[0], a[1]) || !self.is_free_point(b[0], b[1]) {
            return false;
        }
        let mut ok = true;
        traverse(&self.grid, a[0], a[1], b[0], b[1], |i, j| {
            ok = self.is_free(i as i64, j as i64);
            ok
        });
        ok
    }

    /// Exact distance in metres from world point `(x, y)` to the nearest obstacle cell (as a
    /// square) or the map border, capped at `cap_m`. Used to report and test clearance, not in
    /// the planning loop.
    pub fn clearance_m(&self, x: f64, y: f64, cap_m: f64) -> f64 {
        let g = &self.grid;
        let res = g.resolution;
        let (w, h) = (g.width as i64, g.height as i64);
        // Point in cell units (cell (i, j) spans [i, i+1) x [j, j+1)).
        let px = (x - g.origin_x) / res;
        let py = (y - g.origin_y) / res;
        let Some((ci, cj)) = g.cell_of(x, y) else {
            return 0.0;
        };
        let d_cc = self.clearance_cells[g.index(ci, cj)] as f64;
        // The nearest obstacle square's centre lies within d_cc + 2 sqrt(2) of this cell's
        // centre (see the module doc), so that window is exhaustive.
        let reach = (d_cc + 2.0 * std::f64::consts::SQRT_2).min(cap_m / res + 2.0);
        let r = reach.ceil() as i64 + 1;
        let mut best2 = f64::INFINITY;
        let sq_dist2 = |i: i64, j: i64| {
            let dx = (i as f64 - px).max(0.0).max(px - (i as f64 + 1.0));
            let dy = (j as f64 - py).max(0.0).max(py - (j as f64 + 1.0));
            dx * dx + dy * dy
        };
        for j in (cj as i64 - r)..=(cj as i64 + r) {
            for i in (ci as i64 - r)..=(ci as i64 + r) {
                let is_obstacle = if i < 0 || j < 0 || i >= w || j >= h {
                    // Only the ring just outside the map matters (the border).
                    i >= -1 && j >= -1 && i <= w && j <= h
                } else {
                    self.obstacle[(j * w + i) as usize] != 0
                };
                if is_obstacle {
                    best2 = best2.min(sq_dist2(i, j));
                }
            }
        }
        (best2.sqrt() * res).min(cap_m)
    }

    /// Smallest [`clearance_m`](Self::clearance_m) along a polyline, sampled every quarter
    /// cell (the distance function is 1-Lipschitz, so the sampled minimum is within an eighth
    /// of a cell of the true one).
    pub fn min_clearance_along(&self, points: &[[f64; 2]], cap_m: f64) -> f64 {
        let step = self.grid.resolution / 4.0;
        let mut best = cap_m;
        for (k, p) in points.iter().enumerate() {
            best = best.min(self.clearance_m(p[0], p[1], cap_m));
            if let Some(q) = points.get(k + 1) {
                let len = ((q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)).sqrt();
                let n = (len / step).ceil() as usize;
                for s in 1..n {
                    let t = s as f64 / n as f64;
                    let (x, y) = (p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1]));
                    best = best.min(self.clearance_m(x, y, cap_m));
                }
            }
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn room_with_post() -> GridMap {
        let mut m = GridMap::unknown(60, 60, 0.05, 0.0, 0.0);
        m.cells.fill(0);
        let k = m.index(30, 30);
        m.cells[k] = CELL_MAX;
        m
    }

    #[test]
    fn dilation_is_a_disk_not_a_square() {
        let cs = ConfigSpace::build(&room_with_post(), 0.20, true);
        let r = cs.dilation_cells; // 4 + sqrt 2 = 5.41 cells
                                   // Along an axis the blocked run reaches floor(r) cells, along the diagonal only
                                   // floor(r / sqrt 2): a square would block both to floor(r).
        assert!(!cs.is_free(30 + 5, 30));
        assert!(cs.is_free(30 + 6, 30));
        assert!(!cs.is_free(30 + 3, 30 + 3));
        assert!(
            cs.is_free(30 + 4, 30 + 4),
            "a square dilation would block (34, 34)"
        );
        assert!((r - 5.414).abs() < 1e-3);
    }

    #[test]
    fn every_point_of_a_free_cell_clears_the_radius() {
        let cs = ConfigSpace::build(&room_with_post(), 0.20, true);
        let res = 0.05;
        for j in 0..60 {
            for i in 0..60 {
                if !cs.is_free(i, j) {
                    continue;
                }
                // The four corners and the centre of the cell.
                for (fx, fy) in [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0), (0.5, 0.5)] {
                    let (x, y) = ((i as f64 + fx) * res, (j as f64 + fy) * res);
                    let c = cs.clearance_m(x, y, 5.0);
                    assert!(
                        c >= 0.20 - 1e-9,
                        "cell ({i},{j}) point ({x},{y}) clearance {c}"
                    );
                }
            }
        }
    }

    #[test]
    fn clearance_is_point_to_square_distance() {
        let cs = ConfigSpace::build(&room_with_post(), 0.20, true);
        // Post occupies [1.50, 1.55] x [1.50, 1.55]; a point 0.4 m right of its right face.
        let c = cs.clearance_m(1.95, 1.525, 5.0);
        assert!((c - 0.40).abs() < 1e-9, "{c}");
        // Near the map border (x = 0): the border counts as an obstacle.
        let c = cs.clearance_m(0.10, 0.9, 5.0);
        assert!((c - 0.10).abs() < 1e-9, "{c}");
    }

    #[test]
    fn unknown_cells_block_only_when_configured() {
        let mut m = GridMap::unknown(40, 40, 0.05, 0.0, 0.0);
        for j in 0..40 {
            for i in 0..20 {
                let k = m.index(i, j);
                m.cells[k] = 0;
            }
        }
        let strict = ConfigSpace::build(&m, 0.20, true);
        let loose = ConfigSpace::build(&m, 0.20, false);
        assert!(!strict.is_free(17, 20));
        assert!(loose.is_free(17, 20));
        assert!(
            loose.is_free(25, 20),
            "unknown cells are free when not blocking"
        );
    }
}
