//! Unit tests of the state machine on a virtual clock, with pretend processes.

use super::*;
use crate::config;
use std::path::Path;

const MS: u64 = 1_000_000;

/// The supervisor plus pretend children: spawns get increasing pids, signals are recorded.
struct Sim {
    sup: Supervisor,
    now: u64,
    next_pid: u32,
    spawns: Vec<(Service, u32, Option<String>)>,
    signals: Vec<(Service, u32, Signal)>,
    logs: Vec<String>,
}

impl Sim {
    fn new(launch: &str) -> Self {
        let text = format!(
            "[launch]\nstart_timeout_s = 2.0\nrestart_max = 3\nrestart_window_s = 10.0\n{launch}"
        );
        let cfg = config::parse(&text, Path::new("/etc/wheelchair/sim.toml")).unwrap();
        Self {
            sup: Supervisor::new(&cfg, 0),
            now: 0,
            next_pid: 100,
            spawns: vec![],
            signals: vec![],
            logs: vec![],
        }
    }

    fn apply(&mut self, actions: Vec<Action>) {
        for a in actions {
            match a {
                Action::Spawn(s) => {
                    self.next_pid += 1;
                    let pid = self.next_pid;
                    let backend = self.sup.unit(s).backend.as_ref().map(|b| b.to_string());
                    self.spawns.push((s, pid, backend));
                    self.sup.on_spawned(s, pid, self.now);
                }
                Action::Signal {
                    service,
                    pid,
                    signal,
                } => self.signals.push((service, pid, signal)),
                Action::Log(_, l) => self.logs.push(l),
            }
        }
    }

    fn tick(&mut self) {
        let a = self.sup.tick(self.now);
        self.apply(a);
    }

    /// Advances the clock by `ms` in 50 ms ticks; every running child in `healthy` publishes
    /// Health at each tick.
    fn run(&mut self, ms: u64, healthy: &[Service]) {
        let end = self.now + ms * MS;
        while self.now < end {
            self.now += 50 * MS;
            for &s in healthy {
                if let Some(pid) = self.sup.unit(s).pid {
                    let a = self.sup.on_health(s, running(pid, self.now / MS), self.now);
                    self.apply(a);
                }
            }
            self.tick();
        }
    }

    fn exit(&mut self, s: Service, exit: Exit) {
        let pid = self.sup.unit(s).pid.expect("running");
        let a = self.sup.on_exit(pid, exit, self.now);
        self.apply(a);
    }

    fn state(&self, s: Service) -> SupervisedState {
        self.sup.unit(s).state
    }

    fn spawned(&self) -> Vec<Service> {
        self.spawns.iter().map(|(s, _, _)| *s).collect()
    }
}

fn running(pid: u32, cycles: u64) -> HealthSample {
    HealthSample {
        pid,
        state: ServiceState::Running,
        cycles,
        last_output_ns: 0,
    }
}

const SIX: [Service; 6] = Service::PIPELINE;

#[test]
fn start_up_follows_dependency_order_and_waits_for_each_health() {
    let mut sim = Sim::new("[launch.world]\nenabled = true\n[launch.console]\nenabled = true\n");
    sim.tick();
    assert_eq!(sim.spawned(), [Service::World]);
    // Without Health the next service is not started.
    sim.run(500, &[]);
    assert_eq!(sim.spawned(), [Service::World]);
    assert!(!sim.sup.pipeline_healthy(sim.now));
    // Every service healthy at once: they still come up one per tick, in order.
    let mut all = vec![Service::World];
    all.extend(SIX);
    all.push(Service::Console);
    sim.run(1000, &all);
    assert_eq!(sim.spawned(), Service::START_ORDER);
    assert_eq!(sim.sup.phase, SupervisorPhase::Running);
    assert!(sim.sup.pipeline_healthy(sim.now));
    assert!(sim.signals.is_empty());
}

