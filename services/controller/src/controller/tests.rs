//! Unit tests of the controller: stop rules, tracking, obstacles, recovery moves.

use super::*;
use shared_types::msg::RANGE_INVALID;

const MS: u64 = 1_000_000;

fn controller() -> Controller {
    Controller::new(ControllerConfig::default(), ChairParams::default()).unwrap()
}

fn pose(t: u64, x: f64, y: f64, theta: f64, status: PoseStatus) -> PoseEstimate {
    PoseEstimate {
        header: Header {
            seq: t / MS,
            stamp_ns: t,
            sent_ns: t,
            origin_stamp_ns: t.saturating_sub(30 * MS),
            origin_seq: 7,
        },
        x,
        y,
        theta,
        status: status as u8,
        ..Default::default()
    }
}

fn path(status: PathStatus, goal_id: u64, pts: &[[f64; 2]]) -> Box<Path> {
    let mut p: Box<Path> = bytemuck::zeroed_box();
    p.status = status as u8;
    p.goal_id = goal_id;
    p.count = pts.len() as u32;
    p.points[..pts.len()].copy_from_slice(pts);
    if let Some(g) = pts.last() {
        p.goal_x = g[0];
        p.goal_y = g[1];
    }
    p
}

/// A URG-04LX-like scan (682 beams over 240°) with no returns, except the beams within
/// 3° of `object` = (bearing rad, range m) in the laser frame.
fn scan(t: u64, object: Option<(f64, f64)>) -> LaserScan {
    let mut s: LaserScan = bytemuck::Zeroable::zeroed();
    s.header.stamp_ns = t;
    s.count = 682;
    s.angle_min = -120f32.to_radians();
    s.angle_increment = (240f32 / 681.0).to_radians();
    s.range_min_m = 0.02;
    s.range_max_m = 5.6;
    for i in 0..682 {
        s.ranges_mm[i] = 5600;
        if let Some((bearing, range)) = object {
            if (s.angle(i) as f64 - bearing).abs() < 3f64.to_radians() {
                s.ranges_mm[i] = (range * 1e3) as u16;
            }
        }
    }
    s.ranges_mm[0] = RANGE_INVALID;
    s
}

/// A controller with everything in order at t = 1 s: a 5 m straight path along +x from
/// P_l, a tracking pose, a clear scan.
fn ready() -> (Controller, u64) {
    let mut c = controller();
    let t = 1_000 * MS;
    let off = c.linearization().offset_m;
    c.on_path(&path(PathStatus::Ok, 1, &[[0.0, 0.0], [5.0, 0.0]]));
    c.on_pose(&pose(t, -off, 0.0, 0.0, PoseStatus::Tracking));
    c.on_scan(&scan(t, None));
    (c, t)
}

fn drive(c: &mut Controller, t0: u64, ticks: u64) -> WheelCommandOut {
    let mut out = c.tick(t0);
    for k in 1..=ticks {
        out = c.tick(t0 + k * 20 * MS);
    }
    out
}

#[test]
fn with_everything_in_order_it_drives_forward() {
    let (mut c, t) = ready();
    let out = drive(&mut c, t, 10);
    assert_eq!(out.reason, None);
    assert!(!out.stop);
    assert!(out.omega[0] > 0.0 && out.omega[1] > 0.0, "{:?}", out.omega);
    // Straight path: both wheels alike.
    assert!((out.omega[0] - out.omega[1]).abs() < 1e-9);
    assert_eq!(c.counters()[counter::STOP_REASON], 0);
}

#[test]
fn the_command_carries_the_pose_origin_for_latency_tracing() {
    let (mut c, t) = ready();
    let out = c.tick(t);
    let h = out.origin.expect("origin header");
    assert_eq!(h.stamp_ns, t);
    assert_eq!(h.origin_stamp_ns, t - 30 * MS);
    assert_eq!(h.origin_seq, 7);
}

