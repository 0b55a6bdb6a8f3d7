//! The planning service's logic, without IPC: one planning request ([`plan_path`]) and the
//! replanning state machine ([`Planner`]) that `main.rs` feeds with grids, poses, goals and ticks.

pub use crate::config::{ConfigError, PlannerConfig};
use crate::cspace::{ConfigSpace, Corridor};
use crate::harmonic::{self, Potential};
use crate::path;
use shared_types::map::GridMap;
use shared_types::masks::KeepoutMask;
use shared_types::msg::{Goal, OccupancyGrid, PathStatus, PATH_CAPACITY};
use std::time::Instant;

/// The result of one planning request.
#[derive(Clone, Debug)]
pub struct PlanOutcome {
    /// What happened; waypoints are meaningful only when `Ok`.
    pub status: PathStatus,
    /// Waypoints (x, y), metres, start first, goal last.
    pub points: Vec<[f64; 2]>,
    /// The goal actually planned to (after snapping), metres.
    pub goal: [f64; 2],
    /// Path length, metres (0 unless `Ok`).
    pub length_m: f64,
    /// Fine-level multigrid sweeps of the solve (0 when a cached field was reused).
    pub sweeps: u32,
    /// Multigrid cycles of the solve (0 when a cached field was reused).
    pub cycles: u32,
    /// Wall time of the harmonic solve, milliseconds (0 when reused).
    pub solve_ms: f64,
    /// Whether the field came from the cache unchanged.
    pub reused_field: bool,
    /// Whether the solve was warm-started.
    pub warm_started: bool,
    /// Whether the solver converged (true when reused).
    pub converged: bool,
}

impl PlanOutcome {
    /// An outcome with a status and no waypoints.
    pub fn status_only(status: PathStatus, goal: [f64; 2]) -> Self {
        Self {
            status,
            points: Vec::new(),
            goal,
            length_m: 0.0,
            sweeps: 0,
            cycles: 0,
            solve_ms: 0.0,
            reused_field: false,
            warm_started: false,
            converged: false,
        }
    }
}

/// A cached field: the potential and the configuration space generation it was solved on.
#[derive(Clone, Debug)]
pub struct FieldCache {
    /// The solved potential.
    pub potential: Potential,
    /// [`Planner`]'s configuration-space generation when it was solved.
    pub generation: u64,
}

/// The nearest free cell to `(x, y)` within `radius_m` (the point's own cell first).
fn nearest_free(cs: &ConfigSpace, x: f64, y: f64, radius_m: f64) -> Option<(u32, u32)> {
    let (ci, cj) = cs.grid.cell_of(x, y)?;
    if cs.is_free(ci as i64, cj as i64) {
        return Some((ci, cj));
    }
    let r = (radius_m / cs.grid.resolution).floor() as i64;
    let mut best: Option<((u32, u32), f64)> = None;
    for dj in -r..=r {
        for di in -r..=r {
            let (i, j) = (ci as i64 + di, cj as i64 + dj);
            if !cs.is_free(i, j) {
                continue;
            }
            let (cx, cy) = cs.grid.center_of(i as u32, j as u32);
            let d = ((cx - x).powi(2) + (cy - y).powi(2)).sqrt();
            if d <= radius_m && best.is_none_or(|(_, bd)| d < bd) {
                best = Some(((i as u32, j as u32), d));
            }
        }
    }
    best.map(|(c, _)| c)
}

/// Where an end of the path goes: its cell and the world point the path ends at.
fn place_end(
    cs: &ConfigSpace,
    p: [f64; 2],
    snap_m: f64,
) -> Result<((u32, u32), [f64; 2]), bool /* in an obstacle (vs. outside) */> {
    let Some((i, j)) = cs.grid.cell_of(p[0], p[1]) else {
        return Err(false);
    };
    if cs.obstacle[cs.grid.index(i, j)] != 0 {
        return Err(true);
    }
    if cs.is_free(i as i64, j as i64) {
        return Ok(((i, j), p));
    }
    match nearest_free(cs, p[0], p[1], snap_m) {
        Some((a, b)) => {
            let (x, y) = cs.grid.center_of(a, b);
            Ok(((a, b), [x, y]))
        }
        None => Err(true),
    }
}

