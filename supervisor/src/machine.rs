//! The supervisor's state machine, free of processes and IPC: it is told what happened (a tick,
//! a child's exit, a `Health`, a restart request, a shutdown) with the monotonic time, and
//! answers with [`Action`]s for the caller to carry out (spawn, signal). Every rule lives here
//! and is unit-tested on a virtual clock:
//!
//! * start in dependency order, the next service only once the previous one is healthy (or
//!   has failed), a start timeout for the first `Health`;
//! * restart after an exit with the doubling delay and the cap of [`crate::restart`];
//! * a running service with no `Health` for the hung timeout is killed and restarted;
//! * a restart request (optionally with a new backend) stops one service and starts it again,
//!   the others untouched;
//! * shutdown stops the controller, then the actuator, then the rest in reverse start order,
//!   each with SIGTERM and, after the grace period, SIGKILL.

use crate::config::{LaunchConfig, Timing};
use crate::restart::{Decision, RestartHistory, RestartPolicy};
use crate::service::{Backend, Service};
use shared_types::msg::{write_str, ServiceState};
use shared_types::supervisor::{
    ServiceStatus, SupervisedState, SupervisorPhase, SupervisorStatus, MAX_SUPERVISED,
};
use std::time::Duration;

/// A signal the supervisor sends.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Signal {
    Term,
    Kill,
}

/// How much a log line matters.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Level {
    Info,
    Warn,
    Error,
}

/// What the caller must do.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Action {
    /// Start the service's process (with [`Unit::backend`]) and report it with
    /// [`Supervisor::on_spawned`] or [`Supervisor::on_spawn_failed`].
    Spawn(Service),
    /// Send `signal` to `pid`.
    Signal {
        service: Service,
        pid: u32,
        signal: Signal,
    },
    /// Log this line.
    Log(Level, String),
}

/// How a child ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Exit {
    Code(i32),
    Signal(i32),
}

impl Exit {
    /// Exit code, or 128 + signal number (the shell's convention).
    pub fn as_i32(self) -> i32 {
        match self {
            Exit::Code(c) => c,
            Exit::Signal(s) => 128 + s,
        }
    }
}

impl std::fmt::Display for Exit {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Exit::Code(c) => write!(f, "exit status {c}"),
            Exit::Signal(s) => write!(f, "signal {s}"),
        }
    }
}

/// Why the supervisor is stopping a service.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StopReason {
    Hung,
    StartTimeout,
    Request,
    Shutdown,
}

/// What the supervisor reads from one `Health` message.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct HealthSample {
    pub pid: u32,
    pub state: ServiceState,
    /// Cycles run since the service started.
    pub cycles: u64,
    /// Send time of its latest output (0: none yet).
    pub last_output_ns: u64,
}

impl HealthSample {
    /// The fields of a `Health` message.
    pub fn of(h: &shared_types::msg::Health) -> Self {
        Self {
            pid: h.pid,
            state: h.state(),
            cycles: h.cycles,
            last_output_ns: h.last_output_ns,
        }
    }
}

/// Cycles per second from successive `Health::cycles`, measured over about one second.
#[derive(Clone, Copy, Debug, Default)]
pub struct RateMeter {
    reference: Option<(u64, u64)>,
    rate_hz: f64,
}

impl RateMeter {
    /// Adds a sample: `cycles` run so far, at `now_ns`.
    pub fn sample(&mut self, cycles: u64, now_ns: u64) {
        match self.reference {
            None => self.reference = Some((cycles, now_ns)),
            Some((c0, t0)) if now_ns.saturating_sub(t0) >= 1_000_000_000 => {
                let dt = (now_ns - t0) as f64 * 1e-9;
                self.rate_hz = cycles.saturating_sub(c0) as f64 / dt;
                self.reference = Some((cycles, now_ns));
            }
            Some(_) => {}
        }
    }
    /// The latest rate (0 until a second has been measured).
    pub fn rate_hz(&self) -> f64 {
        self.rate_hz
    }
}