#[test]
fn an_exit_restarts_only_that_service_after_100_ms() {
    let mut sim = Sim::new("");
    sim.run(1000, &SIX);
    assert!(sim.sup.pipeline_healthy(sim.now));
    let before: Vec<_> = SIX.iter().map(|&s| sim.sup.unit(s).pid).collect();
    sim.exit(Service::Mapper, Exit::Signal(9));
    assert_eq!(sim.state(Service::Mapper), SupervisedState::Backoff);
    assert!(!sim.sup.pipeline_healthy(sim.now));
    sim.run(50, &SIX);
    assert_eq!(sim.spawns.len(), 6, "not before the 100 ms delay");
    sim.run(50, &SIX);
    assert_eq!(sim.spawns.len(), 7);
    assert_eq!(sim.spawns[6].0, Service::Mapper);
    sim.run(100, &SIX);
    assert!(sim.sup.pipeline_healthy(sim.now));
    for (i, &s) in SIX.iter().enumerate() {
        let u = sim.sup.unit(s);
        if s == Service::Mapper {
            assert_eq!(u.restarts, 1);
            assert_ne!(u.pid, before[i]);
            assert_eq!(u.last_exit, Some(Exit::Signal(9)));
        } else {
            assert_eq!(u.restarts, 0, "{s} was restarted");
            assert_eq!(u.pid, before[i]);
        }
    }
}

#[test]
fn a_crash_loop_is_capped_then_failed_and_the_wheels_are_stopped() {
    let mut sim = Sim::new("");
    sim.run(1000, &SIX);
    let mut delays = vec![];
    let mut last = sim.now;
    while sim.state(Service::Controller) != SupervisedState::Failed {
        assert!(sim.spawns.len() < 20, "never gave up");
        if sim.sup.unit(Service::Controller).pid.is_some() {
            sim.exit(Service::Controller, Exit::Code(1));
            last = sim.now;
            assert!(
                sim.sup.wheels_need_stop(),
                "wheels must stop while it is down"
            );
        }
        let n = sim.spawns.len();
        sim.run(50, &[]);
        if sim.spawns.len() > n {
            delays.push((sim.now - last) / MS);
        }
    }
    // restart_max = 3: delays 100, 200, 400 ms (to the 50 ms tick), then failed.
    assert_eq!(delays, [100, 200, 400]);
    assert_eq!(sim.sup.unit(Service::Controller).restarts, 3);
    assert!(sim.sup.wheels_need_stop());
    assert!(!sim.sup.pipeline_healthy(sim.now));
    assert!(sim.sup.summary(sim.now).contains("FAILED: controller"));
    // The rest keeps running.
    sim.run(2000, &SIX);
    for s in &SIX[..5] {
        assert_eq!(sim.state(*s), SupervisedState::Running, "{s}");
    }
    assert_eq!(sim.state(Service::Controller), SupervisedState::Failed);
}

#[test]
fn a_service_silent_for_the_hung_timeout_is_killed_and_restarted() {
    let mut sim = Sim::new("");
    sim.run(1000, &SIX);
    let pid = sim.sup.unit(Service::Sensor).pid.unwrap();
    let others: Vec<_> = SIX
        .iter()
        .copied()
        .filter(|&s| s != Service::Sensor)
        .collect();
    sim.run(900, &others);
    assert!(sim.signals.is_empty(), "killed too early");
    sim.run(150, &others);
    assert_eq!(sim.signals, [(Service::Sensor, pid, Signal::Kill)]);
    assert_eq!(sim.state(Service::Sensor), SupervisedState::Stopping);
    let a = sim.sup.on_exit(pid, Exit::Signal(9), sim.now);
    sim.apply(a);
    sim.run(200, &SIX);
    assert_eq!(sim.state(Service::Sensor), SupervisedState::Running);
    assert_eq!(sim.sup.unit(Service::Sensor).restarts, 1);
    assert!(sim.logs.iter().any(|l| l.contains("sensor: hung")));
}

#[test]
fn a_start_timeout_kills_and_retries() {
    let mut sim = Sim::new("");
    sim.tick();
    let pid = sim.sup.unit(Service::Actuator).pid.unwrap();
    sim.run(1950, &[]);
    assert!(sim.signals.is_empty());
    sim.run(100, &[]);
    assert_eq!(sim.signals, [(Service::Actuator, pid, Signal::Kill)]);
    let a = sim.sup.on_exit(pid, Exit::Signal(9), sim.now);
    sim.apply(a);
    sim.run(100, &SIX);
    assert_eq!(sim.spawned(), [Service::Actuator, Service::Actuator]);
    // Once the actuator is healthy start-up goes on.
    sim.run(500, &SIX);
    assert_eq!(sim.spawns.len(), 7);
}