#[test]
fn stops_when_the_pose_is_older_than_300_ms() {
    let (mut c, t) = ready();
    // Keep the scan fresh; only the pose ages.
    c.on_scan(&scan(t + 290 * MS, None));
    assert_eq!(c.tick(t + 300 * MS).reason, None);
    c.on_scan(&scan(t + 301 * MS, None));
    let out = c.tick(t + 301 * MS);
    assert_eq!(out.reason, Some(StopReason::PoseStale));
    assert!(out.stop && out.omega == [0.0, 0.0]);
    assert_eq!(c.counters()[counter::SAFETY_STOPS], 1);
    assert!(c.degraded());
    // A fresh pose lifts it.
    c.on_pose(&pose(t + 320 * MS, -0.27, 0.0, 0.0, PoseStatus::Tracking));
    assert_eq!(c.tick(t + 330 * MS).reason, None);
}

#[test]
fn stops_without_any_pose() {
    let mut c = controller();
    c.on_path(&path(PathStatus::Ok, 1, &[[0.0, 0.0], [5.0, 0.0]]));
    c.on_scan(&scan(0, None));
    assert_eq!(c.tick(0).reason, Some(StopReason::NoPose));
}

#[test]
fn stops_when_the_localizer_is_lost_or_not_yet_localized() {
    let (mut c, t) = ready();
    c.on_pose(&pose(t, -0.27, 0.0, 0.0, PoseStatus::Lost));
    let out = c.tick(t);
    assert_eq!(out.reason, Some(StopReason::Lost));
    assert!(out.stop);
    for s in [PoseStatus::Initializing, PoseStatus::Global] {
        c.on_pose(&pose(t, -0.27, 0.0, 0.0, s));
        assert_eq!(c.tick(t).reason, Some(StopReason::NotLocalized));
    }
    c.on_pose(&pose(t, -0.27, 0.0, 0.0, PoseStatus::Tracking));
    assert_eq!(c.tick(t).reason, None);
}

#[test]
fn stops_without_a_valid_path() {
    let mut c = controller();
    let t = 1_000 * MS;
    c.on_pose(&pose(t, -0.27, 0.0, 0.0, PoseStatus::Tracking));
    c.on_scan(&scan(t, None));
    assert_eq!(
        c.tick(t).reason,
        Some(StopReason::NoPath(PathStatus::NoGoal))
    );
    c.on_path(&path(PathStatus::Ok, 1, &[[0.0, 0.0], [5.0, 0.0]]));
    assert_eq!(drive(&mut c, t, 5).reason, None);
    // Replanning fails: stop at once, counted as a safety stop.
    c.on_path(&path(PathStatus::Unreachable, 1, &[]));
    let out = c.tick(t + 120 * MS);
    assert_eq!(
        out.reason,
        Some(StopReason::NoPath(PathStatus::Unreachable))
    );
    assert!(out.stop);
    assert_eq!(c.counters()[counter::SAFETY_STOPS], 1);
    // An Ok status with no waypoints is not a path either.
    c.on_path(&path(PathStatus::Ok, 1, &[]));
    assert!(matches!(
        c.tick(t + 140 * MS).reason,
        Some(StopReason::NoPath(_))
    ));
    // The goal was cancelled.
    c.on_path(&path(PathStatus::NoGoal, 1, &[]));
    assert_eq!(
        c.tick(t + 160 * MS).reason,
        Some(StopReason::NoPath(PathStatus::NoGoal))
    );
}