/// One supervised service.
#[derive(Clone, Debug)]
pub struct Unit {
    pub service: Service,
    pub enabled: bool,
    pub backend: Option<Backend>,
    pub policy: RestartPolicy,
    pub state: SupervisedState,
    /// The running child, if any.
    pub pid: Option<u32>,
    /// When the current child was started.
    pub started_ns: u64,
    /// Latest `Health` from the current child.
    pub last_health_ns: Option<u64>,
    /// Send time of the child's latest output (from its `Health`; 0: none).
    pub last_output_ns: u64,
    /// Restarts so far (crashes, hangs, start timeouts and requests).
    pub restarts: u32,
    pub last_exit: Option<Exit>,
    pub rate: RateMeter,
    restart_at_ns: u64,
    history: RestartHistory,
    stop: Option<StopReason>,
    term_sent_ns: Option<u64>,
    kill_sent: bool,
    ever_spawned: bool,
    pending_backend: Option<Backend>,
}

impl Unit {
    fn new(
        service: Service,
        enabled: bool,
        backend: Option<Backend>,
        policy: RestartPolicy,
    ) -> Self {
        Self {
            service,
            enabled,
            backend,
            policy,
            state: if enabled {
                SupervisedState::Waiting
            } else {
                SupervisedState::Disabled
            },
            pid: None,
            started_ns: 0,
            last_health_ns: None,
            last_output_ns: 0,
            restarts: 0,
            last_exit: None,
            rate: RateMeter::default(),
            restart_at_ns: 0,
            history: RestartHistory::default(),
            stop: None,
            term_sent_ns: None,
            kill_sent: false,
            ever_spawned: false,
            pending_backend: None,
        }
    }

    fn settled(&self) -> bool {
        matches!(
            self.state,
            SupervisedState::Running
                | SupervisedState::Failed
                | SupervisedState::Exited
                | SupervisedState::Disabled
        )
    }
}

fn ns(d: Duration) -> u64 {
    d.as_nanos() as u64
}

fn ms(d_ns: u64) -> u64 {
    d_ns / 1_000_000
}

/// The state of every service and of the supervisor itself.
#[derive(Clone, Debug)]
pub struct Supervisor {
    pub timing: Timing,
    pub phase: SupervisorPhase,
    units: Vec<Unit>,
    started_ns: u64,
}

impl Supervisor {
    /// Every service of `config` (disabled ones too), nothing started yet.
    pub fn new(config: &LaunchConfig, now_ns: u64) -> Self {
        Self {
            timing: config.timing,
            phase: SupervisorPhase::Starting,
            units: config
                .services
                .iter()
                .map(|s| Unit::new(s.service, s.enabled, s.backend.clone(), s.policy))
                .collect(),
            started_ns: now_ns,
        }
    }

    /// The units, in start order.
    pub fn units(&self) -> &[Unit] {
        &self.units
    }

    /// The unit of `service`.
    pub fn unit(&self, service: Service) -> &Unit {
        self.units
            .iter()
            .find(|u| u.service == service)
            .expect("every service has a unit")
    }

    fn unit_mut(&mut self, service: Service) -> &mut Unit {
        self.units
            .iter_mut()
            .find(|u| u.service == service)
            .expect("every service has a unit")
    }

    /// Which service runs as `pid`.
    pub fn service_of(&self, pid: u32) -> Option<Service> {
        self.units
            .iter()
            .find(|u| u.pid == Some(pid))
            .map(|u| u.service)
    }

    /// Every enabled service is running with `Health` younger than the hung timeout, and
    /// start-up is over: what `READY=1` and `WATCHDOG=1` stand for.
    pub fn pipeline_healthy(&self, now_ns: u64) -> bool {
        self.phase == SupervisorPhase::Running
            && self.units.iter().filter(|u| u.enabled).all(|u| {
                u.state == SupervisedState::Running
                    && u.last_health_ns
                        .is_some_and(|t| now_ns.saturating_sub(t) < ns(self.timing.hung_timeout))
            })
    }

