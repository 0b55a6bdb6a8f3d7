//! `wheelchair-planner`: plans paths on the harmonic potential of the dilated configuration
//! space. Thin wiring; the algorithms live in the library (see its crate doc).

use clap::{Parser, Subcommand};
use shared_types::map::{GridMap, MapError};
use shared_types::msg::{Header, PathStatus, ServiceState};
use shared_types::time::monotonic_ns;
use shared_types::{topics, Path as PathMsg};
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::{Duration, Instant};
use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::planner::{plan_path, PlanOutcome, PlannerConfig};
use wheelchair_planner::render;
use wheelchair_planner::worker::PlanWorker;
use wheelchair_runtime::config::load_section;
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, UsageError, Wake};

const SERVICE: &str = "planner";

/// Path planner: harmonic potential (Laplace, seed alg. 5.1) on the dilated configuration
/// space, solved by multigrid in scaled log space, path by gradient ascent.
#[derive(Parser)]
#[command(name = "wheelchair-planner", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Subscribe to grid, pose and goal; publish a Path (with a status) for every outcome.
    Run {
        /// Config file with a [planner] section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file: exit 0, or 2 with one line naming the file and key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
    /// Plan once on a map file and print the outcome.
    Plan {
        /// map_server YAML file.
        #[arg(long)]
        map: PathBuf,
        /// Start X,Y in metres (map frame).
        #[arg(long, value_parser = parse_xy, allow_hyphen_values = true)]
        start: [f64; 2],
        /// Goal X,Y in metres (map frame).
        #[arg(long, value_parser = parse_xy, allow_hyphen_values = true)]
        goal: [f64; 2],
        /// Config file with a [planner] section (robot radius, solver and path settings).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Print {"status", "length_m", "min_clearance_m", "iterations", "solve_ms", ...} as JSON.
        #[arg(long)]
        json: bool,
        /// Also draw map, configuration space, potential and path into this PNG.
        #[arg(long)]
        png: Option<PathBuf>,
        /// Pixels per cell in the PNG.
        #[arg(long, default_value_t = 2)]
        scale: u32,
    },
}

fn parse_xy(s: &str) -> Result<[f64; 2], String> {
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

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The planner solves again and again on maps of one size: keep the solver's memory.
    wheelchair_planner::harmonic::keep_freed_memory();
    exit_code("wheelchair-planner", dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Run { config } => run(load_config(config.as_deref())?),
        Cmd::CheckConfig { config } => {
            load_config(Some(&config))?;
            println!("{}: [planner] ok", config.display());
            Ok(())
        }
        Cmd::Plan {
            map,
            start,
            goal,
            config,
            json,
            png,
            scale,
        } => plan_offline(
            &map,
            start,
            goal,
            load_config(config.as_deref())?,
            json,
            png.as_deref(),
            scale,
        ),
    }
}

fn load_config(path: Option<&Path>) -> anyhow::Result<PlannerConfig> {
    let cfg: PlannerConfig = load_section(path, SERVICE)?;
    cfg.validate().map_err(|e| {
        let file = path.map_or("<defaults>".to_string(), |p| p.display().to_string());
        UsageError(format!("config {file}: [planner] {e}"))
    })?;
    Ok(cfg)
}