#[test]
fn health_from_a_previous_process_does_not_count() {
    let mut sim = Sim::new("");
    sim.tick();
    let pid = sim.sup.unit(Service::Actuator).pid.unwrap();
    let a = sim
        .sup
        .on_health(Service::Actuator, running(pid + 1000, 1), sim.now);
    assert!(a.is_empty());
    assert_eq!(sim.state(Service::Actuator), SupervisedState::Starting);
    sim.sup
        .on_health(Service::Actuator, running(pid, 1), sim.now);
    assert_eq!(sim.state(Service::Actuator), SupervisedState::Running);
}

#[test]
fn a_service_still_loading_is_under_the_start_timeout_not_the_hung_timeout() {
    let mut sim = Sim::new("");
    sim.tick();
    let pid = sim.sup.unit(Service::Actuator).pid.unwrap();
    // Health says Starting (Runtime::new done, loop not entered) for 1.5 s: not hung.
    let starting = HealthSample {
        state: ServiceState::Starting,
        ..running(pid, 0)
    };
    for _ in 0..30 {
        sim.now += 50 * MS;
        sim.sup.on_health(Service::Actuator, starting, sim.now);
        sim.tick();
    }
    assert!(sim.signals.is_empty());
    assert_eq!(sim.state(Service::Actuator), SupervisedState::Starting);
    assert_eq!(sim.spawns.len(), 1, "the next service waits");
    sim.run(50, &SIX);
    assert_eq!(sim.state(Service::Actuator), SupervisedState::Running);
    // A Stopping Health is no sign of life: silent for the hung timeout, it is killed.
    let stopping = HealthSample {
        state: ServiceState::Stopping,
        ..running(pid, 0)
    };
    for _ in 0..21 {
        sim.now += 50 * MS;
        sim.sup.on_health(Service::Actuator, stopping, sim.now);
        sim.tick();
    }
    assert_eq!(sim.signals, [(Service::Actuator, pid, Signal::Kill)]);
}

#[test]
fn a_restart_request_swaps_the_backend_of_one_service() {
    let mut sim = Sim::new("[launch.sensor]\nbackend = \"urg\"\n");
    sim.run(1000, &SIX);
    let pid = sim.sup.unit(Service::Sensor).pid.unwrap();
    let sim_backend = Backend::parse(Service::Sensor, "sim", str::to_string).unwrap();
    let (text, a) = sim
        .sup
        .request_restart(Service::Sensor, Some(sim_backend), sim.now)
        .unwrap();
    sim.apply(a);
    assert!(text.contains("backend sim"), "{text}");
    assert_eq!(sim.signals, [(Service::Sensor, pid, Signal::Term)]);
    sim.run(100, &SIX);
    sim.exit(Service::Sensor, Exit::Code(0));
    sim.run(100, &SIX);
    let last = sim.spawns.last().unwrap();
    assert_eq!((last.0, last.2.as_deref()), (Service::Sensor, Some("sim")));
    assert_eq!(sim.state(Service::Sensor), SupervisedState::Running);
    assert_eq!(sim.spawns.len(), 7, "only the sensor was started again");
    // A service that ignores SIGTERM gets SIGKILL after the grace period (2 s default).
    let pid = sim.sup.unit(Service::Planner).pid.unwrap();
    let (_, a) = sim
        .sup
        .request_restart(Service::Planner, None, sim.now)
        .unwrap();
    sim.apply(a);
    sim.run(1950, &SIX);
    assert_eq!(
        sim.signals.last(),
        Some(&(Service::Planner, pid, Signal::Term))
    );
    sim.run(100, &SIX);
    assert_eq!(
        sim.signals.last(),
        Some(&(Service::Planner, pid, Signal::Kill))
    );
    // Requests naming a disabled service are refused.
    assert!(sim
        .sup
        .request_restart(Service::World, None, sim.now)
        .is_err());
}

