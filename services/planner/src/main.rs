//! `wheelchair-planner`: plans paths on the harmonic potential of the dilated configuration
//! space. Thin wiring; the algorithms and the loop's decisions live in the library (see its
//! crate doc).

use clap::{Parser, Subcommand};
use shared_types::map::GridMap;
use shared_types::masks::KeepoutMask;
use shared_types::msg::Header;
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_planner::config::{PlannerConfig, SECTION};
use wheelchair_planner::offline::PlanCommand;
use wheelchair_planner::service::{fill_path, service_state, GridIntake};
use wheelchair_planner::worker::PlanWorker;
use wheelchair_runtime::cli::{check_ok_line, ServiceCmd};
use wheelchair_runtime::{exit_code, Cycle, Flow, Runtime, Wake};

/// Path planner: harmonic potential (Laplace, seed alg. 5.1) on the dilated configuration
/// space, solved by multigrid in scaled log space, path by gradient ascent. `run` subscribes
/// to grid, pose and goal and publishes a Path (with a status) for every outcome.
#[derive(Parser)]
#[command(name = "wheelchair-planner", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// `run` on the topics (see the about) and `check-config` of a [planner] section.
    #[command(flatten)]
    Service(ServiceCmd),
    /// Plan once on a map file and print the outcome.
    Plan(PlanCommand),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    // The planner solves again and again on maps of one size: keep the solver's memory.
    wheelchair_planner::harmonic::keep_freed_memory();
    exit_code("wheelchair-planner", dispatch(cli))
}

fn dispatch(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Service(ServiceCmd::Run { config }) => {
            let cfg = PlannerConfig::load(config.as_deref())?;
            let keepout = cfg.load_keepout(config.as_deref())?;
            run(cfg, keepout)
        }
        Cmd::Service(ServiceCmd::CheckConfig { config }) => {
            PlannerConfig::load(Some(&config))?.load_keepout(Some(&config))?;
            println!("{}", check_ok_line(&config, SECTION, ""));
            Ok(())
        }
        Cmd::Plan(plan) => {
            println!("{}", plan.run()?);
            Ok(())
        }
    }
}

fn run(cfg: PlannerConfig, keepout: Option<KeepoutMask>) -> anyhow::Result<()> {
    let rt = Runtime::new(SECTION)?;
    let grids = rt.subscriber(&topics::GRID)?;
    let poses = rt.subscriber(&topics::POSE)?;
    let goals = rt.subscriber(&topics::GOAL)?;
    let path_out = rt.publisher(&topics::PATH)?;
    // Solves and configuration-space builds run on the worker: this loop only copies inputs
    // over and publishes, so Health goes out every period on any map size.
    let worker = PlanWorker::spawn_with(cfg, keepout)?;
    let mut origin: Option<Header> = None;
    let mut intake = GridIntake::default();
    rt.set_text("no goal");
    rt.run(
        Cycle::every(Duration::from_millis(100))
            .input(&goals, None)
            .input(&grids, None)
            .input(&poses, None),
        |_wake: Wake| {
            if let Some(g) = grids.latest()? {
                if let Some(map) = intake.accept(g.version, || GridMap::from_msg(&g)) {
                    worker.send_map(map, g.version);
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
                path_out.publish(origin.as_ref(), now, |m| {
                    fill_path(m, &r.outcome, r.goal_id)
                })?;
            }
            let st = worker.state();
            for (i, v) in st.stats.counters().into_iter().enumerate() {
                rt.set_counter(i, v);
            }
            rt.set_text(&st.text);
            let input_errors = grids.errors() + poses.errors() + goals.errors();
            rt.set_errors(input_errors + intake.bad_grids());
            rt.set_state(service_state(st.has_map));
            Ok(Flow::Continue)
        },
    )
}
