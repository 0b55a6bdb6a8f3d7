//! `wheelchair sim`: the whole mission in simulation. Brings up `wheelchair-world` and the six
//! services with their simulated backends under the supervisor (`wheelchair up`, as a child),
//! waits until the localizer is tracking, sends the goal, shows progress on a live status line,
//! and ends when the goal is reached or at the timeout; then writes the mission report (JSON)
//! and, on request, a picture of the run.

use crate::mission::{draw, MissionLog, MissionReport};
use anyhow::Context;
use shared_types::map::GridMap;
use shared_types::msg::{Goal, PoseStatus, RunVerdict, HEALTH_FLAG_GOAL_REACHED};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::io::Write;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::Duration;
use wheelchair::destination;
use wheelchair_runtime::{Cycle, Flow, Runtime, UsageError};

mod setup;
#[cfg(test)]
use setup::set_key;
use setup::{parse_override, plan, write_config, Plan};

/// The default world: a small flat, shipped in `deploy/worlds/` and embedded in the binary.
const FLAT_PGM: &[u8] = include_bytes!("../../deploy/worlds/flat.pgm");
const FLAT_YAML: &str = include_str!("../../deploy/worlds/flat.yaml");
/// Start (x, y, theta) and goal (x, y) in the default world: living room to study.
const FLAT_START: [f64; 3] = [1.5, 2.3, 0.0];
const FLAT_GOAL: [f64; 2] = [10.3, 6.0];
/// The localizer's state file in the run dir (a restarted localizer continues from it).
const LOCALIZER_STATE_FILE: &str = "localizer-pose.json";
/// The simulation config, embedded so `wheelchair sim` works from any directory.
const SIM_TOML: &str = include_str!("../../deploy/config/sim.toml");

/// Options of `wheelchair sim`.
#[derive(clap::Args, Debug, Clone)]
pub struct SimArgs {
    /// World map (map_server YAML); default: the embedded small flat.
    #[arg(long, value_name = "MAP.yaml")]
    pub world: Option<PathBuf>,
    /// Start pose X,Y,THETA (metres, radians) in the world's map frame.
    #[arg(long, value_name = "X,Y,THETA", allow_hyphen_values = true)]
    pub start: Option<String>,
    /// Goal X,Y (metres), or the name of a place in the `--places` file.
    #[arg(long, value_name = "X,Y | PLACE", allow_hyphen_values = true)]
    pub goal: Option<String>,
    /// Named places on the world map (YAML: `name: [x, y]` or `name: [x, y, theta]`), for
    /// `--goal PLACE` and the console's place buttons. Each place is checked against the world
    /// map before anything starts: one outside free space, or nearer a wall than the planner's
    /// robot radius, is refused by name with its distance to the wall.
    #[arg(long, value_name = "FILE")]
    pub places: Option<PathBuf>,
    /// A speed mask on the world map (nav2's costmap-filter format, `mode: scale`; limit =
    /// 100 - value percent of the top speed by default, see the controller's `speed_mask_*`
    /// keys): the chair slows down before each zone and keeps its limit inside.
    #[arg(long, value_name = "MASK.yaml")]
    pub speed_mask: Option<PathBuf>,
    /// A keepout mask on the world map (occupied = never enter): the planner plans round it.
    /// A start or goal inside it is refused.
    #[arg(long, value_name = "MASK.yaml")]
    pub keepout_mask: Option<PathBuf>,
    /// Legs to drive: 1 goes to the goal; 2 goes there and back to the start; and so on
    /// (a longer mission for the pipeline benchmark).
    #[arg(long, default_value_t = 1, value_name = "N")]
    pub laps: u32,
    /// Give up after this many seconds of navigation (`--interactive`: run this long).
    #[arg(long, default_value_t = 180.0, value_name = "S")]
    pub timeout: f64,
    /// Write the mission report (JSON) here.
    #[arg(long, value_name = "R.json")]
    pub report: Option<PathBuf>,
    /// Draw the world, the map, the path and the true and estimated trajectories here.
    #[arg(long, value_name = "P.png")]
    pub png: Option<PathBuf>,
    /// Keep the generated config and logs here (default: a new directory under /tmp).
    #[arg(long, value_name = "DIR")]
    pub run_dir: Option<PathBuf>,
    /// Send no goal: wait for goals from elsewhere (the console, `wheelchair goal`) and keep
    /// running until the timeout or Ctrl-C. Best with `--console`.
    #[arg(long)]
    pub interactive: bool,
    /// Also serve the rider's console on this address (e.g. 127.0.0.1:8080).
    #[arg(long, value_name = "ADDR")]
    pub console: Option<String>,
    /// Override one key of the simulation config, e.g. `--set sensor.sim.noise_fraction=0.01`
    /// (the value is TOML: a number, `true`, `"text"`, `[1.0, 2.0]`; a bare word is a string).
    /// Repeatable; applied last, so it wins over the embedded config and the options above.
    /// Every service checks its section as usual: an unknown key or a bad value stops the run.
    #[arg(long = "set", value_name = "SECTION.KEY=VALUE")]
    pub overrides: Vec<String>,
}

