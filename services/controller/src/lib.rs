//! Path tracking for the wheelchair: input-output feedback linearization on the point P_l
//! (seed ch. 7, eq. 7.22-7.27), with the safety stops of DESIGN.md.
//!
//! # What it does
//!
//! Inputs (topics): `path` (the planner's [`Path`](shared_types::msg::Path)), `pose` (the
//! localizer), `odom` (the actuator's odometry), `scan` (the laser) and `stop` (the rider's
//! console). Output: `wheel_command`, wheel-speed set-points `[left, right]` in rad/s for the
//! actuator's PI loops, at 50 Hz and at once after each new pose and each stop request. All of
//! it is the pure struct [`Controller`] (`on_pose`, `on_odometry`, `on_path`, `on_scan`,
//! `on_stop`, `tick(now_ns) -> WheelCommandOut`); `main.rs` only subscribes and publishes.
//!
//! 1. **Reference** ([`curve`], [`reference`]): the path is resampled, smoothed and splined
//!    into a curve with tangent and curvature; a speed limit along it (max speed, slower in
//!    curves by centripetal acceleration and yaw rate, braking to rest at the goal) and an
//!    on-line integration of the progress (s, v) with the acceleration limit give
//!    y_ref, ẏ_ref, ÿ_ref for P_l. Replanned paths for the same goal keep the speed; the
//!    reference waits when the chair lags by more than `max_tracking_error_m`. With
//!    `axle_on_path` (the default) the curve P_l tracks is the path moved d + L ahead along
//!    its tangent, back onto it over the last 0.54 m ([`curve::Curve::shifted_forward`]), so
//!    P_l still stops on the goal and the axle centre runs on the planned
//!    path instead of trailing P_l on the inside of each bend (the seed's y_ref on the path
//!    itself is `axle_on_path = false`): on the seed's cosine path the axle's RMS distance from
//!    the path drops from 2.2 to 0.8 cm, and in the TurtleBot3 arena's 0.75 m gaps the
//!    footprint keeps 1 cm more clearance.
//! 2. **Pose** ([`dead_reckoning`]): the newest localizer pose carried forward with the
//!    odometry received since its time stamp.
//! 3. **Law** ([`linearization`]): y = h(q) (eq. 7.22), Φ = J_h S (eq. 7.23-7.24, S from
//!    `wheelchair_model::kinematics::s_matrix`), ν = ÿ_ref + K_d(ẏ_ref − ẏ) + K_p(y_ref − y) with
//!    K_p, K_d from the two configured poles, u = Φ⁻¹(ν − Φ̇η) (eq. 7.27).
//! 4. **Set-point**: u = η̇ is integrated into the body-speed set-point η = (v, ω), limited
//!    (wheel-speed limit with the arc kept, small reverse speed only), and mapped to wheel
//!    speeds with `wheelchair_model::kinematics::wheel_speeds`.
//! 5. **Safety** ([`controller::StopReason`], in priority order): stop requested by the rider;
//!    no pose; pose older than `pose_timeout_ms` (300); localizer lost (or not yet localized);
//!    no valid path (status ≠ Ok); goal reached (P_l within `goal_tolerance_m` = 0.10 m of the
//!    goal with the reference at rest at the end, held until a path with a new goal id); scan
//!    older than `scan_timeout_ms`; a blind laser (`blind_scans` scans in a row in which fewer
//!    than `blind_min_fraction` of the beams ahead returned anything); an obstacle of the
//!    newest scan inside the corridor the chair sweeps along its current arc before it could
//!    stop, sized for the larger of the commanded and the odometry's speed ([`obstacle`]; a point beside the
//!    body in the outer half of the side margin counts only for an arc that brings the body
//!    nearer to it). Any stop sends
//!    `stop = 1` with zero speeds, zeroes η and freezes the reference; on resume the reference
//!    restarts from rest at the chair's projection on the path. After an obstacle stop the
//!    chair resumes only when the corridor for full speed is clear (no stop-and-go creep).
//!    Blocked ahead with the path leaving to the side, or moving off with the path more than
//!    `align_first_rad` off the heading, it turns on the spot towards the path instead
//!    ([`recovery::pivot_rate`]: only while the turning circle is clear); at a crawl a
//!    tight arc is checked as such a turn ([`obstacle::swept_blocking_point`]). Blocked with
//!    the path ahead within the pivot angle, it crawls (at most 0.1 m/s) along the arc that
//!    leads straight to the path 0.5 m ahead if that arc's corridor is clear
//!    ([`obstacle::detour_kappa`]): the law's own arc, steering back onto the path, may graze
//!    what the path clears; never round an obstacle on the path itself, which still stops it.
//!
//! # The dynamic level (eq. 7.29-7.31) on speed-controlled motors
//!
//! With the dynamics M(q)q̈ + V = B(q)τ − Aᵀλ reduced to η (eq. 6.27-6.29,
//! f1 η̇ + f2 = Sᵀ B τ), the seed's dynamic level picks the torque that realises u:
//! τ = (SᵀB)⁻¹ (f1 u + f2), so that η̇ = u and ÿ = ν exactly (computed torque on top of the
//! kinematic linearization). That needs a torque (current) interface and the masses and
//! inertias of chair and rider. This chair has neither: its motor boards take a voltage, and
//! the actuator closes a PI wheel-speed loop per wheel (ch. 8-9) whose integral action already
//! rejects the load the dynamic level would cancel (mass, inertia, the rider, the slope,
//! friction). So the controller works one level up, where the interface is: it integrates u
//! into the speed set-point η (η_{k+1} = η_k + u·dt) and hands that to the PI loops. The
//! inner loop (the actuator's default: a critically damped pair at 10 rad/s with integral
//! action, ramp-following error ≈ 2 ms) then plays the role of the dynamic level: measured η
//! follows the set-point, so ÿ ≈ ν as long as the outer poles (default −2.5, −3 1/s) stay
//! well below the inner loop's bandwidth and the motors are not at their voltage limit. The
//! ẏ of ν is taken from the set-point (ẏ = Φ η), not from differenced encoder ticks, so the
//! outer loop sees no quantization noise; position feedback from the pose closes the loop.
//! `actuator_lag_s` (default 0) can lead the set-point by lag·u for a slower inner loop
//! without integral action. What remains of the dynamics shows where the voltage limit is
//! reached: accelerating through a tight bend saturates the outer wheel, which is why the
//! reference reduces its tangential acceleration as the centripetal acceleration approaches
//! its limit. The offline runs (`track`) measure the result with the model's full dynamics,
//! DC motors and PI loops in the loop.
//!
//! # Health counters (`Health::counters[i]`, see [`counter`])
//!
//! | i | meaning |
//! |---|---|
//! | 0 | ticks: wheel commands computed |
//! | 1 | stop reason of the newest command: 0 moving, 1 stop requested, 2 no pose, 3 pose stale, 4 localizer lost, 5 not localized, 6 no valid path, 7 goal reached, 8 scan stale, 9 obstacle, 10 laser blind |
//! | 2 | tracking error \|y_ref − y\| of P_l at the newest moving tick, mm |
//! | 3 | localizer poses received |
//! | 4 | odometry messages received |
//! | 5 | paths received (any status) |
//! | 6 | safety stops begun (moving → stale pose, lost, failed path, scan stale, laser blind, obstacle) |
//! | 7 | ticks whose set-point hit `max_wheel_speed_rad_s` |
//!
//! `Health::flags` has [`HEALTH_FLAG_GOAL_REACHED`](shared_types::msg::HEALTH_FLAG_GOAL_REACHED)
//! while the current goal is reached; the state is `Degraded` while a fault stop holds; the
//! text says "tracking v=.. m/s err=.. mm" or "stopped: <reason>".
//!
//! # How to run it
//!
//! ```text
//! wheelchair-controller run [--config FILE]            # the service ([controller] section)
//! wheelchair-controller check-config --config FILE     # exit 0, or 2 naming file and key
//! wheelchair-controller track --reference line|cosine|exponential|FILE [--json] [--axle-on-path]
//!     # offline run against wheelchair-model's Plant with PI loops; prints
//!     # {"mse_cm2", "max_error_m", "max_wheel_speed_rad_s", ...}
//! cargo test -p wheelchair-controller                 # unit tests incl. the seed paths
//! cargo bench -p wheelchair-controller                # cost of one tick and of a new path
//! ```
//!
//! The configuration keys, units and defaults are in [`ControllerConfig`] and in
//! `services/controller/config.toml`.

pub mod config;
pub mod controller;
pub mod curve;
pub mod dead_reckoning;
pub mod linearization;
pub mod mode;
pub mod obstacle;
pub mod recovery;
pub mod reference;
pub mod stop;
pub mod track;

pub use config::ControllerConfig;
pub use controller::{counter, Controller, StopReason, WheelCommandOut};
pub use mode::{Mode, Move};