#[test]
fn a_blind_laser_stops_the_chair_after_blind_scans_in_a_row() {
    let (mut c, t) = ready();
    assert_eq!(drive(&mut c, t, 2).reason, None);
    // Every beam an error code (a covered window): blind, but only after blind_scans in a row.
    let mut blind = scan(t, None);
    let n = blind.count as usize;
    blind.ranges_mm[..n].fill(RANGE_INVALID);
    let k = c.config().blind_scans as u64;
    for i in 1..k {
        c.on_scan(&LaserScan {
            header: Header {
                stamp_ns: t + i * 100 * MS,
                ..blind.header
            },
            ..blind
        });
        assert_eq!(c.tick(t + i * 100 * MS).reason, None, "scan {i} of {k}");
        c.on_pose(&pose(
            t + i * 100 * MS,
            -0.27,
            0.0,
            0.0,
            PoseStatus::Tracking,
        ));
    }
    let tk = t + k * 100 * MS;
    c.on_pose(&pose(tk, -0.27, 0.0, 0.0, PoseStatus::Tracking));
    c.on_scan(&LaserScan {
        header: Header {
            stamp_ns: tk,
            ..blind.header
        },
        ..blind
    });
    let out = c.tick(tk);
    assert_eq!(out.reason, Some(StopReason::LaserBlind));
    assert!(out.stop && out.omega == [0.0; 2]);
    // Non-finite angles are blind too.
    let mut nan = scan(tk, None);
    nan.angle_min = f32::NAN;
    c.on_scan(&nan);
    assert_eq!(c.tick(tk + 10 * MS).reason, Some(StopReason::LaserBlind));
    // A scan that sees again lifts it at once.
    c.on_scan(&scan(tk + 20 * MS, None));
    assert_eq!(c.tick(tk + 20 * MS).reason, None);
}

#[test]
fn the_real_urg_drive_never_reads_as_blind() {
    // exp1.dat: a real URG-04LX in a lab room, 756 scans; "no echo" is an error code there,
    // so the share of beams ahead that return is often small, but never below the default
    // blind_min_fraction (0.02; the drive's smallest is 0.029).
    let cfg = ControllerConfig::default();
    let path = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../tests/data/exp1.dat");
    let text = std::fs::read_to_string(path).unwrap();
    let (mut n, mut smallest) = (0, f64::INFINITY);
    for line in text.lines() {
        let f: Vec<&str> = line.split_whitespace().collect();
        let mut s: LaserScan = bytemuck::Zeroable::zeroed();
        s.count = 682;
        s.angle_increment = (240.0f32 / 682.0).to_radians();
        s.angle_min = -(120.0f32).to_radians() + 0.5 * s.angle_increment;
        s.range_min_m = 0.02;
        s.range_max_m = 5.6;
        for i in 0..682 {
            let mm: u16 = f[24 + i].parse().unwrap();
            s.ranges_mm[i] = if mm < 20 { RANGE_INVALID } else { mm };
        }
        let p = ScanPoints::from_scan(&s, &cfg);
        smallest = smallest.min(p.seeing_fraction);
        n += 1;
    }
    assert_eq!(n, 756);
    assert!(
        smallest >= cfg.blind_min_fraction,
        "a real scan read as blind: {smallest:.3}"
    );
    eprintln!("exp1.dat: smallest share of beams ahead returning {smallest:.3}");
}

#[test]
fn stops_for_an_obstacle_inside_the_stopping_distance_ahead() {
    let (mut c, t) = ready();
    let laser_x = c.config().laser_x_m;
    // At rest the corridor reaches chair_front + margin = 0.55 m from the axle.
    // Object straight ahead at 0.50 m from the axle: stop.
    c.on_scan(&scan(t, Some((0.0, 0.50 - laser_x))));
    let out = c.tick(t);
    assert_eq!(out.reason, Some(StopReason::Obstacle));
    assert!(out.stop);
    // An object 1 m to the left is not in the direction of travel.
    c.on_scan(&scan(t, Some((std::f64::consts::FRAC_PI_2, 1.0))));
    assert_eq!(c.tick(t + 20 * MS).reason, None);
    // An object at 0.70 m from the axle is outside the at-rest corridor (0.55 m) but inside
    // the corridor at full speed (0.55 + 0.5^2 / (2 * 0.5) = 0.80 m): a chair that stopped
    // for an obstacle waits until the full-speed corridor is clear (no stop-and-go).
    c.on_scan(&scan(t, Some((0.0, 0.50 - laser_x))));
    assert_eq!(c.tick(t + 40 * MS).reason, Some(StopReason::Obstacle));
    c.on_scan(&scan(t + 60 * MS, Some((0.0, 0.70 - laser_x))));
    assert_eq!(c.tick(t + 60 * MS).reason, Some(StopReason::Obstacle));
    c.on_scan(&scan(t + 80 * MS, Some((0.0, 0.90 - laser_x))));
    assert_eq!(c.tick(t + 80 * MS).reason, None);
}

