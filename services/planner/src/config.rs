//! The `[planner]` section of the service configuration: every key with its unit and default
//! (the fragment `config.toml` shows the same), its ranges, and the solver and path settings
//! it implies.

use crate::harmonic::SolverConfig;
use crate::path::PathConfig;
use serde::Deserialize;
use shared_types::masks::KeepoutMask;
use std::path::Path;
use wheelchair_runtime::cli::load_checked;

/// The config file section this service reads.
pub const SECTION: &str = "planner";

/// The `[planner]` section of the service configuration. Every key is optional.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct PlannerConfig {
    /// Robot radius the obstacles are dilated by, metres (default 0.20, the seed's dilation).
    pub robot_radius_m: f64,
    /// Whether never-observed (and undecided) cells count as obstacles (default true).
    pub unknown_is_obstacle: bool,
    /// Periodic replanning while a goal is active, seconds (default 0: off). A path is kept
    /// until a new grid blocks the part ahead of the chair, the goal changes or the chair
    /// leaves the path (`off_path_m`); replanning on a clock only spends CPU on the same answer.
    pub replan_period_s: f64,
    /// A goal that got no path (unreachable, start in an obstacle, no map yet) is planned again
    /// this often on the newest map, seconds (default 2.0; 0 = only on a new goal or grid
    /// change). The first grids of a run may still be settling.
    pub retry_period_s: f64,
    /// The chair farther than this from its path (localization jump, a detour round a person)
    /// starts a replan from where it is, metres (default 0.5; 0 = off).
    pub off_path_m: f64,
    /// Relaxation factor of the multigrid's fine-level Gauss-Seidel smoother, 0 < ω < 2; 0
    /// means 1 (plain Gauss-Seidel, what a multigrid smoother wants). Default 0. (The key
    /// keeps its old name, from when the solver was SOR, so existing configs stay valid.)
    pub sor_omega: f64,
    /// Largest relative residual of eq. 5.5, max |¼Σψ_j - ψ_i| / ψ_i over all free cells,
    /// accepted as converged (default 1e-3: paths agree with those of a converged field to
    /// within 4 mm on every measured case; 1e-2 moves them by up to half a cell; README). The
    /// solver's f32 field cannot go below about 2e-7: values under 1e-6 end at `max_sweeps`.
    pub tolerance: f64,
    /// Cap on fine-level sweeps per solve, 3 per multigrid cycle (default 400, ~130 cycles;
    /// a 60 m x 50 m floor converges in about 100 sweeps). A solve that hits it publishes
    /// its field anyway; paths are still checked cell by cell before they are published.
    pub max_sweeps: u32,
    /// Threads of a harmonic solve, 1 or 2 (default 1). Two overlap independent parts of the
    /// setup and of every fold-in (same field to the bit); on the 2-core build machine they
    /// take ~10-20 % off a solve (README), but they compete with the other services for the
    /// second core.
    pub solver_threads: u32,
    /// Gradient-ascent step, cells (default 0.5).
    pub step_cells: f64,
    /// Waypoint spacing of the published path, metres (default 0.10; raised automatically when
    /// the path would exceed the message's 4096 waypoints).
    pub waypoint_spacing_m: f64,
    /// Smoothing passes (default 20).
    pub smoothing_passes: u32,
    /// Smoothing step towards the neighbours' midpoint, 0..1 (default 0.5).
    pub smoothing_weight: f64,
    /// A goal inside the dilation zone (not in an obstacle cell) moves to the nearest free cell
    /// within this distance, metres (default 0.30; 0 refuses such goals).
    pub goal_snap_m: f64,
    /// A start inside the dilation zone (the chair drifted close to a wall) begins the path at
    /// the nearest free cell within this distance, metres (default 0.30).
    pub start_snap_m: f64,
    /// A keepout mask (nav2's costmap-filter format: a map_server YAML whose occupied cells the
    /// chair never enters), relative to the config file; its cells are walls to the planner,
    /// dilated like walls, so paths go round them. Default "": none.
    pub keepout_mask: String,
}

