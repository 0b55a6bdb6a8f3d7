//! Path extraction from a harmonic field: gradient ascent of ln ψ (the negative gradient of the
//! seed's φ) with bilinear interpolation, resampling at a fixed spacing, and smoothing that never
//! leaves free configuration space.
//!
//! Termination is guaranteed in three layers. The continuous ascent must gain potential over
//! every window of steps and stays within a step budget; if it stalls or would cross a blocked
//! cell, a discrete ascent over the 8 neighbours takes over (ln ψ strictly increases each move,
//! and there are finitely many cells); if that ever stops short of the goal (only possible with
//! an unconverged field), a breadth-first search inside the goal's component finishes the path.

use crate::cspace::ConfigSpace;
use crate::harmonic::Potential;
use std::collections::VecDeque;

/// Settings of path extraction.
#[derive(Clone, Debug)]
pub struct PathConfig {
    /// Gradient-ascent step, in cells.
    pub step_cells: f64,
    /// Waypoint spacing of the published path, metres.
    pub spacing_m: f64,
    /// Smoothing passes over the resampled path.
    pub smoothing_passes: u32,
    /// Fraction of the way each smoothing pass moves a waypoint towards its neighbours' midpoint.
    pub smoothing_weight: f64,
}

impl Default for PathConfig {
    fn default() -> Self {
        Self {
            step_cells: 0.5,
            spacing_m: 0.10,
            smoothing_passes: 20,
            smoothing_weight: 0.5,
        }
    }
}

/// A path and how it was found.
#[derive(Clone, Debug, Default)]
pub struct Extracted {
    /// Waypoints (x, y), metres, start first, goal last.
    pub points: Vec<[f64; 2]>,
    /// Gradient steps taken.
    pub gradient_steps: u32,
    /// Whether the discrete fallback had to finish the path.
    pub used_fallback: bool,
}

/// Value used for interpolation at cell `(i, j)`: ln ψ where finite, else a floor below its
/// finite neighbours so the interpolated gradient points away from blocked cells.
fn value(pot: &Potential, i: i64, j: i64) -> f64 {
    let u = pot.log_psi_at(i, j);
    if u.is_finite() {
        return u;
    }
    let mut lo = f64::INFINITY;
    for dj in -1..=1 {
        for di in -1..=1 {
            let v = pot.log_psi_at(i + di, j + dj);
            if v.is_finite() {
                lo = lo.min(v);
            }
        }
    }
    if lo.is_finite() {
        lo - 5.0
    } else {
        -1e300
    }
}

/// Bilinear interpolation of ln ψ and its gradient (per cell) at grid coordinates `(gx, gy)`,
/// where cell centres sit at integers.
fn bilinear(pot: &Potential, gx: f64, gy: f64) -> (f64, f64, f64) {
    let (i0, j0) = (gx.floor() as i64, gy.floor() as i64);
    let (fx, fy) = (gx - i0 as f64, gy - j0 as f64);
    let u00 = value(pot, i0, j0);
    let u10 = value(pot, i0 + 1, j0);
    let u01 = value(pot, i0, j0 + 1);
    let u11 = value(pot, i0 + 1, j0 + 1);
    let u = (1.0 - fx) * (1.0 - fy) * u00
        + fx * (1.0 - fy) * u10
        + (1.0 - fx) * fy * u01
        + fx * fy * u11;
    let dx = (1.0 - fy) * (u10 - u00) + fy * (u11 - u01);
    let dy = (1.0 - fx) * (u01 - u00) + fx * (u11 - u10);
    (u, dx, dy)
}

