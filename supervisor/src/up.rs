//! `wheelchair up`: the process side of the supervisor. Checks the config, then runs the state
//! machine ([`wheelchair::machine`]) on the runtime's cycle loop: every tick it reaps children
//! (`waitpid(WNOHANG)`), cleans the iceoryx2 resources of dead nodes, reads `Health` and
//! requests, carries out the machine's actions (spawn, signal), commands the wheels to stop
//! while the controller is down, publishes the status table and talks to systemd.

use anyhow::Context;
use shared_types::msg::{read_str, write_str, Health, WheelCommand};
use shared_types::supervisor::{self as sv, RequestKind, SupervisorRequest, SupervisorStatus};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use wheelchair::config::{self, LaunchConfig};
use wheelchair::machine::{Action, Exit, HealthSample, Level, Signal, Supervisor};
use wheelchair::notify::{Note, SystemdNotes};
use wheelchair::{Backend, Service};
use wheelchair_runtime::{namespace, Cycle, Flow, Publisher, Runtime, Subscriber, UsageError};

/// How long one `check-config` may take.
const CHECK_TIMEOUT: Duration = Duration::from_secs(10);

/// The directory holding `wheelchair` and the service binaries.
fn bin_dir() -> anyhow::Result<PathBuf> {
    let exe = std::env::current_exe().context("cannot find the wheelchair executable")?;
    Ok(exe
        .parent()
        .map(Path::to_owned)
        .unwrap_or_else(|| PathBuf::from(".")))
}

/// Reads the config, applies `--replace`, checks that every binary exists and that every
/// service accepts its section. Nothing is started before all of this passed.
fn prepare(config_path: &Path, replace: &[String]) -> anyhow::Result<(LaunchConfig, PathBuf)> {
    let mut cfg = config::load(config_path).map_err(|e| UsageError(e.0))?;
    let cwd = std::env::current_dir().context("working directory")?;
    for r in replace {
        cfg.replace(r, |p| cwd.join(p).display().to_string())
            .map_err(|e| UsageError(e.0))?;
    }
    let bin_dir = bin_dir()?;
    for s in cfg.enabled() {
        let program = s.program(&bin_dir, &cfg.path);
        if !program.is_file() {
            return Err(UsageError(format!(
                "config {}: service {}: binary {} not found (build it, or set enabled = false in [launch.{}])",
                config_path.display(),
                s.service,
                program.display(),
                s.service
            ))
            .into());
        }
    }
    for s in cfg.enabled().filter(|s| s.follows_contract()) {
        check_config(&s.program(&bin_dir, &cfg.path), &cfg.path, s.service)?;
    }
    Ok((cfg, bin_dir))
}

