//! The recovery moves: what the chair does instead of following the law when the law's way is
//! blocked or leads off backwards, and the obstacle latch they share.
//!
//! * Moving off with the path more than `align_first_rad` off the heading
//!   ([`needs_aligning`]): turn on the spot to face it first ([`pivot_rate`]).
//! * Blocked ahead ([`way_round`]): turn on the spot towards the path if the chair faces away
//!   from it and its turning circle is clear ([`WayRound::Turn`]); else crawl along the clear
//!   arc that leads straight to the path ahead ([`WayRound::Arc`], [`crawl_speed`]); else stop
//!   ([`WayRound::Stop`]).
//! * [`Blockage`]: the obstacle latch, from the first blocked tick to the first that finds the
//!   corridor clear. While it holds, the corridor is checked at full speed (no stop-and-go
//!   creep); it counts the ticks stopped and says why every [`BLOCKED_LOG_TICKS`].

use crate::config::ControllerConfig;
use crate::dead_reckoning::Pose2;
use crate::obstacle::{detour_kappa, Corridor, CRAWL_M_S, TIGHT_KAPPA};

/// How far along the path, from the reference, a turn on the spot aims, m.
pub const PIVOT_LOOK_AHEAD_M: f64 = 0.5;
/// Yaw rate per radian of heading error of a turn on the spot, 1/s.
const PIVOT_GAIN: f64 = 1.5;
/// A chair that stands blocked logs why every this many ticks (5 s at the default 50 Hz).
pub const BLOCKED_LOG_TICKS: u64 = 250;

/// Signed angle from the heading of `pose` to the direction of `target`, rad.
pub fn heading_error(pose: &Pose2, target: [f64; 2]) -> f64 {
    let (dx, dy) = (target[0] - pose.x, target[1] - pose.y);
    crate::dead_reckoning::wrap_angle(dy.atan2(dx) - pose.theta)
}

/// True when a chair moving off from rest at `pose` should first face the path point `ahead`:
/// it lies more than `align_first_rad` off the heading (a new leg that turns back), and
/// reversing or sweeping a wide arc past the walls is worse than a turn on the spot.
pub fn needs_aligning(cfg: &ControllerConfig, pose: &Pose2, ahead: [f64; 2]) -> bool {
    heading_error(pose, ahead).abs() > cfg.align_first_rad
}

/// The yaw rate of a turn on the spot when the swept corridor ahead is blocked, or `None`
/// (stop).
///
/// A chair stopped facing a pillar or a wall beside a bend cannot move along any arc, yet the
/// path leaves the other way; without this it waits there for ever. Turning on the spot has no
/// direction of travel: the body only sweeps its own turning circle (radius `chair_front_m`,
/// the farthest point of the body from the axle, plus `side_margin_m`). So the turn is allowed
/// only while the newest scan has no point inside that circle, and only when the path ahead
/// (`ahead`, `PIVOT_LOOK_AHEAD_M` = 0.5 m along it) lies more than `pivot_heading_error_rad` off the
/// heading: facing the path and still blocked means the obstacle is in the way, and the chair
/// stops. The part of the circle behind the chair is outside the laser's 240 degrees; it is
/// where the chair has just been. The rate is `PIVOT_GAIN` (1.5 /s) times the heading error, at most
/// `pivot_rate_rad_s` (0 disables turning on the spot).
pub fn pivot_rate(
    cfg: &ControllerConfig,
    pose: &Pose2,
    ahead: [f64; 2],
    points: &[[f64; 2]],
) -> Option<f64> {
    if cfg.pivot_rate_rad_s <= 0.0 {
        return None;
    }
    if (ahead[0] - pose.x).hypot(ahead[1] - pose.y) < 1e-6 {
        return None;
    }
    let error = heading_error(pose, ahead);
    if error.abs() < cfg.pivot_heading_error_rad {
        return None;
    }
    let radius = cfg.chair_front_m + cfg.side_margin_m;
    if points.iter().any(|p| p[0].hypot(p[1]) <= radius) {
        return None;
    }
    Some((PIVOT_GAIN * error).clamp(-cfg.pivot_rate_rad_s, cfg.pivot_rate_rad_s))
}

/// The map point `ahead` in the base frame of `pose` (x forward, y left), m.
pub fn in_base_frame(pose: &Pose2, ahead: [f64; 2]) -> [f64; 2] {
    let rel = pose.between(Pose2 {
        x: ahead[0],
        y: ahead[1],
        theta: pose.theta,
    });
    [rel.x, rel.y]
}

