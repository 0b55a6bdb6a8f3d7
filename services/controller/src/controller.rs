//! The controller as one pure struct: feed it messages and a clock, ask it for a wheel command.
//!
//! [`Controller`] owns the pose estimate ([`DeadReckoning`]), the reference on the current
//! path ([`Reference`]), the newest scan's points and the rider's stop request. Each call of
//! [`Controller::tick`] first decides whether the chair may move at all (the safety stops of
//! DESIGN.md, in the order of [`StopReason`]); if it may, it advances the reference, evaluates
//! the linearizing law (eq. 7.27), integrates u into the body-speed set-point, limits it, and
//! checks the swept corridor against the scan. Any stop zeroes the set-point and freezes the
//! reference; on resume the reference restarts from rest at the chair's projection on the path.

use crate::config::ControllerConfig;
use crate::curve::Curve;
use crate::dead_reckoning::{DeadReckoning, Pose2};
use crate::linearization::Linearization;
use crate::obstacle::{
    detour_kappa, swept_blocking_point, Corridor, ScanPoints, CRAWL_M_S, TIGHT_KAPPA,
};
use crate::reference::Reference;
use shared_types::msg::{
    Header, LaserScan, Odometry, Path, PathStatus, PoseEstimate, PoseStatus, StopRequest,
    HEALTH_FLAG_GOAL_REACHED,
};
use wheelchair_model::kinematics::wheel_speeds;
use wheelchair_model::ChairParams;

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
    moving: bool,
    obstacle_latched: bool,
    /// Turning on the spot because the way ahead is blocked (see [`pivot_rate`]).
    pivoting: bool,
    /// Blocked ahead and taking a clear arc round (see [`detour_kappa`]).
    detouring: bool,
    /// Consecutive ticks stopped for an obstacle with no turn and no arc allowed.
    blocked_ticks: u64,
    /// Turning on the spot to face the path before moving off.
    aligning: bool,
    last_reason: Option<StopReason>,
    counters: [u64; 8],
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

