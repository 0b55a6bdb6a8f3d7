//! The supervisor (`wheelchair up`) under test: launch configs whose services are played by
//! `wheelchair-probe idle --name <svc>` (a runtime loop publishing Health at 10 Hz, through the
//! launch config's `binary` override, so a test depends on no service's own behaviour), a
//! running supervisor with a reader of its status, and the lookups on that status.

use crate::TestEnv;
use shared_types::msg::read_str;
use shared_types::supervisor::{self as sv, ServiceStatus, SupervisedState, SupervisorStatus};
use std::time::{Duration, Instant};
use wheelchair_runtime::{Runtime, Subscriber};

/// Every service the launch config knows, in start order.
pub const ALL: [&str; 7] = [
    "world",
    "actuator",
    "sensor",
    "mapper",
    "localizer",
    "planner",
    "controller",
];

/// A launch config where each service in `probes` is a probe stand-in and every other one is
/// disabled; `globals` goes into `[launch]` and `extra` is appended (per-service tables must not
/// repeat the probes').
pub fn probe_config(probes: &[&str], globals: &str, extra: &str) -> String {
    let mut s = format!(
        "[launch]\nstart_timeout_s = 5.0\nhung_timeout_s = 1.0\ngrace_period_s = 1.0\n\
         restart_max = 3\nrestart_window_s = 20.0\n{globals}\n"
    );
    for svc in ALL {
        if probes.contains(&svc) {
            s.push_str(&format!(
                "[launch.{svc}]\nenabled = true\nbinary = \"wheelchair-probe\"\nargs = [\"idle\", \"--name\", \"{svc}\"]\n"
            ));
        } else if !extra.contains(&format!("[launch.{svc}]")) {
            s.push_str(&format!("[launch.{svc}]\nenabled = false\n"));
        }
    }
    s.push_str(extra);
    s
}

/// A running supervisor in its own namespace, and a status reader. Fields drop in order: the
/// test's own node goes before the environment kills the supervisor and removes the files.
pub struct Sup {
    status: Subscriber<SupervisorStatus>,
    /// The test's own node in the supervisor's namespace.
    pub rt: Runtime,
    latest: Option<SupervisorStatus>,
    /// The environment; the supervisor is its child `sup`.
    pub env: TestEnv,
}

impl Sup {
    /// Writes `config` as the launch config and starts `wheelchair up` on it with `args`.
    pub fn start(tag: &str, config: &str, args: &[&str]) -> Sup {
        let mut env = TestEnv::new(tag);
        let path = env.dir.path().join("launch.toml");
        std::fs::write(&path, config).unwrap();
        let mut a = vec!["up", "--config", path.to_str().unwrap()];
        a.extend_from_slice(args);
        env.spawn("sup", "wheelchair", &a);
        let rt = env.runtime("test");
        let status = rt.subscriber(&sv::STATUS).unwrap();
        Sup {
            env,
            rt,
            status,
            latest: None,
        }
    }

    /// The newest status (kept from earlier reads when nothing new arrived).
    pub fn status(&mut self) -> Option<SupervisorStatus> {
        if let Some(s) = self.status.latest().unwrap() {
            self.latest = Some(*s);
        }
        self.latest
    }

    /// Polls the status every 5 ms until `pred` holds and returns that status; past `timeout`
    /// it panics with `what`, the last status and the supervisor's stderr.
    pub fn wait(
        &mut self,
        timeout: Duration,
        what: &str,
        mut pred: impl FnMut(&SupervisorStatus) -> bool,
    ) -> SupervisorStatus {
        let deadline = Instant::now() + timeout;
        loop {
            if let Some(s) = self.status() {
                if pred(&s) {
                    return s;
                }
            }
            if Instant::now() > deadline {
                panic!(
                    "timed out after {timeout:?} waiting for {what}; last status: {}\nsupervisor stderr:\n{}",
                    self.status().map(describe).unwrap_or_else(|| "none".into()),
                    crate::process::tail(&self.env.stderr("sup"))
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    /// Waits (bounded) until every one of `services` is running.
    pub fn wait_all_running(&mut self, services: &[&str], timeout: Duration) -> SupervisorStatus {
        self.wait(timeout, "every service running", |s| {
            all_running(s, services)
        })
    }
}

/// Whether every one of `services` is running in status `s`.
pub fn all_running(s: &SupervisorStatus, services: &[&str]) -> bool {
    services
        .iter()
        .all(|svc| state(&row(s, svc)) == SupervisedState::Running)
}

/// The row of `service` in status `s`; panics when there is none.
pub fn row(s: &SupervisorStatus, service: &str) -> ServiceStatus {
    *s.rows()
        .iter()
        .find(|r| read_str(&r.service) == service)
        .unwrap_or_else(|| panic!("no row {service}"))
}

/// The supervised state of a row.
pub fn state(r: &ServiceStatus) -> SupervisedState {
    SupervisedState::from_u8(r.state)
}

/// One line naming every row's service, state, pid and restarts, for failure messages.
pub fn describe(s: SupervisorStatus) -> String {
    s.rows()
        .iter()
        .map(|r| {
            format!(
                "{}={}(pid {}, restarts {})",
                read_str(&r.service),
                state(r).name(),
                r.pid,
                r.restarts
            )
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// Services whose binary is built and implements the service contract (`check-config`).
pub fn real_services() -> Vec<&'static str> {
    ALL.iter()
        .chain(["console"].iter())
        .copied()
        .filter(|s| {
            let p = crate::bin_dir().join(format!("wheelchair-{s}"));
            p.exists()
                && std::process::Command::new(&p)
                    .arg("--help")
                    .output()
                    .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("check-config"))
        })
        .collect()
}