#[test]
fn the_corridor_is_sized_for_the_measured_speed_when_the_chair_runs_faster_than_asked() {
    let (mut c, t) = ready();
    let laser_x = c.config().laser_x_m;
    // Starting from rest the commanded speed is small: an object 0.70 m from the axle is
    // outside the corridor (0.55 m at rest).
    c.on_scan(&scan(t, Some((0.0, 0.70 - laser_x))));
    assert_eq!(c.tick(t).reason, None);
    // The odometry says the chair rolls at 0.5 m/s (a board driving on its own): the
    // corridor is 0.55 + 0.5^2 / (2 * 0.5) = 0.80 m long, and the object is in it.
    let rolling = Odometry {
        header: Header {
            stamp_ns: t + 10 * MS,
            ..Default::default()
        },
        v: 0.5,
        ..Default::default()
    };
    c.on_odometry(&rolling);
    assert_eq!(c.tick(t + 20 * MS).reason, Some(StopReason::Obstacle));
}

#[test]
fn blocked_facing_away_from_the_path_turns_on_the_spot_if_the_turning_circle_is_clear() {
    // The chair at the origin, heading `theta`; the path leaves along +y; one object
    // straight ahead of the axle at `ahead_m`.
    let start = |theta: f64, ahead_m: f64| {
        let mut c = controller();
        let t = 1_000 * MS;
        let laser_x = c.config().laser_x_m;
        c.on_path(&path(PathStatus::Ok, 1, &[[0.0, 0.0], [0.0, 5.0]]));
        c.on_pose(&pose(t, 0.0, 0.0, theta, PoseStatus::Tracking));
        c.on_scan(&scan(t, Some((0.0, ahead_m - laser_x))));
        let out = c.tick(t);
        (c, out)
    };
    // Facing +x, 90 degrees off the path, a wall 0.50 m ahead: inside the corridor
    // (0.55 m at rest), outside the turning circle (chair_front 0.35 + side margin 0.05).
    let (c, out) = start(0.0, 0.50);
    assert_eq!(out.reason, None, "{}", c.status_text());
    // Pure rotation to the left at the configured limit: v = 0, ω = +0.4 rad/s, so the
    // wheels turn at ∓ ω b / r.
    let b = c.chair.half_axle_width_m;
    let r = c.chair.wheel_radius_m;
    assert!(
        out.eta[0].abs() < 1e-12 && (out.eta[1] - 0.4).abs() < 1e-12,
        "{:?}",
        out.eta
    );
    assert!((out.omega[0] + 0.4 * b / r).abs() < 1e-9, "{:?}", out.omega);
    assert!((out.omega[1] - 0.4 * b / r).abs() < 1e-9, "{:?}", out.omega);
    assert!(c.status_text().starts_with("turning on the spot"));
    // Something inside the turning circle (0.35 m from the axle): stop.
    let (_, out) = start(0.0, 0.35);
    assert_eq!(out.reason, Some(StopReason::Obstacle));
    assert_eq!(out.omega, [0.0; 2]);
    // Facing the path with the wall in the way: stop, never turn.
    let (_, out) = start(std::f64::consts::FRAC_PI_2, 0.50);
    assert_eq!(out.reason, Some(StopReason::Obstacle));
    assert_eq!(out.omega, [0.0; 2]);
}

