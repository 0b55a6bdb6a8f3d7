//! The rider's console: a single web page, served from this binary on localhost, showing the
//! live occupancy grid, the latest scan, the pose with its uncertainty, the planned path, the
//! trajectory so far and the status of every service; a click on a free point sets the goal,
//! a large button stops and resumes the chair.
//!
//! The pure part: parsing and checking what the page sends ([`parse_goal`], [`check_goal`],
//! [`parse_stop`]), building the JSON snapshot pushed to the page ([`ConsoleState`]), and
//! encoding the grid as a PNG ([`grid_png`]). Around it: the `[console]` section and the
//! network token ([`config`]); the state the IPC loop and the HTTP threads share ([`hub`]);
//! the HTTP side ([`http`]); the loop that answers the page's goals and stops and pushes the
//! snapshots ([`service`]); the rider's named places, switch settings and current trip
//! ([`rider`]): the page offers the places as large buttons a rider steps through and selects
//! with one or two switches, and while the chair drives any key or long press is STOP. The page can only write two things: a goal and a stop; [`guard`]
//! decides which requests are answered at all (host, origin, content type, a token for other
//! machines, a cap on connections).
//!
//! Run: `wheelchair-console run [--listen 127.0.0.1:8080]`, then open the address.

pub mod config;
pub mod guard;
pub mod http;
pub mod hub;
pub mod rider;
pub mod service;

use serde::Serialize;
use shared_types::map::GridMap;
use shared_types::msg::{
    read_str, Health, LaserScan, LatencyReport, Path, PoseEstimate, HEALTH_FLAG_GOAL_REACHED,
};
use std::collections::{BTreeMap, VecDeque};

/// Why a goal from the page was refused. The names follow the planner's path statuses where
/// one applies, so the page shows the same reason the planner would give.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum GoalRefusal {
    #[error("malformed goal: {0}")]
    Malformed(String),
    #[error("goal_outside_map: ({0:.2}, {1:.2}) is outside the map")]
    OutsideMap(f64, f64),
    #[error("goal_in_obstacle: ({0:.2}, {1:.2}) is an occupied cell")]
    InObstacle(f64, f64),
    #[error("goal_in_unknown_space: ({0:.2}, {1:.2}) has never been observed")]
    Unknown(f64, f64),
    #[error("no_map: no map has been received yet")]
    NoMap,
}

impl GoalRefusal {
    /// The short status name shown on the page.
    pub fn status(&self) -> &'static str {
        match self {
            Self::Malformed(_) => "malformed",
            Self::OutsideMap(..) => "goal_outside_map",
            Self::InObstacle(..) => "goal_in_obstacle",
            Self::Unknown(..) => "goal_in_unknown_space",
            Self::NoMap => "no_map",
        }
    }
}

/// Parses the page's goal request body `{"x": .., "y": ..}` (metres, map frame). Anything else
/// (missing fields, strings, NaN, infinities, extra fields, a body over 1 KiB) is refused.
pub fn parse_goal(body: &str) -> Result<(f64, f64), GoalRefusal> {
    if body.len() > 1024 {
        return Err(GoalRefusal::Malformed("request body over 1 KiB".into()));
    }
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct G {
        x: f64,
        y: f64,
    }
    if !body.trim_start().starts_with('{') {
        return Err(GoalRefusal::Malformed(
            "expected a JSON object {\"x\": .., \"y\": ..}".into(),
        ));
    }
    let g: G = serde_json::from_str(body).map_err(|e| GoalRefusal::Malformed(e.to_string()))?;
    if !g.x.is_finite() || !g.y.is_finite() {
        return Err(GoalRefusal::Malformed("coordinates must be finite".into()));
    }
    Ok((g.x, g.y))
}