    /// The controller has run and is not running now: the supervisor must command the wheels
    /// to stop (the actuator's deadman would stop them too, this makes it explicit and fast).
    pub fn wheels_need_stop(&self) -> bool {
        let c = self.unit(Service::Controller);
        c.enabled && c.ever_spawned && c.state != SupervisedState::Running
    }

    /// Whether shutdown has finished: no child left.
    pub fn is_done(&self) -> bool {
        self.phase == SupervisorPhase::Stopping && self.units.iter().all(|u| u.pid.is_none())
    }

    /// Advances timers: start sequencing, start timeouts, hung detection, restart delays,
    /// grace periods and the shutdown sequence.
    pub fn tick(&mut self, now_ns: u64) -> Vec<Action> {
        let mut actions = Vec::new();
        if self.phase == SupervisorPhase::Stopping {
            self.shutdown_step(now_ns, &mut actions);
            return actions;
        }
        let timing = self.timing;
        for u in self.units.iter_mut() {
            match u.state {
                SupervisedState::Starting
                    if u.pid.is_some()
                        && now_ns.saturating_sub(u.started_ns) >= ns(timing.start_timeout) =>
                {
                    actions.push(Action::Log(
                        Level::Warn,
                        format!(
                            "{}: no Health within the start timeout of {} ms; killing it",
                            u.service,
                            timing.start_timeout.as_millis()
                        ),
                    ));
                    kill(u, StopReason::StartTimeout, &mut actions);
                }
                SupervisedState::Running => {
                    let last = u.last_health_ns.unwrap_or(u.started_ns);
                    if now_ns.saturating_sub(last) >= ns(timing.hung_timeout) {
                        actions.push(Action::Log(
                            Level::Warn,
                            format!(
                                "{}: hung (pid {}, no Health for {} ms); killing it",
                                u.service,
                                u.pid.unwrap_or(0),
                                ms(now_ns.saturating_sub(last))
                            ),
                        ));
                        kill(u, StopReason::Hung, &mut actions);
                    }
                }
                SupervisedState::Stopping => {
                    if let (Some(pid), Some(t), false) = (u.pid, u.term_sent_ns, u.kill_sent) {
                        if now_ns.saturating_sub(t) >= ns(timing.grace) {
                            actions.push(Action::Log(
                                Level::Warn,
                                format!(
                                    "{}: still running {} ms after SIGTERM; SIGKILL",
                                    u.service,
                                    timing.grace.as_millis()
                                ),
                            ));
                            u.kill_sent = true;
                            actions.push(Action::Signal {
                                service: u.service,
                                pid,
                                signal: Signal::Kill,
                            });
                        }
                    }
                }
                SupervisedState::Backoff if now_ns >= u.restart_at_ns => {
                    u.state = SupervisedState::Starting;
                    actions.push(Action::Spawn(u.service));
                }
                _ => {}
            }
        }
        if self.phase == SupervisorPhase::Starting {
            // The first waiting service starts once every enabled service before it is settled.
            let mut all_before_settled = true;
            let mut any_waiting = false;
            for u in self.units.iter_mut() {
                if u.state == SupervisedState::Waiting {
                    any_waiting = true;
                    if all_before_settled {
                        u.state = SupervisedState::Starting;
                        actions.push(Action::Spawn(u.service));
                    }
                    break;
                }
                all_before_settled &= u.settled();
            }
            if !any_waiting {
                self.phase = SupervisorPhase::Running;
                let failed: Vec<_> = self
                    .units
                    .iter()
                    .filter(|u| u.state == SupervisedState::Failed)
                    .map(|u| u.service.name())
                    .collect();
                actions.push(Action::Log(
                    if failed.is_empty() {
                        Level::Info
                    } else {
                        Level::Error
                    },
                    if failed.is_empty() {
                        format!(
                            "every service started in {} ms",
                            ms(now_ns.saturating_sub(self.started_ns))
                        )
                    } else {
                        format!("every service started; failed: {}", failed.join(", "))
                    },
                ));
            }
        }
        actions
    }

