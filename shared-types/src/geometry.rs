//! Grid geometry shared by the sensor simulator, the mapper, the localizer, the planner and the
//! world: ray casting by exact grid traversal and the Euclidean distance transform.

use crate::map::GridMap;

/// A planar pose `(x, y, θ)`, metres and radians: the one SE(2) type of the workspace (the
/// localizer's particles and estimates, the mapper's laser poses, the controller's dead
/// reckoning). The methods take the other pose by value or by reference.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Pose2 {
    /// m
    pub x: f64,
    /// m
    pub y: f64,
    /// rad
    pub theta: f64,
}

impl Pose2 {
    /// A pose from its components.
    pub const fn new(x: f64, y: f64, theta: f64) -> Self {
        Self { x, y, theta }
    }

    /// `self ⊕ d`: the pose `d`, given in this pose's frame, expressed in the parent frame.
    pub fn compose(&self, d: impl core::borrow::Borrow<Pose2>) -> Pose2 {
        let d = d.borrow();
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            self.x + c * d.x - s * d.y,
            self.y + s * d.x + c * d.y,
            wrap_angle(self.theta + d.theta),
        )
    }

    /// `self⁻¹`, so that `self.inverse().compose(self)` is the identity.
    pub fn inverse(&self) -> Pose2 {
        let (s, c) = self.theta.sin_cos();
        Pose2::new(
            -c * self.x - s * self.y,
            s * self.x - c * self.y,
            wrap_angle(-self.theta),
        )
    }

    /// `self⁻¹ ⊕ other`: `other` seen from this pose (the odometry increment between two
    /// readings).
    pub fn between(&self, other: impl core::borrow::Borrow<Pose2>) -> Pose2 {
        let o = other.borrow();
        let (s, c) = self.theta.sin_cos();
        let (dx, dy) = (o.x - self.x, o.y - self.y);
        Pose2::new(
            c * dx + s * dy,
            -s * dx + c * dy,
            wrap_angle(o.theta - self.theta),
        )
    }

    /// Euclidean distance of the positions, m.
    pub fn distance(&self, other: impl core::borrow::Borrow<Pose2>) -> f64 {
        let o = other.borrow();
        (self.x - o.x).hypot(self.y - o.y)
    }
}

/// Wraps an angle into (−π, π] (the one angle wrap of the workspace: poses, odometry, the
/// world's truth and the controller all use it).
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut r = a.rem_euclid(t);
    if r > std::f64::consts::PI {
        r -= t;
    }
    r
}

/// Every cell a ray from `(x0, y0)` to `(x1, y1)` (world metres) crosses, in order, each once,
/// with no gaps: the exact traversal of Amanatides and Woo (1987). Cells outside the map are
/// skipped; traversal stops at the map edge.
pub fn traverse(
    map: &GridMap,
    x0: f64,
    y0: f64,
    x1: f64,
    y1: f64,
    mut visit: impl FnMut(u32, u32) -> bool,
) {
    let res = map.resolution;
    let gx0 = (x0 - map.origin_x) / res;
    let gy0 = (y0 - map.origin_y) / res;
    let gx1 = (x1 - map.origin_x) / res;
    let gy1 = (y1 - map.origin_y) / res;
    let (w, h) = (map.width as i64, map.height as i64);
    let mut i = gx0.floor() as i64;
    let mut j = gy0.floor() as i64;
    let i_end = gx1.floor() as i64;
    let j_end = gy1.floor() as i64;
    let dx = gx1 - gx0;
    let dy = gy1 - gy0;
    let step_i: i64 = if dx > 0.0 { 1 } else { -1 };
    let step_j: i64 = if dy > 0.0 { 1 } else { -1 };
    let t_delta_x = if dx != 0.0 {
        (1.0 / dx).abs()
    } else {
        f64::INFINITY
    };
    let t_delta_y = if dy != 0.0 {
        (1.0 / dy).abs()
    } else {
        f64::INFINITY
    };
    let mut t_max_x = if dx > 0.0 {
        (i as f64 + 1.0 - gx0) * t_delta_x
    } else if dx < 0.0 {
        (gx0 - i as f64) * t_delta_x
    } else {
        f64::INFINITY
    };
    let mut t_max_y = if dy > 0.0 {
        (j as f64 + 1.0 - gy0) * t_delta_y
    } else if dy < 0.0 {
        (gy0 - j as f64) * t_delta_y
    } else {
        f64::INFINITY
    };
    let n = (i_end - i).abs() + (j_end - j).abs() + 1;
    for _ in 0..n {
        if i >= 0 && j >= 0 && i < w && j < h {
            if !visit(i as u32, j as u32) {
                return;
            }
        } else if (step_i > 0 && i >= w)
            || (step_i < 0 && i < 0)
            || (step_j > 0 && j >= h)
            || (step_j < 0 && j < 0)
        {
            return; // left the map for good
        }
        if t_max_x < t_max_y {
            t_max_x += t_delta_x;
            i += step_i;
        } else {
            t_max_y += t_delta_y;
            j += step_j;
        }
    }
}