/// What a chair blocked ahead does instead of the law's arc.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WayRound {
    /// Turn on the spot at `omega` rad/s towards the path ([`pivot_rate`]).
    Turn {
        /// Yaw rate, rad/s.
        omega: f64,
    },
    /// Crawl along the clear arc of curvature `kappa` to the path ahead ([`detour_kappa`]).
    Arc {
        /// Curvature, 1/m.
        kappa: f64,
    },
    /// No way round: stop ([`crate::StopReason::Obstacle`]).
    Stop,
}

/// The way round for a chair at `pose` whose swept corridor is blocked, with the path point
/// `ahead` (map frame) and the newest scan's `points` (base frame): a turn on the spot towards
/// the path if the chair faces away from it and nothing is inside its turning circle; else
/// the forward arc that leads straight to the path ahead, at a crawl, if its corridor is clear
/// at full speed (as after any obstacle stop); else stop.
pub fn way_round(
    cfg: &ControllerConfig,
    pose: &Pose2,
    ahead: [f64; 2],
    points: &[[f64; 2]],
) -> WayRound {
    if let Some(omega) = pivot_rate(cfg, pose, ahead, points) {
        return WayRound::Turn { omega };
    }
    let target = in_base_frame(pose, ahead);
    let full = Corridor::for_speed(cfg, cfg.max_speed_m_s);
    match detour_kappa(points, target, full) {
        Some(kappa) => WayRound::Arc { kappa },
        None => WayRound::Stop,
    }
}

/// The forward speed of a crawl on the next tick, from the set-point speed `v` and the tick's
/// `dt`: accelerating at most `max_accel_m_s2`, up to [`CRAWL_M_S`] (and `max_speed_m_s`).
pub fn crawl_speed(cfg: &ControllerConfig, v: f64, dt: f64) -> f64 {
    (v.max(0.0) + cfg.max_accel_m_s2 * dt).min(CRAWL_M_S.min(cfg.max_speed_m_s))
}

/// The obstacle latch (see the module doc).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Blockage {
    /// Ticks stopped with no way round since the latch was set.
    pub stopped_ticks: u64,
    /// The way round of the newest blocked tick.
    pub way: WayRound,
}

impl Blockage {
    /// The latch after a blocked tick that takes `way`, from the latch `previous` (`None`: the
    /// corridor was clear, this is the first blocked tick).
    pub fn after(previous: Option<Blockage>, way: WayRound) -> Blockage {
        let ticks = previous.map_or(0, |b| b.stopped_ticks);
        Blockage {
            stopped_ticks: ticks + u64::from(way == WayRound::Stop),
            way,
        }
    }

    /// True when the newest blocked tick took the arc round.
    pub fn is_detouring(&self) -> bool {
        matches!(self.way, WayRound::Arc { .. })
    }

    /// True on the blocked ticks that log why the chair still stands.
    pub fn log_due(&self) -> bool {
        self.way == WayRound::Stop && self.stopped_ticks.is_multiple_of(BLOCKED_LOG_TICKS)
    }
}

