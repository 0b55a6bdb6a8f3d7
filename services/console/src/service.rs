//! `wheelchair-console run`: the IPC loop on the main thread, the HTTP server on its own
//! threads ([`crate::http`]), the two talking only through the [`Hub`].
//!
//! Each 50 ms (and on a new path or grid) the loop reads the topics into the [`ConsoleState`],
//! answers the page's requests, and pushes a snapshot at `push_hz`. A goal is checked against
//! the latest map, published, and answered with the planner's status once a path for it
//! arrives (200 `ok`, 422 otherwise), 504 when none came within `goal_reply_timeout_s`, 409
//! when a newer goal superseded it. A stop or resume is published and answered at once. Each
//! goal begins a [`Trip`](crate::rider::Trip), named after the place it is when it is one of
//! the places, and ended by the planner's refusal or the controller's goal-reached flag.

use crate::config::{ConsoleConfig, TOKEN_ENV};
use crate::guard::{ConnectionLimit, Guard};
use crate::hub::{Hub, Reply, Request, RiderSetup};
use crate::rider::{place_at, places_json, switch_json};
use crate::{check_goal, grid_png, ConsoleState};
use shared_types::map::{GridMap, MapError};
use shared_types::msg::{
    Goal, OccupancyGrid, Path, PoseEstimate, StopRequest, HAND_POSE_STD_THETA_RAD,
    HAND_POSE_STD_XY_M,
};
use shared_types::places::Places;
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::sync::Arc;
use std::time::Duration;
use wheelchair_runtime::{Cycle, Flow, Runtime, UsageError};

/// The services whose health and latency the page shows.
pub const SERVICES: [&str; 7] = [
    "world",
    "sensor",
    "mapper",
    "localizer",
    "planner",
    "controller",
    "actuator",
];

/// What the loop publishes for the page's requests.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Outgoing {
    /// A `StopRequest`: stop (true) or resume.
    Stop(bool),
    /// A `Goal` with this id.
    Goal {
        /// The goal id (the time it was sent, ns), which the planner's path answers.
        id: u64,
        /// Metres, map frame.
        x: f64,
        /// Metres, map frame.
        y: f64,
    },
    /// An `initial_pose` ("I am here") at (x, y) heading theta, map frame.
    Pose {
        /// Metres.
        x: f64,
        /// Metres.
        y: f64,
        /// Radians.
        theta: f64,
    },
}

fn json(v: serde_json::Value) -> String {
    v.to_string()
}

/// The console's side of the page: the state it shows and the goal awaiting the planner.
pub struct ConsoleLoop {
    /// What the page shows.
    pub state: ConsoleState,
    /// The goal awaiting the planner's answer: id, deadline (ns) and where to answer.
    pending: Option<(u64, u64, Reply)>,
    reply_timeout_ns: u64,
    push_every_ns: u64,
    last_push: u64,
    requests_seen: u64,
    laser_offset_x: f64,
    places: Places,
    /// See [`ConsoleConfig::robot_radius_m`].
    robot_radius_m: f64,
}

impl ConsoleLoop {
    /// The loop for a checked config.
    pub fn new(cfg: &ConsoleConfig) -> Self {
        Self {
            state: ConsoleState::default(),
            pending: None,
            reply_timeout_ns: (cfg.goal_reply_timeout_s * 1e9) as u64,
            push_every_ns: (1e9 / cfg.push_hz) as u64,
            last_push: 0,
            requests_seen: 0,
            laser_offset_x: cfg.laser_offset_x,
            places: Places::default(),
            robot_radius_m: cfg.robot_radius_m,
        }
    }

    /// This loop naming the goals that are one of `places` after the place.
    pub fn with_places(mut self, places: Places) -> Self {
        self.places = places;
        self.check_places();
        self
    }

    /// Why a goal at (x, y), when it is one of the places, is ruled out by the current map.
    fn unusable_place(&self, x: f64, y: f64) -> Option<String> {
        let name = place_at(&self.places, x, y)?;
        self.state.place_problems.get(&name).cloned()
    }

