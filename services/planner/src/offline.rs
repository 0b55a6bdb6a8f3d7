//! The offline `plan` command: one request on a map file, with the same configuration space,
//! solver and path extraction as the live planner, reported as one JSON object or one line,
//! and optionally drawn into a PNG.

use crate::config::PlannerConfig;
use crate::cspace::ConfigSpace;
use crate::planner::{plan_path, FieldCache, PlanOutcome};
use crate::render;
use shared_types::map::GridMap;
use shared_types::masks::KeepoutMask;
use shared_types::msg::PathStatus;
use std::path::{Path, PathBuf};
use std::time::Instant;
use wheelchair_runtime::UsageError;

/// Clearance along the path is measured up to this distance, metres (beyond it a path is clear
/// enough that the exact figure says nothing).
const CLEARANCE_CAP_M: f64 = 10.0;

/// Plan once on a map file and print the outcome.
#[derive(Debug, Clone, clap::Args)]
pub struct PlanCommand {
    /// map_server YAML file.
    #[arg(long)]
    pub map: PathBuf,
    /// Start X,Y in metres (map frame).
    #[arg(long, value_parser = parse_xy, allow_hyphen_values = true)]
    pub start: [f64; 2],
    /// Goal X,Y in metres (map frame).
    #[arg(long, value_parser = parse_xy, allow_hyphen_values = true)]
    pub goal: [f64; 2],
    /// Config file with a [planner] section (robot radius, solver and path settings).
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Print {"status", "length_m", "min_clearance_m", "iterations", "solve_ms", ...} as JSON.
    #[arg(long)]
    pub json: bool,
    /// Also draw map, configuration space, potential and path into this PNG.
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Pixels per cell in the PNG.
    #[arg(long, default_value_t = 2)]
    pub scale: u32,
    /// A keepout mask (map_server YAML; occupied = never enter) applied to the map; default the
    /// config's `keepout_mask`.
    #[arg(long, value_name = "MASK.yaml")]
    pub keepout_mask: Option<PathBuf>,
}

impl PlanCommand {
    /// Loads the config and the map, plans, draws the PNG when asked and returns the text to
    /// print. A bad config, an unreadable map or a bad argument is a usage error (exit code 2);
    /// a goal without a path is an outcome, not an error.
    pub fn run(&self) -> anyhow::Result<String> {
        let cfg = PlannerConfig::load(self.config.as_deref())?;
        let mut map = GridMap::load_yaml(&self.map).map_err(|e| UsageError(e.to_string()))?;
        let keepout = match &self.keepout_mask {
            Some(p) => {
                Some(KeepoutMask::load(p).map_err(|e| UsageError(format!("--keepout-mask: {e}")))?)
            }
            None => cfg.load_keepout(self.config.as_deref())?,
        };
        if let Some(k) = &keepout {
            k.apply(&mut map);
        }
        let plan = OfflinePlan::on_map(map, self.start, self.goal, &cfg);
        if let Some(png) = &self.png {
            plan.write_png(png, self.scale)?;
        }
        Ok(if self.json {
            plan.json(&cfg).to_string()
        } else {
            plan.summary_line()
        })
    }
}

/// Parses `X,Y` (metres, spaces around either number allowed) for `--start` and `--goal`.
pub fn parse_xy(s: &str) -> Result<[f64; 2], String> {
    let parts: Vec<&str> = s.split(',').collect();
    if parts.len() != 2 {
        return Err(format!("{s:?}: expected X,Y"));
    }
    let x: f64 = parts[0]
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: X is not a number"))?;
    let y: f64 = parts[1]
        .trim()
        .parse()
        .map_err(|_| format!("{s:?}: Y is not a number"))?;
    Ok([x, y])
}

/// One offline request and what it produced: the map, its configuration space, the outcome,
/// the solved field (for the PNG) and the figures the report prints.
pub struct OfflinePlan {
    /// The map planned on.
    pub map: GridMap,
    /// Its configuration space (obstacles dilated by the robot radius).
    pub cspace: ConfigSpace,
    /// Wall time of the configuration-space build, milliseconds.
    pub cspace_ms: f64,
    /// The planner's outcome.
    pub outcome: PlanOutcome,
    /// The solved field, when a solve ran.
    pub cache: Option<FieldCache>,
    /// Smallest clearance along the path, metres (capped at [`CLEARANCE_CAP_M`]); only for a
    /// path that was found.
    pub min_clearance_m: Option<f64>,
}

impl OfflinePlan {
    /// Builds the configuration space of `map` for `cfg` and plans from `start` to `goal`.
    pub fn on_map(map: GridMap, start: [f64; 2], goal: [f64; 2], cfg: &PlannerConfig) -> Self {
        let t0 = Instant::now();
        let cspace = ConfigSpace::build(&map, cfg.robot_radius_m, cfg.unknown_is_obstacle);
        let cspace_ms = t0.elapsed().as_secs_f64() * 1e3;
        let mut cache = None;
        let outcome = plan_path(&cspace, 1, start, goal, cfg, &mut cache);
        let min_clearance_m = (outcome.status == PathStatus::Ok)
            .then(|| cspace.min_clearance_along(&outcome.points, CLEARANCE_CAP_M));
        Self {
            map,
            cspace,
            cspace_ms,
            outcome,
            cache,
            min_clearance_m,
        }
    }