/// Why a chair stands blocked (for the rider's helper and the post-mortem): the `obstacle` on
/// the law's arc and the path `ahead` (both base frame), its `heading_error` against the
/// turn's threshold, and the nearest of `points` against the turning circle.
pub fn log_still_blocked(
    cfg: &ControllerConfig,
    ticks: u64,
    obstacle: [f64; 2],
    ahead: [f64; 2],
    heading_error: f64,
    points: &[[f64; 2]],
) {
    let near = points
        .iter()
        .map(|p| p[0].hypot(p[1]))
        .fold(f64::INFINITY, f64::min);
    tracing::info!(
        "still blocked after {ticks} ticks: obstacle at ({:.2}, {:.2}) m on the law's arc; path \
         ahead at ({:.2}, {:.2}) m in the base frame, {heading_error:.2} rad off the heading (a \
         turn needs {:.2}); nearest scan point {near:.2} m (the turning circle is {:.2} m); the \
         arc to the path is blocked or tighter than {TIGHT_KAPPA} /m",
        obstacle[0],
        obstacle[1],
        ahead[0],
        ahead[1],
        cfg.pivot_heading_error_rad,
        cfg.chair_front_m + cfg.side_margin_m,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at_origin(theta: f64) -> Pose2 {
        Pose2 {
            x: 0.0,
            y: 0.0,
            theta,
        }
    }

    #[test]
    fn aligning_first_only_with_the_path_far_off_the_heading() {
        let cfg = ControllerConfig::default();
        // align_first_rad defaults to 0.785 (45 degrees).
        assert!(needs_aligning(&cfg, &at_origin(0.0), [-1.0, 0.0]));
        assert!(needs_aligning(&cfg, &at_origin(0.0), [0.0, 1.0]));
        assert!(!needs_aligning(&cfg, &at_origin(0.0), [1.0, 0.5]));
        assert!(!needs_aligning(&cfg, &at_origin(0.0), [1.0, 0.0]));
    }

    #[test]
    fn the_path_ahead_in_the_base_frame() {
        let p = Pose2 {
            x: 1.0,
            y: 1.0,
            theta: std::f64::consts::FRAC_PI_2,
        };
        let b = in_base_frame(&p, [1.0, 3.0]);
        assert!((b[0] - 2.0).abs() < 1e-12 && b[1].abs() < 1e-12, "{b:?}");
        let b = in_base_frame(&p, [0.0, 1.0]);
        assert!(b[0].abs() < 1e-12 && (b[1] - 1.0).abs() < 1e-12, "{b:?}");
    }

    #[test]
    fn blocked_facing_away_turns_facing_the_path_takes_a_clear_arc_else_stops() {
        let cfg = ControllerConfig::default();
        // The path 90 degrees to the left, nothing inside the turning circle: turn left.
        let way = way_round(&cfg, &at_origin(0.0), [0.0, 0.5], &[[0.5, 0.0]]);
        assert_eq!(way, WayRound::Turn { omega: 0.4 });
        // The path straight ahead, nothing in the scan: the straight arc.
        let way = way_round(&cfg, &at_origin(0.0), [0.5, 0.0], &[]);
        assert!(
            matches!(way, WayRound::Arc { kappa } if kappa.abs() < 1e-9),
            "{way:?}"
        );
        // The path straight ahead through a wall across it: stop.
        let wall: Vec<[f64; 2]> = (-20..=20).map(|i| [0.45, i as f64 * 0.02]).collect();
        assert_eq!(
            way_round(&cfg, &at_origin(0.0), [0.5, 0.0], &wall),
            WayRound::Stop
        );
        // Facing away, but something inside the turning circle: no turn; the arc to a point
        // behind is no forward arc either.
        let way = way_round(&cfg, &at_origin(0.0), [-0.5, 0.0], &[[0.3, 0.0]]);
        assert_eq!(way, WayRound::Stop);
    }

    #[test]
    fn a_crawl_accelerates_up_to_the_crawl_speed() {
        let cfg = ControllerConfig::default();
        let dt = 0.02;
        let v = crawl_speed(&cfg, 0.0, dt);
        assert!((v - cfg.max_accel_m_s2 * dt).abs() < 1e-12, "{v}");
        // A set-point going backwards crawls from rest.
        assert_eq!(crawl_speed(&cfg, -0.2, dt), v);
        assert_eq!(crawl_speed(&cfg, 0.5, dt), CRAWL_M_S);
        let slow = ControllerConfig {
            max_speed_m_s: 0.05,
            ..cfg.clone()
        };
        assert_eq!(crawl_speed(&slow, 0.5, dt), 0.05);
    }

    #[test]
    fn the_latch_counts_the_ticks_stopped_until_the_corridor_clears() {
        let turn = WayRound::Turn { omega: 0.4 };
        let arc = WayRound::Arc { kappa: 0.5 };
        let first = Blockage::after(None, WayRound::Stop);
        assert_eq!(first.stopped_ticks, 1);
        assert!(!first.is_detouring() && !first.log_due());
        // A turn or an arc in between keeps the count; each stop adds one.
        let b = Blockage::after(Some(first), turn);
        assert_eq!(b.stopped_ticks, 1);
        let b = Blockage::after(Some(b), arc);
        assert!(b.is_detouring());
        assert_eq!(b.stopped_ticks, 1);
        let mut b = Blockage::after(Some(b), WayRound::Stop);
        assert_eq!(b.stopped_ticks, 2);
        assert!(!b.is_detouring());
        while b.stopped_ticks < BLOCKED_LOG_TICKS {
            assert!(!b.log_due());
            b = Blockage::after(Some(b), WayRound::Stop);
        }
        assert!(b.log_due());
        // A turn on a multiple of the log period is no stop to explain.
        assert!(!Blockage::after(Some(b), turn).log_due());
        // A first blocked tick that turns: nothing stopped yet.
        assert_eq!(Blockage::after(None, turn).stopped_ticks, 0);
    }
}