#[test]
fn moving_off_with_the_path_behind_turns_to_face_it_first() {
    let mut c = controller();
    let t = 1_000 * MS;
    // Facing +x at the start of a path that leads back along -x, nothing in the way.
    c.on_path(&path(PathStatus::Ok, 1, &[[0.0, 0.0], [-5.0, 0.0]]));
    c.on_pose(&pose(t, 0.0, 0.0, 0.0, PoseStatus::Tracking));
    c.on_scan(&scan(t, None));
    let out = c.tick(t);
    assert_eq!(out.reason, None);
    // On the spot (no reversing, no wide arc), at the rate limit.
    assert!(
        out.eta[0].abs() < 1e-12 && (out.eta[1].abs() - 0.4).abs() < 1e-12,
        "{:?}",
        out.eta
    );
    // Still well off the path's direction (1 rad): keeps turning.
    c.on_pose(&pose(
        t + 20 * MS,
        0.0,
        0.0,
        std::f64::consts::PI - 1.0,
        PoseStatus::Tracking,
    ));
    let out = c.tick(t + 20 * MS);
    assert!(
        out.eta[0].abs() < 1e-12 && out.eta[1] > 0.0,
        "{:?}",
        out.eta
    );
    // Facing the path: drives off forwards.
    c.on_pose(&pose(
        t + 40 * MS,
        0.0,
        0.0,
        std::f64::consts::PI,
        PoseStatus::Tracking,
    ));
    let out = drive(&mut c, t + 40 * MS, 10);
    assert_eq!(out.reason, None);
    assert!(out.eta[0] > 0.0, "{:?}", out.eta);
}

#[test]
fn a_turn_on_the_spot_needs_a_clear_circle_a_heading_error_and_a_nonzero_rate() {
    let cfg = ControllerConfig::default();
    let at = Pose2 {
        x: 1.0,
        y: 2.0,
        theta: 0.0,
    };
    // Path ahead 45 degrees to the right: turn right at 1.5 x 0.785 = 1.18, capped at 0.4.
    assert_eq!(pivot_rate(&cfg, &at, [1.5, 1.5], &[[0.6, 0.0]]), Some(-0.4));
    // Small error: 0.15 rad x 1.5 = 0.225 rad/s (below the cap) when above the threshold.
    let wide = ControllerConfig {
        pivot_heading_error_rad: 0.1,
        ..cfg.clone()
    };
    let w = pivot_rate(&wide, &at, [1.0 + 0.15f64.cos(), 2.0 + 0.15f64.sin()], &[]).unwrap();
    assert!((w - 0.225).abs() < 1e-9, "{w}");
    // Below the threshold (0.2 rad): stop.
    assert_eq!(pivot_rate(&cfg, &at, [2.0, 2.1], &[]), None);
    // A point 0.39 m from the axle, behind the front: inside the 0.40 m circle.
    assert_eq!(pivot_rate(&cfg, &at, [1.0, 3.0], &[[0.0, -0.39]]), None);
    // Disabled.
    let off = ControllerConfig {
        pivot_rate_rad_s: 0.0,
        ..cfg
    };
    assert_eq!(pivot_rate(&off, &at, [1.0, 3.0], &[]), None);
}

#[test]
fn a_pose_from_the_future_counts_as_stale_and_a_nan_pose_is_never_used() {
    let (mut c, t) = ready();
    assert_eq!(drive(&mut c, t, 5).reason, None);
    // Stamped 10 s ahead: it would never age under a plain `now - stamp`.
    c.on_pose(&pose(
        t + 10_000 * MS,
        -0.27,
        0.0,
        0.0,
        PoseStatus::Tracking,
    ));
    assert_eq!(c.tick(t + 120 * MS).reason, Some(StopReason::PoseStale));
    let (mut c, t) = ready();
    assert_eq!(drive(&mut c, t, 5).reason, None);
    c.on_pose(&pose(
        t + 110 * MS,
        f64::NAN,
        0.0,
        0.0,
        PoseStatus::Tracking,
    ));
    assert!(
        c.pose().is_some_and(|(_, p)| p.x.is_finite()),
        "the NaN pose was used"
    );
    assert_eq!(
        c.refused_inputs(),
        1,
        "the refusal is counted (Health errors)"
    );
    // The last good pose ages out: the chair stops on it.
    assert_eq!(c.tick(t + 600 * MS).reason, Some(StopReason::PoseStale));
}