    fn shutdown_step(&mut self, now_ns: u64, actions: &mut Vec<Action>) {
        let grace = ns(self.timing.grace);
        for service in Service::STOP_ORDER {
            let u = self.unit_mut(service);
            let Some(pid) = u.pid else { continue };
            u.state = SupervisedState::Stopping;
            match (u.term_sent_ns, u.kill_sent) {
                (_, true) => {}
                (None, false) => {
                    u.stop = Some(StopReason::Shutdown);
                    u.term_sent_ns = Some(now_ns);
                    actions.push(Action::Signal {
                        service,
                        pid,
                        signal: Signal::Term,
                    });
                }
                (Some(t), false) => {
                    if now_ns.saturating_sub(t) >= grace {
                        u.kill_sent = true;
                        actions.push(Action::Log(
                            Level::Warn,
                            format!("{service}: still running after the grace period; SIGKILL"),
                        ));
                        actions.push(Action::Signal {
                            service,
                            pid,
                            signal: Signal::Kill,
                        });
                    }
                }
            }
            // One service at a time: the next is stopped only when this one is gone.
            return;
        }
    }

    /// Starts the shutdown: nothing is restarted any more; [`Supervisor::tick`] stops the
    /// children one by one in [`Service::STOP_ORDER`].
    pub fn begin_shutdown(&mut self, now_ns: u64) -> Vec<Action> {
        self.phase = SupervisorPhase::Stopping;
        for u in self.units.iter_mut() {
            if u.pid.is_none() && u.enabled {
                u.state = SupervisedState::Stopped;
            }
        }
        self.tick(now_ns)
    }

    /// The caller started `service` as `pid`.
    pub fn on_spawned(&mut self, service: Service, pid: u32, now_ns: u64) {
        let u = self.unit_mut(service);
        u.pid = Some(pid);
        u.state = SupervisedState::Starting;
        u.started_ns = now_ns;
        u.last_health_ns = None;
        u.last_output_ns = 0;
        u.rate = RateMeter::default();
        u.stop = None;
        u.term_sent_ns = None;
        u.kill_sent = false;
        u.ever_spawned = true;
    }

    /// The caller could not start `service` (missing binary, fork failure): handled like an
    /// immediate exit, so the restart policy applies.
    pub fn on_spawn_failed(&mut self, service: Service, error: &str, now_ns: u64) -> Vec<Action> {
        let mut actions = vec![Action::Log(
            Level::Error,
            format!("{service}: cannot start: {error}"),
        )];
        let u = self.unit_mut(service);
        u.ever_spawned = true;
        u.stop = None;
        u.last_exit = Some(Exit::Code(127));
        self.after_exit(service, false, now_ns, &mut actions);
        actions
    }

    /// The child `pid` ended (reaped). Unknown pids are ignored.
    pub fn on_exit(&mut self, pid: u32, exit: Exit, now_ns: u64) -> Vec<Action> {
        let mut actions = Vec::new();
        let Some(service) = self.service_of(pid) else {
            return actions;
        };
        let stopping = self.phase == SupervisorPhase::Stopping;
        let u = self.unit_mut(service);
        u.pid = None;
        u.last_exit = Some(exit);
        u.last_health_ns = None;
        let uptime = ms(now_ns.saturating_sub(u.started_ns));
        if stopping {
            u.state = SupervisedState::Stopped;
            actions.push(Action::Log(
                Level::Info,
                format!("{service}: stopped ({exit})"),
            ));
            return actions;
        }
        match u.stop {
            Some(StopReason::Request) => {
                if let Some(b) = u.pending_backend.take() {
                    u.backend = Some(b);
                }
                u.restarts += 1;
                u.state = SupervisedState::Backoff;
                u.restart_at_ns = now_ns;
                u.stop = None;
                let backend = u
                    .backend
                    .as_ref()
                    .map(|b| format!(" with backend {b}"))
                    .unwrap_or_default();
                actions.push(Action::Log(
                    Level::Info,
                    format!("{service}: stopped on request ({exit}); starting it{backend}"),
                ));
            }
            reason => {
                let clean = reason.is_none() && exit == Exit::Code(0);
                let why = match reason {
                    Some(StopReason::Hung) => "killed as hung".to_string(),
                    Some(StopReason::StartTimeout) => "killed at its start timeout".to_string(),
                    _ => format!("exited ({exit}) after {uptime} ms"),
                };
                actions.push(Action::Log(Level::Warn, format!("{service}: {why}")));
                self.after_exit(service, clean, now_ns, &mut actions);
            }
        }
        actions
    }