fn plan_offline(
    map_path: &Path,
    start: [f64; 2],
    goal: [f64; 2],
    cfg: PlannerConfig,
    json: bool,
    png: Option<&Path>,
    scale: u32,
) -> anyhow::Result<()> {
    let map = GridMap::load_yaml(map_path).map_err(|e| UsageError(e.to_string()))?;
    let t0 = Instant::now();
    let cs = ConfigSpace::build(&map, cfg.robot_radius_m, cfg.unknown_is_obstacle);
    let cspace_ms = t0.elapsed().as_secs_f64() * 1e3;
    let mut cache = None;
    let out = plan_path(&cs, 1, start, goal, &cfg, &mut cache);
    let clearance = if out.status == PathStatus::Ok {
        Some(cs.min_clearance_along(&out.points, 10.0))
    } else {
        None
    };
    if json {
        let v = serde_json::json!({
            "status": out.status.name(),
            "length_m": out.length_m,
            "min_clearance_m": clearance,
            "iterations": out.sweeps,
            "cycles": out.cycles,
            "solve_ms": out.solve_ms,
            "converged": out.converged,
            "waypoints": out.points.len(),
            "cspace_ms": cspace_ms,
            "robot_radius_m": cfg.robot_radius_m,
        });
        println!("{v}");
    } else {
        println!(
            "{}: {} waypoints, {:.2} m, min clearance {}, {} sweeps in {:.1} ms",
            out.status.name(),
            out.points.len(),
            out.length_m,
            clearance.map_or("-".to_string(), |c| format!("{c:.3} m")),
            out.sweeps,
            out.solve_ms
        );
    }
    if let Some(png) = png {
        render::write_png(
            png,
            &map,
            &cs,
            cache.as_ref().map(|c| &c.potential),
            &out.points,
            scale,
        )?;
    }
    Ok(())
}

/// Writes an outcome into the loaned Path sample.
fn fill_path(msg: &mut PathMsg, out: &PlanOutcome, goal_id: u64) {
    let n = if out.status == PathStatus::Ok {
        out.points.len().min(msg.points.len())
    } else {
        0
    };
    msg.status = out.status as u8;
    msg._pad = [0; 3];
    msg.count = n as u32;
    msg.goal_id = goal_id;
    msg.goal_x = out.goal[0];
    msg.goal_y = out.goal[1];
    msg.points[..n].copy_from_slice(&out.points[..n]);
}

fn run(cfg: PlannerConfig) -> anyhow::Result<()> {
    let rt = Runtime::new(SERVICE)?;
    let grids = rt.subscriber(&topics::GRID)?;
    let poses = rt.subscriber(&topics::POSE)?;
    let goals = rt.subscriber(&topics::GOAL)?;
    let path_out = rt.publisher(&topics::PATH)?;
    // Solves and configuration-space builds run on the worker: this loop only copies inputs
    // over and publishes, so Health goes out every period on any map size.
    let worker = PlanWorker::spawn(cfg)?;
    let mut origin: Option<Header> = None;
    let mut grid_version: Option<u64> = None;
    let mut bad_grids = 0u64;
    rt.set_text("no goal");
    rt.run(
        Cycle::every(Duration::from_millis(100))
            .input(&goals, None)
            .input(&grids, None)
            .input(&poses, None),
        |_wake: Wake| {
            if let Some(g) = grids.latest()? {
                if grid_version != Some(g.version) {
                    grid_version = Some(g.version);
                    match GridMap::from_msg(&g) {
                        Ok(map) => worker.send_map(map, g.version),
                        // A blank start: no map to plan on yet (goals are refused as such).
                        Err(MapError::Empty) => {}
                        Err(e) => {
                            bad_grids += 1;
                            tracing::warn!(version = g.version, "{e}");
                        }
                    }
                }
            }
            if let Some(p) = poses.latest()? {
                worker.send_pose(p.x, p.y);
                origin = Some(*p.header());
            }
            while let Some(g) = goals.take()? {
                worker.send_goal(*g);
            }
            let now = monotonic_ns();
            for r in worker.reports()? {
                publish(&path_out, origin.as_ref(), now, &r.outcome, r.goal_id)?;
            }
            let st = worker.state();
            for (i, v) in st.stats.counters().into_iter().enumerate() {
                rt.set_counter(i, v);
            }
            rt.set_text(&st.text);
            rt.set_errors(grids.errors() + poses.errors() + goals.errors() + bad_grids);
            rt.set_state(if st.has_map {
                ServiceState::Running
            } else {
                ServiceState::Degraded
            });
            Ok(Flow::Continue)
        },
    )
}

fn publish(
    out_pub: &wheelchair_runtime::Publisher<PathMsg>,
    origin: Option<&Header>,
    now: u64,
    out: &PlanOutcome,
    goal_id: u64,
) -> anyhow::Result<()> {
    out_pub.publish(origin, now, |m| fill_path(m, out, goal_id))
}