/// Plans from `start` to `goal` on `cs`. `cache` holds the field of an earlier request:
/// reused as is when `generation` matches and the goal cell is the same, used as a warm start
/// when only the generation differs, replaced by the new field either way.
pub fn plan_path(
    cs: &ConfigSpace,
    generation: u64,
    start: [f64; 2],
    goal: [f64; 2],
    cfg: &PlannerConfig,
    cache: &mut Option<FieldCache>,
) -> PlanOutcome {
    plan_path_unless(cs, generation, start, goal, cfg, cache, &|| false)
        .expect("a plan that is never cancelled ends")
}

/// [`plan_path`], abandoned at the next multigrid cycle once `cancelled()` says so (a newer
/// goal superseded this one); `None` then, and `cache` keeps the field it had.
pub fn plan_path_unless(
    cs: &ConfigSpace,
    generation: u64,
    start: [f64; 2],
    goal: [f64; 2],
    cfg: &PlannerConfig,
    cache: &mut Option<FieldCache>,
    cancelled: &dyn Fn() -> bool,
) -> Option<PlanOutcome> {
    let status = |s, at| Some(PlanOutcome::status_only(s, at));
    if !(goal[0].is_finite() && goal[1].is_finite()) {
        return status(PathStatus::GoalOutsideMap, goal);
    }
    let (goal_cell, goal_pt) = match place_end(cs, goal, cfg.goal_snap_m) {
        Ok(v) => v,
        Err(false) => return status(PathStatus::GoalOutsideMap, goal),
        Err(true) => return status(PathStatus::GoalInObstacle, goal),
    };
    if !(start[0].is_finite() && start[1].is_finite()) {
        return status(PathStatus::StartInObstacle, goal_pt);
    }
    let (start_cell, start_pt) = match place_end(cs, start, cfg.start_snap_m) {
        Ok(v) => v,
        Err(_) => return status(PathStatus::StartInObstacle, goal_pt),
    };
    let same_goal = cache.as_ref().is_some_and(|c| {
        c.potential.goal == goal_cell
            && c.potential.width == cs.width()
            && c.potential.height == cs.height()
    });
    let mut out = PlanOutcome::status_only(PathStatus::Ok, goal_pt);
    if same_goal && cache.as_ref().is_some_and(|c| c.generation == generation) {
        out.reused_field = true;
        out.converged = true;
    } else {
        // The field's domain is the goal's component: a closed room is told at once (a flood
        // fill, milliseconds), not after a whole solve.
        if !cs.connected(goal_cell, start_cell) {
            out.status = PathStatus::Unreachable;
            return Some(out);
        }
        let warm = if same_goal {
            cache.as_ref().map(|c| &c.potential)
        } else {
            None
        };
        let t0 = Instant::now();
        let potential = harmonic::solve_unless(cs, goal_cell, &cfg.solver(), warm, cancelled)?;
        out.solve_ms = t0.elapsed().as_secs_f64() * 1e3;
        out.sweeps = potential.sweeps;
        out.cycles = potential.cycles;
        out.warm_started = potential.warm_started;
        out.converged = potential.converged;
        *cache = Some(FieldCache {
            potential,
            generation,
        });
    }
    let pot = &cache.as_ref().expect("field just stored").potential;
    if !pot.reaches(start_cell.0 as i64, start_cell.1 as i64) {
        out.status = PathStatus::Unreachable;
        return Some(out);
    }
    let pc = cfg.path();
    let (gcx, gcy) = cs.grid.center_of(goal_cell.0, goal_cell.1);
    let mut raw = path::follow_gradient(cs, pot, start_pt, [gcx, gcy], pc.step_cells).points;
    if raw.last() != Some(&goal_pt) {
        raw.push(goal_pt); // inside the goal's free cell: safe
    }
    let raw_len = path::length_m(&raw);
    // Fit the message: at most PATH_CAPACITY waypoints (with room for kept corner vertices).
    let spacing = pc.spacing_m.max(raw_len / (PATH_CAPACITY as f64 * 0.8));
    let mut points = path::resample(cs, &raw, spacing);
    let before_smoothing = points.clone();
    path::smooth(cs, &mut points, pc.smoothing_passes, pc.smoothing_weight);
    if !path::is_safe(cs, &points) {
        points = before_smoothing;
    }
    if !path::is_safe(cs, &points) || points.len() > PATH_CAPACITY {
        // Never publish a path into a wall; this is a bug if it ever happens.
        out.status = PathStatus::Unreachable;
        return Some(out);
    }
    out.length_m = path::length_m(&points);
    out.points = points;
    Some(out)
}