#[test]
fn a_failed_service_can_be_restarted_by_request() {
    let mut sim = Sim::new("[launch.mapper]\nrestart = \"never\"\n");
    sim.run(1000, &SIX);
    sim.exit(Service::Mapper, Exit::Code(3));
    assert_eq!(sim.state(Service::Mapper), SupervisedState::Failed);
    sim.sup
        .request_restart(Service::Mapper, None, sim.now)
        .unwrap();
    sim.run(100, &SIX);
    assert_eq!(sim.state(Service::Mapper), SupervisedState::Running);
}

#[test]
fn shutdown_stops_controller_then_actuator_then_the_rest_in_reverse() {
    let mut sim = Sim::new("[launch.world]\nenabled = true\n[launch.console]\nenabled = true\n");
    let mut all = vec![Service::World];
    all.extend(SIX);
    all.push(Service::Console);
    sim.run(1000, &all);
    let a = sim.sup.begin_shutdown(sim.now);
    sim.apply(a);
    let mut order = vec![];
    for _ in 0..8 {
        let (s, pid, sig) = *sim.signals.last().unwrap();
        assert_eq!(sig, Signal::Term);
        order.push(s);
        // Nothing else is signalled before this one has gone.
        sim.run(100, &all);
        assert_eq!(sim.signals.last().unwrap().1, pid);
        let a = sim.sup.on_exit(pid, Exit::Code(0), sim.now);
        sim.apply(a);
        sim.tick();
    }
    assert_eq!(order, Service::STOP_ORDER);
    assert!(sim.sup.is_done());
    assert_eq!(sim.spawns.len(), 8, "nothing restarted during shutdown");
    assert!(sim
        .sup
        .units()
        .iter()
        .all(|u| u.state == SupervisedState::Stopped));
}

#[test]
fn shutdown_kills_a_service_that_ignores_sigterm_after_the_grace_period() {
    let mut sim = Sim::new("");
    sim.run(1000, &SIX);
    let ctl = sim.sup.unit(Service::Controller).pid.unwrap();
    let a = sim.sup.begin_shutdown(sim.now);
    sim.apply(a);
    sim.run(1950, &[]);
    assert_eq!(sim.signals, [(Service::Controller, ctl, Signal::Term)]);
    sim.run(100, &[]);
    assert_eq!(
        sim.signals.last(),
        Some(&(Service::Controller, ctl, Signal::Kill))
    );
    assert!(sim.sup.wheels_need_stop());
    // A service in back-off is simply not restarted.
    sim.sup.on_exit(ctl, Exit::Signal(9), sim.now);
    sim.tick();
    assert_eq!(sim.signals.last().unwrap().0, Service::Actuator);
}

#[test]
fn the_status_table_reports_each_service() {
    let mut sim = Sim::new("[launch.sensor]\nbackend = \"sim\"\n");
    sim.run(3000, &SIX);
    sim.exit(Service::Mapper, Exit::Signal(9));
    let mut st: SupervisorStatus = bytemuck::Zeroable::zeroed();
    sim.sup.fill_status(sim.now, 42, &mut st);
    assert_eq!(st.count, 8);
    assert_eq!(st.pid, 42);
    let sensor = status_row(&st, "sensor").unwrap();
    assert_eq!(shared_types::msg::read_str(&sensor.backend), "sim");
    assert_eq!(
        SupervisedState::from_u8(sensor.state),
        SupervisedState::Running
    );
    // Health at every 50 ms tick, counting cycles in ms: 1000 cycles per second.
    assert!(
        (sensor.cycle_rate_hz - 1000.0).abs() < 1.0,
        "{}",
        sensor.cycle_rate_hz
    );
    assert!(sensor.uptime_ns > 2000 * MS);
    assert_eq!(sensor.last_output_age_ns, u64::MAX);
    let mapper = status_row(&st, "mapper").unwrap();
    assert_eq!(mapper.pid, 0);
    assert_eq!(mapper.restarts, 1);
    assert_eq!(mapper.last_exit, 137);
    let world = status_row(&st, "world").unwrap();
    assert_eq!(
        SupervisedState::from_u8(world.state),
        SupervisedState::Disabled
    );
}
