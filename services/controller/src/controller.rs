//! The controller as one pure struct: feed it messages and a clock, ask it for a wheel command.
//!
//! [`Controller`] owns the pose estimate ([`DeadReckoning`]), the reference on the current
//! path ([`Reference`]), the newest scan's points and the rider's stop request. Each call of
//! [`Controller::tick`] first decides whether the chair may move at all (the safety stops of
//! DESIGN.md, in the order of [`StopReason`]); if it may, it advances the reference, evaluates
//! the linearizing law (eq. 7.27), integrates u into the body-speed set-point, limits it, and
//! checks the swept corridor against the scan. Any stop zeroes the set-point and freezes the
//! reference; on resume the reference restarts from rest at the chair's projection on the path.
//! What the newest command did is one [`Mode`]; the moves that replace the law's arc when it is
//! blocked or leads off backwards are in [`crate::recovery`].

use crate::config::ControllerConfig;
use crate::curve::Curve;
use crate::dead_reckoning::{DeadReckoning, Pose2};
use crate::linearization::Linearization;
use crate::mode::{Mode, Move};
use crate::obstacle::{swept_blocking_point, Corridor, ScanPoints};
use crate::recovery::{
    crawl_speed, heading_error, in_base_frame, log_still_blocked, needs_aligning, way_round,
    Blockage, WayRound, PIVOT_LOOK_AHEAD_M,
};
use crate::reference::Reference;
use shared_types::masks::SpeedMask;
use shared_types::msg::{
    Header, LaserScan, Odometry, Path, PathStatus, PoseEstimate, PoseStatus, StopRequest,
    HEALTH_FLAG_GOAL_REACHED,
};
use wheelchair_model::kinematics::wheel_speeds;
use wheelchair_model::ChairParams;

pub use crate::recovery::pivot_rate;
pub use crate::stop::StopReason;

/// What one tick asks of the wheels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct WheelCommandOut {
    /// Left, right wheel-speed set-points, rad/s (zero when stopped).
    pub omega: [f64; 2],
    /// True asks the actuator for a ramped stop (`WheelCommand::stop = 1`).
    pub stop: bool,
    /// Why, when stopped.
    pub reason: Option<StopReason>,
    /// Header of the pose this command was computed from: publish with it as the parent so
    /// the command's origin stamps trace back to the scan that produced the pose.
    pub origin: Option<Header>,
    /// Body-speed set-point (v m/s, ω rad/s) behind `omega`.
    pub eta: [f64; 2],
    /// |y_ref - y| when moving, m.
    pub tracking_error_m: f64,
}

impl WheelCommandOut {
    /// An explicit stop with no origin: what the service leaves the wheels with when it ends.
    pub fn shutdown_stop() -> Self {
        Self {
            omega: [0.0; 2],
            stop: true,
            reason: None,
            origin: None,
            eta: [0.0; 2],
            tracking_error_m: 0.0,
        }
    }
}

/// Health counter indices (`Health::counters[i]`), documented in the crate docs.
pub mod counter {
    /// Ticks (wheel commands computed).
    pub const TICKS: usize = 0;
    /// Stop reason code of the newest command (0 = moving; see `StopReason::code`).
    pub const STOP_REASON: usize = 1;
    /// Tracking error of P_l at the newest moving tick, mm.
    pub const TRACKING_ERROR_MM: usize = 2;
    /// Localizer poses received.
    pub const POSES: usize = 3;
    /// Odometry messages received.
    pub const ODOMETRY: usize = 4;
    /// Paths received (any status).
    pub const PATHS: usize = 5;
    /// Safety stops begun (transitions from moving into a fault stop).
    pub const SAFETY_STOPS: usize = 6;
    /// Ticks whose wheel set-point was limited by `max_wheel_speed_rad_s`.
    pub const SATURATED: usize = 7;
}

/// The path being followed.
#[derive(Clone, Debug)]
struct ActivePath {
    goal_id: u64,
    goal: [f64; 2],
    reference: Reference,
    /// The reference has been anchored to the chair at least once.
    anchored: bool,
}

