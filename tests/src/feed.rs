//! Messages a test publishes in place of the services upstream of the one under test: tracking
//! poses, and laser scans ray cast on a known map from a given pose.

use shared_types::geometry::raycast;
use shared_types::map::GridMap;
use shared_types::msg::{LaserScan, Odometry, PoseEstimate, PoseStatus};
use shared_types::time::monotonic_ns;
use wheelchair_runtime::Publisher;

/// Longest range of the simulated laser, m (the URG-04LX's 5.6 m).
pub const RANGE_MAX_M: f64 = 5.6;

/// Fills `p` as a tracking estimate at (`x`, `y`, `theta`): zero covariance, no particles.
pub fn tracking_pose(p: &mut PoseEstimate, x: f64, y: f64, theta: f64) {
    p.x = x;
    p.y = y;
    p.theta = theta;
    p.covariance = [0.0; 9];
    p.status = PoseStatus::Tracking as u8;
    p.particles = 0;
}

/// Fills `s` as a full-circle scan of 360 beams from -pi, ray cast on `map` from
/// (`x`, `y`, `theta`), ranges rounded to the millimetre: what the localizer tests feed.
pub fn full_circle_scan(s: &mut LaserScan, map: &GridMap, (x, y, theta): (f64, f64, f64)) {
    let n = 360;
    s.angle_min = -std::f32::consts::PI;
    s.angle_increment = std::f32::consts::TAU / n as f32;
    s.range_min_m = 0.02;
    s.range_max_m = RANGE_MAX_M as f32;
    s.scan_time_s = 0.1;
    s.count = n as u32;
    for i in 0..n {
        let a = theta + s.angle(i) as f64;
        let r = raycast(map, x, y, a, RANGE_MAX_M, GridMap::is_occupied_value);
        s.ranges_mm[i] = (r * 1000.0).round() as u16;
    }
}

/// Fills `s` as a URG-04LX scan (682 beams of 360/1024 degrees, centred ahead), ray cast on
/// `map` from (`x`, `y`, `theta`), ranges rounded up to the millimetre: what the mapper tests
/// feed.
pub fn urg_scan(s: &mut LaserScan, map: &GridMap, (x, y, theta): (f64, f64, f64)) {
    let n = 682;
    s.count = n as u32;
    s.angle_increment = (360.0f32 / 1024.0).to_radians();
    s.angle_min = -(s.angle_increment * 341.0);
    s.range_min_m = 0.02;
    s.range_max_m = RANGE_MAX_M as f32;
    s.scan_time_s = 0.1;
    for i in 0..n {
        let a = theta + s.angle(i) as f64;
        let r = raycast(map, x, y, a, RANGE_MAX_M, GridMap::is_occupied_value);
        s.ranges_mm[i] = (r * 1000.0).ceil() as u16;
    }
}

/// A standing chair seen from `pose` on `map`: odometry at the origin and a
/// [`full_circle_scan`], both stamped now.
pub fn publish_standing(
    odom: &Publisher<Odometry>,
    scan: &Publisher<LaserScan>,
    map: &GridMap,
    pose: (f64, f64, f64),
) {
    let now = monotonic_ns();
    odom.publish(None, now, |o| *o = Default::default())
        .unwrap();
    scan.publish(None, now, |s| full_circle_scan(s, map, pose))
        .unwrap();
}