    fn after_exit(
        &mut self,
        service: Service,
        clean: bool,
        now_ns: u64,
        actions: &mut Vec<Action>,
    ) {
        let is_controller = service == Service::Controller;
        let u = self.unit_mut(service);
        u.stop = None;
        match u.history.on_exit(&u.policy, now_ns, clean) {
            Decision::RestartAfter(d) => {
                u.restarts += 1;
                u.state = SupervisedState::Backoff;
                u.restart_at_ns = now_ns + ns(d);
                actions.push(Action::Log(
                    Level::Warn,
                    format!("{service}: restart {} in {} ms", u.restarts, d.as_millis()),
                ));
            }
            Decision::GiveUp => {
                u.state = SupervisedState::Failed;
                actions.push(Action::Log(
                    Level::Error,
                    format!(
                        "{service}: FAILED after {} restarts within {} s; left down{}",
                        u.history.recent(),
                        u.policy.window.as_secs_f64(),
                        if is_controller {
                            "; wheels commanded to stop"
                        } else {
                            ""
                        }
                    ),
                ));
            }
            Decision::LeaveExited => {
                u.state = SupervisedState::Exited;
                actions.push(Action::Log(
                    Level::Warn,
                    format!("{service}: exited cleanly; not restarted (restart = on-failure)"),
                ));
            }
        }
    }

    /// A `Health` from `pid` claiming to be `service`, reporting `state`: only the current
    /// child's counts. A service is healthy once it reports `Running` or `Degraded` (it is in
    /// its loop); `Starting` (still loading, before its loop) keeps it under the start timeout
    /// rather than the hung timeout; `Stopping`/`Failed` do not count as a sign of life.
    pub fn on_health(
        &mut self,
        service: Service,
        health: HealthSample,
        now_ns: u64,
    ) -> Vec<Action> {
        let mut actions = Vec::new();
        let HealthSample {
            pid,
            state,
            cycles,
            last_output_ns,
        } = health;
        let u = self.unit_mut(service);
        if u.pid != Some(pid) {
            return actions;
        }
        match state {
            ServiceState::Running | ServiceState::Degraded => {}
            ServiceState::Starting | ServiceState::Stopping | ServiceState::Failed => {
                return actions
            }
        }
        u.last_health_ns = Some(now_ns);
        u.last_output_ns = last_output_ns;
        u.rate.sample(cycles, now_ns);
        if u.state == SupervisedState::Starting {
            u.state = SupervisedState::Running;
            actions.push(Action::Log(
                Level::Info,
                format!(
                    "{service}: healthy (pid {pid}, {} ms after start)",
                    ms(now_ns.saturating_sub(u.started_ns))
                ),
            ));
        }
        actions
    }

    /// Restarts `service` now, with `backend` when given (a run-time backend swap); the other
    /// services are not touched. Returns what was done, or why not.
    pub fn request_restart(
        &mut self,
        service: Service,
        backend: Option<Backend>,
        now_ns: u64,
    ) -> Result<(String, Vec<Action>), String> {
        if self.phase == SupervisorPhase::Stopping {
            return Err("the supervisor is shutting down".into());
        }
        let u = self.unit_mut(service);
        if !u.enabled {
            return Err(format!(
                "service {service} is not enabled in the launch config"
            ));
        }
        let with = backend
            .as_ref()
            .map(|b| format!(" with backend {b}"))
            .unwrap_or_default();
        let mut actions = Vec::new();
        match (u.state, u.pid) {
            (SupervisedState::Waiting, _) => {
                if backend.is_some() {
                    u.backend = backend;
                }
                Ok((
                    format!("{service} has not started yet; it will start{with}"),
                    actions,
                ))
            }
            (_, Some(pid)) => {
                u.pending_backend = backend;
                u.stop = Some(StopReason::Request);
                if u.term_sent_ns.is_none() && !u.kill_sent {
                    u.term_sent_ns = Some(now_ns);
                    actions.push(Action::Signal {
                        service,
                        pid,
                        signal: Signal::Term,
                    });
                }
                u.state = SupervisedState::Stopping;
                Ok((format!("restarting {service} (pid {pid}){with}"), actions))
            }
            (_, None) => {
                if backend.is_some() {
                    u.backend = backend;
                }
                u.history.clear();
                u.restarts += 1;
                u.state = SupervisedState::Backoff;
                u.restart_at_ns = now_ns;
                Ok((format!("starting {service}{with}"), actions))
            }
        }
    }