/// Follows the gradient of `pot` from `start` (a world point in a free cell of the goal's
/// component) to the goal cell's centre `goal`. Returns the dense raw path.
pub fn follow_gradient(
    cs: &ConfigSpace,
    pot: &Potential,
    start: [f64; 2],
    goal: [f64; 2],
    step_cells: f64,
) -> Extracted {
    let g = &cs.grid;
    let res = g.resolution;
    let to_grid = |p: [f64; 2]| {
        (
            (p[0] - g.origin_x) / res - 0.5,
            (p[1] - g.origin_y) / res - 0.5,
        )
    };
    let step = step_cells.clamp(0.05, 1.0);
    let mut out = Extracted {
        points: vec![start],
        ..Default::default()
    };
    let domain_cells = pot.log_psi.iter().filter(|u| u.is_finite()).count();
    let budget = (4.0 * domain_cells as f64 / step) as u32 + 1000;
    const WINDOW: u32 = 32;
    let mut p = start;
    let (gx, gy) = to_grid(p);
    let mut window_start_u = bilinear(pot, gx, gy).0;
    let mut reached = false;
    while out.gradient_steps < budget {
        let dist_goal = ((p[0] - goal[0]).powi(2) + (p[1] - goal[1]).powi(2)).sqrt();
        if dist_goal <= 1.5 * step * res {
            if cs.segment_is_free(p, goal) {
                reached = true;
            }
            break;
        }
        let (gx, gy) = to_grid(p);
        let (_, dx, dy) = bilinear(pot, gx, gy);
        let norm = (dx * dx + dy * dy).sqrt();
        if !norm.is_finite() || norm < 1e-300 {
            break;
        }
        let q = [p[0] + step * res * dx / norm, p[1] + step * res * dy / norm];
        if !cs.segment_is_free(p, q) {
            break;
        }
        p = q;
        out.points.push(p);
        out.gradient_steps += 1;
        if out.gradient_steps.is_multiple_of(WINDOW) {
            let (gx, gy) = to_grid(p);
            let u = bilinear(pot, gx, gy).0;
            if u <= window_start_u {
                break; // no progress: let the discrete ascent decide
            }
            window_start_u = u;
        }
    }
    if !reached {
        out.used_fallback = true;
        discrete_finish(cs, pot, &mut out.points, goal);
    }
    if out.points.last() != Some(&goal) {
        out.points.push(goal);
    }
    out
}

/// Finishes a path from its last point: strict discrete ascent over free 8-neighbours, then a
/// breadth-first search in the goal's component if the ascent stops short.
fn discrete_finish(cs: &ConfigSpace, pot: &Potential, points: &mut Vec<[f64; 2]>, goal: [f64; 2]) {
    let g = &cs.grid;
    let last = *points.last().expect("path starts with the start point");
    let Some((ci, cj)) = g.cell_of(last[0], last[1]) else {
        return;
    };
    let (mut i, mut j) = (ci as i64, cj as i64);
    let centre = |i: i64, j: i64| {
        let (x, y) = g.center_of(i as u32, j as u32);
        [x, y]
    };
    // Back to the centre of the current cell: inside one free cell, so always safe.
    points.push(centre(i, j));
    let (gi, gj) = (pot.goal.0 as i64, pot.goal.1 as i64);
    while (i, j) != (gi, gj) {
        let here = pot.log_psi_at(i, j);
        let mut best = None;
        let mut best_u = here;
        for dj in -1..=1 {
            for di in -1..=1 {
                if (di, dj) == (0, 0) || !cs.is_free(i + di, j + dj) {
                    continue;
                }
                let u = pot.log_psi_at(i + di, j + dj);
                if u > best_u {
                    best_u = u;
                    best = Some((i + di, j + dj));
                }
            }
        }
        match best {
            Some((ni, nj)) => {
                i = ni;
                j = nj;
                points.push(centre(i, j));
            }
            None => break,
        }
    }
    if (i, j) != (gi, gj) {
        if let Some(cells) = bfs_cells(cs, pot, (i, j), (gi, gj)) {
            points.extend(cells.into_iter().skip(1).map(|(a, b)| centre(a, b)));
        }
    }
    let _ = goal;
}

/// Shortest 4-connected cell path inside the goal's component.
fn bfs_cells(
    cs: &ConfigSpace,
    pot: &Potential,
    from: (i64, i64),
    to: (i64, i64),
) -> Option<Vec<(i64, i64)>> {
    let w = cs.width() as i64;
    let idx = |i: i64, j: i64| (j * w + i) as usize;
    let mut parent = vec![u32::MAX; pot.log_psi.len()];
    let mut queue = VecDeque::new();
    parent[idx(from.0, from.1)] = idx(from.0, from.1) as u32;
    queue.push_back(from);
    while let Some((i, j)) = queue.pop_front() {
        if (i, j) == to {
            let mut cells = vec![to];
            let mut k = idx(i, j);
            while k != idx(from.0, from.1) {
                k = parent[k] as usize;
                cells.push(((k as i64) % w, (k as i64) / w));
            }
            cells.reverse();
            return Some(cells);
        }
        for (ni, nj) in [(i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)] {
            if cs.is_free(ni, nj) && pot.reaches(ni, nj) && parent[idx(ni, nj)] == u32::MAX {
                parent[idx(ni, nj)] = idx(i, j) as u32;
                queue.push_back((ni, nj));
            }
        }
    }
    None
}