impl Controller {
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
            moving: false,
            obstacle_latched: false,
            pivoting: false,
            detouring: false,
            blocked_ticks: 0,
            aligning: false,
            last_reason: None,
            counters: [0; 8],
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
                self.moving && self.current_output().is_some(),
            ),
        };
        let s0 = anchor.map_or(0.0, |q| curve.project(q, 0.0, 2.0));
        let reference = Reference::new(curve, &self.cfg, s0, if self.moving { v0 } else { 0.0 });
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

        let mut reason = self.precondition(now_ns);
        let mut tracking_error = 0.0;
        let mut wheels = [0.0; 2];
        if reason.is_none() {
            match self.motion(dt) {
                Ok((w, err)) => {
                    wheels = w;
                    tracking_error = err;
                }
                Err(r) => reason = Some(r),
            }
        }

        let out = match reason {
            Some(r) => {
                if self.moving && r.is_safety_stop() {
                    self.counters[counter::SAFETY_STOPS] += 1;
                }
                if self.last_reason != Some(r) {
                    tracing::info!("stop: {}", r.name());
                }
                self.eta = [0.0; 2];
                self.moving = false;
                WheelCommandOut {
                    omega: [0.0; 2],
                    stop: true,
                    reason: Some(r),
                    origin,
                    eta: [0.0; 2],
                    tracking_error_m: 0.0,
                }
            }
            None => {
                self.moving = true;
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
        self.counters[counter::STOP_REASON] = reason.map_or(0, StopReason::code);
        self.last_reason = reason;
        out
    }

    /// The moving branch of [`Controller::tick`]: reference, law, limits, goal and obstacle
    /// checks. Returns the wheel set-points and the tracking error, or why it must stop.
    fn motion(&mut self, dt: f64) -> Result<([f64; 2], f64), StopReason> {
        let (_, pose) = self.dr.current().ok_or(StopReason::NoPose)?;
        let y = self.lin.output(pose.x, pose.y, pose.theta);
        let was_moving = self.moving;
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
        // face it on the spot first rather than reverse or sweep a wide arc past the walls.
        if !was_moving {
            self.aligning = heading_error(&pose, ahead).abs() > self.cfg.align_first_rad;
        }
        let align = if self.aligning {
            self.scan
                .as_ref()
                .and_then(|scan| pivot_rate(&self.cfg, &pose, ahead, &scan.points))
        } else {
            None
        };
        if self.aligning && align.is_none() {
            // Facing the path now: move off from rest at the chair's projection on it.
            let s = active.reference.s();
            let s_here = active.reference.curve().project(y, s - 0.5, s + 2.0);
            active.reference.restart_at(s_here);
            self.eta = [0.0; 2];
        }
        self.aligning = align.is_some();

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
            return Ok((self.turn_on_the_spot(omega), err));
        }

        // Goal: the reference has come to rest at the end of the path and P_l is close to
        // the goal.
        let to_goal = (active.goal[0] - y[0]).hypot(active.goal[1] - y[1]);
        if to_goal <= self.cfg.goal_tolerance_m && active.reference.finished() {
            self.goal_reached_id = Some(active.goal_id);
            tracing::info!("goal {} reached ({:.3} m)", active.goal_id, to_goal);
            return Err(StopReason::GoalReached);
        }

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
            let speed = if self.obstacle_latched {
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
                if !self.obstacle_latched {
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
                self.obstacle_latched = true;
                // Blocked ahead: turn on the spot towards the path if the chair faces away
                // from it and nothing is inside its turning circle; else stop.
                let Some(omega) = pivot_rate(&self.cfg, &pose, ahead, &scan.points) else {
                    self.pivoting = false;
                    // Else a way round: the forward arc that leads straight to the path
                    // ahead, at a crawl, if it is clear; else stop.
                    let rel = pose.between(Pose2 {
                        x: ahead[0],
                        y: ahead[1],
                        theta: pose.theta,
                    });
                    let target = [rel.x, rel.y];
                    // Checked at the full-speed corridor, as after any obstacle stop.
                    let full = Corridor::for_speed(&self.cfg, self.cfg.max_speed_m_s);
                    let Some(k) = detour_kappa(&scan.points, target, full) else {
                        self.detouring = false;
                        self.blocked_ticks += 1;
                        if self.blocked_ticks.is_multiple_of(BLOCKED_LOG_TICKS) {
                            log_still_blocked(
                                &self.cfg,
                                self.blocked_ticks,
                                point,
                                target,
                                heading_error(&pose, ahead),
                                &scan.points,
                            );
                        }
                        return Err(StopReason::Obstacle);
                    };
                    if !self.detouring {
                        tracing::info!(
                            "blocked ahead: taking the clear arc of curvature {k:.2} /m towards \
                             the path"
                        );
                    }
                    return Ok((self.crawl(k, dt), err));
                };
                self.detouring = false;
                if !self.pivoting {
                    tracing::info!("blocked ahead: turning on the spot towards the path");
                }
                return Ok((self.turn_on_the_spot(omega), err));
            }
        }
        self.obstacle_latched = false;
        self.pivoting = false;
        self.detouring = false;
        self.blocked_ticks = 0;
        Ok((wheels, err))
    }

    /// The set-point and wheel speeds of a turn on the spot at yaw rate `omega` (v = 0).
    fn turn_on_the_spot(&mut self, omega: f64) -> [f64; 2] {
        self.pivoting = true;
        self.eta = [0.0, omega];
        self.wheels(self.eta)
    }

    /// The set-point and wheel speeds of a crawl along the arc of curvature `kappa` (see
    /// [`detour_kappa`]): accelerating at most `max_accel_m_s2` up to [`CRAWL_M_S`].
    fn crawl(&mut self, kappa: f64, dt: f64) -> [f64; 2] {
        self.detouring = true;
        let v = (self.eta[0].max(0.0) + self.cfg.max_accel_m_s2 * dt)
            .min(CRAWL_M_S.min(self.cfg.max_speed_m_s));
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

    /// Limits a body-speed set-point: no faster backwards than `max_reverse_speed_m_s`, and
    /// both wheels scaled together below `max_wheel_speed_rad_s` (the arc ω / v is kept).
    fn limit(&self, eta: [f64; 2], saturated: &mut bool) -> [f64; 2] {
        let mut eta = [eta[0].max(-self.cfg.max_reverse_speed_m_s), eta[1]];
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
        match self.last_reason {
            None if self.pivoting => format!("turning on the spot, ω={:.2} rad/s", self.eta[1]),
            None if self.detouring => format!(
                "blocked: round on a clear arc, v={:.2} m/s κ={:.2} /m",
                self.eta[0],
                self.eta[1] / self.eta[0].max(1e-9)
            ),
            None if self.moving => format!(
                "tracking v={:.2} m/s err={} mm",
                self.eta[0],
                self.counters[counter::TRACKING_ERROR_MM]
            ),
            None => "starting".to_string(),
            Some(StopReason::NoPath(s)) => format!("stopped: no valid path ({})", s.name()),
            Some(r) => format!("stopped: {}", r.name()),
        }
    }

    /// True while a fault stop holds (the service reports `Degraded`).
    pub fn degraded(&self) -> bool {
        self.last_reason.is_some_and(StopReason::is_safety_stop)
    }

    /// The reference's current point and speed, if a path is active (for logs and tests).
    pub fn reference_point(&self) -> Option<([f64; 2], f64)> {
        match &self.path {
            PathState::Active(a) => Some((a.reference.sample().y, a.reference.speed())),
            _ => None,
        }
    }
}

/// A chair that stands blocked logs why every this many ticks (5 s at the default 50 Hz).
const BLOCKED_LOG_TICKS: u64 = 250;

/// Why a chair stands blocked (for the rider's helper and the post-mortem): the `obstacle` on
/// the law's arc and the path `ahead` (both base frame), its `heading_error` against the
/// turn's threshold, and the nearest of `points` against the turning circle.
fn log_still_blocked(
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

/// How far along the path, from the reference, a turn on the spot aims, m.
const PIVOT_LOOK_AHEAD_M: f64 = 0.5;
/// Yaw rate per radian of heading error of a turn on the spot, 1/s.
const PIVOT_GAIN: f64 = 1.5;

/// Signed angle from the heading of `pose` to the direction of `target`, rad.
fn heading_error(pose: &Pose2, target: [f64; 2]) -> f64 {
    let (dx, dy) = (target[0] - pose.x, target[1] - pose.y);
    crate::dead_reckoning::wrap_angle(dy.atan2(dx) - pose.theta)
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

#[cfg(test)]
mod tests;