#[test]
fn stops_when_the_scan_is_stale() {
    let (mut c, t) = ready();
    c.on_pose(&pose(t + 600 * MS, -0.27, 0.0, 0.0, PoseStatus::Tracking));
    assert_eq!(c.tick(t + 600 * MS).reason, Some(StopReason::ScanStale));
}

#[test]
fn the_riders_stop_button_is_honoured_at_once_and_released_by_resume() {
    let (mut c, t) = ready();
    assert_eq!(drive(&mut c, t, 5).reason, None);
    c.on_stop(&StopRequest {
        stop: 1,
        ..Default::default()
    });
    let out = c.tick(t + 101 * MS);
    assert_eq!(out.reason, Some(StopReason::StopRequested));
    assert!(out.stop && out.omega == [0.0, 0.0]);
    // Not a fault: not counted as a safety stop, not degraded.
    assert_eq!(c.counters()[counter::SAFETY_STOPS], 0);
    assert!(!c.degraded());
    c.on_stop(&StopRequest::default());
    assert_eq!(c.tick(t + 120 * MS).reason, None);
}

#[test]
fn goal_reached_stops_and_is_reported_until_a_new_goal() {
    // A kinematic chair that does exactly what it is told.
    let mut c = controller();
    let off = c.linearization().offset_m;
    c.on_path(&path(PathStatus::Ok, 5, &[[0.0, 0.0], [1.0, 0.5]]));
    let (mut x, mut y, mut th) = (-off, 0.0, 0.0);
    let mut t = 1_000 * MS;
    let mut reached_at = None;
    for k in 0..2000 {
        c.on_pose(&pose(t, x, y, th, PoseStatus::Tracking));
        c.on_scan(&scan(t, None));
        let out = c.tick(t);
        if out.reason == Some(StopReason::GoalReached) {
            reached_at = Some(k);
            break;
        }
        assert_eq!(out.reason, None, "tick {k}");
        let [v, w] = out.eta;
        x += v * th.cos() * 0.02;
        y += v * th.sin() * 0.02;
        th += w * 0.02;
        t += 20 * MS;
    }
    assert!(reached_at.is_some(), "goal never reached");
    let p_l = [x + off * th.cos(), y + off * th.sin()];
    assert!((p_l[0] - 1.0).hypot(p_l[1] - 0.5) <= 0.10);
    assert_eq!(
        c.flags() & HEALTH_FLAG_GOAL_REACHED,
        HEALTH_FLAG_GOAL_REACHED
    );
    assert_eq!(c.counters()[counter::STOP_REASON], 7);
    // Replanned path for the same goal: still reached, still stopped.
    c.on_path(&path(PathStatus::Ok, 5, &[[x, y], [1.0, 0.5]]));
    assert_eq!(c.tick(t + 20 * MS).reason, Some(StopReason::GoalReached));
    assert_eq!(c.flags(), HEALTH_FLAG_GOAL_REACHED);
    // A new goal clears the flag and the chair moves again.
    c.on_path(&path(PathStatus::Ok, 6, &[[1.0, 0.5], [3.0, 0.5]]));
    assert_eq!(c.flags(), 0);
    assert_eq!(c.tick(t + 40 * MS).reason, None);
}

#[test]
fn odometry_carries_the_pose_between_localizer_updates() {
    let (mut c, t) = ready();
    // Odometry frame rotated by 90° relative to the map; the chair moved 0.1 m forward
    // since the localizer's stamp.
    let odom = |stamp: u64, fwd: f64| Odometry {
        header: Header {
            stamp_ns: stamp,
            ..Default::default()
        },
        x: 2.0,
        y: 3.0 + fwd,
        theta: std::f64::consts::FRAC_PI_2,
        ..Default::default()
    };
    c.on_odometry(&odom(t - 20 * MS, 0.0));
    c.on_odometry(&odom(t, 0.0));
    c.on_odometry(&odom(t + 200 * MS, 0.1));
    let (stamp, p) = c.pose().unwrap();
    assert_eq!(stamp, t + 200 * MS);
    assert!(
        (p.x - (-0.27 + 0.1)).abs() < 1e-9 && p.y.abs() < 1e-9,
        "{p:?}"
    );
    assert_eq!(c.counters()[counter::ODOMETRY], 3);
}

