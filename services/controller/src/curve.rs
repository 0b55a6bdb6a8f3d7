//! A planner path turned into a smooth curve with arc length, tangent and curvature.
//!
//! The planner's waypoints sit on grid cells, so their direction changes in steps. The curve
//! is built in three passes: resample at a fixed spacing (so later passes see uniform
//! segments), endpoint-preserving Laplacian smoothing (rounds the cell corners, keeps the start
//! and the goal where they are), and a natural cubic spline in x(u), y(u) over the chord
//! length u of the smoothed points. The spline gives continuous tangent and curvature, which
//! the velocity profile (curves are taken slower) and the feed-forward ÿ_ref need.

/// Why a path cannot be turned into a curve.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum CurveError {
    /// The path had no waypoints.
    #[error("path has no waypoints")]
    Empty,
    /// A waypoint coordinate was NaN or infinite.
    #[error("path waypoint {0} is not finite")]
    NotFinite(usize),
    /// The path is longer than any building the grid message can hold.
    #[error("path is {0:.0} m long, more than the {MAX_PATH_M} m any map can hold")]
    TooLong(f64),
}

/// The longest path accepted, m: the diagonal of the largest grid (2048 x 2048 cells) at
/// 0.2 m cells is 580 m, and a path may wind; 5 km leaves room for that and for coarse maps,
/// and stops a malformed message (waypoints 1e12 m apart) from being resampled into an
/// allocation the size of the universe.
pub const MAX_PATH_M: f64 = 5000.0;

/// Position, unit tangent and signed curvature at one arc length.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CurvePoint {
    /// Position in the map frame, m.
    pub p: [f64; 2],
    /// Unit tangent (direction of travel).
    pub t: [f64; 2],
    /// Signed curvature, 1/m (positive turns left).
    pub kappa: f64,
}

/// Natural cubic spline through (u_i, f_i): second derivatives at the knots.
#[derive(Clone, Debug)]
struct Spline {
    f: Vec<f64>,
    m: Vec<f64>,
}

impl Spline {
    /// Solves the tridiagonal system of a natural spline (Thomas algorithm).
    fn new(u: &[f64], f: &[f64]) -> Self {
        let n = f.len();
        let mut m = vec![0.0; n];
        if n >= 3 {
            let mut c = vec![0.0; n];
            let mut d = vec![0.0; n];
            for i in 1..n - 1 {
                let h0 = u[i] - u[i - 1];
                let h1 = u[i + 1] - u[i];
                let a = h0;
                let b = 2.0 * (h0 + h1);
                let cc = h1;
                let rhs = 6.0 * ((f[i + 1] - f[i]) / h1 - (f[i] - f[i - 1]) / h0);
                let denom = b - a * c[i - 1];
                c[i] = cc / denom;
                d[i] = (rhs - a * d[i - 1]) / denom;
            }
            for i in (1..n - 1).rev() {
                m[i] = d[i] - c[i] * m[i + 1];
            }
        }
        Self { f: f.to_vec(), m }
    }

    /// Value, first and second derivative in segment `i` at local offset `x` of width `h`.
    fn eval(&self, i: usize, x: f64, h: f64) -> [f64; 3] {
        let (f0, f1, m0, m1) = (self.f[i], self.f[i + 1], self.m[i], self.m[i + 1]);
        let a = (h - x) / h;
        let b = x / h;
        let v = a * f0 + b * f1 + ((a * a * a - a) * m0 + (b * b * b - b) * m1) * h * h / 6.0;
        let d1 = (f1 - f0) / h + (-(3.0 * a * a - 1.0) * m0 + (3.0 * b * b - 1.0) * m1) * h / 6.0;
        let d2 = a * m0 + b * m1;
        [v, d1, d2]
    }
}

/// A smooth, arc-length-parameterized curve through a planner path.
#[derive(Clone, Debug)]
pub struct Curve {
    /// Knot parameters (chord length of the smoothed points), m.
    u: Vec<f64>,
    /// Smoothed knot positions.
    pts: Vec<[f64; 2]>,
    sx: Spline,
    sy: Spline,
}

impl Curve {
    /// Builds the curve from waypoints: resampled every `spacing` metres, smoothed `passes`
    /// times. A path whose waypoints all coincide gives a zero-length curve at that point.
    pub fn from_points(points: &[[f64; 2]], spacing: f64, passes: u32) -> Result<Self, CurveError> {
        if points.is_empty() {
            return Err(CurveError::Empty);
        }
        if let Some(i) = points
            .iter()
            .position(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(CurveError::NotFinite(i));
        }
        let length: f64 = points.windows(2).map(|w| dist(w[0], w[1])).sum();
        if length > MAX_PATH_M {
            return Err(CurveError::TooLong(length));
        }
        let mut pts = resample(points, spacing);
        for _ in 0..passes {
            smooth_once(&mut pts);
        }
        Ok(Self::through(pts))
    }

