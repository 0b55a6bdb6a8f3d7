//! The mapper's grid: fixed-point log-odds per cell (the probabilities eq. 3.2 needs), a
//! message-ready cell-value view kept in step with it, and growth/shift near the edge.

use crate::logodds::{Clamp, LogOdds, LOGODDS_UNKNOWN};
use shared_types::map::GridMap;
use shared_types::{CELL_UNKNOWN, GRID_MAX_HEIGHT, GRID_MAX_WIDTH};

/// An occupancy grid in log-odds with its cell-value view.
///
/// `view` is a [`GridMap`] with the message's layout (row 0 at the bottom, 255 = unknown) whose
/// values always equal `clamp.cell_value(logodds[k])`, so publishing and saving are copies.
/// Cell boundaries never move: growth only adds whole cells, so no data is resampled.
#[derive(Clone, Debug)]
pub struct OccupancyMap {
    pub(crate) clamp: Clamp,
    pub(crate) view: GridMap,
    pub(crate) logodds: Vec<LogOdds>,
    /// Scan id that last updated each cell, so no cell is updated twice in one scan.
    pub(crate) stamp: Vec<u32>,
    pub(crate) scan_id: u32,
    /// Bumped whenever any cell changes (see [`OccupancyMap::version`]).
    version: u64,
    /// Widest and tallest the grid may grow (cells), at most the message capacity.
    max_width: u32,
    max_height: u32,
    /// Extra room added around the needed region when the grid grows, cells.
    growth_margin: u32,
    /// Times the grid grew or shifted.
    pub(crate) growths: u64,
    /// Cells observed at least once (kept up to date by every update).
    known: usize,
    /// Navigation mode: free cells next to a prior obstacle, where a hit is the known
    /// obstacle seen through the laser's range noise, not a new one (see
    /// [`OccupancyMap::explain_near_prior`]). Empty: off.
    explained: Vec<bool>,
}

impl OccupancyMap {
    /// An empty (0 x 0) map at `resolution` metres per cell; it grows around the first scan.
    pub fn blank(resolution: f64, clamp: Clamp) -> Self {
        Self::from_parts(
            GridMap::unknown(0, 0, resolution, 0.0, 0.0),
            Vec::new(),
            clamp,
            1,
        )
    }

    /// A map whose prior is `prior` (e.g. a static map or a saved map in PGM form); cell
    /// values become clamped log-odds (free 0 -> the lower clamp, occupied 254 -> the upper).
    pub fn from_prior(prior: GridMap, clamp: Clamp) -> Self {
        let logodds = prior
            .cells
            .iter()
            .map(|&v| clamp.from_cell_value(v))
            .collect();
        Self::from_parts(prior, logodds, clamp, 1)
    }

    /// A map from saved log-odds (`geometry.cells` is ignored and rebuilt from `logodds`).
    pub fn from_logodds(
        geometry: GridMap,
        logodds: Vec<LogOdds>,
        clamp: Clamp,
        version: u64,
    ) -> Self {
        let logodds = logodds.into_iter().map(|q| clamp.clamp(q)).collect();
        Self::from_parts(geometry, logodds, clamp, version)
    }

    fn from_parts(mut view: GridMap, logodds: Vec<LogOdds>, clamp: Clamp, version: u64) -> Self {
        let n = view.width as usize * view.height as usize;
        let logodds = if logodds.len() == n {
            logodds
        } else {
            vec![LOGODDS_UNKNOWN; n]
        };
        view.cells = logodds.iter().map(|&q| clamp.cell_value(q)).collect();
        let known = logodds.iter().filter(|&&q| q != LOGODDS_UNKNOWN).count();
        Self {
            known,
            clamp,
            view,
            stamp: vec![0; n],
            logodds,
            scan_id: 0,
            version,
            max_width: GRID_MAX_WIDTH,
            max_height: GRID_MAX_HEIGHT,
            growth_margin: 100,
            growths: 0,
            explained: Vec::new(),
        }
    }

    /// Limits growth to `max_width x max_height` cells (capped at the message capacity) and sets
    /// the margin added around the needed region when growing.
    pub fn with_limits(mut self, max_width: u32, max_height: u32, growth_margin: u32) -> Self {
        self.max_width = max_width.min(GRID_MAX_WIDTH);
        self.max_height = max_height.min(GRID_MAX_HEIGHT);
        self.growth_margin = growth_margin;
        self
    }