/// Counters the service publishes in `Health::counters` (documented in the README).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct PlannerStats {
    /// Paths published (any status).
    pub published: u64,
    /// Harmonic solves from scratch.
    pub cold_solves: u64,
    /// Warm-started solves (same goal, changed map).
    pub warm_solves: u64,
    /// Sweeps of the latest solve.
    pub last_sweeps: u64,
    /// Wall time of the latest solve, microseconds.
    pub last_solve_us: u64,
    /// Replans because a new grid blocked the current path.
    pub blocked_replans: u64,
    /// Goals refused as non-finite.
    pub refused_goals: u64,
    /// Plans that ended in a status other than ok or no_goal.
    pub failed_plans: u64,
    /// New grid versions that left the path ahead clear (kept for the next plan; no rebuild,
    /// no replan). Logged, not in `Health`.
    pub clear_grids: u64,
    /// Configuration spaces built (a new map geometry, a blocked path, a plan on a newer map).
    pub cspace_builds: u64,
    /// Replans because the chair was farther than `off_path_m` from its path. Logged.
    pub off_path_replans: u64,
    /// Solves abandoned for a newer goal. Logged.
    pub superseded_solves: u64,
}

impl PlannerStats {
    /// As the eight `Health::counters`.
    pub fn counters(&self) -> [u64; 8] {
        [
            self.published,
            self.cold_solves,
            self.warm_solves,
            self.last_sweeps,
            self.last_solve_us,
            self.blocked_replans,
            self.refused_goals,
            self.failed_plans,
        ]
    }
}

/// What [`Planner::on_goal`] did with a goal message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum GoalAction {
    /// A new goal; plan now.
    Accepted,
    /// The goal was cancelled; publish `no_goal`.
    Cancelled,
    /// Non-finite coordinates; publish `goal_outside_map` and log.
    Refused,
    /// The same goal again; nothing to do.
    Unchanged,
}

/// An accepted goal.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ActiveGoal {
    /// The sender's id, echoed in every path.
    pub goal_id: u64,
    /// Goal position, metres.
    pub x: f64,
    /// Goal position, metres.
    pub y: f64,
}

/// What [`Planner::plan_unless`] did.
#[derive(Clone, Debug)]
pub enum Planning {
    /// An outcome to publish (a path, or the status that says why there is none).
    Done(PlanOutcome),
    /// A goal is active but no pose has arrived yet: plan when it does.
    WaitingForPose,
    /// No goal is active.
    NoGoal,
    /// The solve was abandoned for newer input (see [`plan_path_unless`]).
    Superseded,
}

/// The replanning state machine: keeps the latest map, pose and goal, and decides when to plan.
///
/// It plans once per goal and keeps that path. It plans again only when a new map blocks the
/// part of the path ahead of the chair ([`Planner::on_map`]), when the chair is farther than
/// `off_path_m` from it ([`Planner::on_pose`]), when the goal changes, when a goal without a
/// path is retried (`retry_period_s`), or on the optional clock (`replan_period_s`).
pub struct Planner {
    cfg: PlannerConfig,
    cspace: Option<ConfigSpace>,
    generation: u64,
    map_version: Option<u64>,
    pose: Option<[f64; 2]>,
    goal: Option<ActiveGoal>,
    cache: Option<FieldCache>,
    last_plan_ns: Option<u64>,
    last_path: Option<PlanOutcome>,
    /// The cells that can block `last_path` in maps of the configuration space's geometry.
    corridor: Corridor,
    /// The newest map, when it is not the one `cspace` was built from (same geometry).
    pending: Option<GridMap>,
    /// Counters for `Health`.
    pub stats: PlannerStats,
    /// The keepout mask, with the cells it marks in maps of the last geometry seen.
    keepout: Option<(KeepoutMask, Option<KeepoutCells>)>,
}

/// Width, height, resolution and origin of a map: what the keepout cells depend on.
type MapGeometry = (u32, u32, f64, f64, f64);

/// The keepout cells of maps of one geometry.
type KeepoutCells = (MapGeometry, Vec<usize>);