impl Default for PlannerConfig {
    fn default() -> Self {
        Self {
            keepout_mask: String::new(),
            robot_radius_m: 0.20,
            unknown_is_obstacle: true,
            replan_period_s: 0.0,
            retry_period_s: 2.0,
            off_path_m: 0.5,
            sor_omega: 0.0,
            tolerance: 1e-3,
            max_sweeps: 400,
            solver_threads: 1,
            step_cells: 0.5,
            waypoint_spacing_m: 0.10,
            smoothing_passes: 20,
            smoothing_weight: 0.5,
            goal_snap_m: 0.30,
            start_snap_m: 0.30,
        }
    }
}

/// A configuration value out of its range.
#[derive(Debug, thiserror::Error, PartialEq)]
#[error("key `{key}`: {reason}")]
pub struct ConfigError {
    /// The offending key.
    pub key: &'static str,
    /// What is wrong with it.
    pub reason: String,
}

impl PlannerConfig {
    /// Reads the `[planner]` section of the config at `path` (built-in defaults without one)
    /// and checks its ranges: an unknown key or a value out of range is a config error (exit
    /// code 2) that names the file and the key, for `run`, `check-config` and `plan` alike.
    pub fn load(path: Option<&Path>) -> Result<Self, wheelchair_runtime::config::ConfigError> {
        load_checked(path, SECTION, Self::validate)
    }

    /// The keepout mask `keepout_mask` names (relative to the config file at `config`), loaded;
    /// `None` when none is set. An unreadable mask is a config error naming the file.
    pub fn load_keepout(
        &self,
        config: Option<&Path>,
    ) -> Result<Option<KeepoutMask>, wheelchair_runtime::config::ConfigError> {
        if self.keepout_mask.is_empty() {
            return Ok(None);
        }
        let path = wheelchair_runtime::config::resolve(config, &self.keepout_mask);
        KeepoutMask::load(&path).map(Some).map_err(|e| {
            wheelchair_runtime::config::ConfigError(format!(
                "config {}: [{SECTION}] keepout_mask: {e}",
                wheelchair_runtime::cli::config_name(config)
            ))
        })
    }

    /// Checks ranges that serde cannot.
    pub fn validate(&self) -> Result<(), ConfigError> {
        let bad = |key, reason: &str| {
            Err(ConfigError {
                key,
                reason: reason.to_string(),
            })
        };
        if !(self.robot_radius_m.is_finite() && self.robot_radius_m >= 0.0) {
            return bad("robot_radius_m", "must be a finite distance >= 0");
        }
        if !(self.replan_period_s.is_finite() && self.replan_period_s >= 0.0) {
            return bad("replan_period_s", "must be >= 0");
        }
        if !(self.retry_period_s.is_finite() && self.retry_period_s >= 0.0) {
            return bad("retry_period_s", "must be >= 0");
        }
        if !(self.off_path_m.is_finite() && self.off_path_m >= 0.0) {
            return bad("off_path_m", "must be a finite distance >= 0");
        }
        if !(self.sor_omega == 0.0 || (self.sor_omega > 0.0 && self.sor_omega < 2.0)) {
            return bad("sor_omega", "must be 0 (automatic) or in (0, 2)");
        }
        // The fine level is f32: its relative residual bottoms out near 2e-7, so a tolerance
        // below 1e-6 could never be met (the solve would run to max_sweeps, unconverged).
        if !(self.tolerance >= 1e-6 && self.tolerance < 1.0) {
            return bad(
                "tolerance",
                "must be in [1e-6, 1) (the f32 field's floor is ~2e-7)",
            );
        }
        if self.max_sweeps == 0 {
            return bad("max_sweeps", "must be at least 1");
        }
        if !(1..=2).contains(&self.solver_threads) {
            return bad("solver_threads", "must be 1 or 2");
        }
        if !(self.step_cells > 0.0 && self.step_cells <= 1.0) {
            return bad("step_cells", "must be in (0, 1]");
        }
        if !(self.waypoint_spacing_m > 0.0 && self.waypoint_spacing_m.is_finite()) {
            return bad("waypoint_spacing_m", "must be > 0");
        }
        if !(0.0..=1.0).contains(&self.smoothing_weight) {
            return bad("smoothing_weight", "must be in [0, 1]");
        }
        if !(self.goal_snap_m >= 0.0 && self.goal_snap_m.is_finite()) {
            return bad("goal_snap_m", "must be >= 0");
        }
        if !(self.start_snap_m >= 0.0 && self.start_snap_m.is_finite()) {
            return bad("start_snap_m", "must be >= 0");
        }
        Ok(())
    }

