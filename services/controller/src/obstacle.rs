//! Obstacle check on the newest scan: is anything inside the stopping distance in the
//! direction of travel?
//!
//! The scan's beams are turned into points of the base frame once per scan (laser mounting
//! from the config). Each cycle the controller asks whether any point lies in the corridor the
//! chair's body would sweep along its current arc (curvature ω / v) before it could stop:
//! arc length from the axle up to `chair_front + margin + v² / (2 a_brake)`, lateral offset from
//! the arc within `half_width + side_margin`. Following the arc rather than a straight box
//! keeps walls beside a bend from stopping the chair and catches what the chair turns into.
//! A point beside the body already (less than `chair_front` along) that lies in the outer half
//! of the side margin blocks only an arc that brings the body nearer to it: the chair passing a
//! pillar a little inside its margin may drive on past it, straight or turning away, but not
//! towards it; half a margin from the body every point blocks.

use crate::config::ControllerConfig;
use shared_types::msg::LaserScan;

/// Half width of the sector ahead whose beams judge whether the laser sees, rad (60°).
pub const SEEING_SECTOR_RAD: f64 = std::f64::consts::FRAC_PI_3;

/// Scan points in the base frame, from the newest scan.
#[derive(Clone, Debug, Default)]
pub struct ScanPoints {
    /// Data time of the scan, ns.
    pub stamp_ns: u64,
    /// Valid returns as (x forward, y left), m.
    pub points: Vec<[f64; 2]>,
    /// Fraction of the beams within [`SEEING_SECTOR_RAD`] of ahead that returned something:
    /// a distance, or no echo within range (0 when the angles are not finite or no beam looks
    /// ahead). A blind laser (covered, all error codes) gives 0.
    pub seeing_fraction: f64,
}

impl ScanPoints {
    /// Converts the valid beams of `scan` with the laser mounting of `cfg`.
    pub fn from_scan(scan: &LaserScan, cfg: &ControllerConfig) -> Self {
        let mut points = Vec::with_capacity(scan.ranges().len());
        let (mut ahead, mut seen) = (0usize, 0usize);
        for (i, &mm) in scan.ranges().iter().enumerate() {
            let a = scan.angle(i) as f64 + cfg.laser_yaw_rad;
            if !a.is_finite() {
                continue;
            }
            if shared_types::geometry::wrap_angle(a).abs() <= SEEING_SECTOR_RAD {
                ahead += 1;
                let m = mm as f32 * 1e-3;
                seen += (mm != shared_types::RANGE_INVALID && m >= scan.range_min_m) as usize;
            }
            if let Some(r) = scan.range_m(i) {
                let r = r as f64;
                points.push([cfg.laser_x_m + r * a.cos(), cfg.laser_y_m + r * a.sin()]);
            }
        }
        Self {
            stamp_ns: scan.header.stamp_ns,
            points,
            seeing_fraction: if ahead == 0 {
                0.0
            } else {
                seen as f64 / ahead as f64
            },
        }
    }
}

/// Geometry of the swept corridor.
#[derive(Clone, Copy, Debug)]
pub struct Corridor {
    /// Arc length ahead of the axle that must be free, m.
    pub reach_m: f64,
    /// Half width of the corridor, m.
    pub half_width_m: f64,
    /// Points less than this far along the arc lie beside the body already (its reach ahead
    /// of the axle, `chair_front_m`), m; 0 treats every point as ahead of it.
    pub beside_m: f64,
    /// The side margin included in `half_width_m`, m (`side_margin_m`).
    pub margin_m: f64,
}

/// How much nearer than now an arc may bring the body's side to a point beside it, m.
pub const BESIDE_TOLERANCE_M: f64 = 0.01;

impl Corridor {
    /// The corridor for travelling at speed `speed` (magnitude, m/s).
    pub fn for_speed(cfg: &ControllerConfig, speed: f64) -> Self {
        Self {
            reach_m: cfg.chair_front_m
                + cfg.stop_margin_m
                + speed * speed / (2.0 * cfg.braking_decel_m_s2),
            half_width_m: cfg.chair_half_width_m + cfg.side_margin_m,
            beside_m: cfg.chair_front_m,
            margin_m: cfg.side_margin_m,
        }
    }
}

