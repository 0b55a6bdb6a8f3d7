//! The command-line side: `wheelchair status`, `wheelchair restart`, `wheelchair goal`. Each
//! opens a short-lived runtime node in the namespace, reads or writes one topic, and waits a
//! bounded time for the answer.

use shared_types::msg::{read_str, write_str, Goal, PoseStatus};
use shared_types::supervisor::{self as sv, RequestKind, SupervisedState, SupervisorStatus};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::path::Path;
use std::time::{Duration, Instant};
use wheelchair::machine::status_row;
use wheelchair::{destination, hand_pose, report};
use wheelchair::{Backend, Service};
use wheelchair_runtime::{Runtime, Subscriber, UsageError};

/// A status older than this means the supervisor is gone (it publishes every tick).
const STALE: Duration = Duration::from_secs(2);

fn wait_s(name: &str, v: f64) -> anyhow::Result<Duration> {
    if !v.is_finite() || !(0.0..=3600.0).contains(&v) {
        return Err(UsageError(format!("--{name} {v}: must be 0 to 3600 s")).into());
    }
    Ok(Duration::from_secs_f64(v))
}

fn cli_runtime(what: &str) -> anyhow::Result<Runtime> {
    // A node per invocation; the pid keeps parallel invocations apart in logs.
    Runtime::new(&format!("cli-{what}"))
}