#[derive(Clone, Debug)]
enum PathState {
    None,
    Invalid(PathStatus),
    Active(Box<ActivePath>),
}

/// The path-tracking controller (see the module doc).
#[derive(Clone, Debug)]
pub struct Controller {
    cfg: ControllerConfig,
    chair: ChairParams,
    lin: Linearization,
    dr: DeadReckoning,
    pose_header: Option<Header>,
    pose_status: PoseStatus,
    path: PathState,
    scan: Option<ScanPoints>,
    /// The wheel odometry's forward speed, |m/s| (0 until the first reading): the obstacle
    /// corridor is sized for the larger of it and the commanded speed, so a chair that runs
    /// faster than asked (a board driving on its own) looks far enough ahead.
    measured_speed: f64,
    /// Consecutive blind scans (see [`StopReason::LaserBlind`]).
    blind_scans: u32,
    /// Messages refused as input (a non-finite pose, a path no map can hold): Health errors.
    refused: u64,
    stop_requested: bool,
    goal_reached_id: Option<u64>,
    /// Body-speed set-point η = (v, ω), the integral of u.
    eta: [f64; 2],
    last_tick_ns: Option<u64>,
    /// What the newest command does.
    mode: Mode,
    /// The obstacle latch, while the swept corridor stays blocked.
    blockage: Option<Blockage>,
    counters: [u64; 8],
    /// Speed zones the reference keeps to ([`Controller::with_speed_zones`]).
    speed_zones: Option<SpeedMask>,
    /// The zones' limit where the chair is now (axle and P_l), m/s: a cap on the set-point, so
    /// the tracking law's catching up never breaks it (infinite outside every zone).
    zone_cap: f64,
}