/// Length of a polyline, metres.
pub fn length_m(points: &[[f64; 2]]) -> f64 {
    points
        .windows(2)
        .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
        .sum()
}

/// Resamples a polyline every `spacing` metres along its length (start and end kept). Where the
/// chord between two samples would cross a blocked cell, the original vertices in between are
/// kept, so the result crosses only free cells when the input does.
pub fn resample(cs: &ConfigSpace, points: &[[f64; 2]], spacing: f64) -> Vec<[f64; 2]> {
    if points.len() < 2 || spacing <= 0.0 {
        return points.to_vec();
    }
    let mut out = vec![points[0]];
    // Raw vertices passed since the last sample: the fallback when a chord cuts a corner.
    let mut pending: Vec<[f64; 2]> = Vec::new();
    let emit = |out: &mut Vec<[f64; 2]>, pending: &mut Vec<[f64; 2]>, q: [f64; 2]| {
        let prev = *out.last().expect("non-empty");
        if !cs.segment_is_free(prev, q) {
            out.append(pending);
        }
        pending.clear();
        out.push(q);
    };
    let mut next_at = spacing; // distance along the current segment of the next sample
    for w in points.windows(2) {
        let (a, b) = (w[0], w[1]);
        let seg = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        if seg == 0.0 {
            continue;
        }
        if a != points[0] {
            pending.push(a);
        }
        let mut t = next_at;
        while t <= seg {
            let q = [
                a[0] + (b[0] - a[0]) * t / seg,
                a[1] + (b[1] - a[1]) * t / seg,
            ];
            emit(&mut out, &mut pending, q);
            t += spacing;
        }
        next_at = t - seg;
    }
    let end = *points.last().expect("non-empty");
    let prev = *out.last().expect("non-empty");
    if prev != end {
        let d = ((end[0] - prev[0]).powi(2) + (end[1] - prev[1]).powi(2)).sqrt();
        // Drop a sample that would sit right next to the goal, unless the chord needs it.
        if d < 0.3 * spacing && out.len() > 1 && pending.is_empty() {
            let before = out[out.len() - 2];
            if cs.segment_is_free(before, end) {
                out.pop();
            }
        }
        emit(&mut out, &mut pending, end);
    }
    out
}

/// Moves every interior waypoint a fraction `weight` towards the midpoint of its neighbours,
/// `passes` times, accepting a move only when both adjacent segments still cross only free
/// cells. Endpoints stay put.
pub fn smooth(cs: &ConfigSpace, points: &mut [[f64; 2]], passes: u32, weight: f64) {
    let n = points.len();
    if n < 3 {
        return;
    }
    for _ in 0..passes {
        for i in 1..n - 1 {
            let (a, p, b) = (points[i - 1], points[i], points[i + 1]);
            let mid = [(a[0] + b[0]) / 2.0, (a[1] + b[1]) / 2.0];
            let q = [
                p[0] + weight * (mid[0] - p[0]),
                p[1] + weight * (mid[1] - p[1]),
            ];
            if cs.segment_is_free(a, q) && cs.segment_is_free(q, b) {
                points[i] = q;
            }
        }
    }
}

/// The distance from `p` to the polyline `points` and the index of the vertex that starts
/// its nearest segment: where along a published path the chair is, and how far off it. `None`
/// for an empty polyline.
pub fn nearest_on(points: &[[f64; 2]], p: [f64; 2]) -> Option<(f64, usize)> {
    let dist_to = |a: [f64; 2], b: [f64; 2]| {
        let (dx, dy) = (b[0] - a[0], b[1] - a[1]);
        let len2 = dx * dx + dy * dy;
        let t = if len2 > 0.0 {
            (((p[0] - a[0]) * dx + (p[1] - a[1]) * dy) / len2).clamp(0.0, 1.0)
        } else {
            0.0
        };
        ((a[0] + t * dx - p[0]).powi(2) + (a[1] + t * dy - p[1]).powi(2)).sqrt()
    };
    match points {
        [] => None,
        [a] => Some((dist_to(*a, *a), 0)),
        _ => points
            .windows(2)
            .enumerate()
            .map(|(k, w)| (dist_to(w[0], w[1]), k))
            .min_by(|x, y| x.0.total_cmp(&y.0)),
    }
}

/// Whether every segment of the polyline crosses only free cells (a single point: lies in one).
pub fn is_safe(cs: &ConfigSpace, points: &[[f64; 2]]) -> bool {
    points.len() == 1 && cs.is_free_point(points[0][0], points[0][1])
        || points.windows(2).all(|w| cs.segment_is_free(w[0], w[1]))
}
