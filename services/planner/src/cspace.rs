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

/// Whether a map cell value is an obstacle for planning: occupied, or never observed when
/// unknown counts as an obstacle (a cell observed but undecided, between the thresholds, is not
/// unknown).
pub fn is_obstacle_value(v: u8, unknown_is_obstacle: bool) -> bool {
    GridMap::is_occupied_value(v) || (unknown_is_obstacle && v == shared_types::CELL_UNKNOWN)
}

/// The map cells that can block one path: each with the last path segment whose crossed
/// cells lie within the dilation of it. A map of the same geometry blocks the path from segment
/// `k` on exactly when one of the cells with a last segment >= `k` is an obstacle in it, which
/// is what building that map's configuration space and checking the path cell by cell would
/// say, for a few thousand cell reads instead of a distance transform of the whole floor.
#[derive(Clone, Debug, Default)]
pub struct Corridor {
    width: u32,
    height: u32,
    cells: Vec<(u32, u32)>,
}

impl Corridor {
    /// Whether `map` blocks the path from segment `from` on. A map of another geometry always
    /// does (the corridor means nothing in it).
    pub fn blocked_in(&self, map: &GridMap, unknown_is_obstacle: bool, from: usize) -> bool {
        if map.width != self.width || map.height != self.height {
            return true;
        }
        self.cells.iter().any(|&(k, seg)| {
            seg as usize >= from && is_obstacle_value(map.cells[k as usize], unknown_is_obstacle)
        })
    }

    /// How many cells it holds.
    pub fn len(&self) -> usize {
        self.cells.len()
    }

    /// Whether it holds no cell (no path).
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }
}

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
            .map(|&v| is_obstacle_value(v, unknown_is_obstacle) as u8)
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

    /// Whether `map` has this space's geometry and the same obstacle cells, so that building
    /// its configuration space again would give this one. The mapper republishes its grid twice
    /// a second while only a few cells' odds move; this pass (one compare per cell, a
    /// millisecond at 1.7 M cells) is what keeps those grids from costing a rebuild and a solve.
    pub fn same_obstacles(&self, map: &GridMap, unknown_is_obstacle: bool) -> bool {
        let g = &self.grid;
        g.width == map.width
            && g.height == map.height
            && g.resolution == map.resolution
            && g.origin_x == map.origin_x
            && g.origin_y == map.origin_y
            && self.obstacle.len() == map.cells.len()
            && self
                .obstacle
                .iter()
                .zip(&map.cells)
                .all(|(&o, &v)| (o != 0) == is_obstacle_value(v, unknown_is_obstacle))
    }

    /// The cells whose obstacles would block `points` in this space: every map cell whose
    /// centre lies within the dilation of a cell the path crosses. See [`Corridor`].
    pub fn corridor(&self, points: &[[f64; 2]]) -> Corridor {
        let g = &self.grid;
        let (w, h) = (g.width as i64, g.height as i64);
        let limit2 = (self.dilation_cells * self.dilation_cells) as f32;
        let r = self.dilation_cells.ceil() as i64;
        // The disk of the dilation, as cell offsets: an obstacle cell centre at offset (di, dj)
        // blocks a cell exactly when di² + dj² < limit2 (the test of `build`).
        let disk: Vec<(i64, i64)> = (-r..=r)
            .flat_map(|dj| (-r..=r).map(move |di| (di, dj)))
            .filter(|&(di, dj)| ((di * di + dj * dj) as f32) < limit2)
            .collect();
        let mut last_segment = vec![u32::MAX; (w * h) as usize];
        let mut cells = Vec::new();
        let mut cover = |i: u32, j: u32, seg: u32| {
            for &(di, dj) in &disk {
                let (a, b) = (i as i64 + di, j as i64 + dj);
                if a < 0 || b < 0 || a >= w || b >= h {
                    continue;
                }
                let k = (b * w + a) as usize;
                if last_segment[k] == u32::MAX {
                    cells.push(k as u32);
                }
                // Segments come in order, so this is the last one whose cells the disk covers.
                last_segment[k] = seg;
            }
        };
        if let [p] = points {
            if let Some((i, j)) = g.cell_of(p[0], p[1]) {
                cover(i, j, 0);
            }
        }
        for (seg, s) in points.windows(2).enumerate() {
            traverse(g, s[0][0], s[0][1], s[1][0], s[1][1], |i, j| {
                cover(i, j, seg as u32);
                true
            });
        }
        let cells = cells
            .into_iter()
            .map(|k| (k, last_segment[k as usize]))
            .collect();
        Corridor {
            width: g.width,
            height: g.height,
            cells,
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

    /// Whether free cell `a` can reach free cell `b` through 4-connected free cells: the
    /// harmonic field's domain is exactly the goal's 4-connected component, so this answers
    /// "unreachable" before paying for a solve. A flood fill from `a` that stops on reaching
    /// `b`, linear in the cells it visits.
    pub fn connected(&self, a: (u32, u32), b: (u32, u32)) -> bool {
        let (w, h) = (self.grid.width as usize, self.grid.height as usize);
        let idx = |c: (u32, u32)| c.1 as usize * w + c.0 as usize;
        let (ka, kb) = (idx(a), idx(b));
        let free = |k: usize| self.grid.cells[k] == FREE;
        if ka >= w * h || kb >= w * h || !free(ka) || !free(kb) {
            return false;
        }
        let mut seen = vec![false; w * h];
        let mut stack = vec![ka];
        seen[ka] = true;
        while let Some(k) = stack.pop() {
            if k == kb {
                return true;
            }
            let (i, j) = (k % w, k / w);
            let mut visit = |nb: usize| {
                if !seen[nb] && free(nb) {
                    seen[nb] = true;
                    stack.push(nb);
                }
            };
            if i > 0 {
                visit(k - 1);
            }
            if i + 1 < w {
                visit(k + 1);
            }
            if j > 0 {
                visit(k - w);
            }
            if j + 1 < h {
                visit(k + w);
            }
        }
        false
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
    fn the_corridor_says_what_a_rebuilt_space_says_about_a_path() {
        // A path round the post, safe in the room's space; then 400 maps with one to three
        // random obstacle cells added: the corridor's answer must be the rebuilt space's, for
        // the whole path and for the part from its third segment on.
        let room = room_with_post();
        let cs = ConfigSpace::build(&room, 0.20, true);
        let path = [[0.6, 0.6], [2.2, 0.6], [2.4, 2.4], [1.0, 2.6], [0.7, 1.9]];
        assert!(crate::path::is_safe(&cs, &path));
        let corridor = cs.corridor(&path);
        assert!(corridor.len() > 100);
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = |n: u64| {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed % n
        };
        let (mut blocked, mut clear) = (0, 0);
        for _ in 0..400 {
            let mut m = room.clone();
            for _ in 0..=next(3) {
                let k = m.index(next(60) as u32, next(60) as u32);
                m.cells[k] = CELL_MAX;
            }
            let rebuilt = ConfigSpace::build(&m, 0.20, true);
            for from in [0, 2] {
                let truth = !crate::path::is_safe(&rebuilt, &path[from..]);
                assert_eq!(corridor.blocked_in(&m, true, from), truth, "from {from}");
                if truth {
                    blocked += 1;
                } else {
                    clear += 1;
                }
            }
        }
        assert!(
            blocked > 50 && clear > 50,
            "{blocked} blocked, {clear} clear"
        );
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