/// The nearest point (by arc length along the path of travel) inside the corridor, if any.
///
/// `forward` is the sign of travel; `kappa` the signed curvature of the arc, 1/m. Returns the
/// arc length of the first blocking point from the axle centre.
pub fn first_blocking(points: &[[f64; 2]], forward: bool, kappa: f64, c: Corridor) -> Option<f64> {
    first_blocking_point(points, forward, kappa, c).map(|(along, _)| along)
}

/// Like [`first_blocking`], with the blocking point itself (base frame), for the log.
pub fn first_blocking_point(
    points: &[[f64; 2]],
    forward: bool,
    kappa: f64,
    c: Corridor,
) -> Option<(f64, [f64; 2])> {
    let mut best: Option<(f64, [f64; 2])> = None;
    for &[x, y] in points {
        // Backward travel mirrors x; the arc's curvature is unchanged (see module doc).
        let px = if forward { x } else { -x };
        let (along, lateral) = arc_coordinates(px, y, kappa);
        // Beside the body already, a point in the outer half of the side margin blocks only
        // an arc that brings the body nearer to it than it is now (driving on past a pillar
        // 2 cm inside the margin keeps it 2 cm inside); in the inner half it always blocks, so
        // creeping nearer tick by tick stops half a margin from the body.
        let inside = if along < c.beside_m {
            lateral <= c.half_width_m - 0.5 * c.margin_m
                || (lateral <= c.half_width_m && lateral < y.abs() - BESIDE_TOLERANCE_M)
        } else {
            lateral <= c.half_width_m
        };
        if (0.0..=c.reach_m).contains(&along) && inside && best.is_none_or(|(b, _)| along < b) {
            best = Some((along, [x, y]));
        }
    }
    best
}

/// Curvature above which an arc at a crawl counts as a turn on the spot, 1/m (radius 0.5 m).
pub const TIGHT_KAPPA: f64 = 2.0;
/// Speeds up to this are a crawl, m/s: the stopping distance v² / (2 a) is at most 1 cm.
pub const CRAWL_M_S: f64 = 0.1;

/// The swept-region check the controller uses: [`first_blocking_point`] along the arc, with an
/// arc tighter than [`TIGHT_KAPPA`] at a crawl (`speed` at most [`CRAWL_M_S`]) checked as a
/// turn on the spot plus a little travel. Faster arcs are always checked exactly.
///
/// Arc tightness comes from the linearizing law at a crawl (ω large against a v of a few cm/s:
/// the yaw-rate limit keeps faster arcs gentler). Followed for the whole corridor length, such an
/// arc would wrap the corridor round the turn centre and take in pillars beside the chair that
/// the body never reaches before it could stop: the chair stopped and started for ever between
/// the TurtleBot3 arena's pillars. At a crawl the body sweeps its turning circle
/// (`turn_radius_m`, the body's reach plus the side margin) and a stopping distance of
/// millimetres; so a tight arc is checked as the turning circle plus the corridor along an arc
/// of curvature `TIGHT_KAPPA` (which still covers what lies ahead on the turning side).
pub fn swept_blocking_point(
    points: &[[f64; 2]],
    forward: bool,
    kappa: f64,
    speed: f64,
    c: Corridor,
    turn_radius_m: f64,
) -> Option<(f64, [f64; 2])> {
    if kappa.abs() <= TIGHT_KAPPA || speed.abs() > CRAWL_M_S {
        return first_blocking_point(points, forward, kappa, c);
    }
    points
        .iter()
        .find(|p| p[0].hypot(p[1]) <= turn_radius_m)
        .map(|&p| (0.0, p))
        .or_else(|| first_blocking_point(points, forward, TIGHT_KAPPA.copysign(kappa), c))
}

/// A way round when the arc the tracking law asks for is blocked: the curvature of the forward
/// arc that leads from the axle straight to `target` (the path ahead, base frame), if that arc
/// is no tighter than [`TIGHT_KAPPA`] and its corridor `c` is clear; else `None` (stop).
///
/// The law steers P_l back onto the path, and while the chair is off it the arc that takes
/// curves towards the path's side more than the path itself does. In the TurtleBot3 arena's
/// 0.75 m gaps that arc grazed the pillar at a gap's mouth while the way along the path was
/// clear; the pivot was refused (the path lay within 0.2 rad of the heading) and the chair stood
/// for good. Only the arc to the path is taken, never a way round something on the path: an
/// obstacle there stops the chair as before. The arc through the origin, tangent to the
/// heading, that passes through (x, y) has curvature 2y / (x² + y²); a target behind or
/// beside the axle (x ≤ |y|, more than 45 degrees off) has none.
pub fn detour_kappa(points: &[[f64; 2]], target: [f64; 2], c: Corridor) -> Option<f64> {
    let [x, y] = target;
    if x <= y.abs() {
        return None;
    }
    let kappa = 2.0 * y / (x * x + y * y);
    if kappa.abs() > TIGHT_KAPPA || first_blocking_point(points, true, kappa, c).is_some() {
        return None;
    }
    Some(kappa)
}