    /// The message-ready view (cell values 0..=254, 255 unknown).
    pub fn view(&self) -> &GridMap {
        &self.view
    }

    /// The grid's geometry (the view, whose cells the caller may ignore).
    pub(crate) fn geometry(&self) -> &GridMap {
        &self.view
    }

    /// The stored log-odds, same layout as the view.
    pub fn logodds(&self) -> &[LogOdds] {
        &self.logodds
    }

    /// The clamp and lookup table in use.
    pub fn clamp(&self) -> &Clamp {
        &self.clamp
    }

    /// Incremented whenever any cell changed; consumers compare it for inequality.
    pub fn version(&self) -> u64 {
        self.version
    }

    /// Times the grid grew or shifted since it was made.
    pub fn growths(&self) -> u64 {
        self.growths
    }

    /// Occupancy probability of cell `(i, j)`, `None` if never observed.
    pub fn probability(&self, i: u32, j: u32) -> Option<f32> {
        shared_types::cell_probability(self.view.get(i, j))
    }

    /// Cells observed at least once.
    pub fn known_cells(&self) -> usize {
        self.known
    }

    /// Starts a new scan: cells may be updated once each until the next call.
    pub(crate) fn begin_scan(&mut self) {
        if self.scan_id == u32::MAX {
            self.stamp.fill(0);
            self.scan_id = 0;
        }
        self.scan_id += 1;
    }

    /// Applies fixed-point evidence `delta` to cell `k` unless it was already updated in this
    /// scan (eq. 3.2). Returns whether the cell was updated.
    #[inline]
    pub(crate) fn update(&mut self, k: usize, delta: i32) -> bool {
        if delta > 0 && self.explained.get(k) == Some(&true) {
            return false;
        }
        if self.stamp[k] == self.scan_id {
            return false;
        }
        self.stamp[k] = self.scan_id;
        let old = self.logodds[k];
        self.known += (old == LOGODDS_UNKNOWN) as usize;
        let q = self.clamp.update(old, delta);
        self.logodds[k] = q;
        self.view.cells[k] = self.clamp.cell_value(q);
        true
    }

    /// Navigation mode on a prior map: hits on free cells within `radius_m` of an occupied cell
    /// of the current map (the prior) no longer raise their occupancy. With a noisy laser
    /// (3 % of the range) the hits on a known wall or pillar scatter a few centimetres around
    /// it; painted in, they thicken every known obstacle by the noise and close narrow passages
    /// the prior leaves open. Obstacles farther than `radius_m` from known ones (a person, a
    /// moved chair) are still mapped. 0 turns it off.
    pub fn explain_near_prior(&mut self, radius_m: f64) {
        if radius_m <= 0.0 {
            self.explained.clear();
            return;
        }
        let d = shared_types::geometry::obstacle_distance_m(&self.view);
        self.explained = d
            .iter()
            .map(|&d| d > 0.0 && (d as f64) <= radius_m)
            .collect();
    }

    /// Marks the grid as changed (bumps the version once per changed scan).
    pub(crate) fn bump_version(&mut self) {
        self.version += 1;
    }

    /// Overwrites cell `k`'s log-odds (used by tests and prior loading).
    pub fn set_logodds(&mut self, k: usize, q: LogOdds) {
        let q = self.clamp.clamp(q);
        self.known = self.known + (self.logodds[k] == LOGODDS_UNKNOWN) as usize
            - (q == LOGODDS_UNKNOWN) as usize;
        self.logodds[k] = q;
        self.view.cells[k] = self.clamp.cell_value(q);
        self.version += 1;
    }