    /// A grid message: a new map goes to the hub as an image; a malformed grid is logged and
    /// never drawn (the last good one stays); an empty one (a blank start) is nothing to draw.
    pub fn on_grid(&mut self, g: &OccupancyGrid, hub: &Hub) {
        match GridMap::from_msg(g) {
            Ok(map) => {
                if self.state.on_grid(map, g.version) {
                    let map = self.state.map.as_ref().expect("just set");
                    hub.set_map_png(Arc::new(grid_png(map)));
                    self.check_places();
                }
            }
            Err(MapError::Empty) => {}
            Err(e) => tracing::warn!(version = g.version, "{e}"),
        }
    }

    /// Checks the places against the current map; a change in which are ruled out is logged,
    /// one line per place.
    fn check_places(&mut self) {
        let Some(map) = self.state.map.as_ref() else {
            return;
        };
        let problems: std::collections::BTreeMap<String, String> = self
            .places
            .check(map, self.robot_radius_m)
            .into_iter()
            .map(|p| (p.name, p.message))
            .collect();
        if problems != self.state.place_problems {
            for (name, why) in &problems {
                if self.state.place_problems.get(name) != Some(why) {
                    tracing::warn!(place = %name, "place not offered: {why}");
                }
            }
            for name in self.state.place_problems.keys() {
                if !problems.contains_key(name) {
                    tracing::info!(place = %name, "place offered again");
                }
            }
            self.state.place_problems = problems;
        }
    }

    /// A scan, drawn from the laser's position.
    pub fn on_scan(&mut self, s: &shared_types::msg::LaserScan) {
        self.state.on_scan(s, self.laser_offset_x);
    }

    /// A path; when it answers the pending goal, the page gets the planner's status.
    pub fn on_path(&mut self, p: &Path) {
        self.state.on_path(p);
        if let Some((id, _, reply)) = &self.pending {
            if p.goal_id == *id {
                let status = p.status().name();
                self.state.message = format!("planner: {status}");
                let code = if status == "ok" { 200 } else { 422 };
                self.state.trip.on_planned(status == "ok");
                let _ = reply.send((code, json(serde_json::json!({"status": status}))));
                self.pending = None;
            }
        }
    }

    /// At `now`: a pending goal past its deadline is answered 504.
    pub fn expire(&mut self, now: u64) {
        if let Some((_, deadline, reply)) = &self.pending {
            if now > *deadline {
                let _ = reply.send((
                    504,
                    json(serde_json::json!({"status": "no_answer", "message": "the planner did not answer"})),
                ));
                self.state.message = "the planner did not answer".into();
                self.state.trip.on_no_answer();
                self.pending = None;
            }
        }
    }

    /// Handles the page's requests at `now`, publishing through `send`; an error of `send`
    /// ends the handling (the request goes unanswered).
    pub fn on_requests(
        &mut self,
        requests: Vec<Request>,
        now: u64,
        mut send: impl FnMut(Outgoing) -> anyhow::Result<()>,
    ) -> anyhow::Result<()> {
        for r in requests {
            self.requests_seen += 1;
            match r {
                Request::Stop(stop, reply) => {
                    send(Outgoing::Stop(stop))?;
                    self.state.stopped = stop;
                    self.state.message = if stop {
                        "stopped by the rider".into()
                    } else {
                        "resumed".into()
                    };
                    let _ = reply.send((200, json(serde_json::json!({"stopped": stop}))));
                }
                Request::Pose(x, y, theta, reply) => {
                    // The chair stands on free floor: a press on a wall or off the map is a slip.
                    match check_goal(self.state.map.as_ref(), x, y) {
                        Err(e) => {
                            self.state.message = format!("pose refused: {e}");
                            let body =
                                serde_json::json!({"status": e.status(), "message": e.to_string()});
                            let _ = reply.send((422, json(body)));
                        }
                        Ok(()) => {
                            send(Outgoing::Pose { x, y, theta })?;
                            self.state.message = format!(
                                "pose set at ({x:.2}, {y:.2}): the localizer converges, then tracks"
                            );
                            let _ = reply.send((200, json(serde_json::json!({"status": "sent"}))));
                        }
                    }
                }
                Request::Goal(x, y, reply) if self.unusable_place(x, y).is_some() => {
                    let why = self.unusable_place(x, y).expect("just checked");
                    self.state.message = format!("refused: {why}");
                    let body = serde_json::json!({"status": "place_unusable", "message": why});
                    let _ = reply.send((422, json(body)));
                }
                Request::Goal(x, y, reply) => match check_goal(self.state.map.as_ref(), x, y) {
                    Err(e) => {
                        self.state.message = format!("refused: {e}");
                        let body =
                            serde_json::json!({"status": e.status(), "message": e.to_string()});
                        let _ = reply.send((422, json(body)));
                    }
                    Ok(()) => {
                        let id = now;
                        send(Outgoing::Goal { id, x, y })?;
                        self.state.goal = Some((x, y));
                        let place = place_at(&self.places, x, y);
                        self.state.message = match &place {
                            Some(name) => format!("going to {name}"),
                            None => format!("goal ({x:.2}, {y:.2}) sent"),
                        };
                        self.state.trip.on_goal_sent(place);
                        if let Some((_, _, old)) = self.pending.take() {
                            let _ =
                                old.send((409, json(serde_json::json!({"status": "superseded"}))));
                        }
                        self.pending = Some((id, now + self.reply_timeout_ns, reply));
                    }
                },
            }
        }
        Ok(())
    }