/// Runs the mission; the exit code is 0 when the goal was reached without a collision.
pub fn run(args: SimArgs) -> anyhow::Result<std::process::ExitCode> {
    if !args.timeout.is_finite() || args.timeout <= 0.0 {
        return Err(UsageError(format!(
            "--timeout {}: must be a positive number of seconds",
            args.timeout
        ))
        .into());
    }
    if args.laps == 0 {
        return Err(UsageError("--laps 0: at least one leg is needed".into()).into());
    }
    // The masks go to the services as config keys (absolute: the run config lives in the run
    // dir), before the user's own overrides.
    let mut overrides = Vec::new();
    for (mask, key) in [
        (&args.speed_mask, ["controller", "speed_mask"]),
        (&args.keepout_mask, ["planner", "keepout_mask"]),
    ] {
        if let Some(m) = mask {
            let abs = std::fs::canonicalize(m).map_err(|e| {
                UsageError(format!(
                    "--{}: {}: {e}",
                    key[1].replace('_', "-"),
                    m.display()
                ))
            })?;
            let path = key.iter().map(|k| k.to_string()).collect();
            overrides.push((path, toml::Value::String(abs.display().to_string())));
        }
    }
    for o in &args.overrides {
        overrides.push(parse_override(o)?);
    }
    let ns = std::env::var(topics::NAMESPACE_ENV)
        .unwrap_or_else(|_| format!("sim{}", std::process::id()));
    topics::validate_namespace(&ns).map_err(UsageError)?;
    let run_dir = match &args.run_dir {
        Some(d) => d.clone(),
        None => std::env::temp_dir().join(format!("wheelchair-sim-{}", std::process::id())),
    };
    std::fs::create_dir_all(&run_dir).with_context(|| format!("run dir {}", run_dir.display()))?;
    // A run dir used before keeps the last run's localizer state file; this run starts from
    // its own start pose, not from where the previous one ended.
    let state_file = run_dir.join(LOCALIZER_STATE_FILE);
    match std::fs::remove_file(&state_file) {
        Ok(()) => {}
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(e) => return Err(e).with_context(|| format!("removing {}", state_file.display())),
    }
    let plan = plan(&args, &run_dir)?;
    let config = write_config(
        &plan,
        &run_dir,
        args.console.as_deref(),
        args.places.as_deref(),
        &overrides,
    )?;
    let world_map = GridMap::load_yaml(&plan.world)?;

    let exe = std::env::current_exe()?;
    let log = std::fs::File::create(run_dir.join("supervisor.log"))?;
    eprintln!(
        "wheelchair sim: world {}, start ({:.2}, {:.2}, {:.2}), goal ({:.2}, {:.2}); logs in {}",
        plan.world.display(),
        plan.start[0],
        plan.start[1],
        plan.start[2],
        plan.goal[0],
        plan.goal[1],
        run_dir.display()
    );
    let mut command = Command::new(&exe);
    // SAFETY: only async-signal-safe prctl between fork and exec.
    unsafe {
        command.pre_exec(|| {
            // If this command dies, even by SIGKILL, the supervisor gets SIGTERM and stops
            // the services in order instead of driving on unwatched.
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
    let mut supervisor = command
        .args(["up", "--config"])
        .arg(&config)
        .env(topics::NAMESPACE_ENV, &ns)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log)
        .spawn()
        .context("cannot start the supervisor")?;
    let outcome = monitor(
        &ns,
        &plan,
        args.timeout,
        args.laps,
        args.interactive,
        &mut supervisor,
        &run_dir.join("supervisor.log"),
    );
    stop_child(&mut supervisor);
    let Outcome {
        log,
        verdict,
        reached,
        time_s,
        restarts,
        grid,
        cpu_percent,
        legs_reached,
        health_gaps,
        path_status,
    } = outcome?;
    let mut report: MissionReport = log.report(&verdict, reached, time_s, restarts);
    report.cpu_percent_six_services = (cpu_percent.values().sum::<f64>() * 100.0).round() / 100.0;
    report.cpu_percent = cpu_percent;
    report.laps = args.laps;
    report.legs_reached = legs_reached;
    report.longest_health_gap_ms = health_gaps;
    report.path_status = path_status;
    let json = serde_json::to_string_pretty(&report)?;
    // Every chain's latency with its start (the tail's post-mortem), the true trajectory and
    // the last path (where the chair went, and where it stood).
    for (name, text) in [
        ("e2e.csv", log.e2e_csv()),
        ("truth.csv", log.truth_csv()),
        ("path.csv", log.path_csv()),
    ] {
        let file = run_dir.join(name);
        if let Err(e) = std::fs::write(&file, text) {
            eprintln!("wheelchair sim: cannot write {}: {e}", file.display());
        }
    }
    println!("{json}");
    if let Some(p) = &args.report {
        std::fs::write(p, &json).with_context(|| format!("report {}", p.display()))?;
    }
    if let Some(p) = &args.png {
        let (w, h, rgb) = draw(&world_map, grid.as_ref(), &log, 3);
        write_png(p, w, h, &rgb).with_context(|| format!("picture {}", p.display()))?;
    }
    wheelchair_runtime::namespace::remove_namespace_files(&ns);
    Ok(if report.reached && report.collisions == 0 {
        std::process::ExitCode::SUCCESS
    } else {
        std::process::ExitCode::from(1)
    })
}

fn stop_child(child: &mut Child) {
    // SAFETY: kill(2) on our own child, not yet reaped.
    unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
    for _ in 0..200 {
        if let Ok(Some(_)) = child.try_wait() {
            return;
        }
        std::thread::sleep(Duration::from_millis(50));
    }
    let _ = child.kill();
    let _ = child.wait();
}

/// What the monitor saw: the log, the world's verdict, whether every leg was reached, the
/// navigation time, the restarts, the last grid and the CPU use of the six services.
struct Outcome {
    log: MissionLog,
    verdict: RunVerdict,
    reached: bool,
    time_s: f64,
    restarts: u32,
    grid: Option<GridMap>,
    cpu_percent: std::collections::BTreeMap<String, f64>,
    legs_reached: u32,
    health_gaps: std::collections::BTreeMap<String, f64>,
    path_status: String,
}

#[derive(PartialEq, Clone, Copy, Debug)]
enum Phase {
    WaitTracking,
    Navigating,
    /// Interactive: no goal, or the last one reached; waiting for the next.
    Idle,
    Done,
}

fn monitor(
    ns: &str,
    plan: &Plan,
    timeout_s: f64,
    laps: u32,
    interactive: bool,
    supervisor: &mut Child,
    log_path: &Path,
) -> anyhow::Result<Outcome> {
    use std::io::IsTerminal;
    let live = std::io::stderr().is_terminal();
    let rt = Runtime::with_namespace("sim-monitor", ns)?;
    let truth = rt.subscriber(&topics::TRUTH_POSE)?;
    let pose = rt.subscriber(&topics::POSE)?;
    let path = rt.subscriber(&topics::PATH)?;
    let commands = rt.subscriber(&topics::WHEEL_COMMAND)?;
    let verdict_in = rt.subscriber(&topics::RUN_VERDICT)?;
    let controller = rt.subscriber(&topics::health("controller"))?;
    let healths = wheelchair::Service::PIPELINE
        .iter()
        .map(|s| {
            rt.subscriber(&topics::health(s.name()))
                .map(|sub| (s.name(), sub))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let mut gaps = crate::mission::HealthGaps::default();
    let mut planner_text = String::new();
    let grid_in = rt.subscriber(&topics::GRID)?;
    let status_in = rt.subscriber(&shared_types::supervisor::STATUS)?;
    let goal_out = rt.publisher(&topics::GOAL)?;
    // Interactive: the goals come from others; follow the newest.
    let goal_in = rt.subscriber(&topics::GOAL)?;

    let mut log = MissionLog::default();
    let mut verdict = RunVerdict::default();
    let mut grid: Option<GridMap> = None;
    let mut phase = Phase::WaitTracking;
    let start = monotonic_ns();
    let mut goal_sent = 0u64;
    let mut goal_id = 0u64;
    let mut path_status = String::from("-");
    let mut loc_status = PoseStatus::Initializing;
    let mut reached = false;
    let mut restarts = 0u32;
    let mut last_line = 0u64;
    let mut last_goal_send = 0u64;
    let mut answered_ok = false;
    let mut planned_goal: Option<[f64; 2]> = None;
    let mut speed = 0.0;
    let mut failure: Option<String> = None;
    let startup_limit = 90_000_000_000u64;
    // Leg k drives to the goal when k is even, back to the start when it is odd.
    let mut leg = 0u32;
    let mut target = plan.goal;
    let mut cpu = wheelchair::cpu::CpuMeter::new();
    let mut cpu_window: Option<(u64, u64)> = None;
    rt.run(
        Cycle::every(Duration::from_millis(50)).input(&commands, None).input(&truth, None),
        |_| {
            let now = monotonic_ns();
            if let Ok(Some(status)) = supervisor.try_wait() {
                let log = std::fs::read_to_string(log_path).unwrap_or_default();
                let last = log.lines().rev().find(|l| l.contains("error")).unwrap_or("").to_string();
                failure = Some(format!("the supervisor exited ({status}): {last}"));
                return Ok(Flow::Stop);
            }
            while let Some(t) = truth.take()? {
                speed = t.v;
                log.on_truth(&t);
            }
            while let Some(p) = pose.take()? {
                loc_status = p.status();
                log.on_pose(&p);
            }
            while let Some(c) = commands.take()? {
                log.on_wheel_command(&c);
            }
            if let Some(v) = verdict_in.latest()? {
                verdict = *v;
            }
            if let Some(g) = grid_in.latest()? {
                if let Ok(m) = GridMap::from_msg(&g) {
                    grid = Some(m);
                }
            }
            if let Some(s) = status_in.latest()? {
                if phase == Phase::Navigating {
                    for r in s.rows() {
                        let name = shared_types::msg::read_str(&r.service);
                        if !matches!(name, "world" | "console") {
                            cpu.sample(name, r.pid);
                        }
                    }
                    let w = cpu_window.get_or_insert((now, now));
                    w.1 = now;
                }
                restarts = s.services[..(s.count as usize).min(s.services.len())].iter().map(|r| r.restarts).sum();
            }
            if interactive {
                while let Some(g) = goal_in.take()? {
                    if phase != Phase::WaitTracking && g.goal_id != goal_id && g.x.is_finite() && g.y.is_finite() {
                        goal_id = g.goal_id;
                        target = [g.x, g.y];
                        path_status = "sent".into();
                        answered_ok = false;
                        planned_goal = None;
                        reached = false;
                        phase = Phase::Navigating;
                        eprintln!("\nnew goal ({:.2}, {:.2}) from outside", g.x, g.y);
                    }
                }
            }
            while let Some(p) = path.take()? {
                if p.goal_id == goal_id && goal_id != 0 {
                    path_status = p.status().name().to_string();
                    log.on_path(&p);
                    match p.status() {
                        shared_types::PathStatus::Ok => {
                            answered_ok = true;
                            // The planner moves a goal in the dilation zone to the nearest free
                            // cell (up to goal_snap_m): the chair ends there, not on the click.
                            planned_goal = Some([p.goal_x, p.goal_y]);
                        }
                        // The planner has no grid yet: ask again.
                        shared_types::PathStatus::NoMap => path_status = "-".into(),
                        // A first answer that is not ok is final (the goal is bad); after a
                        // path was found, a failed replan is waited out: the controller holds
                        // the chair while the planner tries again.
                        // The first grids may still be settling (live obstacles, the prior
                        // being merged): ask again for a while before giving up.
                        // A goal in an obstacle or off the map stays so: said at once.
                        shared_types::PathStatus::GoalInObstacle | shared_types::PathStatus::GoalOutsideMap if !answered_ok && !interactive => {
                            failure = Some(format!("the planner answered {path_status} for the goal"))
                        }
                        _ if !answered_ok && !interactive && now.saturating_sub(goal_sent) < 10_000_000_000 => path_status = "-".into(),
                        _ if !answered_ok && !interactive => failure = Some(format!("the planner answered {path_status} for the goal")),
                        _ => {}
                    }
                }
            }
            for (name, sub) in &healths {
                while let Some(h) = sub.take()? {
                    gaps.on_health(name, h.pid, h.header.sent_ns);
                    if *name == "planner" {
                        planner_text = shared_types::msg::read_str(&h.text).to_string();
                    }
                }
            }
            if let Some(h) = controller.latest()? {
                if phase == Phase::Navigating && h.flags & HEALTH_FLAG_GOAL_REACHED != 0 && path_status == "ok" {
                    // The controller steers the point P_l, `lookahead` ahead of the axle.
                    let at_goal = log.truth.last().is_some_and(|t| {
                        let (px, py) = (t.1 + plan.lookahead * t.3.cos(), t.2 + plan.lookahead * t.3.sin());
                        let goal = planned_goal.unwrap_or(target);
                        (px - goal[0]).hypot(py - goal[1]) < 0.25
                    });
                    if at_goal && leg + 1 < laps {
                        leg += 1;
                        target = if leg % 2 == 1 { [plan.start[0], plan.start[1]] } else { plan.goal };
                        goal_id = now;
                        path_status = "-".into();
                        answered_ok = false;
                        planned_goal = None;
                        last_goal_send = 0;
                        eprintln!("\nleg {} of {laps} reached; now to ({:.2}, {:.2})", leg, target[0], target[1]);
                    } else if at_goal && interactive {
                        reached = true;
                        phase = Phase::Idle;
                        eprintln!("\ngoal ({:.2}, {:.2}) reached; waiting for the next one", target[0], target[1]);
                    } else if at_goal {
                        reached = true;
                        phase = Phase::Done;
                    }
                }
            }
            match phase {
                Phase::WaitTracking => {
                    if loc_status == PoseStatus::Tracking && grid.is_some() && interactive {
                        phase = Phase::Idle;
                        goal_sent = now;
                        log.goal_sent_ns = Some(now);
                        eprintln!("\ntracking; waiting for a goal (console or `wheelchair goal`)");
                    } else if loc_status == PoseStatus::Tracking && grid.is_some() {
                        phase = Phase::Navigating;
                        gaps.restart();
                        goal_id = now;
                        goal_sent = now;
                        log.goal_sent_ns = Some(now);
                    } else if now - start > startup_limit {
                        failure = Some("the localizer did not reach tracking within 90 s".into());
                    }
                }
                Phase::Navigating | Phase::Idle => {
                    if now - goal_sent > (timeout_s * 1e9) as u64 && !interactive {
                        failure = Some(format!("timeout after {timeout_s} s"));
                    }
                }
                Phase::Done => {}
            }
            if interactive && now - start > (timeout_s * 1e9) as u64 {
                return Ok(Flow::Stop);
            }
            // (Re)send the goal until the planner has answered it.
            if phase == Phase::Navigating && !interactive && path_status == "-" && now - last_goal_send > 1_000_000_000 {
                last_goal_send = now;
                goal_out.send_copy(None, now, &Goal { goal_id, x: target[0], y: target[1], ..bytemuck::Zeroable::zeroed() })?;
            }
            let line_every = if live { 200_000_000 } else { 5_000_000_000 };
            if now - last_line > line_every {
                last_line = now;
                let to_go = log.truth.last().map(|t| (t.1 - target[0]).hypot(t.2 - target[1])).unwrap_or(f64::NAN);
                let elapsed = if goal_sent > 0 { (now - goal_sent) as f64 * 1e-9 } else { 0.0 };
                let shown = if path_status == "-" && planner_text == "planning" { "planning" } else { &path_status };
                let line = format!("[{:6.1} s] {:<12} path {:<18} to go {:5.2} m  speed {:4.2} m/s  collisions {}  restarts {}",
                    elapsed, loc_status.name(), shown, to_go, speed, verdict.collisions, restarts);
                if live {
                    eprint!("\r{line}   ");
                } else {
                    eprintln!("{line}");
                }
                let _ = std::io::stderr().flush();
            }
            Ok(if phase == Phase::Done || failure.is_some() { Flow::Stop } else { Flow::Continue })
        },
    )?;
    eprintln!();
    if let Some(f) = &failure {
        eprintln!("wheelchair sim: {f}");
    }
    let time_s = if goal_sent > 0 {
        (monotonic_ns() - goal_sent) as f64 * 1e-9
    } else {
        0.0
    };
    let cpu_percent = match cpu_window {
        Some((a, b)) if b > a => {
            cpu.percent((b - a) as f64 * 1e-9, wheelchair::cpu::ticks_per_second())
        }
        _ => Default::default(),
    };
    Ok(Outcome {
        log,
        verdict,
        reached,
        time_s,
        restarts,
        grid,
        cpu_percent,
        legs_reached: leg + u32::from(reached && !interactive),
        health_gaps: gaps.longest_ms(),
        path_status,
    })
}

fn write_png(path: &Path, w: u32, h: u32, rgb: &[u8]) -> anyhow::Result<()> {
    let f = std::fs::File::create(path)?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(f), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header()?.write_image_data(rgb)?;
    Ok(())
}

#[cfg(test)]
mod tests;