/// Parses the "I am here" body `{"x": .., "y": .., "theta": ..}` (metres, radians, map frame):
/// the pose the carer pressed and dragged on the map.
pub fn parse_pose(body: &str) -> Result<(f64, f64, f64), GoalRefusal> {
    if body.len() > 1024 {
        return Err(GoalRefusal::Malformed("request body over 1 KiB".into()));
    }
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct P {
        x: f64,
        y: f64,
        theta: f64,
    }
    // serde would also take a list [x, y, theta]: only the named form is unambiguous.
    if !body.trim_start().starts_with('{') {
        return Err(GoalRefusal::Malformed(
            "expected a JSON object {\"x\": .., \"y\": .., \"theta\": ..}".into(),
        ));
    }
    let p: P = serde_json::from_str(body).map_err(|e| GoalRefusal::Malformed(e.to_string()))?;
    if !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()) {
        return Err(GoalRefusal::Malformed("the pose must be finite".into()));
    }
    Ok((p.x, p.y, p.theta))
}

/// Parses the stop request body `{"stop": true|false}`.
pub fn parse_stop(body: &str) -> Result<bool, GoalRefusal> {
    #[derive(serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    struct S {
        stop: bool,
    }
    if body.len() > 1024 {
        return Err(GoalRefusal::Malformed("request body over 1 KiB".into()));
    }
    serde_json::from_str::<S>(body)
        .map(|s| s.stop)
        .map_err(|e| GoalRefusal::Malformed(e.to_string()))
}

/// Checks a goal against the latest map: inside it, on a cell observed free. The planner then
/// applies its own, stricter check (clearance of the robot radius) and answers with a status.
pub fn check_goal(map: Option<&GridMap>, x: f64, y: f64) -> Result<(), GoalRefusal> {
    let map = map.ok_or(GoalRefusal::NoMap)?;
    let (i, j) = map.cell_of(x, y).ok_or(GoalRefusal::OutsideMap(x, y))?;
    let v = map.get(i, j);
    if GridMap::is_occupied_value(v) {
        Err(GoalRefusal::InObstacle(x, y))
    } else if GridMap::is_free_value(v) {
        Ok(())
    } else {
        Err(GoalRefusal::Unknown(x, y))
    }
}

/// The grid as a greyscale PNG, image row 0 at the top (largest y): free white, occupied
/// black, unknown mid-grey, and probabilities in between as shades.
pub fn grid_png(map: &GridMap) -> Vec<u8> {
    let mut pixels = Vec::with_capacity(map.cells.len());
    for row in 0..map.height {
        let j = map.height - 1 - row;
        for i in 0..map.width {
            let v = map.get(i, j);
            pixels.push(match shared_types::cell_probability(v) {
                None => 128,
                Some(p) => (255.0 * (1.0 - p)).round() as u8,
            });
        }
    }
    let mut out = Vec::new();
    {
        let mut enc = png::Encoder::new(&mut out, map.width, map.height);
        enc.set_color(png::ColorType::Grayscale);
        enc.set_depth(png::BitDepth::Eight);
        let mut w = enc.write_header().expect("in-memory PNG header");
        w.write_image_data(&pixels).expect("in-memory PNG data");
    }
    out
}

/// One service's row on the page.
#[derive(Serialize, Clone, Debug, PartialEq)]
pub struct ServiceRow {
    pub name: String,
    pub state: String,
    /// Cycles per second over the last health interval.
    pub rate_hz: f64,
    /// 99th percentile of its processing time over the last latency window, µs.
    pub processing_p99_us: f64,
    /// 99th percentile of its outputs' end-to-end age, µs (0 when it has no timed output).
    pub e2e_p99_us: f64,
    /// Milliseconds since its last health message.
    pub silent_ms: f64,
    pub text: String,
}

#[derive(Default)]
struct ServiceTrack {
    last: Option<(u64, u64)>, // (time ns, cycles)
    rate_hz: f64,
    state: String,
    text: String,
    last_seen_ns: u64,
    processing_p99_us: f64,
    e2e_p99_us: f64,
}

/// Map metadata the page needs to place the grid image.
#[derive(Serialize, Clone, Debug, PartialEq, Default)]
pub struct MapMeta {
    pub version: u64,
    pub width: u32,
    pub height: u32,
    pub resolution: f64,
    pub origin_x: f64,
    pub origin_y: f64,
}