impl Planner {
    /// This planner treating the occupied cells of `mask` as walls in every map it takes.
    pub fn with_keepout(mut self, mask: KeepoutMask) -> Self {
        self.keepout = Some((mask, None));
        self
    }

    /// Marks the keepout cells of `map` occupied; the cells are found once per map geometry.
    fn apply_keepout(&mut self, map: &mut GridMap) {
        let Some((mask, cached)) = &mut self.keepout else {
            return;
        };
        let geometry = (
            map.width,
            map.height,
            map.resolution,
            map.origin_x,
            map.origin_y,
        );
        if cached.as_ref().is_none_or(|(g, _)| *g != geometry) {
            *cached = Some((geometry, mask.cells_in(map)));
        }
        let (_, cells) = cached.as_ref().expect("just filled");
        for &k in cells {
            map.cells[k] = shared_types::msg::CELL_MAX;
        }
    }

    /// A planner with no map, pose or goal yet.
    pub fn new(cfg: PlannerConfig) -> Self {
        Self {
            cfg,
            cspace: None,
            generation: 0,
            map_version: None,
            pose: None,
            goal: None,
            cache: None,
            last_plan_ns: None,
            last_path: None,
            corridor: Corridor::default(),
            pending: None,
            stats: PlannerStats::default(),
            keepout: None,
        }
    }

    /// The configuration space in use, if a map has arrived.
    pub fn cspace(&self) -> Option<&ConfigSpace> {
        self.cspace.as_ref()
    }

    /// The active goal.
    pub fn goal(&self) -> Option<ActiveGoal> {
        self.goal
    }

    /// The latest pose.
    pub fn pose(&self) -> Option<[f64; 2]> {
        self.pose
    }

    /// The configuration.
    pub fn config(&self) -> &PlannerConfig {
        &self.cfg
    }

    /// The index of the path segment nearest to the latest pose: where the path ahead begins.
    fn segment_ahead(&self) -> usize {
        match (&self.last_path, self.pose) {
            (Some(p), Some(q)) => path::nearest_on(&p.points, q).map_or(0, |(_, k)| k),
            _ => 0,
        }
    }

    /// Builds the configuration space of `map`, a new generation.
    fn build(&mut self, map: &GridMap) {
        let cs = ConfigSpace::build(map, self.cfg.robot_radius_m, self.cfg.unknown_is_obstacle);
        self.generation += 1;
        self.stats.cspace_builds += 1;
        if let Some(p) = self
            .last_path
            .as_ref()
            .filter(|p| p.status == PathStatus::Ok)
        {
            self.corridor = cs.corridor(&p.points);
        }
        self.cspace = Some(cs);
    }

    /// Takes a new map (a static map file or a grid message copied to the heap). Returns true
    /// when the path ahead of the chair crosses a cell the new map blocks, so the caller
    /// replans now.
    ///
    /// A map of the geometry in use is checked against the path's [`Corridor`] only (a few
    /// thousand cells) and kept for the next plan; the configuration space is rebuilt (a
    /// distance transform of the whole floor, ~100 ms at 1.7 M cells) only when the map
    /// blocks the path or a plan needs the newer map. The mapper publishes twice a second,
    /// and in a lived-in building nearly every grid moves some cells.
    pub fn on_map(&mut self, mut map: GridMap, version: u64) -> bool {
        if self.map_version == Some(version) && self.cspace.is_some() {
            return false;
        }
        self.apply_keepout(&mut map);
        self.map_version = Some(version);
        let has_path = self.goal.is_some()
            && self
                .last_path
                .as_ref()
                .is_some_and(|p| p.status == PathStatus::Ok);
        let same_geometry = self.cspace.as_ref().is_some_and(|cs| {
            let g = &cs.grid;
            (g.width, g.height, g.resolution, g.origin_x, g.origin_y)
                == (
                    map.width,
                    map.height,
                    map.resolution,
                    map.origin_x,
                    map.origin_y,
                )
        });
        if !same_geometry {
            self.pending = None;
            self.build(&map);
            let ahead = self.segment_ahead();
            let blocked = has_path
                && self.last_path.as_ref().is_some_and(|p| {
                    !path::is_safe(
                        self.cspace.as_ref().expect("just built"),
                        &p.points[ahead..],
                    )
                });
            if blocked {
                self.stats.blocked_replans += 1;
            }
            return blocked;
        }
        let unknown = self.cfg.unknown_is_obstacle;
        let blocked = has_path
            && self
                .corridor
                .blocked_in(&map, unknown, self.segment_ahead());
        if blocked {
            self.pending = None;
            self.build(&map);
            self.stats.blocked_replans += 1;
        } else {
            self.pending = Some(map);
            self.stats.clear_grids += 1;
        }
        blocked
    }