    /// One-line summary for systemd's `STATUS=` and the log.
    pub fn summary(&self, now_ns: u64) -> String {
        let enabled: Vec<&Unit> = self.units.iter().filter(|u| u.enabled).collect();
        let running = enabled
            .iter()
            .filter(|u| u.state == SupervisedState::Running)
            .count();
        let restarts: u32 = enabled.iter().map(|u| u.restarts).sum();
        let failed: Vec<_> = enabled
            .iter()
            .filter(|u| u.state == SupervisedState::Failed)
            .map(|u| u.service.name())
            .collect();
        let mut s = format!(
            "{}: {running}/{} running, {restarts} restarts",
            if self.pipeline_healthy(now_ns) {
                "healthy"
            } else {
                self.phase.name()
            },
            enabled.len()
        );
        if !failed.is_empty() {
            s.push_str(&format!(", FAILED: {}", failed.join(" ")));
        }
        if self.wheels_need_stop() {
            s.push_str(", wheels stopped");
        }
        s
    }

    /// Fills the status table (everything but the request fields and the header).
    pub fn fill_status(&self, now_ns: u64, pid: u32, st: &mut SupervisorStatus) {
        st.pid = pid;
        st.phase = self.phase as u8;
        st.healthy = self.pipeline_healthy(now_ns) as u8;
        st.wheels_stopped = self.wheels_need_stop() as u8;
        st.uptime_ns = now_ns.saturating_sub(self.started_ns);
        st.count = self.units.len().min(MAX_SUPERVISED) as u32;
        for (row, u) in st.services.iter_mut().zip(self.units.iter()) {
            *row = bytemuck::Zeroable::zeroed();
            write_str(&mut row.service, u.service.name());
            if let Some(b) = &u.backend {
                write_str(&mut row.backend, &b.to_string());
            }
            row.state = u.state as u8;
            row.pid = u.pid.unwrap_or(0);
            row.restarts = u.restarts;
            row.last_exit = u.last_exit.map(Exit::as_i32).unwrap_or(-1);
            row.uptime_ns = match u.pid {
                Some(_) => now_ns.saturating_sub(u.started_ns),
                None => 0,
            };
            row.cycle_rate_hz = if u.pid.is_some() {
                u.rate.rate_hz()
            } else {
                0.0
            };
            row.last_output_age_ns = match (u.pid, u.last_output_ns) {
                (Some(_), t) if t != 0 => now_ns.saturating_sub(t),
                _ => u64::MAX,
            };
            row.health_age_ns = match u.last_health_ns {
                Some(t) => now_ns.saturating_sub(t),
                None => u64::MAX,
            };
        }
    }
}

fn kill(u: &mut Unit, reason: StopReason, actions: &mut Vec<Action>) {
    let Some(pid) = u.pid else { return };
    u.stop = Some(reason);
    u.kill_sent = true;
    u.state = SupervisedState::Stopping;
    actions.push(Action::Signal {
        service: u.service,
        pid,
        signal: Signal::Kill,
    });
}

/// Row `service` of a status table.
pub fn status_row(st: &SupervisorStatus, service: &str) -> Option<ServiceStatus> {
    st.rows()
        .iter()
        .find(|r| shared_types::msg::read_str(&r.service) == service)
        .copied()
}

#[cfg(test)]
#[path = "machine_tests.rs"]
mod tests;
