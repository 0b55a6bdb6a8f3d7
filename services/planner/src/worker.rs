//! The planner's worker thread, which keeps every solve out of the service loop.
//!
//! A harmonic solve of a whole building takes from tens of milliseconds (a flat) to seconds (a
//! 1.7 M-cell warehouse on the chair's 1 GHz board), and rebuilding the configuration space of
//! such a floor takes about 100 ms. The service loop must publish `Health` every 100 ms
//! whatever the map size (docs/DESIGN.md), so it only copies inputs into the worker's inbox
//! and publishes what the worker reports; the [`Planner`] state machine runs here.
//!
//! A newer goal (or a cancel) supersedes a running solve: the solver asks at every multigrid
//! cycle boundary whether the inbox holds a goal other than the one being solved, or a grid of
//! another size or origin, and drops the stale field if so. Grids with only a few changed
//! cells do not interrupt a solve; once it ends, the newest grid is checked against the new
//! path and blocks it (and starts a warm replan) only if the path ahead crosses a new obstacle.

use crate::planner::Planning;
use crate::planner::{ActiveGoal, GoalAction, PlanOutcome, Planner, PlannerConfig, PlannerStats};
use shared_types::map::GridMap;
use shared_types::masks::KeepoutMask;
use shared_types::msg::{Goal, PathStatus};
use shared_types::time::monotonic_ns;
use std::collections::VecDeque;
use std::sync::mpsc::{self, Receiver, Sender, TryRecvError};
use std::sync::{Arc, Condvar, Mutex, MutexGuard};
use std::thread::JoinHandle;
use std::time::Duration;

/// How long the worker sleeps without input before it checks its retry and replan clocks.
const IDLE_WAKE: Duration = Duration::from_millis(100);

/// An outcome for the service loop to publish on the path topic.
#[derive(Clone, Debug)]
pub struct Report {
    /// The path or the status that says why there is none.
    pub outcome: PlanOutcome,
    /// The goal it answers (echoed in the message).
    pub goal_id: u64,
}

/// What the worker is doing, for `Health` (state, text, counters).
#[derive(Clone, Debug, Default)]
pub struct WorkerState {
    /// Whether a map has arrived (the service is `Running`, not `Degraded`).
    pub has_map: bool,
    /// The goal being solved right now, if any.
    pub planning: Option<u64>,
    /// One line for `wheelchair status`: "planning", "ok 42.1 m", "waiting for pose", ...
    pub text: String,
    /// The state machine's counters.
    pub stats: PlannerStats,
}

#[derive(Default)]
struct Inbox {
    map: Option<(GridMap, u64)>,
    pose: Option<[f64; 2]>,
    goals: VecDeque<Goal>,
    stop: bool,
}

impl Inbox {
    fn is_empty(&self) -> bool {
        self.map.is_none() && self.pose.is_none() && self.goals.is_empty()
    }
}

struct Shared {
    inbox: Mutex<Inbox>,
    wake: Condvar,
    state: Mutex<WorkerState>,
}

/// Locks a mutex, taking the data even if the other thread panicked holding it (the panic is
/// reported separately: the worker's channel closes and [`PlanWorker::reports`] fails).
fn lock<T>(m: &Mutex<T>) -> MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

/// Whether the inbox holds input that makes a solve for `target` on a map of `geometry`
/// pointless: another goal, a cancel, a grid of another size or origin, or the stop request.
fn supersedes(inbox: &Inbox, target: Option<ActiveGoal>, geometry: Option<Geometry>) -> bool {
    let other_goal = inbox.goals.iter().any(|g| {
        g.cancel != 0 || target.is_none_or(|t| (t.goal_id, t.x, t.y) != (g.goal_id, g.x, g.y))
    });
    let other_map = match (&inbox.map, geometry) {
        (Some((m, _)), Some(geo)) => Geometry::of(m) != geo,
        _ => false,
    };
    inbox.stop || other_goal || other_map
}

/// A map's size, resolution and origin: a field solved on one is no use on another.
#[derive(Clone, Copy, Debug, PartialEq)]
struct Geometry(u32, u32, f64, f64, f64);

impl Geometry {
    fn of(m: &GridMap) -> Self {
        Self(m.width, m.height, m.resolution, m.origin_x, m.origin_y)
    }
}