    /// Takes a grid message; skips the copy when its version is the one already in use.
    pub fn on_grid(&mut self, grid: &OccupancyGrid) -> bool {
        if self.map_version == Some(grid.version) && self.cspace.is_some() {
            return false;
        }
        match GridMap::from_msg(grid) {
            Ok(map) => self.on_map(map, grid.version),
            // A malformed grid is not a map: the one in use stays.
            Err(_) => false,
        }
    }

    /// Takes the latest pose (map frame, metres). Returns true when the chair is farther than
    /// `off_path_m` from the current path, so the caller replans from where it is.
    pub fn on_pose(&mut self, x: f64, y: f64) -> bool {
        if !(x.is_finite() && y.is_finite()) {
            return false;
        }
        self.pose = Some([x, y]);
        let off = self.cfg.off_path_m;
        let off_path = off > 0.0
            && self.goal.is_some()
            && self
                .last_path
                .as_ref()
                .filter(|p| p.status == PathStatus::Ok)
                .and_then(|p| path::nearest_on(&p.points, [x, y]))
                .is_some_and(|(d, _)| d > off);
        if off_path {
            self.stats.off_path_replans += 1;
        }
        off_path
    }

    /// Takes a goal message.
    pub fn on_goal(&mut self, goal: &Goal) -> GoalAction {
        if goal.cancel != 0 {
            self.goal = None;
            self.last_path = None;
            return GoalAction::Cancelled;
        }
        if !(goal.x.is_finite() && goal.y.is_finite()) {
            self.goal = None;
            self.last_path = None;
            self.stats.refused_goals += 1;
            return GoalAction::Refused;
        }
        let g = ActiveGoal {
            goal_id: goal.goal_id,
            x: goal.x,
            y: goal.y,
        };
        if self.goal == Some(g) {
            return GoalAction::Unchanged;
        }
        self.goal = Some(g);
        self.last_path = None;
        GoalAction::Accepted
    }

    /// Whether a replan is due at `now_ns` without new input: the goal has no path yet and
    /// `retry_period_s` has passed, or the optional `replan_period_s` clock ran out.
    pub fn replan_due(&self, now_ns: u64) -> bool {
        if self.goal.is_none() {
            return false;
        }
        let Some(t) = self.last_plan_ns else {
            return true;
        };
        let since = now_ns.saturating_sub(t) as f64 * 1e-9;
        let failed = self
            .last_path
            .as_ref()
            .is_none_or(|p| p.status != PathStatus::Ok);
        let retry = self.cfg.retry_period_s;
        let period = self.cfg.replan_period_s;
        failed && retry > 0.0 && since >= retry || period > 0.0 && since >= period
    }

    /// Plans for the active goal from the latest pose. `None` when there is no goal, or no pose
    /// yet (the plan follows when the first pose arrives).
    pub fn plan(&mut self, now_ns: u64) -> Option<PlanOutcome> {
        match self.plan_unless(now_ns, &|| false) {
            Planning::Done(out) => Some(out),
            _ => None,
        }
    }