    /// The `--json` report (`min_clearance_m` is null without a path).
    pub fn json(&self, cfg: &PlannerConfig) -> serde_json::Value {
        let out = &self.outcome;
        serde_json::json!({
            "status": out.status.name(),
            "length_m": out.length_m,
            "min_clearance_m": self.min_clearance_m,
            "iterations": out.sweeps,
            "cycles": out.cycles,
            "solve_ms": out.solve_ms,
            "converged": out.converged,
            "waypoints": out.points.len(),
            "cspace_ms": self.cspace_ms,
            "robot_radius_m": cfg.robot_radius_m,
        })
    }

    /// The one-line report: status, waypoints, length, clearance (`-` without a path), sweeps
    /// and solve time.
    pub fn summary_line(&self) -> String {
        let out = &self.outcome;
        format!(
            "{}: {} waypoints, {:.2} m, min clearance {}, {} sweeps in {:.1} ms",
            out.status.name(),
            out.points.len(),
            out.length_m,
            self.min_clearance_m
                .map_or("-".to_string(), |c| format!("{c:.3} m")),
            out.sweeps,
            out.solve_ms
        )
    }

    /// Draws map, configuration space, potential (when solved) and path into a PNG at `png`,
    /// `scale` pixels per cell.
    pub fn write_png(&self, png: &Path, scale: u32) -> Result<(), render::RenderError> {
        render::write_png(
            png,
            &self.map,
            &self.cspace,
            self.cache.as_ref().map(|c| &c.potential),
            &self.outcome.points,
            scale,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::corridor;
    use clap::Parser;

    #[derive(Parser)]
    struct Cli {
        #[command(flatten)]
        plan: PlanCommand,
    }

    #[test]
    fn xy_takes_two_numbers_and_names_the_bad_one() {
        assert_eq!(parse_xy("-2,-0.5"), Ok([-2.0, -0.5]));
        assert_eq!(parse_xy(" 1.5 , 3 "), Ok([1.5, 3.0]));
        assert!(parse_xy("1").unwrap_err().contains("expected X,Y"));
        assert!(parse_xy("1,2,3").unwrap_err().contains("expected X,Y"));
        assert!(parse_xy("a,2").unwrap_err().contains("X is not a number"));
        assert!(parse_xy("1,b").unwrap_err().contains("Y is not a number"));
    }

    #[test]
    fn negative_coordinates_parse_as_values_not_flags() {
        let c = Cli::try_parse_from([
            "plan", "--map", "m.yaml", "--start", "-2,-0.5", "--goal", "-1,3",
        ])
        .unwrap();
        assert_eq!((c.plan.start, c.plan.goal), ([-2.0, -0.5], [-1.0, 3.0]));
        assert_eq!(c.plan.scale, 2);
        assert!(!c.plan.json && c.plan.png.is_none() && c.plan.config.is_none());
    }

    /// Along a 1.5 m wide corridor the path is found, clears the robot radius and the reports
    /// say so; a goal inside the wall is an outcome with no clearance, reported as `-`.
    #[test]
    fn a_corridor_plan_reports_its_path_and_a_wall_goal_its_status() {
        let cfg = PlannerConfig::default();
        // Free interior: x 0.1 .. 5.1 m, y 0.1 .. 1.6 m (5 cm cells, 2-cell walls).
        let plan = OfflinePlan::on_map(corridor(100, 30), [0.6, 0.85], [4.6, 0.85], &cfg);
        assert_eq!(plan.outcome.status, PathStatus::Ok);
        let v = plan.json(&cfg);
        assert_eq!(v["status"], "ok");
        let len = v["length_m"].as_f64().unwrap();
        assert!((3.9..4.3).contains(&len), "{len}");
        assert!(v["min_clearance_m"].as_f64().unwrap() >= cfg.robot_radius_m);
        assert!(v["iterations"].as_u64().unwrap() > 0);
        assert_eq!(v["robot_radius_m"], 0.2);
        let line = plan.summary_line();
        assert!(
            line.starts_with("ok: ") && line.contains(" m, min clearance 0."),
            "{line}"
        );

        // In the wall, farther from free space than the goal may snap.
        let cfg = PlannerConfig {
            goal_snap_m: 0.05,
            ..cfg
        };
        let wall = OfflinePlan::on_map(corridor(100, 30), [0.6, 0.85], [4.6, 0.02], &cfg);
        assert_eq!(wall.outcome.status, PathStatus::GoalInObstacle);
        assert!(wall.min_clearance_m.is_none());
        assert!(wall.json(&cfg)["min_clearance_m"].is_null());
        let line = wall.summary_line();
        assert!(line.starts_with("goal_in_obstacle: 0 waypoints"), "{line}");
        assert!(line.contains("min clearance -,"), "{line}");
    }

    #[test]
    fn an_unreadable_map_is_a_usage_error() {
        let cmd = Cli::try_parse_from([
            "plan",
            "--map",
            "/nonexistent/map.yaml",
            "--start",
            "0,0",
            "--goal",
            "1,1",
        ])
        .unwrap()
        .plan;
        let err = cmd.run().unwrap_err();
        assert!(err.is::<UsageError>(), "{err:#}");
        assert!(err.to_string().contains("/nonexistent/map.yaml"), "{err:#}");
    }
}