/// Everything the page shows, updated from the topics.
#[derive(Default)]
pub struct ConsoleState {
    pub map: Option<GridMap>,
    /// The places the current map rules out, name -> why ([`shared_types::places::Places::check`]).
    pub place_problems: std::collections::BTreeMap<String, String>,
    pub map_meta: MapMeta,
    pose: Option<PoseEstimate>,
    scan_points: Vec<[f32; 2]>,
    path: Vec<[f32; 2]>,
    path_status: String,
    trajectory: VecDeque<[f32; 2]>,
    services: BTreeMap<String, ServiceTrack>,
    /// Whether the rider's stop is active.
    pub stopped: bool,
    /// The last message for the rider (goal accepted or refused, and why).
    pub message: String,
    /// The current goal.
    pub goal: Option<(f64, f64)>,
    /// The trip to the current goal.
    pub trip: rider::Trip,
}

/// Trajectory points kept for the page.
pub const TRAJECTORY_POINTS: usize = 2000;

impl ConsoleState {
    /// A new grid: returns true when the map changed (the page then fetches it again).
    pub fn on_grid(&mut self, map: GridMap, version: u64) -> bool {
        let changed = self.map_meta.version != version
            || self.map.as_ref().map(|m| (m.width, m.height)) != Some((map.width, map.height));
        self.map_meta = MapMeta {
            version,
            width: map.width,
            height: map.height,
            resolution: map.resolution,
            origin_x: map.origin_x,
            origin_y: map.origin_y,
        };
        self.map = Some(map);
        changed
    }

    /// A new pose: kept, and appended to the trajectory when it moved 2 cm or more.
    pub fn on_pose(&mut self, p: &PoseEstimate) {
        let pt = [p.x as f32, p.y as f32];
        let moved = self
            .trajectory
            .back()
            .is_none_or(|b| (b[0] - pt[0]).hypot(b[1] - pt[1]) >= 0.02);
        if moved {
            self.trajectory.push_back(pt);
            if self.trajectory.len() > TRAJECTORY_POINTS {
                self.trajectory.pop_front();
            }
        }
        self.pose = Some(*p);
    }

    /// A new scan: its valid endpoints in the map frame at the latest pose (every 2nd beam).
    pub fn on_scan(&mut self, s: &LaserScan, laser_offset_x: f64) {
        let Some(p) = self.pose else { return };
        let (c, sn) = (p.theta.cos(), p.theta.sin());
        let (lx, ly) = (p.x + laser_offset_x * c, p.y + laser_offset_x * sn);
        self.scan_points = (0..s.ranges().len())
            .step_by(2)
            .filter_map(|i| {
                let r = s.range_m(i)? as f64;
                let a = p.theta + s.angle(i) as f64;
                Some([(lx + r * a.cos()) as f32, (ly + r * a.sin()) as f32])
            })
            .collect();
    }

    /// A new path.
    pub fn on_path(&mut self, p: &Path) {
        self.path_status = p.status().name().to_string();
        self.path = p
            .points()
            .iter()
            .map(|q| [q[0] as f32, q[1] as f32])
            .collect();
    }

    /// A service's health; the controller's also tells whether the goal is reached.
    pub fn on_health(&mut self, h: &Health, now_ns: u64) {
        let name = read_str(&h.service).to_string();
        if name == "controller" {
            self.trip
                .on_goal_reached_flag(h.flags & HEALTH_FLAG_GOAL_REACHED != 0);
        }
        let t = self.services.entry(name).or_default();
        if let Some((t0, c0)) = t.last {
            let dt = (h.header.stamp_ns.saturating_sub(t0)) as f64 * 1e-9;
            if dt > 0.05 {
                t.rate_hz = h.cycles.saturating_sub(c0) as f64 / dt;
                t.last = Some((h.header.stamp_ns, h.cycles));
            }
        } else {
            t.last = Some((h.header.stamp_ns, h.cycles));
        }
        t.state = h.state().name().to_string();
        t.text = read_str(&h.text).to_string();
        t.last_seen_ns = now_ns;
    }