    /// [`Planner::plan`], abandoned at the next multigrid cycle once `cancelled()` says so.
    pub fn plan_unless(&mut self, now_ns: u64, cancelled: &dyn Fn() -> bool) -> Planning {
        let Some(goal) = self.goal else {
            return Planning::NoGoal;
        };
        if self.cspace.is_none() {
            self.last_plan_ns = Some(now_ns);
            self.stats.failed_plans += 1;
            return Planning::Done(PlanOutcome::status_only(
                PathStatus::NoMap,
                [goal.x, goal.y],
            ));
        }
        let Some(start) = self.pose else {
            return Planning::WaitingForPose;
        };
        // Plan on the newest map; rebuild only if its obstacles differ from the space's.
        if let Some(m) = self.pending.take() {
            let unknown = self.cfg.unknown_is_obstacle;
            if !self
                .cspace
                .as_ref()
                .is_some_and(|cs| cs.same_obstacles(&m, unknown))
            {
                self.build(&m);
            }
        }
        let cs = self.cspace.as_ref().expect("a map has arrived");
        let Some(out) = plan_path_unless(
            cs,
            self.generation,
            start,
            [goal.x, goal.y],
            &self.cfg,
            &mut self.cache,
            cancelled,
        ) else {
            self.stats.superseded_solves += 1;
            return Planning::Superseded;
        };
        self.last_plan_ns = Some(now_ns);
        if !out.reused_field && out.sweeps > 0 || out.solve_ms > 0.0 {
            if out.warm_started {
                self.stats.warm_solves += 1;
            } else {
                self.stats.cold_solves += 1;
            }
            self.stats.last_sweeps = out.sweeps as u64;
            self.stats.last_solve_us = (out.solve_ms * 1e3) as u64;
        }
        if out.status != PathStatus::Ok {
            self.stats.failed_plans += 1;
            self.corridor = Corridor::default();
        } else {
            self.corridor = cs.corridor(&out.points);
        }
        self.last_path = Some(out.clone());
        Planning::Done(out)
    }