    /// Requests handled so far (Health counter 0).
    pub fn requests_seen(&self) -> u64 {
        self.requests_seen
    }

    /// At `now`: pushes a snapshot to the hub when one is due (`push_hz`).
    pub fn push(&mut self, now: u64, hub: &Hub) {
        if now - self.last_push >= self.push_every_ns {
            self.last_push = now;
            hub.publish_snapshot(self.state.snapshot(now).to_string());
        }
    }
}

/// Serves the console with a checked config and its places until SIGTERM / SIGINT.
pub fn serve(cfg: ConsoleConfig, places: Places) -> anyhow::Result<()> {
    let rt = Runtime::new("console")?;
    let server = tiny_http::Server::http(&cfg.listen)
        .map_err(|e| UsageError(format!("cannot listen on {}: {e}", cfg.listen)))?;
    tracing::info!("console at http://{}/", cfg.listen);
    let hub = Arc::new(Hub::new(RiderSetup {
        places_json: places_json(&places),
        switch_json: switch_json(&cfg),
    }));
    if !places.is_empty() {
        tracing::info!("places offered: {}", places.names().join(", "));
    }
    let limit = ConnectionLimit::new(cfg.max_connections);
    let mut guard = Guard::new(
        cfg.validate().map_err(anyhow::Error::msg)?,
        &cfg.allowed_hosts,
    );
    if let Some(token) = cfg.token(std::env::var(TOKEN_ENV).ok())? {
        guard = guard.with_token(&token);
    }
    crate::http::spawn_server(server, hub.clone(), guard, limit.clone());

    let grid = rt.subscriber(&topics::GRID)?;
    let pose = rt.subscriber(&topics::POSE)?;
    let scan = rt.subscriber(&topics::SCAN)?;
    let path = rt.subscriber(&topics::PATH)?;
    let health: Vec<_> = SERVICES
        .iter()
        .map(|s| rt.subscriber(&topics::health(s)))
        .collect::<Result<_, _>>()?;
    let latency: Vec<_> = SERVICES
        .iter()
        .map(|s| rt.subscriber(&topics::latency(s)))
        .collect::<Result<_, _>>()?;
    let goal_out = rt.publisher(&topics::GOAL)?;
    let stop_out = rt.publisher(&topics::STOP)?;
    let pose_out = rt.publisher(&topics::INITIAL_POSE)?;

    let mut console = ConsoleLoop::new(&cfg).with_places(places);
    rt.run(
        Cycle::every(Duration::from_millis(50))
            .input(&path, None)
            .input(&grid, None),
        |_| {
            let now = monotonic_ns();
            if let Some(g) = grid.latest()? {
                console.on_grid(&g, &hub);
            }
            while let Some(p) = pose.take()? {
                console.state.on_pose(&p);
            }
            if let Some(s) = scan.latest()? {
                console.on_scan(&s);
            }
            while let Some(p) = path.take()? {
                console.on_path(&p);
            }
            for h in &health {
                while let Some(m) = h.take()? {
                    console.state.on_health(&m, now);
                }
            }
            for l in &latency {
                if let Some(m) = l.latest()? {
                    console.state.on_latency(&m);
                }
            }
            console.expire(now);
            console.on_requests(hub.take_requests(), now, |out| match out {
                Outgoing::Stop(stop) => stop_out.send_copy(
                    None,
                    now,
                    &StopRequest {
                        stop: stop as u8,
                        ..bytemuck::Zeroable::zeroed()
                    },
                ),
                Outgoing::Pose { x, y, theta } => pose_out.send_copy(
                    None,
                    now,
                    &PoseEstimate::given_by_hand(
                        x,
                        y,
                        theta,
                        HAND_POSE_STD_XY_M,
                        HAND_POSE_STD_THETA_RAD,
                    ),
                ),
                Outgoing::Goal { id, x, y } => goal_out.send_copy(
                    None,
                    now,
                    &Goal {
                        goal_id: id,
                        x,
                        y,
                        ..bytemuck::Zeroable::zeroed()
                    },
                ),
            })?;
            rt.set_counter(0, console.requests_seen());
            rt.set_counter(1, limit.open() as u64);
            console.push(now, &hub);
            Ok(Flow::Continue)
        },
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::msg::{PathStatus, CELL_MAX};
    use std::sync::mpsc;

    const S: u64 = 1_000_000_000;

    fn console() -> ConsoleLoop {
        let mut c = ConsoleLoop::new(&ConsoleConfig::default());
        // A 2 m x 1 m map, free but for an obstacle at (0.55, 0.55).
        let mut m = GridMap::unknown(20, 10, 0.1, 0.0, 0.0);
        m.cells.iter_mut().for_each(|v| *v = 0);
        let k = m.index(5, 5);
        m.cells[k] = CELL_MAX;
        c.state.on_grid(m, 1);
        c
    }

    fn path(goal_id: u64, status: PathStatus) -> Box<Path> {
        let mut p: Box<Path> = bytemuck::zeroed_box();
        p.goal_id = goal_id;
        p.status = status as u8;
        p
    }

    /// Handles one request at `now`; returns what was published and the answer, if any yet.
    fn ask(
        c: &mut ConsoleLoop,
        now: u64,
        make: impl FnOnce(Reply) -> Request,
    ) -> (Vec<Outgoing>, mpsc::Receiver<(u16, String)>) {
        let (tx, rx) = mpsc::channel();
        let mut sent = Vec::new();
        c.on_requests(vec![make(tx)], now, |o| {
            sent.push(o);
            Ok(())
        })
        .unwrap();
        (sent, rx)
    }

    #[test]
    fn a_place_the_map_rules_out_is_named_in_the_snapshot_and_a_goal_to_it_refused() {
        let places = Places::parse(
            std::path::Path::new("p.yaml"),
            "open: [1.5, 0.5]\nby the pillar: [0.65, 0.55]\n",
        )
        .unwrap();
        let mut c = console().with_places(places);
        // (0.65, 0.55) is 0.05 m from the obstacle cell's edge; the chair needs 0.20 m.
        let snap = c.state.snapshot(0);
        let why = snap["unusable_places"]["by the pillar"]
            .as_str()
            .unwrap()
            .to_string();
        assert!(
            why.contains("from the nearest wall; the chair needs 0.20 m"),
            "{why}"
        );
        assert!(snap["unusable_places"].get("open").is_none());
        let (sent, rx) = ask(&mut c, S, |r| Request::Goal(0.65, 0.55, r));
        assert!(sent.is_empty(), "a goal to a ruled-out place was published");
        let (code, body) = rx.try_recv().unwrap();
        assert_eq!(code, 422);
        assert!(body.contains("place_unusable"), "{body}");
        // The usable place goes out as usual.
        let (sent, _) = ask(&mut c, 2 * S, |r| Request::Goal(1.5, 0.5, r));
        assert_eq!(sent.len(), 1);
    }

    #[test]
    fn i_am_here_on_free_floor_is_published_and_on_a_wall_refused() {
        let mut c = console();
        let (sent, rx) = ask(&mut c, S, |r| Request::Pose(0.25, 0.25, 1.0, r));
        assert_eq!(
            sent,
            [Outgoing::Pose {
                x: 0.25,
                y: 0.25,
                theta: 1.0
            }]
        );
        assert_eq!(rx.try_recv().unwrap().0, 200);
        assert!(c.state.message.starts_with("pose set at (0.25, 0.25)"));
        let (sent, rx) = ask(&mut c, 2 * S, |r| Request::Pose(0.55, 0.55, 0.0, r));
        assert!(sent.is_empty());
        let (code, body) = rx.try_recv().unwrap();
        assert_eq!(code, 422);
        assert!(body.contains("goal_in_obstacle"), "{body}");
        assert!(c.state.message.starts_with("pose refused"));
    }

    #[test]
    fn a_stop_is_published_and_answered_at_once() {
        let mut c = console();
        let (sent, rx) = ask(&mut c, S, |r| Request::Stop(true, r));
        assert_eq!(sent, [Outgoing::Stop(true)]);
        assert_eq!(rx.try_recv().unwrap(), (200, "{\"stopped\":true}".into()));
        assert!(c.state.stopped);
        assert_eq!(c.state.message, "stopped by the rider");
        let (sent, _) = ask(&mut c, 2 * S, |r| Request::Stop(false, r));
        assert_eq!(sent, [Outgoing::Stop(false)]);
        assert_eq!(c.state.message, "resumed");
        assert_eq!(c.requests_seen(), 2);
    }

    #[test]
    fn a_goal_on_an_obstacle_is_refused_and_not_published() {
        let mut c = console();
        let (sent, rx) = ask(&mut c, S, |r| Request::Goal(0.55, 0.55, r));
        assert!(sent.is_empty());
        let (code, body) = rx.try_recv().unwrap();
        assert_eq!(code, 422);
        assert!(body.contains("\"status\":\"goal_in_obstacle\""), "{body}");
        assert!(c.state.message.starts_with("refused: goal_in_obstacle"));
        assert_eq!(c.state.goal, None);
    }

    #[test]
    fn a_goal_is_answered_with_the_status_of_its_path() {
        let mut c = console();
        let (sent, rx) = ask(&mut c, S, |r| Request::Goal(0.25, 0.25, r));
        assert_eq!(
            sent,
            [Outgoing::Goal {
                id: S,
                x: 0.25,
                y: 0.25
            }]
        );
        assert_eq!(c.state.message, "goal (0.25, 0.25) sent");
        assert!(rx.try_recv().is_err(), "waits for the planner");
        // A path for another goal is no answer.
        c.on_path(&path(S - 1, PathStatus::Ok));
        assert!(rx.try_recv().is_err());
        c.on_path(&path(S, PathStatus::Unreachable));
        assert_eq!(
            rx.try_recv().unwrap(),
            (422, "{\"status\":\"unreachable\"}".into())
        );
        assert_eq!(c.state.message, "planner: unreachable");
        // Answered once: the deadline passes unnoticed.
        c.expire(10 * S);
        assert_eq!(c.state.message, "planner: unreachable");
    }

    #[test]
    fn a_goal_on_a_place_is_a_trip_there_until_the_planner_refuses_it() {
        let places = Places::parse(
            std::path::Path::new("p.yaml"),
            "door: [0.25, 0.25]\nwindow: [1.5, 0.5]\n",
        )
        .unwrap();
        let mut c = console().with_places(places);
        let (_, rx) = ask(&mut c, S, |r| Request::Goal(0.25, 0.25, r));
        assert_eq!(c.state.message, "going to door");
        assert_eq!(c.state.trip.place(), Some("door"));
        assert!(c.state.trip.driving(false));
        c.on_path(&path(S, PathStatus::Ok));
        assert_eq!(rx.try_recv().unwrap().0, 200);
        assert_eq!(c.state.trip.phase(), crate::rider::TripPhase::Driving);
        // A point that is no place: a trip without a name, ended by the planner's refusal.
        let (_, _rx) = ask(&mut c, 2 * S, |r| Request::Goal(0.35, 0.25, r));
        assert_eq!(c.state.trip.place(), None);
        c.on_path(&path(2 * S, PathStatus::Unreachable));
        assert_eq!(c.state.trip.phase(), crate::rider::TripPhase::Failed);
        // An unanswered goal ends its trip too.
        let (_, _rx) = ask(&mut c, 3 * S, |r| Request::Goal(0.25, 0.25, r));
        c.expire(6 * S);
        assert_eq!(c.state.trip.phase(), crate::rider::TripPhase::Failed);
    }

    #[test]
    fn an_ok_path_answers_200() {
        let mut c = console();
        let (_, rx) = ask(&mut c, S, |r| Request::Goal(0.25, 0.25, r));
        c.on_path(&path(S, PathStatus::Ok));
        assert_eq!(rx.try_recv().unwrap(), (200, "{\"status\":\"ok\"}".into()));
    }

    #[test]
    fn an_unanswered_goal_times_out_after_the_reply_timeout() {
        let mut c = console();
        let (_, rx) = ask(&mut c, S, |r| Request::Goal(0.25, 0.25, r));
        c.expire(3 * S);
        assert!(rx.try_recv().is_err(), "2 s is not past the deadline");
        c.expire(3 * S + 1);
        let (code, body) = rx.try_recv().unwrap();
        assert_eq!(code, 504);
        assert!(body.contains("no_answer"), "{body}");
        assert_eq!(c.state.message, "the planner did not answer");
        // A late path is no answer any more.
        c.on_path(&path(S, PathStatus::Ok));
        assert_eq!(c.state.message, "the planner did not answer");
    }

    #[test]
    fn a_newer_goal_supersedes_the_pending_one() {
        let mut c = console();
        let (_, first) = ask(&mut c, S, |r| Request::Goal(0.25, 0.25, r));
        let (_, second) = ask(&mut c, 2 * S, |r| Request::Goal(0.35, 0.25, r));
        assert_eq!(
            first.try_recv().unwrap(),
            (409, "{\"status\":\"superseded\"}".into())
        );
        c.on_path(&path(S, PathStatus::Ok));
        assert!(
            second.try_recv().is_err(),
            "the old goal's path answers nothing"
        );
        c.on_path(&path(2 * S, PathStatus::Ok));
        assert_eq!(second.try_recv().unwrap().0, 200);
        assert_eq!(c.state.goal, Some((0.35, 0.25)));
    }

    #[test]
    fn a_failed_publication_leaves_the_request_unanswered_and_the_state_unchanged() {
        let mut c = console();
        let (tx, rx) = mpsc::channel();
        let r = c.on_requests(vec![Request::Stop(true, tx)], S, |_| {
            anyhow::bail!("no shared memory")
        });
        assert!(r.is_err());
        assert!(!c.state.stopped);
        assert!(rx.try_recv().is_err());
    }

    #[test]
    fn snapshots_are_pushed_at_push_hz() {
        let mut c = console();
        let hub = Hub::default();
        let next = |hub: &Hub, seen| hub.next_snapshot(seen, Duration::ZERO).map(|(n, _)| n);
        c.push(S, &hub);
        assert_eq!(next(&hub, 0), Some(1));
        c.push(S + S / 5 - 1, &hub);
        assert_eq!(next(&hub, 1), None, "5 Hz: not before 200 ms");
        c.push(S + S / 5, &hub);
        let (n, snap) = hub.next_snapshot(1, Duration::ZERO).unwrap();
        assert_eq!(n, 2);
        let v: serde_json::Value = serde_json::from_str(&snap).unwrap();
        assert_eq!(v["map"]["width"], 20);
    }

    #[test]
    fn a_new_map_goes_to_the_hub_as_an_image() {
        let mut c = ConsoleLoop::new(&ConsoleConfig::default());
        let hub = Hub::default();
        let mut msg: Box<OccupancyGrid> = bytemuck::zeroed_box();
        // An empty grid (a blank start): nothing to draw.
        c.on_grid(&msg, &hub);
        assert!(hub.map_png().is_empty());
        GridMap::unknown(4, 3, 0.1, 0.0, 0.0)
            .write_into(&mut msg)
            .unwrap();
        msg.version = 7;
        c.on_grid(&msg, &hub);
        assert!(!hub.map_png().is_empty());
        assert_eq!(c.state.map_meta.version, 7);
        // A malformed grid is never drawn: the last good one stays.
        msg.resolution = f64::NAN;
        msg.version = 8;
        c.on_grid(&msg, &hub);
        assert_eq!(c.state.map_meta.version, 7);
    }
}