/// Runs `wheelchair-<svc> check-config --config FILE`; its first stderr line becomes the error.
fn check_config(program: &Path, config: &Path, service: Service) -> anyhow::Result<()> {
    let mut child = Command::new(program)
        .arg("check-config")
        .arg("--config")
        .arg(config)
        .stdin(Stdio::null())
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .env_remove("NOTIFY_SOCKET")
        .spawn()
        .with_context(|| format!("cannot run {} check-config", program.display()))?;
    let deadline = Instant::now() + CHECK_TIMEOUT;
    let status = loop {
        if let Some(s) = child.try_wait()? {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            anyhow::bail!(
                "{} check-config did not finish within {} s",
                program.display(),
                CHECK_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    if status.success() {
        return Ok(());
    }
    let mut err = String::new();
    if let Some(mut e) = child.stderr.take() {
        use std::io::Read;
        let _ = e.read_to_string(&mut err);
    }
    let line = err
        .lines()
        .find(|l| !l.trim().is_empty())
        .unwrap_or("(no message)")
        .trim()
        .to_string();
    let msg = format!("{service} check-config: {line}");
    if status.code() == Some(2) {
        Err(UsageError(msg).into())
    } else {
        Err(anyhow::anyhow!("{msg} ({status})"))
    }
}

/// Refuses to run a second supervisor in the same namespace: two would fight over the
/// services.
fn refuse_second_supervisor(ns: &str) -> anyhow::Result<()> {
    use iceoryx2::node::NodeView;
    use iceoryx2::prelude::*;
    let cfg = namespace::config(ns)?;
    let mut other = None;
    let _ = Node::<ipc::Service>::list(&cfg, |state| {
        if let NodeState::Alive(view) = &state {
            if let Some(d) = view.details() {
                if d.name().as_str() == "supervisor" {
                    other = Some(d.process_id().value());
                }
            }
        }
        CallbackProgression::Continue
    });
    if let Some(pid) = other {
        anyhow::bail!("another supervisor (pid {pid}) is running in namespace {ns}");
    }
    Ok(())
}

/// Starts children and signals them.
struct Spawner {
    bin_dir: PathBuf,
    cfg: LaunchConfig,
    namespace: String,
}

impl Spawner {
    fn spawn(&self, service: Service, backend: Option<&Backend>) -> std::io::Result<u32> {
        let mut launch = self.cfg.service(service).clone();
        launch.backend = backend.cloned();
        let program = launch.program(&self.bin_dir, &self.cfg.path);
        let args = launch.arguments(&self.cfg.path);
        let mut cmd = Command::new(&program);
        cmd.args(&args)
            .env("WHEELCHAIR_NS", &self.namespace)
            .env("WHEELCHAIR_SERVICE", service.name())
            .env(
                "WHEELCHAIR_BACKEND",
                backend.map(|b| b.to_string()).unwrap_or_default(),
            )
            .env_remove("NOTIFY_SOCKET")
            .env_remove("WATCHDOG_USEC")
            .env_remove("WATCHDOG_PID")
            .stdin(Stdio::null())
            // Its own process group: a Ctrl-C in the terminal reaches only the supervisor,
            // which then stops the services in order.
            .process_group(0);
        let parent = std::process::id() as i32;
        let nice = launch.nice;
        // SAFETY: only async-signal-safe calls (prctl, getppid, setpriority, _exit) between
        // fork and exec.
        unsafe {
            cmd.pre_exec(move || {
                // Niceness first: a value the supervisor may not set (a negative one without
                // CAP_SYS_NICE) leaves the default and the service still starts.
                if nice != 0 {
                    libc::setpriority(libc::PRIO_PROCESS, 0, nice);
                }
                // If the supervisor dies (even by SIGKILL) the services get SIGTERM, so the
                // actuator stops the wheels instead of running on without supervision.
                if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                    return Err(std::io::Error::last_os_error());
                }
                if libc::getppid() != parent {
                    libc::_exit(1);
                }
                Ok(())
            });
        }
        tracing::info!(
            "{service}: starting {} {}",
            program.display(),
            args.join(" ")
        );
        let child = cmd.spawn()?;
        // Not waited through `Child`: every child is reaped by `reap()` with waitpid(-1).
        Ok(child.id())
    }
}

fn send_signal(pid: u32, signal: Signal) {
    let sig = match signal {
        Signal::Term => libc::SIGTERM,
        Signal::Kill => libc::SIGKILL,
    };
    // SAFETY: kill(2) on a child we started and have not reaped (the machine forgets a pid
    // when it is reaped), so the pid cannot have been reused.
    unsafe { libc::kill(pid as i32, sig) };
}

/// Reaps every child that has ended: (pid, how).
fn reap() -> Vec<(u32, Exit)> {
    let mut out = Vec::new();
    loop {
        let mut status = 0;
        // SAFETY: plain waitpid(2) with a valid out-pointer.
        let pid = unsafe { libc::waitpid(-1, &mut status, libc::WNOHANG) };
        if pid <= 0 {
            break;
        }
        let exit = if libc::WIFEXITED(status) {
            Exit::Code(libc::WEXITSTATUS(status))
        } else if libc::WIFSIGNALED(status) {
            Exit::Signal(libc::WTERMSIG(status))
        } else {
            continue;
        };
        out.push((pid as u32, exit));
    }
    out
}

fn notify_systemd(notes: Vec<Note>) {
    if notes.is_empty() {
        return;
    }
    let states: Vec<sd_notify::NotifyState> = notes
        .iter()
        .map(|n| match n {
            Note::Ready => sd_notify::NotifyState::Ready,
            Note::Watchdog => sd_notify::NotifyState::Watchdog,
            Note::Stopping => sd_notify::NotifyState::Stopping,
            Note::Status(s) => sd_notify::NotifyState::Status(s),
        })
        .collect();
    if let Err(e) = sd_notify::notify(false, &states) {
        tracing::warn!("sd_notify: {e}");
    }
}

/// The supervisor's ports and state.
struct Loop {
    ns: String,
    sup: Supervisor,
    spawner: Spawner,
    notes: SystemdNotes,
    health: Vec<(Service, Subscriber<Health>)>,
    status_pub: Publisher<SupervisorStatus>,
    wheels: Publisher<WheelCommand>,
    ever_healthy: bool,
    last_request: (u64, bool, String),
}

impl Loop {
    fn execute(&mut self, actions: Vec<Action>) {
        let mut queue = std::collections::VecDeque::from(actions);
        while let Some(a) = queue.pop_front() {
            match a {
                Action::Spawn(service) => {
                    let backend = self.sup.unit(service).backend.clone();
                    let now = monotonic_ns();
                    match self.spawner.spawn(service, backend.as_ref()) {
                        Ok(pid) => self.sup.on_spawned(service, pid, now),
                        Err(e) => {
                            queue.extend(self.sup.on_spawn_failed(service, &e.to_string(), now))
                        }
                    }
                }
                Action::Signal {
                    service,
                    pid,
                    signal,
                } => {
                    tracing::debug!("{service}: {signal:?} to pid {pid}");
                    send_signal(pid, signal);
                }
                Action::Log(Level::Info, l) => tracing::info!("{l}"),
                Action::Log(Level::Warn, l) => tracing::warn!("{l}"),
                Action::Log(Level::Error, l) => tracing::error!("{l}"),
            }
        }
    }

    fn reap_and_clean(&mut self) {
        let exits = reap();
        if exits.is_empty() {
            return;
        }
        for (pid, exit) in exits {
            let a = self.sup.on_exit(pid, exit, monotonic_ns());
            self.execute(a);
        }
        // The dead child's node is only recognised as dead once it is reaped.
        match namespace::cleanup_dead_nodes(&self.ns) {
            Ok(n) if n > 0 => tracing::debug!("removed the resources of {n} dead node(s)"),
            Ok(_) => {}
            Err(e) => tracing::warn!("cleaning dead nodes: {e:#}"),
        }
    }

    fn read_health(&mut self) {
        for (service, sub) in &self.health {
            loop {
                match sub.take() {
                    Ok(Some(h)) => {
                        let now = monotonic_ns();
                        let a = self.sup.on_health(*service, HealthSample::of(&h), now);
                        for l in a {
                            if let Action::Log(_, l) = l {
                                tracing::info!("{l}");
                            }
                        }
                    }
                    Ok(None) => break,
                    Err(e) => {
                        tracing::warn!("health of {service}: {e:#}");
                        break;
                    }
                }
            }
        }
    }

    fn read_requests(&mut self, requests: &Subscriber<SupervisorRequest>) {
        loop {
            let r = match requests.take() {
                Ok(Some(r)) => *r,
                Ok(None) => break,
                Err(e) => {
                    tracing::warn!("requests: {e:#}");
                    break;
                }
            };
            let now = monotonic_ns();
            let result = self.handle_request(&r, now);
            let ok = result.is_ok();
            let text = result.unwrap_or_else(|e| e);
            if ok {
                tracing::info!("request {}: {text}", r.request_id);
            } else {
                tracing::warn!("request {} refused: {text}", r.request_id);
            }
            self.last_request = (r.request_id, ok, text);
        }
    }

    fn handle_request(&mut self, r: &SupervisorRequest, now: u64) -> Result<String, String> {
        if r.kind != RequestKind::Restart as u8 {
            return Err(format!("unknown request kind {}", r.kind));
        }
        let name = read_str(&r.service);
        let service = Service::from_name(name)
            .ok_or_else(|| format!("unknown service {name:?} (known: {})", Service::all_names()))?;
        let backend = if r.has_backend == 1 {
            let spec = read_str(&r.backend);
            Some(Backend::parse(service, spec, str::to_string).map_err(|e| e.to_string())?)
        } else {
            None
        };
        let (text, actions) = self.sup.request_restart(service, backend, now)?;
        self.execute(actions);
        Ok(text)
    }

    fn publish(&mut self) {
        let now = monotonic_ns();
        let healthy = self.sup.pipeline_healthy(now);
        self.ever_healthy |= healthy;
        if self.sup.wheels_need_stop() {
            let r = self.wheels.publish(None, now, |c| {
                c.omega = [0.0, 0.0];
                c.stop = 1;
                c._pad = [0; 7];
            });
            if let Err(e) = r {
                tracing::warn!("wheel stop command: {e:#}");
            }
        }
        let summary = self.sup.summary(now);
        let pid = std::process::id();
        let (id, ok, text) = &self.last_request;
        let ready = self.ever_healthy;
        let sup = &self.sup;
        let r = self.status_pub.publish(None, now, |st| {
            *st = bytemuck::Zeroable::zeroed();
            sup.fill_status(now, pid, st);
            st.ready = ready as u8;
            st.last_request_id = *id;
            st.last_request_ok = *ok as u8;
            write_str(&mut st.last_request_text, text);
        });
        if let Err(e) = r {
            tracing::warn!("status: {e:#}");
        }
        // After the status: whoever systemd starts once READY=1 finds the status saying ready.
        notify_systemd(self.notes.on_tick(now, healthy, &summary));
    }

    /// One supervisor tick.
    fn step(&mut self, requests: &Subscriber<SupervisorRequest>) {
        self.reap_and_clean();
        self.read_health();
        self.read_requests(requests);
        let a = self.sup.tick(monotonic_ns());
        self.execute(a);
        // A spawn that failed at once, or a child that died during this tick.
        self.reap_and_clean();
        self.publish();
    }
}

/// `wheelchair up --config FILE [--replace SERVICE=BACKEND[:ARG]]...`
pub fn up(config_path: &Path, replace: &[String]) -> anyhow::Result<()> {
    let ns = topics::namespace().map_err(UsageError)?;
    let (cfg, bin_dir) = prepare(config_path, replace)?;
    refuse_second_supervisor(&ns)?;
    // Leftovers of a previous run that died (power loss, SIGKILL) would block new ports.
    let _ = namespace::cleanup_dead_nodes(&ns);

    let rt = Runtime::new("supervisor")?;
    let health = cfg
        .enabled()
        .map(|s| Ok((s.service, rt.subscriber(&topics::health(s.service.name()))?)))
        .collect::<anyhow::Result<Vec<_>>>()?;
    let env = |k: &str| std::env::var(k).ok();
    let notes = SystemdNotes::from_env(
        env("NOTIFY_SOCKET").as_deref(),
        env("WATCHDOG_USEC").as_deref(),
        env("WATCHDOG_PID").as_deref(),
        std::process::id(),
    );
    if let Some(w) = notes.watchdog_interval {
        tracing::info!(
            "systemd watchdog: WATCHDOG=1 every {} ms while healthy",
            w.as_millis()
        );
    }
    let tick = cfg.timing.tick;
    let grace = cfg.timing.grace;
    let requests = rt.subscriber(&sv::REQUEST)?;
    let mut lp = Loop {
        ns: ns.clone(),
        sup: Supervisor::new(&cfg, monotonic_ns()),
        spawner: Spawner {
            bin_dir,
            cfg,
            namespace: ns.clone(),
        },
        notes,
        health,
        status_pub: rt.publisher(&sv::STATUS)?,
        wheels: rt.publisher(&topics::WHEEL_COMMAND)?,
        ever_healthy: false,
        last_request: (0, false, String::new()),
    };
    tracing::info!(namespace = %ns, "supervising");

    let result = rt.run(Cycle::every(tick).input(&requests, None), |_| {
        lp.step(&requests);
        Ok(Flow::Continue)
    });
    if let Err(e) = &result {
        tracing::error!("supervisor loop failed: {e:#}; stopping every service");
    }

    // Shutdown: controller, actuator, then the rest; SIGKILL after the grace period.
    let now = monotonic_ns();
    let summary = lp.sup.summary(now);
    notify_systemd(lp.notes.on_shutdown(&format!("stopping ({summary})")));
    tracing::info!("stopping every service");
    let a = lp.sup.begin_shutdown(now);
    lp.execute(a);
    let limit = Instant::now() + (grace + Duration::from_secs(2)) * 8;
    while !lp.sup.is_done() {
        if Instant::now() > limit {
            tracing::error!("some services did not exit even after SIGKILL; giving up on them");
            break;
        }
        std::thread::sleep(Duration::from_millis(5));
        lp.reap_and_clean();
        let a = lp.sup.tick(monotonic_ns());
        lp.execute(a);
        lp.publish();
    }
    let _ = namespace::cleanup_dead_nodes(&ns);
    // Our own ports and node go first; then nothing of the namespace is left in /dev/shm.
    drop(lp);
    drop(requests);
    drop(rt);
    namespace::remove_namespace_files(&ns);
    tracing::info!("stopped");
    result
}