/// Waits up to `timeout` for a fresh status; `None` when no supervisor answers.
fn fresh_status(
    sub: &Subscriber<SupervisorStatus>,
    timeout: Duration,
    accept: impl Fn(&SupervisorStatus) -> bool,
) -> anyhow::Result<Option<(SupervisorStatus, u64)>> {
    let deadline = Instant::now() + timeout;
    loop {
        while let Some(s) = sub.take()? {
            let age = monotonic_ns().saturating_sub(s.header().sent_ns);
            if age < STALE.as_nanos() as u64 && accept(&s) {
                return Ok(Some((*s, age)));
            }
        }
        if Instant::now() >= deadline {
            return Ok(None);
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `wheelchair status [--json]`
pub fn status(json: bool, timeout_s: f64) -> anyhow::Result<()> {
    let timeout = wait_s("timeout-s", timeout_s)?;
    let ns = topics::namespace().map_err(UsageError)?;
    let rt = cli_runtime("status")?;
    let sub = rt.subscriber(&sv::STATUS)?;
    let Some((st, age)) = fresh_status(&sub, timeout, |_| true)? else {
        anyhow::bail!(
            "no supervisor is running in namespace {ns} (no status within {} s)",
            timeout.as_secs_f64()
        );
    };
    // Each service's own status line, from the newest Health on its topic (history kept).
    let mut texts = report::ServiceTexts::new();
    for r in st.rows() {
        let name = read_str(&r.service);
        if let Some(h) = rt.subscriber(&topics::health(name))?.latest()? {
            texts.insert(name.to_string(), read_str(&h.text).to_string());
        }
    }
    if json {
        println!("{}", report::status_json(&st, &texts, &ns, age));
    } else {
        print!("{}", report::status_table(&st, &texts, &ns));
    }
    Ok(())
}

/// `wheelchair restart SERVICE [--backend B]`
pub fn restart(service: &str, backend: Option<&str>, timeout_s: f64) -> anyhow::Result<()> {
    let timeout = wait_s("timeout-s", timeout_s)?;
    let svc = Service::from_name(service).ok_or_else(|| {
        UsageError(format!(
            "unknown service {service} (known: {})",
            Service::all_names()
        ))
    })?;
    let cwd = std::env::current_dir()?;
    let backend = backend
        .map(|b| Backend::parse(svc, b, |p| cwd.join(p).display().to_string()))
        .transpose()
        .map_err(|e| UsageError(e.to_string()))?;
    if let Some(b) = &backend {
        if b.to_string().len() >= sv::BACKEND_CAPACITY {
            return Err(UsageError(format!(
                "--backend {b}: longer than {} bytes",
                sv::BACKEND_CAPACITY - 1
            ))
            .into());
        }
    }
    let ns = topics::namespace().map_err(UsageError)?;
    let rt = cli_runtime("restart")?;
    let status = rt.subscriber(&sv::STATUS)?;
    let requests = rt.publisher(&sv::REQUEST)?;
    let Some((before, _)) = fresh_status(&status, Duration::from_secs(2), |_| true)? else {
        anyhow::bail!("no supervisor is running in namespace {ns}");
    };
    let old_pid = status_row(&before, service).map(|r| r.pid).unwrap_or(0);
    let id = monotonic_ns();
    requests.publish(None, id, |r| {
        *r = bytemuck::Zeroable::zeroed();
        r.request_id = id;
        r.kind = RequestKind::Restart as u8;
        write_str(&mut r.service, service);
        if let Some(b) = &backend {
            r.has_backend = 1;
            write_str(&mut r.backend, &b.to_string());
        }
    })?;
    let Some((answer, _)) =
        fresh_status(&status, Duration::from_secs(3), |s| s.last_request_id == id)?
    else {
        anyhow::bail!("the supervisor in namespace {ns} did not answer the request within 3 s");
    };
    let text = read_str(&answer.last_request_text).to_string();
    if answer.last_request_ok != 1 {
        anyhow::bail!("refused: {text}");
    }
    println!("{text}");
    let running_again = fresh_status(&status, timeout, |s| {
        status_row(s, service).is_some_and(|r| {
            SupervisedState::from_u8(r.state) == SupervisedState::Running && r.pid != old_pid
        })
    })?;
    match running_again.and_then(|(s, _)| status_row(&s, service)) {
        Some(r) => {
            let b = read_str(&r.backend);
            println!(
                "{service} is running again as pid {}{}",
                r.pid,
                if b.is_empty() {
                    String::new()
                } else {
                    format!(" with backend {b}")
                }
            );
            Ok(())
        }
        None => anyhow::bail!(
            "{service} was not healthy again within {} s (see `wheelchair status`)",
            timeout.as_secs_f64()
        ),
    }
}

/// `wheelchair pose X Y THETA`: send the pose, then report the localizer's answer: a pose near
/// it stamped after the request (`global`: converging), then `tracking`.
pub fn pose(
    x: &str,
    y: &str,
    theta: &str,
    std_xy: f64,
    std_theta: f64,
    wait: f64,
) -> anyhow::Result<()> {
    let request =
        hand_pose::pose_request(x, y, theta, std_xy, std_theta).map_err(|e| UsageError(e.0))?;
    let wait = wait_s("wait-s", wait)?;
    let rt = cli_runtime("pose")?;
    let poses = rt.subscriber(&topics::POSE)?;
    let out = rt.publisher(&topics::INITIAL_POSE)?;
    let sent = monotonic_ns();
    out.send_copy(None, sent, &request)?;
    println!(
        "pose sent: ({:.3}, {:.3}) heading {:.3} rad, spread {std_xy:.2} m / {std_theta:.2} rad",
        request.x, request.y, request.theta
    );
    let deadline = Instant::now() + wait;
    let mut taken = false;
    while Instant::now() < deadline {
        while let Some(p) = poses.take()? {
            if p.header.stamp_ns < sent {
                continue;
            }
            let near = (p.x - request.x).hypot(p.y - request.y) <= 3.0 * std_xy;
            match p.status() {
                PoseStatus::Global if !taken && near => {
                    taken = true;
                    println!("localizer restarted there: converging");
                }
                PoseStatus::Tracking if taken || near => {
                    println!(
                        "tracking at ({:.3}, {:.3}) heading {:.3} rad",
                        p.x, p.y, p.theta
                    );
                    return Ok(());
                }
                _ => {}
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    if taken {
        anyhow::bail!(
            "the localizer took the pose but the scans did not confirm it within {} s \
             (it keeps converging; see `wheelchair status`)",
            wait.as_secs_f64()
        )
    }
    anyhow::bail!(
        "no localizer took the pose within {} s (is the pipeline running?)",
        wait.as_secs_f64()
    )
}

/// `wheelchair places`: the named places, one per line.
pub fn places(places: Option<&Path>) -> anyhow::Result<()> {
    let file = destination::places_file(places, std::env::var(destination::PLACES_ENV).ok());
    let list = destination::load_places(file.as_deref()).map_err(|e| UsageError(e.0))?;
    for line in destination::place_lines(&list) {
        println!("{line}");
    }
    Ok(())
}

/// `wheelchair goal PLACE | X Y [THETA]`
pub fn goal(target: &[String], places: Option<&Path>, wait: f64) -> anyhow::Result<()> {
    let file = destination::places_file(places, std::env::var(destination::PLACES_ENV).ok());
    let d = destination::goal_destination(target, file.as_deref()).map_err(|e| UsageError(e.0))?;
    let (gx, gy, gtheta) = (d.x, d.y, d.theta);
    if let Some(name) = &d.place {
        println!("{name}: ({gx:.3}, {gy:.3})");
    }
    let wait = wait_s("wait-s", wait)?;
    let rt = cli_runtime("goal")?;
    let paths = rt.subscriber(&topics::PATH)?;
    let goals = rt.publisher(&topics::GOAL)?;
    let goal_id = monotonic_ns();
    let goal = Goal {
        goal_id,
        x: gx,
        y: gy,
        theta: gtheta.unwrap_or(0.0),
        has_theta: gtheta.is_some() as u8,
        ..Default::default()
    };
    goals.send_copy(None, goal_id, &goal)?;
    println!(
        "goal {goal_id} sent: ({gx:.3}, {gy:.3}){}",
        gtheta
            .map(|t| format!(" heading {t:.3} rad"))
            .unwrap_or_default()
    );
    let planner = rt.subscriber(&topics::health("planner"))?;
    let mut said_planning = false;
    let deadline = Instant::now() + wait;
    loop {
        // A building-sized solve takes seconds: say so rather than sit silent.
        if !said_planning {
            if let Some(h) = planner.latest()? {
                if read_str(&h.text) == "planning" {
                    said_planning = true;
                    println!("planning...");
                }
            }
        }
        while let Some(p) = paths.take()? {
            if p.goal_id == goal_id {
                return match report::describe_path(&p) {
                    Ok(line) => {
                        println!("{line}");
                        Ok(())
                    }
                    Err(line) => anyhow::bail!("{line}"),
                };
            }
        }
        if Instant::now() >= deadline {
            anyhow::bail!(
                "no planner answered goal {goal_id} within {} s (is the planner running? see `wheelchair status`)",
                wait.as_secs_f64()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    }
}

/// `wheelchair trace [--seconds N] [--json] [--chrome OUT.json]`
pub fn trace(seconds: f64, json: bool, chrome: Option<&std::path::Path>) -> anyhow::Result<()> {
    use wheelchair::trace::TraceCollector;
    if !seconds.is_finite() || !(1.0..=3600.0).contains(&seconds) {
        return Err(UsageError(format!("--seconds {seconds}: must be 1 to 3600")).into());
    }
    let ns = topics::namespace().map_err(UsageError)?;
    let rt = cli_runtime("trace")?;
    let services: Vec<&str> = Service::START_ORDER.iter().map(|s| s.name()).collect();
    let health = services
        .iter()
        .map(|s| rt.subscriber(&topics::health(s)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let latency = services
        .iter()
        .map(|s| rt.subscriber(&topics::latency(s)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    // The pipeline's messages, by producer: a slice per message in the Chrome trace.
    let scans = rt.subscriber(&topics::SCAN)?;
    let odom = rt.subscriber(&topics::ODOMETRY)?;
    let grids = rt.subscriber(&topics::GRID)?;
    let poses = rt.subscriber(&topics::POSE)?;
    let paths = rt.subscriber(&topics::PATH)?;
    let commands = rt.subscriber(&topics::WHEEL_COMMAND)?;
    let mut c = TraceCollector::new();
    let start = Instant::now();
    let total = Duration::from_secs_f64(seconds);
    let mut last_progress = Instant::now();
    while start.elapsed() < total {
        for sub in &health {
            while let Some(h) = sub.take()? {
                c.on_health(&h);
            }
        }
        for sub in &latency {
            while let Some(r) = sub.take()? {
                c.on_latency(&r);
            }
        }
        while let Some(m) = scans.take()? {
            c.on_message("sensor", "scan", m.header());
        }
        while let Some(m) = odom.take()? {
            c.on_message("actuator", "odom", m.header());
        }
        while let Some(m) = grids.take()? {
            c.on_message("mapper", "grid", m.header());
        }
        while let Some(m) = poses.take()? {
            c.on_message("localizer", "pose", m.header());
        }
        while let Some(m) = paths.take()? {
            c.on_message("planner", "path", m.header());
        }
        while let Some(m) = commands.take()? {
            c.on_message("controller", "wheel_command", m.header());
        }
        if last_progress.elapsed() >= Duration::from_secs(1) && !json {
            eprint!(
                "\rtracing namespace {ns}: {:.0} / {seconds:.0} s, {} messages",
                start.elapsed().as_secs_f64(),
                c.messages().len()
            );
            last_progress = Instant::now();
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    if !json {
        eprintln!();
    }
    if c.rows().is_empty() {
        anyhow::bail!(
            "no service reported in namespace {ns} within {seconds} s (is the supervisor running?)"
        );
    }
    if let Some(path) = chrome {
        std::fs::write(path, serde_json::to_vec(&c.chrome_trace())?)
            .map_err(|e| anyhow::anyhow!("cannot write {}: {e}", path.display()))?;
        eprintln!(
            "Chrome trace with {} messages written to {} (open it in https://ui.perfetto.dev)",
            c.messages().len(),
            path.display()
        );
    }
    if json {
        println!("{}", c.json());
    } else {
        print!("{}", c.table(seconds));
    }
    Ok(())
}