/// Distance from `(x, y)` along `angle` to the first cell for which `blocked` is true, up to
/// `max_range` (returned when nothing is hit). The distance is to the ray's entry into that cell,
/// so a ray never passes through a wall, also at a diagonal.
pub fn raycast(
    map: &GridMap,
    x: f64,
    y: f64,
    angle: f64,
    max_range: f64,
    blocked: impl Fn(u8) -> bool,
) -> f64 {
    let (c, s) = (angle.cos(), angle.sin());
    let mut hit = max_range;
    let res = map.resolution;
    traverse(map, x, y, x + c * max_range, y + s * max_range, |i, j| {
        if blocked(map.get(i, j)) {
            // Entry distance into cell (i, j) along the ray: the largest of the slab entry times.
            let (cx0, cy0) = (map.origin_x + i as f64 * res, map.origin_y + j as f64 * res);
            let tx = if c > 0.0 {
                (cx0 - x) / c
            } else if c < 0.0 {
                (cx0 + res - x) / c
            } else {
                f64::NEG_INFINITY
            };
            let ty = if s > 0.0 {
                (cy0 - y) / s
            } else if s < 0.0 {
                (cy0 + res - y) / s
            } else {
                f64::NEG_INFINITY
            };
            hit = tx.max(ty).max(0.0).min(max_range);
            return false;
        }
        true
    });
    hit
}

/// Exact squared Euclidean distance transform in cell units (Felzenszwalb and Huttenlocher,
/// 2012): for each cell of a `width x height` grid, the squared distance to the nearest cell for
/// which `is_source` is true (`f32::INFINITY` when there is none). Linear in the cell count.
pub fn squared_distance_transform(
    width: u32,
    height: u32,
    is_source: impl Fn(usize) -> bool,
) -> Vec<f32> {
    let (w, h) = (width as usize, height as usize);
    let inf = f32::INFINITY;
    let mut d: Vec<f32> = (0..w * h)
        .map(|k| if is_source(k) { 0.0 } else { inf })
        .collect();
    let n = w.max(h);
    let mut f = vec![0f32; n];
    let mut out = vec![0f32; n];
    let mut v = vec![0usize; n];
    let mut z = vec![0f32; n + 1];
    // Columns, then rows.
    for i in 0..w {
        for j in 0..h {
            f[j] = d[j * w + i];
        }
        dt_1d(&f[..h], &mut out[..h], &mut v, &mut z);
        for j in 0..h {
            d[j * w + i] = out[j];
        }
    }
    for j in 0..h {
        f[..w].copy_from_slice(&d[j * w..(j + 1) * w]);
        dt_1d(&f[..w], &mut out[..w], &mut v, &mut z);
        d[j * w..(j + 1) * w].copy_from_slice(&out[..w]);
    }
    d
}

/// One-dimensional squared distance transform of a sampled function (lower envelope of
/// parabolas).
fn dt_1d(f: &[f32], out: &mut [f32], v: &mut [usize], z: &mut [f32]) {
    let n = f.len();
    let first = match f.iter().position(|x| x.is_finite()) {
        Some(k) => k,
        None => {
            out.fill(f32::INFINITY);
            return;
        }
    };
    let mut k = 0usize;
    v[0] = first;
    z[0] = f32::NEG_INFINITY;
    z[1] = f32::INFINITY;
    for q in first + 1..n {
        if !f[q].is_finite() {
            continue;
        }
        loop {
            let p = v[k];
            let s =
                ((f[q] + (q * q) as f32) - (f[p] + (p * p) as f32)) / (2.0 * (q as f32 - p as f32));
            if s <= z[k] && k > 0 {
                k -= 1;
            } else if s <= z[k] {
                // k == 0 and the new parabola dominates from -inf: replace.
                v[0] = q;
                z[1] = f32::INFINITY;
                break;
            } else {
                k += 1;
                v[k] = q;
                z[k] = s;
                z[k + 1] = f32::INFINITY;
                break;
            }
        }
    }
    k = 0;
    for (q, o) in out.iter_mut().enumerate() {
        while z[k + 1] < q as f32 {
            k += 1;
        }
        let p = v[k];
        let dq = q as f32 - p as f32;
        *o = dq * dq + f[p];
    }
}