    /// Counts one published path.
    pub fn note_published(&mut self) {
        self.stats.published += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::msg::CELL_MAX;

    fn open_room() -> GridMap {
        let mut m = GridMap::unknown(80, 60, 0.05, 0.0, 0.0);
        m.cells.fill(0);
        m
    }

    fn goal(id: u64, x: f64, y: f64, cancel: u8) -> Goal {
        Goal {
            goal_id: id,
            x,
            y,
            cancel,
            ..Default::default()
        }
    }

    #[test]
    fn a_keepout_zone_is_a_wall_in_every_map_and_the_path_goes_round_it() {
        // A wall of keepout across the room's middle, x in [1.8, 2.2), open for y above 2.4.
        let mut mask = GridMap::unknown(40, 30, 0.1, 0.0, 0.0);
        mask.cells.fill(0);
        for j in 0..24 {
            for i in 18..22 {
                let k = mask.index(i, j);
                mask.cells[k] = CELL_MAX;
            }
        }
        let keepout = KeepoutMask::new(mask);
        let mut p = Planner::new(PlannerConfig::default()).with_keepout(keepout);
        p.on_pose(1.0, 0.5);
        assert_eq!(p.on_goal(&goal(1, 3.0, 0.5, 0)), GoalAction::Accepted);
        p.on_map(open_room(), 1);
        let cs = p.cspace().unwrap();
        let (i, j) = cs.grid.cell_of(2.0, 0.5).unwrap();
        assert!(
            GridMap::is_occupied_value(cs.grid.get(i, j)),
            "keepout not a wall"
        );
        let out = p.plan(0).expect("a plan");
        assert_eq!(out.status, PathStatus::Ok);
        // Round the zone: over its end at y = 2.4, never through it.
        let top = out.points.iter().map(|q| q[1]).fold(f64::MIN, f64::max);
        assert!(
            top > 2.4,
            "the path does not go round the keepout zone (top y {top:.2})"
        );
        for q in &out.points {
            assert!(
                !(1.8..2.2).contains(&q[0]) || q[1] > 2.4,
                "path point {q:?} in the zone"
            );
        }
        // A later map of the same geometry gets the same cells.
        p.on_map(open_room(), 2);
        let cs = p.cspace().unwrap();
        assert!(GridMap::is_occupied_value(cs.grid.get(i, j)));
    }

    #[test]
    fn replanning_follows_goals_map_changes_and_the_chair_not_a_clock() {
        const S: u64 = 1_000_000_000;
        let mut p = Planner::new(PlannerConfig::default());
        assert_eq!(p.on_goal(&goal(1, 3.0, 1.5, 0)), GoalAction::Accepted);
        // No map yet: no_map, retried after retry_period_s (2 s).
        assert!(!p.on_pose(0.8, 1.5));
        assert_eq!(p.plan(0).unwrap().status, PathStatus::NoMap);
        assert!(!p.replan_due(S) && p.replan_due(2 * S + 1));
        let map = open_room();
        assert!(!p.on_map(map.clone(), 1));
        let out = p.plan(3 * S).unwrap();
        assert_eq!(out.status, PathStatus::Ok);
        // A good path is kept: no clock replans it.
        assert!(!p.replan_due(3 * S + 600 * S));
        // A new grid version with the same obstacles changes nothing.
        assert!(!p.on_map(map.clone(), 2));
        assert_eq!(p.stats.clear_grids, 1);
        assert_eq!(
            p.stats.cspace_builds, 1,
            "a grid that blocks nothing builds nothing"
        );
        // The chair 0.3 m off the path: kept; 0.7 m off (more than off_path_m): replan.
        assert!(!p.on_pose(1.5, 1.8));
        assert!(p.on_pose(1.5, 2.2));
        assert_eq!(p.stats.off_path_replans, 1);
        let out = p.plan(4 * S).unwrap();
        assert_eq!(out.status, PathStatus::Ok);
        assert!(out.reused_field, "same map, same goal: no solve");
        // The chair 70 % of the way along; a box on the path 10 % along (behind it) blocks
        // nothing ahead, the same box 90 % along does.
        let at = |f: f64| out.points[((out.points.len() - 1) as f64 * f) as usize];
        let [x, y] = at(0.7);
        assert!(!p.on_pose(x, y));
        let boxed = |c: [f64; 2]| {
            let mut m = map.clone();
            let (i, j) = m.cell_of(c[0], c[1]).unwrap();
            let k = m.index(i, j);
            m.cells[k] = CELL_MAX;
            m
        };
        let behind = boxed(at(0.1));
        assert!(!p.on_map(behind.clone(), 3), "an obstacle behind the chair");
        let mut ahead = Planner::new(PlannerConfig::default());
        ahead.on_goal(&goal(1, 3.0, 1.5, 0));
        ahead.on_map(map.clone(), 1);
        ahead.on_pose(0.8, 1.5);
        let first = ahead.plan(0).unwrap().points;
        ahead.on_pose(first[0][0], first[0][1]);
        let late = first[((first.len() - 1) as f64 * 0.9) as usize];
        let mut m = map.clone();
        let (i, j) = m.cell_of(late[0], late[1]).unwrap();
        let k = m.index(i, j);
        m.cells[k] = CELL_MAX;
        assert!(ahead.on_map(m, 2), "an obstacle on the path ahead");
        // A wall across the room ahead blocks the path: replan now, and it is unreachable.
        let mut walled = behind.clone();
        for j in 0..60 {
            let k = walled.index(40, j);
            walled.cells[k] = CELL_MAX;
        }
        assert!(!p.on_pose(1.5, 2.2), "back at the path's start");
        assert!(p.on_map(walled.clone(), 4));
        assert_eq!(p.stats.blocked_replans, 1);
        let out = p.plan(5 * S).unwrap();
        assert_eq!(out.status, PathStatus::Unreachable);
        assert_eq!(out.sweeps, 0, "the flood fill tells, no solve");
        // A goal without a path is retried.
        assert!(!p.replan_due(6 * S) && p.replan_due(7 * S + 1));
        // The same version again is skipped.
        assert!(!p.on_map(walled.clone(), 4));
        assert_eq!(
            p.on_goal(&goal(2, f64::INFINITY, 0.0, 0)),
            GoalAction::Refused
        );
        assert_eq!(p.stats.refused_goals, 1);
        assert!(p.plan(8 * S).is_none(), "no goal after a refusal");
        assert_eq!(p.on_goal(&goal(3, 1.0, 1.0, 0)), GoalAction::Accepted);
        assert_eq!(p.on_goal(&goal(3, 1.0, 1.0, 0)), GoalAction::Unchanged);
        assert_eq!(p.on_goal(&goal(3, 0.0, 0.0, 1)), GoalAction::Cancelled);
        assert!(p.goal().is_none() && !p.replan_due(u64::MAX));
    }

    #[test]
    fn the_optional_clock_still_replans_when_set() {
        let mut p = Planner::new(PlannerConfig {
            replan_period_s: 1.0,
            ..Default::default()
        });
        p.on_goal(&goal(1, 3.0, 1.5, 0));
        p.on_pose(0.8, 1.5);
        p.on_map(open_room(), 1);
        assert_eq!(p.plan(0).unwrap().status, PathStatus::Ok);
        assert!(!p.replan_due(500_000_000) && p.replan_due(1_000_000_001));
    }
}