#[test]
fn the_mode_follows_the_moves_align_track_and_stop() {
    let mut c = controller();
    assert_eq!(c.mode(), Mode::Starting);
    assert_eq!(c.status_text(), "starting");
    let t = 1_000 * MS;
    c.on_path(&path(PathStatus::Ok, 1, &[[0.0, 0.0], [-5.0, 0.0]]));
    c.on_pose(&pose(t, 0.0, 0.0, 0.0, PoseStatus::Tracking));
    c.on_scan(&scan(t, None));
    let out = c.tick(t);
    assert!(
        matches!(c.mode(), Mode::Moving(Move::Aligning { omega }) if omega == out.eta[1]),
        "{:?}",
        c.mode()
    );
    // The rider's stop pauses the turn; resuming from rest decides afresh.
    c.on_stop(&StopRequest {
        stop: 1,
        ..Default::default()
    });
    c.tick(t + 20 * MS);
    assert!(matches!(
        c.mode(),
        Mode::Stopped {
            reason: StopReason::StopRequested,
            paused: Some(Move::Aligning { .. })
        }
    ));
    c.on_stop(&StopRequest::default());
    c.on_pose(&pose(
        t + 40 * MS,
        0.0,
        0.0,
        std::f64::consts::PI,
        PoseStatus::Tracking,
    ));
    c.tick(t + 40 * MS);
    assert_eq!(c.mode(), Mode::Moving(Move::Tracking));
    assert!(c.status_text().starts_with("tracking"));
}

#[test]
fn blocked_the_mode_is_a_turn_on_the_spot_or_an_obstacle_stop_that_ends_it() {
    let mut c = controller();
    let t = 1_000 * MS;
    let laser_x = c.config().laser_x_m;
    // The path leaves 0.5 rad to the left: beyond the turn's threshold (0.2 rad), within
    // the angle that moves off straight (0.785 rad).
    let (dx, dy) = (5.0 * 0.5f64.cos(), 5.0 * 0.5f64.sin());
    c.on_path(&path(PathStatus::Ok, 1, &[[0.0, 0.0], [dx, dy]]));
    c.on_pose(&pose(t, 0.0, 0.0, 0.0, PoseStatus::Tracking));
    c.on_scan(&scan(t, Some((0.0, 0.50 - laser_x))));
    c.tick(t);
    assert_eq!(c.mode(), Mode::Moving(Move::Pivoting { omega: 0.4 }));
    assert!(c.status_text().starts_with("turning on the spot"));
    assert!(c.blockage.is_some());
    // Something inside the turning circle: the obstacle stop ends the turn.
    c.on_scan(&scan(t + 20 * MS, Some((0.0, 0.35 - laser_x))));
    c.tick(t + 20 * MS);
    assert_eq!(
        c.mode(),
        Mode::Stopped {
            reason: StopReason::Obstacle,
            paused: None
        }
    );
    assert_eq!(c.blockage.map(|b| b.stopped_ticks), Some(1));
    // The way clear: tracking again, the latch released.
    c.on_pose(&pose(t + 40 * MS, 0.0, 0.0, 0.5, PoseStatus::Tracking));
    c.on_scan(&scan(t + 40 * MS, None));
    c.tick(t + 40 * MS);
    assert_eq!(c.mode(), Mode::Moving(Move::Tracking));
    assert_eq!(c.blockage, None);
}

#[test]
fn the_shutdown_command_is_an_explicit_stop_at_zero() {
    let s = WheelCommandOut::shutdown_stop();
    assert!(s.stop && s.omega == [0.0; 2] && s.eta == [0.0; 2]);
    assert_eq!((s.reason, s.origin), (None, None));
}