    /// A service's latency report.
    pub fn on_latency(&mut self, r: &LatencyReport) {
        let name = read_str(&r.service).to_string();
        let t = self.services.entry(name).or_default();
        t.processing_p99_us = r.processing.p99_ns as f64 / 1e3;
        t.e2e_p99_us = r.outputs[..(r.n_outputs as usize).min(r.outputs.len())]
            .iter()
            .map(|o| o.stats.p99_ns as f64 / 1e3)
            .fold(0.0, f64::max);
    }

    /// The JSON snapshot pushed to the page.
    pub fn snapshot(&self, now_ns: u64) -> serde_json::Value {
        let pose = self.pose.map(|p| {
            serde_json::json!({"x": p.x, "y": p.y, "theta": p.theta,
                "cov_xx": p.covariance[0], "cov_xy": p.covariance[1], "cov_yy": p.covariance[4],
                "status": p.status().name(), "particles": p.particles})
        });
        let services: Vec<ServiceRow> = self
            .services
            .iter()
            .map(|(name, t)| ServiceRow {
                name: name.clone(),
                state: t.state.clone(),
                rate_hz: (t.rate_hz * 10.0).round() / 10.0,
                processing_p99_us: t.processing_p99_us.round(),
                e2e_p99_us: t.e2e_p99_us.round(),
                silent_ms: (now_ns.saturating_sub(t.last_seen_ns) as f64 / 1e6).round(),
                text: t.text.clone(),
            })
            .collect();
        serde_json::json!({
            "map": self.map_meta,
            "pose": pose,
            "scan": self.scan_points,
            "path": self.path,
            "path_status": self.path_status,
            "trajectory": self.trajectory,
            "services": services,
            "stopped": self.stopped,
            "message": self.message,
            "goal": self.goal.map(|(x, y)| [x, y]),
            "trip": self.trip.phase().name(),
            "goal_place": self.trip.place(),
            "driving": self.trip.driving(self.stopped),
            "unusable_places": self.place_problems,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::msg::CELL_MAX;

    fn map() -> GridMap {
        let mut m = GridMap::unknown(20, 10, 0.1, 0.0, 0.0);
        for i in 0..10 {
            for j in 0..10 {
                let k = m.index(i, j);
                m.cells[k] = 0;
            }
        }
        let k = m.index(5, 5);
        m.cells[k] = CELL_MAX;
        m
    }

    #[test]
    fn malformed_goals_are_refused_with_a_reason() {
        for body in [
            "",
            "{}",
            "{\"x\": 1}",
            "{\"x\": \"a\", \"y\": 1}",
            "[1,2]",
            "{\"x\":1,\"y\":2,\"z\":3}",
            "{\"x\": 1e999, \"y\": 0}",
        ] {
            let e = parse_goal(body).unwrap_err();
            assert_eq!(e.status(), "malformed", "{body}: {e}");
        }
        assert!(parse_goal(&format!("{{\"x\":1,\"y\":2{}}}", " ".repeat(2000))).is_err());
        assert_eq!(parse_goal("{\"x\": 1.5, \"y\": -2}").unwrap(), (1.5, -2.0));
        assert!(parse_stop("{\"stop\": true}").unwrap());
        assert!(parse_stop("{\"stop\": 1}").is_err());
    }

    #[test]
    fn a_pose_needs_finite_x_y_and_theta() {
        assert_eq!(
            parse_pose("{\"x\": 1.5, \"y\": -2, \"theta\": 0.5}").unwrap(),
            (1.5, -2.0, 0.5)
        );
        for body in [
            "{\"x\": 1, \"y\": 2}",
            "{\"x\": 1, \"y\": 2, \"theta\": 1e999}",
            "{\"x\": 1, \"y\": 2, \"theta\": 0, \"z\": 3}",
            "[1, 2, 3]",
        ] {
            assert!(parse_pose(body).is_err(), "{body}");
        }
    }

    #[test]
    fn goals_on_walls_unknown_space_or_off_the_map_are_refused() {
        let m = map();
        assert!(check_goal(Some(&m), 0.25, 0.25).is_ok());
        assert_eq!(
            check_goal(Some(&m), 0.55, 0.55).unwrap_err().status(),
            "goal_in_obstacle"
        );
        assert_eq!(
            check_goal(Some(&m), 1.5, 0.5).unwrap_err().status(),
            "goal_in_unknown_space"
        );
        assert_eq!(
            check_goal(Some(&m), -0.1, 0.5).unwrap_err().status(),
            "goal_outside_map"
        );
        assert_eq!(
            check_goal(Some(&m), 0.5, 1.01).unwrap_err().status(),
            "goal_outside_map"
        );
        assert_eq!(check_goal(None, 0.5, 0.5).unwrap_err().status(), "no_map");
    }

    #[test]
    fn grid_png_is_a_valid_image_of_the_map_size_with_row_zero_on_top() {
        let m = map();
        let bytes = grid_png(&m);
        let dec = png::Decoder::new(std::io::Cursor::new(bytes));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (20, 10));
        // Cell (5, 5) is image row 10-1-5 = 4, column 5: black.
        assert_eq!(buf[4 * 20 + 5], 0);
        assert_eq!(buf[0], 255, "free cell (0, 9) is white");
        assert_eq!(buf[19], 128, "unknown cell is grey");
    }

    #[test]
    fn map_changes_are_detected_by_version() {
        let mut s = ConsoleState::default();
        assert!(s.on_grid(map(), 1));
        assert!(!s.on_grid(map(), 1));
        assert!(s.on_grid(map(), 2));
    }

    #[test]
    fn the_controller_health_ends_the_trip_in_the_snapshot() {
        let mut s = ConsoleState::default();
        let snap = s.snapshot(0);
        assert_eq!(
            (&snap["trip"], &snap["goal_place"], &snap["driving"]),
            (
                &serde_json::json!("idle"),
                &serde_json::Value::Null,
                &serde_json::json!(false)
            )
        );
        s.trip.on_goal_sent(Some("kitchen".into()));
        s.trip.on_planned(true);
        let mut h: Health = bytemuck::Zeroable::zeroed();
        shared_types::msg::write_str(&mut h.service, "controller");
        s.on_health(&h, 0);
        let snap = s.snapshot(0);
        assert_eq!(snap["trip"], "driving");
        assert_eq!(snap["goal_place"], "kitchen");
        assert_eq!(snap["driving"], true);
        s.stopped = true;
        assert_eq!(s.snapshot(0)["driving"], false, "stopped by the rider");
        s.stopped = false;
        // Another service's flags say nothing about the goal.
        shared_types::msg::write_str(&mut h.service, "planner");
        h.flags = HEALTH_FLAG_GOAL_REACHED;
        s.on_health(&h, 0);
        assert_eq!(s.snapshot(0)["trip"], "driving");
        shared_types::msg::write_str(&mut h.service, "controller");
        s.on_health(&h, 0);
        let snap = s.snapshot(0);
        assert_eq!(
            (&snap["trip"], &snap["driving"]),
            (&serde_json::json!("arrived"), &serde_json::json!(false))
        );
    }

    #[test]
    fn health_rates_come_from_cycle_deltas() {
        let mut s = ConsoleState::default();
        let mut h: Health = bytemuck::Zeroable::zeroed();
        shared_types::msg::write_str(&mut h.service, "mapper");
        h.state = 1;
        h.header.stamp_ns = 1_000_000_000;
        h.cycles = 10;
        s.on_health(&h, 0);
        h.header.stamp_ns = 2_000_000_000;
        h.cycles = 30;
        s.on_health(&h, 2_000_000_000);
        let snap = s.snapshot(2_100_000_000);
        assert_eq!(snap["services"][0]["name"], "mapper");
        assert_eq!(snap["services"][0]["rate_hz"], 20.0);
        assert_eq!(snap["services"][0]["state"], "running");
        assert_eq!(snap["services"][0]["silent_ms"], 100.0);
    }
}