    /// The solver settings this configuration implies.
    pub fn solver(&self) -> SolverConfig {
        SolverConfig {
            omega: self.sor_omega,
            tolerance: self.tolerance,
            max_sweeps: self.max_sweeps,
            threads: self.solver_threads,
            ..SolverConfig::default()
        }
    }

    /// The path-extraction settings this configuration implies.
    pub fn path(&self) -> PathConfig {
        PathConfig {
            step_cells: self.step_cells,
            spacing_m: self.waypoint_spacing_m,
            smoothing_passes: self.smoothing_passes,
            smoothing_weight: self.smoothing_weight,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_config_fragment_lists_every_key_with_its_default() {
        let text = include_str!("../config.toml");
        let cfg: PlannerConfig =
            wheelchair_runtime::config::parse_section(text, "planner").expect("fragment parses");
        assert_eq!(cfg, PlannerConfig::default());
        let keys = text
            .lines()
            .filter(|l| !l.trim_start().starts_with('#') && l.contains(" = "))
            .count();
        assert_eq!(keys, 16, "one line per field of PlannerConfig");
    }

    #[test]
    fn out_of_range_values_name_their_key() {
        let cfg = PlannerConfig {
            sor_omega: 2.0,
            ..Default::default()
        };
        assert_eq!(cfg.validate().unwrap_err().key, "sor_omega");
        let cfg = PlannerConfig {
            robot_radius_m: f64::NAN,
            ..Default::default()
        };
        assert_eq!(cfg.validate().unwrap_err().key, "robot_radius_m");
        let cfg = PlannerConfig {
            solver_threads: 3,
            ..Default::default()
        };
        assert_eq!(cfg.validate().unwrap_err().key, "solver_threads");
        // Below the f32 field's residual floor a solve could never converge.
        let cfg = PlannerConfig {
            tolerance: 1e-7,
            ..Default::default()
        };
        assert_eq!(cfg.validate().unwrap_err().key, "tolerance");
        let cfg = PlannerConfig {
            tolerance: 1e-6,
            ..Default::default()
        };
        assert!(cfg.validate().is_ok());
    }

    #[test]
    fn load_names_the_file_section_and_key_of_a_bad_value() {
        assert_eq!(PlannerConfig::load(None).unwrap(), PlannerConfig::default());
        let path = std::env::temp_dir().join(format!("planner-load-{}.toml", std::process::id()));
        std::fs::write(&path, "[planner]\nsor_omega = 2.5\n").unwrap();
        let err = PlannerConfig::load(Some(&path)).unwrap_err().to_string();
        std::fs::write(&path, "[planner]\nrobot_radius = 0.3\n").unwrap();
        let unknown = PlannerConfig::load(Some(&path)).unwrap_err().to_string();
        std::fs::write(&path, "[planner]\nrobot_radius_m = 0.3\n").unwrap();
        let ok = PlannerConfig::load(Some(&path));
        std::fs::remove_file(&path).unwrap();
        let file = path.display().to_string();
        assert!(
            err.contains(&file) && err.contains("[planner] key `sor_omega`"),
            "{err}"
        );
        assert!(
            unknown.contains(&file) && unknown.contains("robot_radius"),
            "{unknown}"
        );
        assert_eq!(ok.unwrap().robot_radius_m, 0.3);
    }
}