/// Why a controller cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum ControllerError {
    /// The controller's own configuration.
    #[error(transparent)]
    Config(#[from] crate::config::ConfigError),
    /// The chair parameters.
    #[error("chair parameters: {0}")]
    Chair(#[from] wheelchair_model::ModelError),
    /// P_l on the axle: Φ is singular (eq. 7.24).
    #[error("controller.lookahead_l_m: d + L = {0} m puts P_l on the axle, Φ is singular")]
    Singular(f64),
}

/// How far behind the axle a speed zone still holds, m: the axle's own position is what the
/// zone's limit is judged by, plus a margin for the pose estimate's error.
pub const ZONE_REACH_MARGIN_M: f64 = 0.1;

impl Controller {
    /// This controller keeping to the speed zones of `mask` (read as the config says: see
    /// [`ControllerConfig::load_speed_mask`]) on every path it follows.
    pub fn with_speed_zones(mut self, mask: SpeedMask) -> Self {
        self.speed_zones = Some(mask);
        self
    }

    /// A controller for `chair` with `cfg`.
    pub fn new(cfg: ControllerConfig, chair: ChairParams) -> Result<Self, ControllerError> {
        cfg.validate()?;
        chair.validate()?;
        let offset = chair.com_offset_m + cfg.lookahead_l_m;
        if offset.abs() < 1e-3 {
            return Err(ControllerError::Singular(offset));
        }
        let lin = Linearization {
            offset_m: offset,
            kp: cfg.kp(),
            kd: cfg.kd(),
        };
        Ok(Self {
            dr: DeadReckoning::new(cfg.odometry_buffer_s),
            cfg,
            chair,
            lin,
            pose_header: None,
            pose_status: PoseStatus::Initializing,
            path: PathState::None,
            scan: None,
            measured_speed: 0.0,
            blind_scans: 0,
            refused: 0,
            stop_requested: false,
            goal_reached_id: None,
            eta: [0.0; 2],
            last_tick_ns: None,
            mode: Mode::Starting,
            blockage: None,
            counters: [0; 8],
            speed_zones: None,
            zone_cap: f64::INFINITY,
        })
    }

    /// The configuration in use.
    pub fn config(&self) -> &ControllerConfig {
        &self.cfg
    }

    /// The linearization (P_l offset and gains) in use.
    pub fn linearization(&self) -> &Linearization {
        &self.lin
    }

    /// A localizer pose (map frame). Call [`Controller::tick`] right after it for the
    /// immediate recomputation.
    pub fn on_pose(&mut self, pose: &PoseEstimate) {
        self.counters[counter::POSES] += 1;
        if !(pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite()) {
            // Never used: the previous pose ages out and the chair stops on it.
            tracing::warn!("pose with a non-finite coordinate refused");
            self.refused += 1;
            return;
        }
        self.pose_status = pose.status();
        self.pose_header = Some(pose.header);
        self.dr.on_pose(
            pose.header.stamp_ns,
            Pose2 {
                x: pose.x,
                y: pose.y,
                theta: pose.theta,
            },
        );
    }

    /// Wheel odometry (odom frame), used to carry the pose forward.
    pub fn on_odometry(&mut self, odom: &Odometry) {
        self.counters[counter::ODOMETRY] += 1;
        // A non-finite speed is no measurement: the commanded speed alone sizes the corridor.
        self.measured_speed = if odom.v.is_finite() {
            odom.v.abs()
        } else {
            0.0
        };
        let resets = self.dr.odometry_resets;
        self.dr.on_odometry(
            odom.header.stamp_ns,
            Pose2 {
                x: odom.x,
                y: odom.y,
                theta: odom.theta,
            },
        );
        if self.dr.odometry_resets != resets {
            tracing::warn!("odometry jumped (new odom frame?): dead reckoning restarted");
        }
    }

    /// The newest scan (replaces the previous one for the obstacle check).
    pub fn on_scan(&mut self, scan: &LaserScan) {
        let points = ScanPoints::from_scan(scan, &self.cfg);
        self.blind_scans = if points.seeing_fraction < self.cfg.blind_min_fraction {
            self.blind_scans.saturating_add(1)
        } else {
            0
        };
        self.scan = Some(points);
    }

    /// The rider's stop (1) or resume (0) request.
    pub fn on_stop(&mut self, req: &StopRequest) {
        self.stop_requested = req.stop != 0;
    }

    /// A new or replanned path. A path for the same goal id replaces the curve and keeps the
    /// reference's speed; a new goal id clears "goal reached".
    pub fn on_path(&mut self, path: &Path) {
        self.counters[counter::PATHS] += 1;
        if self.goal_reached_id.is_some_and(|id| id != path.goal_id) {
            self.goal_reached_id = None;
        }
        let status = path.status();
        if status != PathStatus::Ok || path.points().is_empty() {
            let status = if status == PathStatus::Ok {
                PathStatus::Unreachable
            } else {
                status
            };
            self.path = PathState::Invalid(status);
            return;
        }
        let offset = if self.cfg.axle_on_path {
            self.lin.offset_m
        } else {
            0.0
        };
        let curve = match Curve::from_points(
            path.points(),
            self.cfg.path_resample_m,
            self.cfg.path_smoothing_passes,
        )
        .map(|c| c.shifted_forward(offset))
        {
            Ok(c) => c,
            Err(e) => {
                tracing::warn!("path for goal {} refused: {e}", path.goal_id);
                self.refused += 1;
                self.path = PathState::Invalid(PathStatus::Unreachable);
                return;
            }
        };
        let previous = match &self.path {
            PathState::Active(a) if a.goal_id == path.goal_id && a.anchored => {
                Some((a.reference.sample().y, a.reference.speed()))
            }
            _ => None,
        };
        // Replanned: continue from where the reference was, at its speed. New goal: from the
        // chair's P_l, at the chair's current forward speed (so a goal change while driving
        // does not brake hard).
        let (anchor, v0, anchored) = match previous {
            Some((y, v)) => (Some(y), v, true),
            None => (
                self.current_output(),
                self.eta[0].max(0.0),
                self.mode.is_moving() && self.current_output().is_some(),
            ),
        };
        let s0 = anchor.map_or(0.0, |q| curve.project(q, 0.0, 2.0));
        let v0 = if self.mode.is_moving() { v0 } else { 0.0 };
        // The body trails P_l by d + L (and the rear of the footprint a little more).
        let reach = self.lin.offset_m.abs() + ZONE_REACH_MARGIN_M;
        let zones = self.speed_zones.as_ref().map(|m| (m, reach));
        let reference = Reference::with_zones(curve, &self.cfg, s0, v0, zones);
        self.path = PathState::Active(Box::new(ActivePath {
            goal_id: path.goal_id,
            goal: [path.goal_x, path.goal_y],
            reference,
            anchored,
        }));
    }

    /// y = P_l of the current pose estimate.
    fn current_output(&self) -> Option<[f64; 2]> {
        self.dr
            .current()
            .map(|(_, p)| self.lin.output(p.x, p.y, p.theta))
    }

    /// The current pose estimate (map frame) and the time it is valid at.
    pub fn pose(&self) -> Option<(u64, Pose2)> {
        self.dr.current()
    }

    /// The first stop condition that holds before any motion is computed.
    fn precondition(&self, now_ns: u64) -> Option<StopReason> {
        if self.stop_requested {
            return Some(StopReason::StopRequested);
        }
        let Some(stamp) = self.dr.pose_stamp_ns() else {
            return Some(StopReason::NoPose);
        };
        // A pose stamped in the future (a clock gone wrong, a malformed message) would never
        // age: it counts as stale. 50 ms of slack for the stamps' own jitter.
        let timeout_ns = self.cfg.pose_timeout_ms * 1_000_000;
        if now_ns.saturating_sub(stamp) > timeout_ns || stamp > now_ns + 50_000_000 {
            return Some(StopReason::PoseStale);
        }
        match self.pose_status {
            PoseStatus::Tracking => {}
            PoseStatus::Lost => return Some(StopReason::Lost),
            PoseStatus::Initializing | PoseStatus::Global => return Some(StopReason::NotLocalized),
        }
        match &self.path {
            PathState::None => return Some(StopReason::NoPath(PathStatus::NoGoal)),
            PathState::Invalid(s) => return Some(StopReason::NoPath(*s)),
            PathState::Active(a) => {
                if self.goal_reached_id == Some(a.goal_id) {
                    return Some(StopReason::GoalReached);
                }
            }
        }
        if self.cfg.scan_timeout_ms > 0 {
            let fresh = self.scan.as_ref().is_some_and(|s| {
                now_ns.saturating_sub(s.stamp_ns) <= self.cfg.scan_timeout_ms * 1_000_000
            });
            if !fresh {
                return Some(StopReason::ScanStale);
            }
        }
        if self.blind_scans >= self.cfg.blind_scans {
            return Some(StopReason::LaserBlind);
        }
        None
    }

    /// One control step at time `now_ns` (the 50 Hz loop, and right after each new pose).
    pub fn tick(&mut self, now_ns: u64) -> WheelCommandOut {
        self.counters[counter::TICKS] += 1;
        let dt = self
            .last_tick_ns
            .map_or(0.0, |t| now_ns.saturating_sub(t) as f64 * 1e-9)
            .min(0.1);
        self.last_tick_ns = Some(now_ns);
        let origin = self.pose_header;

        let outcome = match self.precondition(now_ns) {
            Some(r) => Err(r),
            None => self.motion(dt),
        };

        let out = match outcome {
            Err(r) => {
                if self.mode.is_moving() && r.is_safety_stop() {
                    self.counters[counter::SAFETY_STOPS] += 1;
                }
                if self.mode.reason() != Some(r) {
                    tracing::info!("stop: {}", r.name());
                }
                self.eta = [0.0; 2];
                self.mode = self.mode.stopped(r);
                WheelCommandOut {
                    omega: [0.0; 2],
                    stop: true,
                    reason: Some(r),
                    origin,
                    eta: [0.0; 2],
                    tracking_error_m: 0.0,
                }
            }
            Ok((wheels, tracking_error, how)) => {
                self.mode = Mode::moving(how);
                self.counters[counter::TRACKING_ERROR_MM] = (tracking_error * 1e3).round() as u64;
                WheelCommandOut {
                    omega: wheels,
                    stop: false,
                    reason: None,
                    origin,
                    eta: self.eta,
                    tracking_error_m: tracking_error,
                }
            }
        };
        self.counters[counter::STOP_REASON] = self.mode.reason().map_or(0, StopReason::code);
        out
    }

    /// The moving branch of [`Controller::tick`]: reference, law, limits, goal and obstacle
    /// checks. Returns the wheel set-points, the tracking error and the move, or why it must
    /// stop.
    fn motion(&mut self, dt: f64) -> Result<([f64; 2], f64, Move), StopReason> {
        let (_, pose) = self.dr.current().ok_or(StopReason::NoPose)?;
        let y = self.lin.output(pose.x, pose.y, pose.theta);
        let was_moving = self.mode.is_moving();
        let PathState::Active(active) = &mut self.path else {
            return Err(StopReason::NoPath(PathStatus::NoGoal));
        };
        if !was_moving || !active.anchored {
            // Resume after a stop (or first motion on this path): from rest, at the chair.
            let s = active.reference.s();
            let (lo, hi) = if active.anchored {
                (s - 0.5, s + 2.0)
            } else {
                (0.0, 2.0)
            };
            let s_here = active.reference.curve().project(y, lo, hi);
            active.reference.restart_at(s_here);
            active.anchored = true;
            self.eta = [0.0; 2];
        }

        // Where the path goes next: the heading a turn on the spot would face.
        let ahead = active
            .reference
            .curve()
            .at(active.reference.s() + PIVOT_LOOK_AHEAD_M)
            .p;
        // Moving off with the path far to the side or behind (a new leg that turns back):
        // face it on the spot first rather than reverse or sweep a wide arc past the walls,
        // and go on turning until it faces the path.
        let aligning = if was_moving {
            self.mode.is_aligning()
        } else {
            needs_aligning(&self.cfg, &pose, ahead)
        };
        let align = if aligning {
            self.scan
                .as_ref()
                .and_then(|scan| pivot_rate(&self.cfg, &pose, ahead, &scan.points))
        } else {
            None
        };
        if aligning && align.is_none() {
            // Facing the path now: move off from rest at the chair's projection on it.
            let s = active.reference.s();
            let s_here = active.reference.curve().project(y, s - 0.5, s + 2.0);
            active.reference.restart_at(s_here);
            self.eta = [0.0; 2];
        }

        // Tracking error before advancing: the reference waits while the chair lags (and
        // while it turns to face the path).
        let before = active.reference.sample();
        let lag = (before.y[0] - y[0]).hypot(before.y[1] - y[1]);
        active
            .reference
            .advance(dt, align.is_some() || lag > self.cfg.max_tracking_error_m);
        let r = active.reference.sample();
        let err = (r.y[0] - y[0]).hypot(r.y[1] - y[1]);
        if let Some(omega) = align {
            return Ok((self.turn_on_the_spot(omega), err, Move::Aligning { omega }));
        }

        // Goal: the reference has come to rest at the end of the path and P_l is close to
        // the goal.
        let to_goal = (active.goal[0] - y[0]).hypot(active.goal[1] - y[1]);
        if to_goal <= self.cfg.goal_tolerance_m && active.reference.finished() {
            self.goal_reached_id = Some(active.goal_id);
            tracing::info!("goal {} reached ({:.3} m)", active.goal_id, to_goal);
            return Err(StopReason::GoalReached);
        }

        self.zone_cap = self.zone_limit([pose.x, pose.y], y);
        // eq. 7.27, integrated: η(k+1) = η(k) + u dt feeds the wheel-speed loops.
        let law = self
            .lin
            .law([pose.x, pose.y, pose.theta], self.eta, r.y, r.dy, r.ddy);
        let eta = [self.eta[0] + law.u[0] * dt, self.eta[1] + law.u[1] * dt];
        let mut saturated = false;
        let eta = self.limit(eta, &mut saturated);
        self.eta = eta;
        // The wheel-speed loops lag their set-point by about `actuator_lag_s`; leading the
        // set-point by lag * η̇ makes the measured η follow the integrated η (first-order
        // inverse of the inner loop, see the crate doc on eq. 7.29-7.31).
        let lag = self.cfg.actuator_lag_s;
        let lead = self.limit(
            [eta[0] + lag * law.u[0], eta[1] + lag * law.u[1]],
            &mut saturated,
        );
        let wheels = self.wheels(lead);
        if saturated {
            self.counters[counter::SATURATED] += 1;
        }

        if let Some(scan) = &self.scan {
            let speed = if self.blockage.is_some() {
                self.cfg.max_speed_m_s
            } else {
                eta[0].abs().max(self.measured_speed)
            };
            let forward = eta[0] >= 0.0;
            let kappa = if eta[0].abs() > 0.05 {
                eta[1] / eta[0]
            } else {
                0.0
            };
            let corridor = Corridor::for_speed(&self.cfg, speed);
            let turn_radius = self.cfg.chair_front_m + self.cfg.side_margin_m;
            if let Some((along, point)) =
                swept_blocking_point(&scan.points, forward, kappa, eta[0], corridor, turn_radius)
            {
                if self.blockage.is_none() {
                    tracing::info!(
                        "obstacle at ({:.2}, {:.2}) m in the base frame, {along:.2} m along the \
                         {} arc (curvature {kappa:.2} /m, corridor {:.2} m long, {:.2} m half width)",
                        point[0],
                        point[1],
                        if forward { "forward" } else { "backward" },
                        corridor.reach_m,
                        corridor.half_width_m
                    );
                }
                // Blocked ahead: a recovery move if there is one (see `way_round`), else stop.
                let way = way_round(&self.cfg, &pose, ahead, &scan.points);
                let previous = self.blockage;
                let blockage = Blockage::after(previous, way);
                self.blockage = Some(blockage);
                match way {
                    WayRound::Stop => {
                        if blockage.log_due() {
                            log_still_blocked(
                                &self.cfg,
                                blockage.stopped_ticks,
                                point,
                                in_base_frame(&pose, ahead),
                                heading_error(&pose, ahead),
                                &scan.points,
                            );
                        }
                        return Err(StopReason::Obstacle);
                    }
                    WayRound::Arc { kappa } => {
                        if !previous.is_some_and(|b| b.is_detouring()) {
                            tracing::info!(
                                "blocked ahead: taking the clear arc of curvature {kappa:.2} /m \
                                 towards the path"
                            );
                        }
                        return Ok((self.crawl(kappa, dt), err, Move::Detouring { kappa }));
                    }
                    WayRound::Turn { omega } => {
                        if !self.mode.is_turning() {
                            tracing::info!("blocked ahead: turning on the spot towards the path");
                        }
                        return Ok((self.turn_on_the_spot(omega), err, Move::Pivoting { omega }));
                    }
                }
            }
        }
        self.blockage = None;
        Ok((wheels, err, Move::Tracking))
    }

    /// The set-point and wheel speeds of a turn on the spot at yaw rate `omega` (v = 0).
    fn turn_on_the_spot(&mut self, omega: f64) -> [f64; 2] {
        self.eta = [0.0, omega];
        self.wheels(self.eta)
    }

    /// The set-point and wheel speeds of a crawl along the arc of curvature `kappa` (see
    /// [`crate::obstacle::detour_kappa`]) at the speed of [`crawl_speed`].
    fn crawl(&mut self, kappa: f64, dt: f64) -> [f64; 2] {
        let v = crawl_speed(&self.cfg, self.eta[0], dt);
        self.eta = [v, v * kappa];
        self.wheels(self.eta)
    }

    /// Wheel speeds for the body-speed set-point `eta` = (v, ω) of this chair.
    fn wheels(&self, eta: [f64; 2]) -> [f64; 2] {
        wheel_speeds(
            eta[0],
            eta[1],
            self.chair.wheel_radius_m,
            self.chair.half_axle_width_m,
        )
    }

    /// The lowest speed-zone limit at the axle `axle` and at P_l `p_l` (map frame), m/s;
    /// infinite with no zones or outside them. Never below the creep speed: a zone drawn at 0 %
    /// is crept through (and out of), not a place the chair stands in for ever.
    fn zone_limit(&self, axle: [f64; 2], p_l: [f64; 2]) -> f64 {
        let Some(mask) = &self.speed_zones else {
            return f64::INFINITY;
        };
        let top = self.cfg.max_speed_m_s;
        [axle, p_l]
            .iter()
            .filter_map(|q| mask.limit_at(q[0], q[1], top))
            .fold(f64::INFINITY, f64::min)
            .max(self.cfg.creep_speed_m_s)
    }

    /// Limits a body-speed set-point: no faster backwards than `max_reverse_speed_m_s`, and
    /// both wheels scaled together below `max_wheel_speed_rad_s` (the arc ω / v is kept).
    fn limit(&self, eta: [f64; 2], saturated: &mut bool) -> [f64; 2] {
        let mut eta = [eta[0].max(-self.cfg.max_reverse_speed_m_s), eta[1]];
        // A speed zone: v and ω scaled together (the arc is kept).
        if eta[0].abs() > self.zone_cap {
            let k = self.zone_cap / eta[0].abs();
            eta = [eta[0] * k, eta[1] * k];
        }
        let w = self.wheels(eta);
        let peak = w[0].abs().max(w[1].abs());
        if peak > self.cfg.max_wheel_speed_rad_s {
            let k = self.cfg.max_wheel_speed_rad_s / peak;
            eta = [eta[0] * k, eta[1] * k];
            *saturated = true;
        }
        eta
    }

    /// Health counters (see [`counter`] and the crate docs).
    pub fn counters(&self) -> [u64; 8] {
        self.counters
    }

    /// Input messages refused so far (non-finite poses, paths no map can hold).
    pub fn refused_inputs(&self) -> u64 {
        self.refused
    }

    /// Health flags: [`HEALTH_FLAG_GOAL_REACHED`] while the current goal is reached.
    pub fn flags(&self) -> u8 {
        if self.goal_reached_id.is_some() {
            HEALTH_FLAG_GOAL_REACHED
        } else {
            0
        }
    }

    /// One line for the Health text: moving with speed and error, or the stop reason.
    pub fn status_text(&self) -> String {
        match self.mode {
            Mode::Moving(Move::Aligning { .. } | Move::Pivoting { .. }) => {
                format!("turning on the spot, ω={:.2} rad/s", self.eta[1])
            }
            Mode::Moving(Move::Detouring { .. }) => format!(
                "blocked: round on a clear arc, v={:.2} m/s κ={:.2} /m",
                self.eta[0],
                self.eta[1] / self.eta[0].max(1e-9)
            ),
            Mode::Moving(Move::Tracking) => format!(
                "tracking v={:.2} m/s err={} mm",
                self.eta[0],
                self.counters[counter::TRACKING_ERROR_MM]
            ),
            Mode::Starting => "starting".to_string(),
            Mode::Stopped {
                reason: StopReason::NoPath(s),
                ..
            } => format!("stopped: no valid path ({})", s.name()),
            Mode::Stopped { reason, .. } => format!("stopped: {}", reason.name()),
        }
    }

    /// What the newest command does: moving (tracking or a recovery move) or stopped, and why.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// True while a fault stop holds (the service reports `Degraded`).
    pub fn degraded(&self) -> bool {
        self.mode.reason().is_some_and(StopReason::is_safety_stop)
    }

    /// The reference's current point and speed, if a path is active (for logs and tests).
    pub fn reference_point(&self) -> Option<([f64; 2], f64)> {
        match &self.path {
            PathState::Active(a) => Some((a.reference.sample().y, a.reference.speed())),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests;