/// Arc length along, and distance from, the arc of curvature `kappa` leaving the origin
/// along +x, of the point (px, py). Points more than half a turn around count as far away.
fn arc_coordinates(px: f64, py: f64, kappa: f64) -> (f64, f64) {
    if kappa.abs() < 1e-3 {
        return (px, py.abs());
    }
    let r = 1.0 / kappa; // centre at (0, r)
    let dx = px;
    let dy = py - r;
    let lateral = (dx.hypot(dy) - r.abs()).abs();
    let alpha = dy.atan2(dx);
    let phi = if kappa > 0.0 {
        (alpha + std::f64::consts::FRAC_PI_2).rem_euclid(2.0 * std::f64::consts::PI)
    } else {
        (std::f64::consts::FRAC_PI_2 - alpha).rem_euclid(2.0 * std::f64::consts::PI)
    };
    if phi > std::f64::consts::PI {
        return (f64::INFINITY, lateral);
    }
    (phi * r.abs(), lateral)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn corridor() -> Corridor {
        Corridor {
            reach_m: 1.0,
            half_width_m: 0.4,
            beside_m: 0.0,
            margin_m: 0.0,
        }
    }

    #[test]
    fn straight_corridor() {
        let c = corridor();
        assert_eq!(first_blocking(&[[0.9, 0.1]], true, 0.0, c), Some(0.9));
        assert_eq!(first_blocking(&[[1.1, 0.0]], true, 0.0, c), None);
        assert_eq!(first_blocking(&[[0.5, 0.5]], true, 0.0, c), None);
        // Behind the axle: not in the way when going forward, in the way when reversing.
        assert_eq!(first_blocking(&[[-0.5, 0.0]], true, 0.0, c), None);
        assert_eq!(first_blocking(&[[-0.5, 0.0]], false, 0.0, c), Some(0.5));
    }

    #[test]
    fn the_corridor_bends_with_the_arc() {
        let c = corridor();
        // Left turn of radius 1 m: the point 45 degrees round the circle is 0.785 m along.
        let a = std::f64::consts::FRAC_PI_4;
        let p = [a.sin(), 1.0 - a.cos()];
        let d = first_blocking(&[p], true, 1.0, c).unwrap();
        assert!((d - a).abs() < 1e-9, "{d}");
        // A point front-left at (0.7, 0.45) is 0.11 m off the left arc (in the way) but
        // 0.61 m off the right arc (clear).
        assert_eq!(first_blocking(&[[0.7, 0.45]], true, -1.0, c), None);
        assert!(first_blocking(&[[0.7, 0.45]], true, 1.0, c).is_some());
    }

    #[test]
    fn a_tight_arc_is_a_turn_on_the_spot_plus_a_little_travel() {
        let c = Corridor {
            reach_m: 0.55,
            half_width_m: 0.30,
            beside_m: 0.0,
            margin_m: 0.0,
        };
        // A pillar front-left, 0.51 m from the axle. Along an arc of curvature 8 /m (radius
        // 0.125 m) followed for 0.55 m the corridor wraps round the turn and takes it in...
        let pillar = [0.20, 0.47];
        assert!(first_blocking(&[pillar], true, 8.0, c).is_some());
        // ...but at a crawl the body only sweeps its 0.40 m turning circle: clear.
        assert_eq!(
            swept_blocking_point(&[pillar], true, 8.0, 0.05, c, 0.40),
            None
        );
        // Faster than a crawl the arc is checked as it is.
        assert!(swept_blocking_point(&[pillar], true, 8.0, 0.2, c, 0.40).is_some());
        // Inside the turning circle: blocked, whatever the arc.
        let close = [0.10, -0.30];
        assert_eq!(
            swept_blocking_point(&[close], true, 8.0, 0.05, c, 0.40),
            Some((0.0, close))
        );
        // Straight ahead at 0.5 m is still in the way of the tight arc (checked at 2 /m).
        assert!(swept_blocking_point(&[[0.5, 0.0]], true, 8.0, 0.05, c, 0.40).is_some());
        // Gentle arcs are checked exactly as before.
        for kappa in [-1.5, 0.0, 1.0] {
            assert_eq!(
                swept_blocking_point(&[pillar, [0.5, 0.1]], true, kappa, 0.05, c, 0.40),
                first_blocking_point(&[pillar, [0.5, 0.1]], true, kappa, c)
            );
        }
    }

    /// The simulated chair's corridor at its 0.25 m/s: body 0.25 m half width, margin 0.05 m,
    /// front 0.35 m, so 0.35 + 0.20 + 0.0625 = 0.6125 m long and 0.30 m half width.
    fn sim_corridor() -> Corridor {
        let cfg = ControllerConfig {
            chair_half_width_m: 0.25,
            max_speed_m_s: 0.25,
            ..Default::default()
        };
        let c = Corridor::for_speed(&cfg, cfg.max_speed_m_s);
        assert!((c.reach_m - 0.6125).abs() < 1e-12 && (c.half_width_m - 0.30).abs() < 1e-12);
        c
    }

    #[test]
    fn a_blocked_chair_takes_the_clear_arc_to_the_path_but_never_one_round_an_obstacle_on_it() {
        let c = sim_corridor();
        // The arena case: a pillar corner front-right at (0.48, -0.32) blocks the law's arc
        // (curving right at 0.6 /m); the path ahead lies slightly left at (0.52, 0.07).
        let corner = [0.48, -0.32];
        let target = [0.52, 0.07];
        assert!(first_blocking_point(&[corner], true, -0.6, c).is_some());
        let k = detour_kappa(&[corner], target, c).expect("the arc to the path is clear");
        // 2 * 0.07 / (0.52^2 + 0.07^2) = 0.51 /m, and it clears the corner.
        assert!((k - 0.5091).abs() < 1e-3, "{k}");
        assert!(first_blocking_point(&[corner], true, k, c).is_none());
        // Something on the way to the path: stop, however many arcs would go round it.
        let post = [0.60, 0.05];
        assert!(first_blocking_point(&[post], true, -2.0, c).is_none());
        assert_eq!(detour_kappa(&[post], target, c), None);
        // The path behind or beside the chair, or only at a turn tighter than 0.5 m: no arc.
        assert_eq!(detour_kappa(&[], [-0.5, 0.0], c), None);
        assert_eq!(detour_kappa(&[], [0.2, 0.3], c), None);
        assert_eq!(detour_kappa(&[], [0.4, 0.35], c), None);
        assert!(detour_kappa(&[], [0.5, 0.2], c).is_some());
    }

    #[test]
    fn a_point_beside_the_body_inside_the_margin_blocks_only_arcs_that_bring_it_nearer() {
        let c = sim_corridor();
        // A pillar's edge beside the front right, 0.29 m from the centreline (4 cm from the
        // body, 1 cm inside the margin): straight on keeps it there, so it does not block...
        let pillar = [0.19, -0.29];
        assert_eq!(first_blocking_point(&[pillar], true, 0.0, c), None);
        // ...nor does an arc away from it; an arc towards it (nearer by over 1 cm) does.
        assert_eq!(first_blocking_point(&[pillar], true, 0.5, c), None);
        assert!(first_blocking_point(&[pillar], true, -0.5, c).is_some());
        // In the inner half of the margin (2.5 cm) it always blocks, and ahead of the body the
        // margin counts in full, as before.
        assert!(first_blocking_point(&[[0.19, -0.27]], true, 0.0, c).is_some());
        assert!(first_blocking_point(&[[0.19, -0.24]], true, 0.0, c).is_some());
        assert!(first_blocking_point(&[[0.45, -0.29]], true, 0.0, c).is_some());
        // Without `beside_m` the point beside blocks too (the old rule).
        let old = Corridor { beside_m: 0.0, ..c };
        assert!(first_blocking_point(&[pillar], true, 0.0, old).is_some());
    }

    #[test]
    fn stopping_distance_grows_with_speed() {
        let cfg = ControllerConfig::default();
        let slow = Corridor::for_speed(&cfg, 0.0);
        let fast = Corridor::for_speed(&cfg, 0.5);
        // chair_front 0.35 + margin 0.20.
        assert!((slow.reach_m - 0.55).abs() < 1e-12);
        // 0.5^2 / (2 * 0.5) = 0.25 m more.
        assert!((fast.reach_m - slow.reach_m - 0.25).abs() < 1e-12);
    }
}