    /// The natural spline through `pts` (at least one point, no two consecutive ones equal)
    /// over their chord length.
    fn through(pts: Vec<[f64; 2]>) -> Self {
        let mut u = Vec::with_capacity(pts.len());
        let mut acc = 0.0;
        u.push(0.0);
        for w in pts.windows(2) {
            acc += dist(w[0], w[1]);
            u.push(acc);
        }
        let xs: Vec<f64> = pts.iter().map(|p| p[0]).collect();
        let ys: Vec<f64> = pts.iter().map(|p| p[1]).collect();
        let sx = Spline::new(&u, &xs);
        let sy = Spline::new(&u, &ys);
        Self { u, pts, sx, sy }
    }

    /// The curve P_l must follow for the axle centre to follow this one: every knot moved
    /// d + L (`offset`) ahead along its own tangent, q(s) = p(s) + (d + L) t(s), except over the
    /// last `2 offset` of the path, where the shift fades linearly to zero so that P_l still
    /// comes to rest on the goal (the spline through the moved knots: resampling them onto
    /// chords would add curvature noise to the feed-forward ÿ_ref).
    ///
    /// Tracking the planner's path with P_l itself makes the axle, which trails P_l by d + L
    /// like a trailer, cut every bend: on an arc of radius R it runs on radius
    /// sqrt(R² - (d + L)²), and round a pillar that is the side the pillar is on. With the
    /// shifted curve the axle runs on the path itself once the heading has settled on the
    /// tangent (then y = h(q) is exactly q(s), eq. 7.22), so the chair keeps the clearance the
    /// planner gave the path. The shift never folds the curve: with the shift D(s),
    /// dq/ds = (1 + D') t + D κ n, and D' is 0 or -1/2. Ending with P_l on the goal keeps the
    /// body's front where the planner's clearance and the obstacle corridor allow it (an axle
    /// on a goal 0.6 m from a wall would put the chair's 0.35 m front within the corridor's
    /// 0.20 m margin of it). A curve of a single point has no tangent and is returned as it is.
    pub fn shifted_forward(&self, offset: f64) -> Self {
        if self.pts.len() < 2 || offset <= 0.0 {
            return self.clone();
        }
        let length = self.length();
        let fade = 2.0 * offset;
        let shifted: Vec<[f64; 2]> = self
            .u
            .iter()
            .map(|&s| {
                let c = self.at(s);
                let d = offset * ((length - s) / fade).clamp(0.0, 1.0);
                [c.p[0] + d * c.t[0], c.p[1] + d * c.t[1]]
            })
            .collect();
        Self::through(shifted)
    }

    /// Length of the curve, m.
    pub fn length(&self) -> f64 {
        *self.u.last().unwrap_or(&0.0)
    }

    /// The end point (the goal end of the path).
    pub fn end(&self) -> [f64; 2] {
        *self.pts.last().expect("a curve has at least one point")
    }

    /// Knot spacing along the curve, m (the resolution of [`Curve::curvature_samples`]).
    pub fn knots(&self) -> &[f64] {
        &self.u
    }

    /// Position, tangent and curvature at arc length `s` (clamped to the curve).
    pub fn at(&self, s: f64) -> CurvePoint {
        if self.pts.len() < 2 {
            return CurvePoint {
                p: self.pts[0],
                t: [1.0, 0.0],
                kappa: 0.0,
            };
        }
        let s = s.clamp(0.0, self.length());
        let i = match self.u.binary_search_by(|k| k.total_cmp(&s)) {
            Ok(i) => i.min(self.u.len() - 2),
            Err(i) => i.saturating_sub(1).min(self.u.len() - 2),
        };
        let h = self.u[i + 1] - self.u[i];
        let x = s - self.u[i];
        let [px, dx, ddx] = self.sx.eval(i, x, h);
        let [py, dy, ddy] = self.sy.eval(i, x, h);
        let speed = dx.hypot(dy).max(1e-12);
        CurvePoint {
            p: [px, py],
            t: [dx / speed, dy / speed],
            kappa: (dx * ddy - dy * ddx) / (speed * speed * speed),
        }
    }

    /// Curvature at each knot, 1/m (input to the velocity profile).
    pub fn curvature_samples(&self) -> Vec<f64> {
        self.u.iter().map(|&s| self.at(s).kappa).collect()
    }