/// The planner's worker thread and the service loop's handle on it.
pub struct PlanWorker {
    shared: Arc<Shared>,
    reports: Receiver<Report>,
    thread: Option<JoinHandle<()>>,
}

impl PlanWorker {
    /// Starts the worker with a fresh [`Planner`].
    pub fn spawn(cfg: PlannerConfig) -> std::io::Result<Self> {
        Self::spawn_with(cfg, None)
    }

    /// [`PlanWorker::spawn`] with a keepout mask ([`Planner::with_keepout`]).
    pub fn spawn_with(cfg: PlannerConfig, keepout: Option<KeepoutMask>) -> std::io::Result<Self> {
        let shared = Arc::new(Shared {
            inbox: Mutex::new(Inbox::default()),
            wake: Condvar::new(),
            state: Mutex::new(WorkerState {
                text: "no goal".into(),
                ..Default::default()
            }),
        });
        let (tx, rx) = mpsc::channel();
        let inner = shared.clone();
        let thread = std::thread::Builder::new()
            .name("planner-solve".into())
            .spawn(move || {
                let planner = Planner::new(cfg);
                let planner = match keepout {
                    Some(mask) => planner.with_keepout(mask),
                    None => planner,
                };
                work(&inner, planner, &tx)
            })?;
        Ok(Self {
            shared,
            reports: rx,
            thread: Some(thread),
        })
    }

    fn post(&self, f: impl FnOnce(&mut Inbox)) {
        f(&mut lock(&self.shared.inbox));
        self.shared.wake.notify_one();
    }

    /// Hands over a new map (replacing one the worker has not taken yet).
    pub fn send_map(&self, map: GridMap, version: u64) {
        self.post(|i| i.map = Some((map, version)));
    }

    /// Hands over the latest pose (map frame, metres).
    pub fn send_pose(&self, x: f64, y: f64) {
        self.post(|i| i.pose = Some([x, y]));
    }

    /// Queues a goal message (every one is seen, in order: a cancel is never skipped).
    pub fn send_goal(&self, goal: Goal) {
        self.post(|i| i.goals.push_back(goal));
    }

    /// The outcomes reported since the last call. An error when the worker has died (it
    /// panicked): the service must exit so the supervisor restarts it.
    pub fn reports(&self) -> anyhow::Result<Vec<Report>> {
        let mut out = Vec::new();
        loop {
            match self.reports.try_recv() {
                Ok(r) => out.push(r),
                Err(TryRecvError::Empty) => return Ok(out),
                Err(TryRecvError::Disconnected) => {
                    anyhow::bail!("the planner's worker thread died")
                }
            }
        }
    }

    /// What the worker is doing now.
    pub fn state(&self) -> WorkerState {
        lock(&self.shared.state).clone()
    }
}

