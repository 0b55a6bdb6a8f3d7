//! The wheelchair's path planner: a harmonic potential field (seed ch. 5, algorithm 5.1) on the
//! configuration space dilated by the robot radius, and the path that climbs it.
//!
//! * [`cspace`] — obstacles (occupied cells, unknown ones when configured, the map border)
//!   dilated by an exact Euclidean disk from the shared distance transform. The margin is chosen
//!   so that every point of a free cell clears the robot radius from every obstacle square.
//! * [`harmonic`] — eq. 5.5 (four-neighbour average; obstacles φ = 1, goal φ = 0) solved for
//!   ψ = 1 - φ in scaled log space so the gradient survives at any distance; multigrid from a
//!   geodesic guess or from the previous solution (warm start), with Newton fold-ins of the
//!   solution into the guess, relative convergence test. The seed's plain iteration is kept as
//!   the benchmark baseline.
//! * [`multigrid`] — the aggregation multigrid (red-black Gauss-Seidel on the grid, Galerkin
//!   coarse graphs that never join cells across a wall, W-cycles, exact coarsest solve).
//! * [`pair`] — the solver's second thread, kept waiting between the passes it halves.
//! * [`path`] — gradient ascent of ln ψ with bilinear interpolation (guaranteed to terminate via
//!   a discrete fallback), resampling at a fixed spacing, smoothing that never leaves free cells.
//! * [`astar`] — 8-connected A* on the same configuration space, for comparison.
//! * [`planner`] — one request ([`planner::plan_path`] → [`shared_types::PathStatus`] and
//!   waypoints) and the replanning state machine [`planner::Planner`] (plan once per goal;
//!   replan when a new grid blocks the path ahead, the chair leaves the path or a goal without
//!   a path is retried), with the `[planner]` config section.
//! * [`worker`] — the thread that runs the state machine and every solve, so the service loop
//!   never waits for one; a newer goal supersedes a running solve at its next cycle.
//! * [`config`] — the `[planner]` section: keys, defaults, ranges, and its checked load.
//! * [`service`] — the service loop's decisions: which grids become maps, how an outcome
//!   fills a `Path` sample, the Health state.
//! * [`offline`] — the `plan` command: one request on a map file, as JSON or one line, and
//!   its PNG.
//! * [`render`] — PNG of map, configuration space, potential and path.
//! * [`synthetic`] — corridors, mazes and office floors for tests and benchmarks.
//!
//! Inputs: `grid` ([`shared_types::OccupancyGrid`], `version` skips unchanged grids), `pose`
//! (start), `goal` (`cancel = 1` → `no_goal`). Output: `path` ([`shared_types::Path`], written in
//! place, with a status for every outcome).
//!
//! Run: `wheelchair-planner run [--config FILE]`; offline:
//! `wheelchair-planner plan --map MAP.yaml --start X,Y --goal X,Y --json [--png OUT.png]`.

pub mod astar;
pub mod config;
pub mod cspace;
pub mod harmonic;
pub mod multigrid;
pub mod offline;
pub mod pair;
pub mod path;
pub mod planner;
pub mod render;
pub mod service;
pub mod synthetic;
pub mod worker;