    /// Arc length of the point of the curve nearest to `q`, searching only knots within
    /// `[lo, hi]` of arc length (the whole curve for `0..=f64::INFINITY`), refined on the
    /// neighbouring segments.
    pub fn project(&self, q: [f64; 2], lo: f64, hi: f64) -> f64 {
        if self.pts.len() < 2 {
            return 0.0;
        }
        let mut best = (f64::INFINITY, 0.0);
        for i in 0..self.pts.len() - 1 {
            if self.u[i + 1] < lo || self.u[i] > hi {
                continue;
            }
            let (a, b) = (self.pts[i], self.pts[i + 1]);
            let ab = [b[0] - a[0], b[1] - a[1]];
            let len2 = ab[0] * ab[0] + ab[1] * ab[1];
            let t = if len2 > 0.0 {
                (((q[0] - a[0]) * ab[0] + (q[1] - a[1]) * ab[1]) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            let c = [a[0] + t * ab[0], a[1] + t * ab[1]];
            let d = dist(c, q);
            if d < best.0 {
                best = (d, self.u[i] + t * (self.u[i + 1] - self.u[i]));
            }
        }
        best.1
    }
}

fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    (a[0] - b[0]).hypot(a[1] - b[1])
}

/// Points every `spacing` metres along the polyline, both ends included, duplicates dropped.
fn resample(points: &[[f64; 2]], spacing: f64) -> Vec<[f64; 2]> {
    let mut poly: Vec<[f64; 2]> = Vec::with_capacity(points.len());
    for &p in points {
        if poly.last().is_none_or(|&l| dist(l, p) > 1e-9) {
            poly.push(p);
        }
    }
    if poly.len() < 2 {
        return poly;
    }
    let total: f64 = poly.windows(2).map(|w| dist(w[0], w[1])).sum();
    let n = ((total / spacing).ceil() as usize).max(1);
    let step = total / n as f64;
    let mut out = Vec::with_capacity(n + 1);
    out.push(poly[0]);
    let mut seg = 0;
    let mut seg_start = 0.0;
    for k in 1..n {
        let target = k as f64 * step;
        while seg + 1 < poly.len() - 1 && seg_start + dist(poly[seg], poly[seg + 1]) < target {
            seg_start += dist(poly[seg], poly[seg + 1]);
            seg += 1;
        }
        let len = dist(poly[seg], poly[seg + 1]);
        let t = ((target - seg_start) / len).clamp(0.0, 1.0);
        let (a, b) = (poly[seg], poly[seg + 1]);
        out.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
    }
    out.push(*poly.last().unwrap());
    out
}

/// One pass of Laplacian smoothing with the ends fixed (each interior point moves half way
/// towards the midpoint of its neighbours).
fn smooth_once(pts: &mut [[f64; 2]]) {
    if pts.len() < 3 {
        return;
    }
    let prev = pts.to_vec();
    for i in 1..pts.len() - 1 {
        for k in 0..2 {
            let mid = 0.5 * (prev[i - 1][k] + prev[i + 1][k]);
            pts[i][k] = 0.5 * prev[i][k] + 0.5 * mid;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_shifted_curve_leads_the_path_by_the_offset_and_ends_on_the_goal() {
        let d = 0.27;
        // A quarter circle of radius 1 m round the origin, then 1 m straight on.
        let mut pts: Vec<[f64; 2]> = (0..=90)
            .map(|k| {
                let a = (k as f64).to_radians();
                [a.cos(), a.sin()]
            })
            .collect();
        pts.extend((1..=20).map(|k| [-0.05 * k as f64, 1.0]));
        let c = Curve::from_points(&pts, 0.05, 0).unwrap();
        let q = c.shifted_forward(d);
        // The start moves d along the first tangent (+y); the end stays on the goal.
        let q0 = q.at(0.0).p;
        // (The natural spline's end tangent is within a few mrad of +y.)
        assert!(
            (q0[0] - 1.0).abs() < 5e-3 && (q0[1] - d).abs() < 1e-3,
            "{q0:?}"
        );
        let (e, g) = (q.end(), c.end());
        assert!((e[0] - g[0]).hypot(e[1] - g[1]) < 1e-12, "{e:?}");
        // On the arc, every point of p + d t lies on the circle of radius sqrt(1 + d²).
        let r = (1.0 + d * d).sqrt();
        for k in 1..30 {
            let p = c.at(0.05 * k as f64);
            let moved = [p.p[0] + d * p.t[0], p.p[1] + d * p.t[1]];
            let s = q.project(moved, 0.0, f64::INFINITY);
            let on = q.at(s).p;
            assert!(
                (on[0] - moved[0]).hypot(on[1] - moved[1]) < 2e-3,
                "knot {k}"
            );
            assert!((on[0].hypot(on[1]) - r).abs() < 2e-3, "knot {k}");
        }
        // No fold: arc length grows along the knots, and the tangents never reverse.
        for w in q.knots().windows(2) {
            assert!(w[1] > w[0]);
            let (a, b) = (q.at(w[0]).t, q.at(w[1]).t);
            assert!(a[0] * b[0] + a[1] * b[1] > 0.9);
        }
        // A zero offset leaves the curve as it was.
        assert_eq!(c.shifted_forward(0.0).end(), c.end());
    }

    #[test]
    fn a_circle_has_its_curvature_and_length() {
        // Radius 2 m quarter circle, densely sampled: curvature 0.5 1/m, length pi.
        let pts: Vec<[f64; 2]> = (0..=200)
            .map(|k| {
                let a = k as f64 / 200.0 * std::f64::consts::FRAC_PI_2;
                [2.0 * a.sin(), 2.0 - 2.0 * a.cos()]
            })
            .collect();
        let c = Curve::from_points(&pts, 0.05, 0).unwrap();
        assert!(
            (c.length() - std::f64::consts::PI).abs() < 1e-3,
            "{}",
            c.length()
        );
        // Away from the natural-spline ends, curvature within 5 %: the resampled points lie
        // on chords of the 200-segment input, up to 15 µm inside the circle, which over 5 cm
        // knots is worth about 4 * 15e-6 / 0.05^2 = 0.024 1/m of curvature.
        for s in [0.5, 1.0, 1.5, 2.0, 2.5] {
            let k = c.at(s).kappa;
            assert!((k - 0.5).abs() < 0.025, "kappa({s}) = {k}");
        }
        let mid = c.at(c.length() / 2.0);
        let a = std::f64::consts::FRAC_PI_4;
        assert!((mid.p[0] - 2.0 * a.sin()).abs() < 1e-3);
        assert!((mid.t[0] - a.cos()).abs() < 1e-3);
    }

    #[test]
    fn smoothing_keeps_the_ends_and_rounds_a_corner() {
        let pts = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]];
        let c = Curve::from_points(&pts, 0.05, 8).unwrap();
        assert_eq!(c.at(0.0).p, [0.0, 0.0]);
        let e = c.end();
        assert!((e[0] - 1.0).abs() < 1e-12 && (e[1] - 1.0).abs() < 1e-12);
        let kmax = c
            .curvature_samples()
            .iter()
            .fold(0.0f64, |m, k| m.max(k.abs()));
        // A sharp corner becomes a bend of finite curvature (radius above 5 cm).
        assert!(kmax.is_finite() && kmax < 20.0, "{kmax}");
        // The bend stays close to the corner (within 10 cm).
        let s = c.project([1.0, 0.0], 0.0, f64::INFINITY);
        let p = c.at(s).p;
        assert!(dist(p, [1.0, 0.0]) < 0.10, "{p:?}");
    }

    #[test]
    fn a_path_no_building_can_hold_is_refused_before_it_is_resampled() {
        let far = [[0.0, 0.0], [1e12, 0.0]];
        assert!(matches!(
            Curve::from_points(&far, 0.05, 0),
            Err(CurveError::TooLong(_))
        ));
        let nan = [[0.0, 0.0], [f64::NAN, 0.0]];
        assert!(matches!(
            Curve::from_points(&nan, 0.05, 0),
            Err(CurveError::NotFinite(1))
        ));
        assert!(Curve::from_points(&[[0.0, 0.0], [100.0, 0.0]], 0.05, 0).is_ok());
    }

    #[test]
    fn projection_finds_the_nearest_arc_length() {
        let c = Curve::from_points(&[[0.0, 0.0], [4.0, 0.0]], 0.05, 0).unwrap();
        assert!((c.project([1.3, 0.4], 0.0, f64::INFINITY) - 1.3).abs() < 1e-9);
        assert!((c.project([-1.0, 0.0], 0.0, f64::INFINITY)).abs() < 1e-12);
        assert!((c.project([9.0, 0.0], 0.0, f64::INFINITY) - 4.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_paths() {
        assert_eq!(
            Curve::from_points(&[], 0.05, 0).unwrap_err(),
            CurveError::Empty
        );
        assert_eq!(
            Curve::from_points(&[[0.0, f64::NAN]], 0.05, 0).unwrap_err(),
            CurveError::NotFinite(0)
        );
        let c = Curve::from_points(&[[1.0, 2.0], [1.0, 2.0]], 0.05, 3).unwrap();
        assert_eq!(c.length(), 0.0);
        assert_eq!(c.at(5.0).p, [1.0, 2.0]);
    }
}