impl Drop for PlanWorker {
    fn drop(&mut self) {
        self.post(|i| i.stop = true);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The worker's loop: wait for input (or the idle wake), feed it to the state machine, plan
/// when it says so, report.
fn work(shared: &Shared, mut planner: Planner, reports: &Sender<Report>) {
    let mut waiting_for_pose = false;
    // A solve abandoned for newer input is owed: whatever superseded it (a goal, or a grid of
    // another geometry) is taken first, then the goal in force is planned.
    let mut superseded = false;
    let set_text = |t: &str| lock(&shared.state).text = t.to_string();
    let report = |planner: &mut Planner, outcome: PlanOutcome, goal_id: u64| {
        planner.note_published();
        // The loop is gone only when the service is shutting down.
        let _ = reports.send(Report { outcome, goal_id });
    };
    loop {
        let (map, pose, goals) = {
            let mut inbox = lock(&shared.inbox);
            if inbox.is_empty() && !inbox.stop {
                inbox = shared
                    .wake
                    .wait_timeout(inbox, IDLE_WAKE)
                    .unwrap_or_else(|e| e.into_inner())
                    .0;
            }
            if inbox.stop {
                return;
            }
            (
                inbox.map.take(),
                inbox.pose.take(),
                std::mem::take(&mut inbox.goals),
            )
        };
        let now = monotonic_ns();
        let mut plan_now = std::mem::take(&mut superseded);
        if let Some((m, version)) = map {
            if planner.on_map(m, version) {
                tracing::info!(version, "new grid blocks the path ahead: replanning");
                plan_now = true;
            }
        }
        if let Some([x, y]) = pose {
            if planner.on_pose(x, y) {
                tracing::info!(x, y, "the chair is off its path: replanning from here");
                plan_now = true;
            }
            plan_now |= waiting_for_pose;
        }
        for g in goals {
            match planner.on_goal(&g) {
                GoalAction::Accepted => {
                    tracing::info!(goal_id = g.goal_id, x = g.x, y = g.y, "new goal");
                    plan_now = true;
                }
                GoalAction::Unchanged => {}
                GoalAction::Cancelled => {
                    tracing::info!(goal_id = g.goal_id, "goal cancelled");
                    waiting_for_pose = false;
                    let out = PlanOutcome::status_only(PathStatus::NoGoal, [g.x, g.y]);
                    report(&mut planner, out, g.goal_id);
                    set_text("no goal");
                }
                GoalAction::Refused => {
                    tracing::warn!(
                        goal_id = g.goal_id,
                        x = g.x,
                        y = g.y,
                        "goal refused: coordinates are not finite"
                    );
                    waiting_for_pose = false;
                    let out = PlanOutcome::status_only(PathStatus::GoalOutsideMap, [g.x, g.y]);
                    report(&mut planner, out, g.goal_id);
                    set_text("goal refused (not finite)");
                }
            }
        }
        if plan_now || planner.replan_due(now) {
            let target = planner.goal();
            let geometry = planner.cspace().map(|cs| Geometry::of(&cs.grid));
            {
                let mut st = lock(&shared.state);
                st.planning = target.map(|g| g.goal_id);
                st.text = "planning".into();
            }
            let cancelled = || supersedes(&lock(&shared.inbox), target, geometry);
            match planner.plan_unless(now, &cancelled) {
                Planning::Done(out) => {
                    waiting_for_pose = false;
                    let goal_id = target.map_or(0, |g| g.goal_id);
                    if out.status != PathStatus::Ok {
                        tracing::warn!(goal_id, status = out.status.name(), "no path");
                    } else if !out.reused_field {
                        tracing::info!(
                            goal_id,
                            sweeps = out.sweeps,
                            solve_ms = out.solve_ms,
                            warm = out.warm_started,
                            length_m = out.length_m,
                            clear_grids = planner.stats.clear_grids,
                            cspace_builds = planner.stats.cspace_builds,
                            "planned"
                        );
                    }
                    set_text(&format!("{} {:.1} m", out.status.name(), out.length_m));
                    report(&mut planner, out, goal_id);
                }
                Planning::WaitingForPose => {
                    waiting_for_pose = true;
                    set_text("waiting for pose");
                }
                Planning::NoGoal => set_text("no goal"),
                Planning::Superseded => {
                    tracing::info!("solve superseded by a newer goal or map");
                    superseded = true;
                    set_text("planning");
                }
            }
            lock(&shared.state).planning = None;
        }
        let mut st = lock(&shared.state);
        st.has_map = planner.cspace().is_some();
        st.stats = planner.stats;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Instant;

    fn open_room(w: u32, h: u32) -> GridMap {
        let mut m = GridMap::unknown(w, h, 0.05, 0.0, 0.0);
        m.cells.fill(0);
        m
    }

    fn goal(id: u64, x: f64, y: f64) -> Goal {
        Goal {
            goal_id: id,
            x,
            y,
            ..Default::default()
        }
    }

    /// Waits (at most 30 s) for the first report that satisfies `want`.
    fn wait_for(w: &PlanWorker, want: impl Fn(&Report) -> bool) -> Report {
        let t0 = Instant::now();
        while t0.elapsed() < Duration::from_secs(30) {
            if let Some(r) = w
                .reports()
                .expect("worker alive")
                .into_iter()
                .find(|r| want(r))
            {
                return r;
            }
            std::thread::sleep(Duration::from_millis(5));
        }
        panic!("no such report within 30 s; state {:?}", w.state());
    }

    #[test]
    fn plans_a_goal_and_answers_a_cancel() {
        let w = PlanWorker::spawn(PlannerConfig::default()).unwrap();
        w.send_map(open_room(80, 60), 1);
        w.send_pose(0.8, 1.5);
        w.send_goal(goal(7, 3.0, 1.5));
        let r = wait_for(&w, |r| r.goal_id == 7);
        assert_eq!(r.outcome.status, PathStatus::Ok);
        assert!(r.outcome.length_m > 2.0, "{} m", r.outcome.length_m);
        let cancel = Goal {
            cancel: 1,
            ..goal(7, 3.0, 1.5)
        };
        w.send_goal(cancel);
        let r = wait_for(&w, |r| r.outcome.status == PathStatus::NoGoal);
        assert_eq!(r.goal_id, 7);
        assert!(w.state().has_map);
    }

    #[test]
    fn a_newer_goal_supersedes_a_running_solve_and_the_loop_is_never_held() {
        // A 1600 x 1200 open floor: a cold solve takes hundreds of milliseconds or more, so
        // the second goal arrives while the first is being solved.
        let w = PlanWorker::spawn(PlannerConfig::default()).unwrap();
        w.send_map(open_room(1600, 1200), 1);
        w.send_pose(1.0, 1.0);
        w.send_goal(goal(1, 78.0, 58.0));
        // Wait until the first solve is under way, then send the second goal. Every call on
        // the handle returns at once (a lock held only to copy), whatever the worker does.
        let t0 = Instant::now();
        while w.state().planning != Some(1) {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "never started planning"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        let t = Instant::now();
        w.send_goal(goal(2, 5.0, 5.0));
        let st = w.state();
        assert!(
            t.elapsed() < Duration::from_millis(50),
            "handle blocked {:?}",
            t.elapsed()
        );
        assert_eq!(st.text, "planning");
        let r = wait_for(&w, |r| r.goal_id == 2);
        assert_eq!(r.outcome.status, PathStatus::Ok);
        let st = w.state();
        // Goal 1's solve either was abandoned or had just finished before goal 2 came in.
        assert!(
            st.stats.superseded_solves == 1 || st.stats.cold_solves == 2,
            "{:?}",
            st.stats
        );
    }

    #[test]
    fn a_grid_of_another_size_supersedes_a_solve_and_the_goal_is_planned_on_it() {
        let w = PlanWorker::spawn(PlannerConfig::default()).unwrap();
        w.send_map(open_room(1600, 1200), 1);
        w.send_pose(1.0, 1.0);
        w.send_goal(goal(4, 78.0, 58.0));
        let t0 = Instant::now();
        while w.state().planning != Some(4) {
            assert!(
                t0.elapsed() < Duration::from_secs(30),
                "never started planning"
            );
            std::thread::sleep(Duration::from_millis(1));
        }
        // The mapper grew its map: the goal is now answered on the new one (off it here).
        w.send_map(open_room(400, 300), 2);
        let r = wait_for(&w, |r| r.goal_id == 4);
        let st = w.state();
        if st.stats.superseded_solves == 1 {
            assert_eq!(
                r.outcome.status,
                PathStatus::GoalOutsideMap,
                "planned on the new map"
            );
        } else {
            // The solve ended before the grid came: its path, and then the new map's answer.
            let r2 = wait_for(&w, |r| r.goal_id == 4);
            assert_eq!(
                r2.outcome.status,
                PathStatus::GoalOutsideMap,
                "{:?}",
                st.stats
            );
        }
    }

    #[test]
    fn a_goal_in_a_closed_room_is_unreachable_at_once() {
        let mut m = open_room(400, 300);
        // A closed 1 m box round (10, 7.5).
        for j in 140..160 {
            for i in 190..210 {
                if j == 140 || j == 159 || i == 190 || i == 209 {
                    let k = m.index(i, j);
                    m.cells[k] = shared_types::msg::CELL_MAX;
                }
            }
        }
        let w = PlanWorker::spawn(PlannerConfig::default()).unwrap();
        w.send_map(m, 1);
        w.send_pose(1.0, 1.0);
        w.send_goal(goal(3, 10.0, 7.5));
        let r = wait_for(&w, |r| r.goal_id == 3);
        assert_eq!(r.outcome.status, PathStatus::Unreachable);
        assert_eq!(
            r.outcome.sweeps, 0,
            "told by the flood fill, before any solve"
        );
    }
}