    /// Grows or shifts the grid so that the world box `(x0, y0)-(x1, y1)` is inside it, keeping
    /// every observed cell. Within the size limit the whole box fits; beyond it the grid keeps
    /// all observed cells and covers as much of the box as the limit allows (rays leaving the
    /// grid are clipped at its edge). Returns whether the grid changed shape.
    pub fn ensure_contains(&mut self, x0: f64, y0: f64, x1: f64, y1: f64) -> bool {
        let res = self.view.resolution;
        // Cell coordinates relative to the current origin (may be negative).
        let ci = |x: f64, o: f64| ((x - o) / res).floor() as i64;
        let (w, h) = (self.view.width as i64, self.view.height as i64);
        let need = (
            ci(x0, self.view.origin_x),
            ci(y0, self.view.origin_y),
            ci(x1, self.view.origin_x) + 1,
            ci(y1, self.view.origin_y) + 1,
        );
        if w > 0 && h > 0 && need.0 >= 0 && need.1 >= 0 && need.2 <= w && need.3 <= h {
            return false;
        }
        let m = self.growth_margin as i64;
        let known = self.known_box();
        // Wanted box: current (or known) cells plus the needed box plus a margin.
        let (mut a0, mut b0, mut a1, mut b1) = if w > 0 && h > 0 {
            (
                need.0.min(0) - if need.0 < 0 { m } else { 0 },
                need.1.min(0) - if need.1 < 0 { m } else { 0 },
                need.2.max(w) + if need.2 > w { m } else { 0 },
                need.3.max(h) + if need.3 > h { m } else { 0 },
            )
        } else {
            (need.0 - m, need.1 - m, need.2 + m, need.3 + m)
        };
        let fit =
            |lo: &mut i64, hi: &mut i64, max: i64, keep: Option<(i64, i64)>, want: (i64, i64)| {
                if *hi - *lo <= max {
                    return;
                }
                // Too big: first drop the unobserved part of the old grid, then centre on the need.
                let (klo, khi) = keep.unwrap_or(want);
                let lo_all = klo.min(want.0);
                let hi_all = khi.max(want.1);
                if hi_all - lo_all <= max {
                    let spare = max - (hi_all - lo_all);
                    *lo = lo_all - spare / 2;
                    *hi = *lo + max;
                } else {
                    // Keep all observed cells; extend toward the need as far as the limit allows.
                    let spare = (max - (khi - klo)).max(0);
                    if want.0 < klo {
                        *lo = klo - spare;
                        *hi = *lo + max;
                    } else {
                        *hi = khi + spare;
                        *lo = *hi - max;
                    }
                }
            };
        fit(
            &mut a0,
            &mut a1,
            self.max_width as i64,
            known.map(|k| (k.0, k.2)),
            (need.0, need.2),
        );
        fit(
            &mut b0,
            &mut b1,
            self.max_height as i64,
            known.map(|k| (k.1, k.3)),
            (need.1, need.3),
        );
        if a0 == 0 && b0 == 0 && a1 == w && b1 == h {
            return false;
        }
        self.reshape(a0, b0, a1, b1);
        true
    }

    /// Bounding box `(i0, j0, i1, j1)` (exclusive ends) of the observed cells.
    fn known_box(&self) -> Option<(i64, i64, i64, i64)> {
        let w = self.view.width as usize;
        let mut b: Option<(i64, i64, i64, i64)> = None;
        for (k, &v) in self.view.cells.iter().enumerate() {
            if v != CELL_UNKNOWN {
                let (i, j) = ((k % w) as i64, (k / w) as i64);
                b = Some(match b {
                    None => (i, j, i + 1, j + 1),
                    Some((a, c, d, e)) => (a.min(i), c.min(j), d.max(i + 1), e.max(j + 1)),
                });
            }
        }
        b
    }