/// Distance in metres from every cell to the nearest occupied cell of `map` (by
/// [`GridMap::is_occupied_value`]); `f32::INFINITY` where the map has no occupied cell.
pub fn obstacle_distance_m(map: &GridMap) -> Vec<f32> {
    let res = map.resolution as f32;
    squared_distance_transform(map.width, map.height, |k| {
        GridMap::is_occupied_value(map.cells[k])
    })
    .into_iter()
    .map(|d2| d2.sqrt() * res)
    .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn compose_between_and_inverse_agree() {
        let a = Pose2::new(1.0, -2.0, 0.7);
        let b = Pose2::new(-0.3, 4.0, -2.9);
        let d = a.between(b);
        let back = a.compose(d);
        assert!(
            back.distance(b) < 1e-12 && (back.theta - b.theta).abs() < 1e-12,
            "{back:?}"
        );
        let via_inverse = a.inverse().compose(b);
        assert!(via_inverse.distance(d) < 1e-12 && (via_inverse.theta - d.theta).abs() < 1e-12);
        let id = a.inverse().compose(a);
        assert!(
            id.distance(Pose2::default()) < 1e-12 && id.theta.abs() < 1e-12,
            "{id:?}"
        );
    }

    #[test]
    fn wrap_angle_lands_in_minus_pi_exclusive_to_pi_inclusive() {
        use std::f64::consts::{PI, TAU};
        for (a, want) in [
            (0.0, 0.0),
            (PI, PI),
            (-PI, PI),
            (3.0 * PI, PI),
            (TAU + 0.5, 0.5),
            (-TAU - 0.5, -0.5),
            (1e6, 1e6f64.rem_euclid(TAU) - TAU),
        ] {
            let w = wrap_angle(a);
            assert!((w - want).abs() < 1e-9, "{a} -> {w}, want {want}");
            assert!(w > -PI && w <= PI, "{a} -> {w}");
        }
    }
    use crate::msg::CELL_MAX;

    fn room(w: u32, h: u32) -> GridMap {
        GridMap::walled_room(w, h, 0.05)
    }

    #[test]
    fn traversal_has_no_gaps_and_no_repeats() {
        let m = room(100, 100);
        for k in 0..64 {
            let a = k as f64 * std::f64::consts::TAU / 64.0;
            let (x0, y0) = (2.51, 2.47);
            let mut cells = Vec::new();
            traverse(
                &m,
                x0,
                y0,
                x0 + 2.0 * a.cos(),
                y0 + 2.0 * a.sin(),
                |i, j| {
                    cells.push((i as i64, j as i64));
                    true
                },
            );
            for w in cells.windows(2) {
                let d = (w[0].0 - w[1].0).abs() + (w[0].1 - w[1].1).abs();
                assert_eq!(
                    d, 1,
                    "cells {:?} -> {:?} are not 4-neighbours at angle {a}",
                    w[0], w[1]
                );
            }
            let mut sorted = cells.clone();
            sorted.sort();
            sorted.dedup();
            assert_eq!(sorted.len(), cells.len(), "a cell was visited twice");
        }
    }

    #[test]
    fn raycast_in_a_room_matches_geometry() {
        // Interior spans x in [0.05, 4.95]; from the centre the wall faces are 2.45 m away.
        let m = room(100, 100);
        let r = raycast(&m, 2.5, 2.5, 0.0, 10.0, GridMap::is_occupied_value);
        assert!((r - 2.45).abs() < 1e-9, "{r}");
        let r = raycast(
            &m,
            2.5,
            2.5,
            std::f64::consts::FRAC_PI_4,
            10.0,
            GridMap::is_occupied_value,
        );
        assert!((r - 2.45 * 2f64.sqrt()).abs() < 0.05 * 1.5, "{r}");
        let r = raycast(&m, 2.5, 2.5, 1.0, 1.0, GridMap::is_occupied_value);
        assert_eq!(r, 1.0, "max range when nothing is hit");
    }

    #[test]
    fn rays_do_not_slip_through_diagonal_walls() {
        // A diagonal wall of single cells touching only at corners.
        let mut m = GridMap::unknown(60, 60, 0.05, 0.0, 0.0);
        m.cells.fill(0);
        for k in 0..60 {
            let idx = m.index(k, 59 - k);
            m.cells[idx] = CELL_MAX;
        }
        for a in 0..90 {
            let ang = (a as f64).to_radians();
            let r = raycast(&m, 0.3, 0.3, ang, 10.0, GridMap::is_occupied_value);
            assert!(r < 3.0, "ray at {a} deg slipped through: {r}");
        }
    }

    #[test]
    fn distance_transform_is_exact_against_brute_force() {
        let (w, h) = (37u32, 23u32);
        let src: Vec<bool> = (0..w * h).map(|k| (k * 7919) % 53 == 0).collect();
        let d = squared_distance_transform(w, h, |k| src[k]);
        for j in 0..h as i64 {
            for i in 0..w as i64 {
                let mut best = f32::INFINITY;
                for q in 0..(w * h) as i64 {
                    if src[q as usize] {
                        let (qi, qj) = (q % w as i64, q / w as i64);
                        best = best.min(((qi - i).pow(2) + (qj - j).pow(2)) as f32);
                    }
                }
                assert_eq!(d[(j * w as i64 + i) as usize], best, "cell {i},{j}");
            }
        }
        let none = squared_distance_transform(4, 4, |_| false);
        assert!(none.iter().all(|x| x.is_infinite()));
    }
}