    /// Replaces the grid by the cell box `[a0, a1) x [b0, b1)` in current cell coordinates,
    /// copying every overlapping cell.
    fn reshape(&mut self, a0: i64, b0: i64, a1: i64, b1: i64) {
        let (ow, oh) = (self.view.width as i64, self.view.height as i64);
        let (nw, nh) = ((a1 - a0) as usize, (b1 - b0) as usize);
        let mut lo = vec![LOGODDS_UNKNOWN; nw * nh];
        let mut cells = vec![CELL_UNKNOWN; nw * nh];
        for j in b0.max(0)..b1.min(oh) {
            let i_lo = a0.max(0);
            let i_hi = a1.min(ow);
            if i_lo >= i_hi {
                break;
            }
            let src = (j * ow + i_lo) as usize..(j * ow + i_hi) as usize;
            let dst_start = ((j - b0) as usize) * nw + (i_lo - a0) as usize;
            let dst = dst_start..dst_start + (i_hi - i_lo) as usize;
            lo[dst.clone()].copy_from_slice(&self.logodds[src.clone()]);
            cells[dst].copy_from_slice(&self.view.cells[src]);
        }
        let res = self.view.resolution;
        self.view.origin_x += a0 as f64 * res;
        self.view.origin_y += b0 as f64 * res;
        self.view.width = nw as u32;
        self.view.height = nh as u32;
        self.view.cells = cells;
        self.logodds = lo;
        self.stamp = vec![0; nw * nh];
        self.scan_id = 0;
        self.growths += 1;
        // The explained band was computed for the old geometry.
        self.explained.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logodds::quantize;

    fn clamp() -> Clamp {
        Clamp::new(0.12, 0.97)
    }

    #[test]
    fn hits_next_to_a_prior_wall_are_the_wall_but_a_new_obstacle_is_mapped() {
        // A 4 m x 2 m free prior with a wall along x = 1.0 m (one cell wide).
        let mut prior = GridMap::unknown(80, 40, 0.05, 0.0, 0.0);
        prior.cells.iter_mut().for_each(|c| *c = 0);
        for j in 0..40 {
            prior.cells[j * 80 + 20] = 254;
        }
        let mut m = OccupancyMap::from_prior(prior, clamp());
        m.explain_near_prior(0.15);
        let cell = |m: &OccupancyMap, x: f64, y: f64| {
            let (i, j) = m.view.cell_of(x, y).unwrap();
            m.view.index(i, j)
        };
        let near = cell(&m, 1.10, 1.0); // 0.1 m beside the wall: range noise
        let far = cell(&m, 2.5, 1.0); // 1.5 m away: a new obstacle
        let before = m.logodds[near];
        for _ in 0..10 {
            m.begin_scan();
            m.update(near, quantize(1.0) as i32);
            m.update(far, quantize(1.0) as i32);
        }
        assert_eq!(
            m.logodds[near], before,
            "a hit beside the wall thickened it"
        );
        assert!(GridMap::is_occupied_value(m.view.cells[far]));
        // Free-space evidence is still taken beside the wall, and off means off.
        m.begin_scan();
        assert!(m.update(near, -(quantize(1.0) as i32)));
        m.explain_near_prior(0.0);
        m.begin_scan();
        assert!(m.update(near, quantize(1.0) as i32));
    }

    #[test]
    fn growth_keeps_every_cell_where_it_was_in_the_world() {
        let mut m = OccupancyMap::blank(0.05, clamp()).with_limits(2048, 2048, 20);
        assert!(m.ensure_contains(-1.0, -1.0, 1.0, 1.0));
        let (i, j) = m.view.cell_of(0.33, -0.42).unwrap();
        let k = m.view.index(i, j);
        m.set_logodds(k, quantize(2.0));
        let before = m.view.get(i, j);
        // Grow toward negative x and positive y: the origin shifts.
        assert!(m.ensure_contains(-7.0, -1.0, 1.0, 9.0));
        let (i2, j2) = m.view.cell_of(0.33, -0.42).unwrap();
        assert_eq!(m.view.get(i2, j2), before);
        assert_eq!(m.known_cells(), 1);
        assert!(m.view.origin_x <= -7.0 && m.view.origin_y <= -1.0);
        assert!(m.view.bounds().2 >= 1.0 && m.view.bounds().3 >= 9.0);
        // Already inside: nothing changes.
        assert!(!m.ensure_contains(-0.5, -0.5, 0.5, 0.5));
    }

    #[test]
    fn growth_at_the_capacity_shifts_away_unobserved_cells_but_never_observed_ones() {
        // Limit 100 x 100 cells (5 m).
        let mut m = OccupancyMap::blank(0.05, clamp()).with_limits(100, 100, 10);
        m.ensure_contains(0.0, 0.0, 2.0, 2.0);
        let (i, j) = m.view.cell_of(1.0, 1.0).unwrap();
        let k = m.view.index(i, j);
        m.set_logodds(k, quantize(-1.0));
        // Needs 0..6 m in x: more than 100 cells, so the window covers the observed cell and as
        // much of the need as fits.
        m.ensure_contains(3.0, 0.0, 6.0, 2.0);
        assert!(m.view.width <= 100 && m.view.height <= 100);
        let (i2, j2) = m.view.cell_of(1.0, 1.0).expect("observed cell kept");
        assert_eq!(m.logodds[m.view.index(i2, j2)], quantize(-1.0));
        assert!(m.view.bounds().2 >= 5.5, "extends toward the need");
    }
}
