//! The supervisor (`wheelchair up`) with real processes: restarts after kill -9, the restart
//! cap, hung detection, ordered shutdown without leftovers, systemd notifications, backend
//! swaps, bad input, and the `status`/`restart`/`goal` commands.
//!
//! Services are played by `wheelchair-probe idle --name <svc>` (a runtime loop publishing
//! Health at 10 Hz) through the launch config's `binary` override, so these tests depend on
//! no service's own behaviour. Tests run one at a time (a lock): each starts up to eight
//! processes and the timing assertions (healthy again within 1 s) need the CPU.

use shared_types::msg::{read_str, Path, PathStatus, WheelCommand};
use shared_types::supervisor::{self as sv, ServiceStatus, SupervisedState, SupervisorStatus};
use shared_types::topics;
use std::os::unix::net::UnixDatagram;
use std::sync::Mutex;
use std::time::{Duration, Instant};
use wheelchair_runtime::{Runtime, Subscriber};
use wheelchair_tests::{wait_for, TestEnv};

static SERIAL: Mutex<()> = Mutex::new(());

fn serial() -> std::sync::MutexGuard<'static, ()> {
    SERIAL.lock().unwrap_or_else(|e| e.into_inner())
}

const ALL: [&str; 7] = [
    "world",
    "actuator",
    "sensor",
    "mapper",
    "localizer",
    "planner",
    "controller",
];

/// A launch config where each service in `probes` is a probe stand-in and every other one is
/// disabled; `extra` is appended (per-service tables must not repeat the probes').
fn probe_config(probes: &[&str], globals: &str, extra: &str) -> String {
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
struct Sup {
    status: Subscriber<SupervisorStatus>,
    rt: Runtime,
    latest: Option<SupervisorStatus>,
    env: TestEnv,
}

impl Sup {
    fn start(tag: &str, config: &str, args: &[&str]) -> Sup {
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
    fn status(&mut self) -> Option<SupervisorStatus> {
        if let Some(s) = self.status.latest().unwrap() {
            self.latest = Some(*s);
        }
        self.latest
    }

    fn wait(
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
                    tail(&self.env.stderr("sup"))
                );
            }
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    fn wait_all_running(&mut self, services: &[&str], timeout: Duration) -> SupervisorStatus {
        self.wait(timeout, "every service running", |s| {
            services
                .iter()
                .all(|svc| state(&row(s, svc)) == SupervisedState::Running)
        })
    }
}

fn tail(s: &str) -> String {
    let lines: Vec<&str> = s.lines().collect();
    lines[lines.len().saturating_sub(30)..].join("\n")
}

fn row(s: &SupervisorStatus, service: &str) -> ServiceStatus {
    *s.rows()
        .iter()
        .find(|r| read_str(&r.service) == service)
        .unwrap_or_else(|| panic!("no row {service}"))
}

fn state(r: &ServiceStatus) -> SupervisedState {
    SupervisedState::from_u8(r.state)
}

fn describe(s: SupervisorStatus) -> String {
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

fn alive(pid: u32) -> bool {
    // SAFETY: signal 0 only checks for existence.
    unsafe { libc::kill(pid as i32, 0) == 0 }
}

fn signal(pid: u32, sig: i32) {
    // SAFETY: kill(2) on a pid read from the supervisor's status (its child).
    unsafe { libc::kill(pid as i32, sig) };
}

fn environ(pid: u32, key: &str) -> Option<String> {
    let raw = std::fs::read(format!("/proc/{pid}/environ")).ok()?;
    raw.split(|&b| b == 0)
        .filter_map(|kv| std::str::from_utf8(kv).ok())
        .find_map(|kv| kv.strip_prefix(&format!("{key}=")).map(str::to_string))
}

#[test]
fn kill_9_of_each_service_is_healthy_again_within_1_s_and_nothing_else_restarts() {
    let _g = serial();
    let mut sup = Sup::start("kill9", &probe_config(&ALL, "", ""), &[]);
    let st = sup.wait_all_running(&ALL, Duration::from_secs(15));
    assert_eq!(st.ready, 1);
    let mut worst = Duration::ZERO;
    for (k, victim) in ALL.iter().enumerate() {
        let before = sup.status().unwrap();
        let pids: Vec<u32> = ALL.iter().map(|s| row(&before, s).pid).collect();
        let old = pids[k];
        let t0 = Instant::now();
        signal(old, libc::SIGKILL);
        let after = sup.wait(
            Duration::from_secs(3),
            &format!("{victim} running again"),
            |s| {
                let r = row(s, victim);
                state(&r) == SupervisedState::Running && r.pid != old && r.pid != 0
            },
        );
        let took = t0.elapsed();
        println!("kill -9 {victim}: healthy again after {took:?}");
        worst = worst.max(took);
        assert!(
            took < Duration::from_secs(1),
            "{victim} took {took:?} to be healthy again"
        );
        let r = row(&after, victim);
        assert_eq!(r.restarts, 1, "{victim}");
        assert_eq!(r.last_exit, 128 + libc::SIGKILL, "{victim}");
        assert!(alive(r.pid));
        for (j, other) in ALL.iter().enumerate() {
            if j != k {
                let o = row(&after, other);
                assert_eq!(
                    o.pid, pids[j],
                    "{other} was restarted when {victim} was killed"
                );
                assert_eq!(o.restarts, if j < k { 1 } else { 0 }, "{other}");
            }
        }
    }
    println!("worst kill -9 to healthy: {worst:?}");
    // The pipeline is healthy again (every Health fresh).
    sup.wait(Duration::from_secs(2), "healthy", |s| s.healthy == 1);
}

#[test]
fn a_crash_looping_controller_is_capped_failed_and_the_wheels_are_commanded_to_stop() {
    let _g = serial();
    // The controller stand-in exits with status 2 at once (unknown probe subcommand).
    let extra = "[launch.controller]\nbinary = \"wheelchair-probe\"\nargs = [\"crash\"]\n";
    let mut sup = Sup::start(
        "crashloop",
        &probe_config(&["actuator", "sensor"], "", extra),
        &[],
    );
    let wheels = sup.rt.subscriber(&topics::WHEEL_COMMAND).unwrap();
    let t0 = Instant::now();
    let st = sup.wait(Duration::from_secs(10), "controller failed", |s| {
        state(&row(s, "controller")) == SupervisedState::Failed
    });
    // restart_max = 3: delays 100 + 200 + 400 ms, so failed after at least 0.7 s.
    assert!(
        t0.elapsed() > Duration::from_millis(700),
        "{:?}",
        t0.elapsed()
    );
    let c = row(&st, "controller");
    assert_eq!(c.restarts, 3);
    assert_eq!(c.last_exit, 2);
    assert_eq!(c.pid, 0);
    assert_eq!(st.healthy, 0);
    assert_eq!(st.ready, 0, "never all healthy");
    // The rest keeps running, untouched.
    let a = row(&st, "actuator");
    let s = row(&st, "sensor");
    assert_eq!((state(&a), a.restarts), (SupervisedState::Running, 0));
    assert_eq!((state(&s), s.restarts), (SupervisedState::Running, 0));
    // Stop commands keep coming (at the 50 ms tick) while the controller is down.
    let _ = wheels.latest();
    let mut stops = 0;
    let deadline = Instant::now() + Duration::from_millis(600);
    while Instant::now() < deadline {
        while let Some(c) = wheels.take().unwrap() {
            let c: &WheelCommand = &c;
            assert_eq!(c.stop, 1);
            assert_eq!(c.omega, [0.0, 0.0]);
            stops += 1;
        }
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(stops >= 6, "only {stops} stop commands in 600 ms");
    assert_eq!(sup.status().unwrap().wheels_stopped, 1);
    // `wheelchair status --json` reports it too.
    let out = sup
        .env
        .command("wheelchair")
        .args(["status", "--json"])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    let rows = v["services"].as_array().unwrap();
    let ctl = rows.iter().find(|r| r["service"] == "controller").unwrap();
    assert_eq!(ctl["state"], "failed", "{v}");
    assert_eq!(ctl["restarts"], 3, "{v}");
    assert_eq!(v["wheels_stopped"], true, "{v}");
    let err = sup.env.stderr("sup");
    assert!(err.contains("controller: FAILED"), "{}", tail(&err));
}

#[test]
fn a_sigstopped_service_is_detected_hung_killed_and_restarted() {
    let _g = serial();
    let services = ["actuator", "sensor", "controller"];
    let mut sup = Sup::start("hung", &probe_config(&services, "", ""), &[]);
    let st = sup.wait_all_running(&services, Duration::from_secs(15));
    let old = row(&st, "sensor").pid;
    let others = [row(&st, "actuator").pid, row(&st, "controller").pid];
    let t0 = Instant::now();
    signal(old, libc::SIGSTOP);
    let st = sup.wait(Duration::from_secs(4), "sensor restarted", |s| {
        let r = row(s, "sensor");
        state(&r) == SupervisedState::Running && r.pid != old && r.pid != 0
    });
    let took = t0.elapsed();
    // Hung timeout 1 s after the last Health (at most 100 ms before the stop), then restart.
    assert!(
        took > Duration::from_millis(850),
        "killed too early: {took:?}"
    );
    assert!(took < Duration::from_millis(2500), "took {took:?}");
    let r = row(&st, "sensor");
    assert_eq!(r.restarts, 1);
    assert_eq!(r.last_exit, 128 + libc::SIGKILL, "killed with SIGKILL");
    assert!(
        !alive(old),
        "the stopped process must be gone (killed and reaped)"
    );
    assert_eq!(
        [row(&st, "actuator").pid, row(&st, "controller").pid],
        others
    );
    assert!(sup.env.stderr("sup").contains("sensor: hung"));
    println!("SIGSTOP to healthy again: {took:?}");
}

#[test]
fn sigterm_stops_controller_then_actuator_then_the_rest_and_leaves_nothing_behind() {
    let _g = serial();
    let env = TestEnv::new("sigterm");
    let path = env.dir.path().join("launch.toml");
    std::fs::write(&path, probe_config(&ALL, "", "")).unwrap();
    // Info logs, to read the stop order.
    let err = std::fs::File::create(env.dir.path().join("sup.err")).unwrap();
    let mut child = env
        .command("wheelchair")
        .args(["up", "--config", path.to_str().unwrap()])
        .env("RUST_LOG", "info")
        .stderr(err)
        .stdout(std::process::Stdio::null())
        .spawn()
        .unwrap();
    let ns = env.namespace.clone();
    let pids: Vec<u32> = {
        let rt = env.runtime("test");
        let status = rt.subscriber(&sv::STATUS).unwrap();
        let st = wait_for(Duration::from_secs(15), "all running", || {
            status
                .latest()
                .unwrap()
                .filter(|s| {
                    ALL.iter()
                        .all(|svc| state(&row(s, svc)) == SupervisedState::Running)
                })
                .map(|s| *s)
        });
        ALL.iter().map(|s| row(&st, s).pid).collect()
    };
    // The test's own node is gone (dropped) before the supervisor cleans up.
    signal(child.id(), libc::SIGTERM);
    let deadline = Instant::now() + Duration::from_secs(10);
    let code = loop {
        if let Some(s) = child.try_wait().unwrap() {
            break s;
        }
        if Instant::now() > deadline {
            let _ = child.kill();
            panic!("supervisor did not exit within 10 s after SIGTERM");
        }
        std::thread::sleep(Duration::from_millis(10));
    };
    let log = env.stderr("sup");
    assert_eq!(code.code(), Some(0), "{}", tail(&log));
    for (svc, pid) in ALL.iter().zip(&pids) {
        assert!(!alive(*pid), "{svc} (pid {pid}) is still there");
    }
    let left = wheelchair_runtime::namespace::shm_files(&ns);
    assert!(left.is_empty(), "shared memory left: {left:?}");
    assert_eq!(
        wheelchair_runtime::namespace::node_count(&ns).unwrap_or(0),
        0
    );
    // Stop order from the log: controller, actuator, then reverse start order.
    let order: Vec<&str> = log
        .lines()
        .filter_map(|l| {
            let i = l.find(": stopped (")?;
            let head = &l[..i];
            Some(&head[head.rfind('"').map(|k| k + 1).unwrap_or(0)..])
        })
        .collect();
    assert_eq!(
        order,
        [
            "controller",
            "actuator",
            "planner",
            "localizer",
            "mapper",
            "sensor",
            "world"
        ],
        "{}",
        tail(&log)
    );
    drop(env);
}

/// A datagram socket playing systemd's notify socket.
struct FakeSystemd {
    sock: UnixDatagram,
    log: Vec<(Instant, String)>,
}

impl FakeSystemd {
    fn bind(path: &std::path::Path) -> Self {
        let sock = UnixDatagram::bind(path).unwrap();
        sock.set_read_timeout(Some(Duration::from_millis(20)))
            .unwrap();
        Self { sock, log: vec![] }
    }
    /// Reads what arrived, for up to `d`; returns the new messages' lines.
    fn read_for(&mut self, d: Duration) -> Vec<(Instant, String)> {
        let end = Instant::now() + d;
        let mut new = vec![];
        let mut buf = [0u8; 4096];
        while Instant::now() < end {
            if let Ok(n) = self.sock.recv(&mut buf) {
                let now = Instant::now();
                for line in String::from_utf8_lossy(&buf[..n]).lines() {
                    new.push((now, line.to_string()));
                }
            }
        }
        self.log.extend(new.iter().cloned());
        new
    }
}

#[test]
fn playing_systemd_ready_after_all_healthy_watchdog_while_healthy_and_not_after_a_failure() {
    let _g = serial();
    let probe = wheelchair_tests::bin("wheelchair-probe");
    // The controller takes 1 s to come up: READY=1 must wait for it.
    let extra = format!(
        "[launch.controller]\nbinary = \"/bin/sh\"\nargs = [\"-c\", \"sleep 1; exec {} idle --name controller\"]\n\
         [launch.sensor]\nbinary = \"wheelchair-probe\"\nargs = [\"idle\", \"--name\", \"sensor\"]\nrestart_max = 1\n",
        probe.display()
    );
    let env = TestEnv::new("systemd");
    let sock_path = env.dir.path().join("notify.sock");
    let mut systemd = FakeSystemd::bind(&sock_path);
    let path = env.dir.path().join("launch.toml");
    std::fs::write(&path, probe_config(&["actuator"], "", &extra)).unwrap();
    let err = std::fs::File::create(env.dir.path().join("sup.err")).unwrap();
    let t0 = Instant::now();
    struct Kill(std::process::Child);
    impl Drop for Kill {
        fn drop(&mut self) {
            let _ = self.0.kill();
            let _ = self.0.wait();
        }
    }
    let mut sup = Kill(
        env.command("wheelchair")
            .args(["up", "--config", path.to_str().unwrap()])
            .env("NOTIFY_SOCKET", &sock_path)
            .env("WATCHDOG_USEC", "400000")
            .stderr(err)
            .spawn()
            .unwrap(),
    );
    let rt = env.runtime("test");
    let status = rt.subscriber(&sv::STATUS).unwrap();

    // READY=1 comes once, after the slow controller's Health.
    let mut ready_at = None;
    while ready_at.is_none() && t0.elapsed() < Duration::from_secs(15) {
        for (t, l) in systemd.read_for(Duration::from_millis(50)) {
            if l == "READY=1" {
                ready_at = Some(t);
            }
            assert!(
                !(l == "WATCHDOG=1" && ready_at.is_none()),
                "watchdog before READY"
            );
        }
    }
    let ready_at = ready_at.unwrap_or_else(|| panic!("no READY=1; got {:?}", systemd.log));
    assert!(
        ready_at - t0 > Duration::from_secs(1),
        "READY=1 after {:?}, before the controller could be up",
        ready_at - t0
    );
    // The status of the tick that sent READY=1 is the first with `ready` set (published just
    // before the datagram); waiting for it, rather than taking whatever status came first,
    // keeps the check from reading an earlier tick's.
    let st = wait_for(Duration::from_secs(2), "a status with ready set", || {
        status
            .latest()
            .unwrap()
            .map(|s| *s)
            .filter(|s| s.ready == 1)
    });
    for svc in ["actuator", "sensor", "controller"] {
        assert_eq!(
            state(&row(&st, svc)),
            SupervisedState::Running,
            "{svc} at READY; supervisor log:\n{}",
            tail(&std::fs::read_to_string(env.dir.path().join("sup.err")).unwrap_or_default())
        );
    }
    assert!(systemd.log.iter().any(|(_, l)| l.starts_with("STATUS=")));

    // WATCHDOG=1 every 200 ms (half of WATCHDOG_USEC) while healthy.
    let pings = systemd
        .read_for(Duration::from_millis(1200))
        .into_iter()
        .filter(|(_, l)| l == "WATCHDOG=1")
        .count();
    assert!((4..=8).contains(&pings), "{pings} pings in 1.2 s");

    // Kill the sensor twice: restart_max = 1, so it is failed after the second kill.
    let sensor = row(&st, "sensor").pid;
    signal(sensor, libc::SIGKILL);
    let again = wait_for(Duration::from_secs(3), "sensor restarted", || {
        status
            .latest()
            .unwrap()
            .map(|s| row(&s, "sensor"))
            .filter(|r| state(r) == SupervisedState::Running && r.pid != sensor)
    });
    signal(again.pid, libc::SIGKILL);
    wait_for(Duration::from_secs(3), "sensor failed", || {
        status
            .latest()
            .unwrap()
            .filter(|s| state(&row(s, "sensor")) == SupervisedState::Failed)
            .map(|_| ())
    });
    // Give a ping in flight time to arrive, then nothing more.
    systemd.read_for(Duration::from_millis(100));
    let after = systemd.read_for(Duration::from_millis(1500));
    assert!(
        !after.iter().any(|(_, l)| l == "WATCHDOG=1"),
        "watchdog fed while the sensor is failed: {after:?}"
    );
    let failed_status = systemd
        .log
        .iter()
        .any(|(_, l)| l.starts_with("STATUS=") && l.contains("FAILED: sensor"));
    assert!(failed_status, "{:?}", systemd.log);

    // STOPPING=1 on SIGTERM (the test's node goes first: the supervisor removes the files).
    drop(status);
    drop(rt);
    signal(sup.0.id(), libc::SIGTERM);
    let mut stopping = false;
    let deadline = Instant::now() + Duration::from_secs(5);
    while !stopping && Instant::now() < deadline {
        stopping = systemd
            .read_for(Duration::from_millis(50))
            .iter()
            .any(|(_, l)| l == "STOPPING=1");
    }
    assert!(stopping, "no STOPPING=1");
    let deadline = Instant::now() + Duration::from_secs(10);
    while sup.0.try_wait().unwrap().is_none() {
        assert!(Instant::now() < deadline, "supervisor did not exit");
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(sup.0.try_wait().unwrap().and_then(|s| s.code()), Some(0));
}

#[test]
fn backends_are_swapped_at_launch_and_at_run_time_without_touching_the_others() {
    let _g = serial();
    let services = ["actuator", "sensor", "controller"];
    let mut sup = Sup::start(
        "swap",
        &probe_config(&services, "", ""),
        &["--replace", "sensor=replay:logs/run.log"],
    );
    let st = sup.wait_all_running(&services, Duration::from_secs(15));
    let s = row(&st, "sensor");
    let expect = format!("replay:{}/logs/run.log", sup.env.dir.path().display());
    assert_eq!(read_str(&s.backend), expect);
    assert_eq!(
        environ(s.pid, "WHEELCHAIR_BACKEND").as_deref(),
        Some(&*expect)
    );
    assert_eq!(
        environ(s.pid, "WHEELCHAIR_SERVICE").as_deref(),
        Some("sensor")
    );
    // No backend in the config: no --backend, nothing shown.
    assert_eq!(read_str(&row(&st, "actuator").backend), "");
    let others = [row(&st, "actuator").pid, row(&st, "controller").pid];

    let out = sup
        .env
        .command("wheelchair")
        .args(["restart", "sensor", "--backend", "sim"])
        .output()
        .unwrap();
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("with backend sim"), "{stdout}");
    let st = sup.wait(Duration::from_secs(2), "sensor on sim", |st| {
        let r = row(st, "sensor");
        state(&r) == SupervisedState::Running && read_str(&r.backend) == "sim"
    });
    let r = row(&st, "sensor");
    assert_ne!(r.pid, s.pid);
    assert_eq!(r.restarts, 1);
    assert_eq!(environ(r.pid, "WHEELCHAIR_BACKEND").as_deref(), Some("sim"));
    assert_eq!(
        [row(&st, "actuator").pid, row(&st, "controller").pid],
        others
    );
    assert_eq!(
        row(&st, "actuator").restarts + row(&st, "controller").restarts,
        0
    );

    // Refused requests: one line, non-zero, nothing restarted.
    for (args, code, needle) in [
        (vec!["restart", "sensor", "--backend", "lidar"], 2, "lidar"),
        (vec!["restart", "sensr"], 2, "unknown service sensr"),
        (vec!["restart", "mapper"], 1, "not enabled"),
    ] {
        let out = sup.env.command("wheelchair").args(&args).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(code), "{args:?}: {err}");
        assert!(err.contains(needle), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{err}");
    }
    let st = sup.status().unwrap();
    assert_eq!(row(&st, "sensor").restarts, 1);
}

#[test]
fn bad_input_is_one_line_exit_2_and_starts_nothing() {
    let _g = serial();
    let good = probe_config(&["actuator", "sensor"], "", "");
    let cases: Vec<(&str, String, Vec<&str>, &str)> = vec![
        (
            "unknown key",
            good.replace("[launch]\n", "[launch]\nhung_timeot_s = 1.0\n"),
            vec![],
            "hung_timeot_s",
        ),
        (
            "unknown service",
            format!("{good}[launch.mappr]\nenabled = true\n"),
            vec![],
            "mappr",
        ),
        (
            "unknown section",
            format!("{good}[mappr]\nx = 1\n"),
            vec![],
            "[mappr]",
        ),
        (
            "unknown backend",
            good.replace(
                "[launch.sensor]\n",
                "[launch.sensor]\nbackend = \"lidar\"\n",
            ),
            vec![],
            "lidar",
        ),
        (
            "replace unknown service",
            good.clone(),
            vec!["--replace", "sensr=sim"],
            "sensr",
        ),
        (
            "replace unknown backend",
            good.clone(),
            vec!["--replace", "sensor=lidar"],
            "lidar",
        ),
        (
            "missing binary",
            good.replace(
                "binary = \"wheelchair-probe\"",
                "binary = \"wheelchair-nonesuch\"",
            ),
            vec![],
            "wheelchair-nonesuch",
        ),
    ];
    for (what, config, extra, needle) in cases {
        let env = TestEnv::new("badinput");
        let path = env.dir.path().join("launch.toml");
        std::fs::write(&path, &config).unwrap();
        let out = env
            .command("wheelchair")
            .args(["up", "--config", path.to_str().unwrap()])
            .args(&extra)
            .output()
            .unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{what}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{what}: not one line: {err}");
        assert!(err.contains(needle), "{what}: {err} does not name {needle}");
        assert_eq!(
            wheelchair_runtime::namespace::node_count(&env.namespace).unwrap_or(0),
            0,
            "{what}: something was started"
        );
        assert!(wheelchair_runtime::namespace::shm_files(&env.namespace).is_empty());
    }
    let env = TestEnv::new("badinput");
    let missing = env.dir.path().join("nonesuch.toml");
    let out = env
        .command("wheelchair")
        .args(["up", "--config", missing.to_str().unwrap()])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("nonesuch.toml") && err.trim().lines().count() == 1,
        "{err}"
    );
}

#[test]
fn goal_refuses_bad_numbers_and_reports_the_planners_answer() {
    let _g = serial();
    let env = TestEnv::new("goal");
    for bad in [
        vec!["goal", "NaN", "1"],
        vec!["goal", "1", "inf"],
        vec!["goal", "1", "2", "-inf"],
        vec!["goal", "1.0.0", "2"],
        vec!["goal", "1"],
    ] {
        let out = env.command("wheelchair").args(&bad).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{bad:?}: {err}");
        if bad.len() > 2 {
            assert!(
                err.contains("goal") && err.trim().lines().count() == 1,
                "{err}"
            );
        }
    }
    // No planner: says so, exit 1, within the wait.
    let t0 = Instant::now();
    let out = env
        .command("wheelchair")
        .args(["goal", "1", "2", "--wait-s", "0.5"])
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "{err}");
    assert!(err.contains("no planner answered"), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(5));

    // A stand-in planner that answers each goal with a two-point path.
    let rt = env.runtime("planner");
    let goals = rt.subscriber(&topics::GOAL).unwrap();
    let paths = rt.publisher(&topics::PATH).unwrap();
    let mut cli = env
        .command("wheelchair")
        .args(["goal", "-1.5", "2", "0.5"])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let g = wait_for(Duration::from_secs(5), "the goal", || {
        goals.take().unwrap().map(|g| *g)
    });
    assert_eq!((g.x, g.y, g.theta, g.has_theta), (-1.5, 2.0, 0.5, 1));
    assert!(g.goal_id > 0);
    paths
        .publish(None, g.goal_id, |p: &mut Path| {
            p.status = PathStatus::Ok as u8;
            p.count = 2;
            p.goal_id = g.goal_id;
            p.goal_x = g.x;
            p.goal_y = g.y;
            p.points[0] = [0.0, 0.0];
            p.points[1] = [-1.5, 2.0];
        })
        .unwrap();
    let out = cli.wait_with_output_bounded(Duration::from_secs(5));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("2 waypoints, 2.50 m"), "{stdout}");
}

trait WaitBounded {
    fn wait_with_output_bounded(&mut self, d: Duration) -> std::process::Output;
}

impl WaitBounded for std::process::Child {
    fn wait_with_output_bounded(&mut self, d: Duration) -> std::process::Output {
        use std::io::Read;
        let deadline = Instant::now() + d;
        let status = loop {
            if let Some(s) = self.try_wait().unwrap() {
                break s;
            }
            if Instant::now() > deadline {
                let _ = self.kill();
                panic!("child did not exit within {d:?}");
            }
            std::thread::sleep(Duration::from_millis(10));
        };
        let mut stdout = vec![];
        let mut stderr = vec![];
        if let Some(mut o) = self.stdout.take() {
            o.read_to_end(&mut stdout).unwrap();
        }
        if let Some(mut e) = self.stderr.take() {
            e.read_to_end(&mut stderr).unwrap();
        }
        std::process::Output {
            status,
            stdout,
            stderr,
        }
    }
}

#[test]
fn systemd_analyze_verify_accepts_the_unit() {
    let Ok(version) = std::process::Command::new("systemd-analyze")
        .arg("--version")
        .output()
    else {
        wheelchair_tests::cannot_check(
            "systemd_analyze_verify_accepts_the_unit",
            "systemd-analyze is not installed (apt-get install systemd)",
        );
        return;
    };
    assert!(version.status.success());
    let unit = std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/systemd/wheelchair.service");
    let text = std::fs::read_to_string(&unit).expect("deploy/systemd/wheelchair.service");
    // verify also checks that ExecStart's program exists: point it at the built binary.
    let dir = tempfile::tempdir().unwrap();
    let wheelchair = wheelchair_tests::bin("wheelchair");
    let text = text.replace("/usr/local/bin/wheelchair", wheelchair.to_str().unwrap());
    let copy = dir.path().join("wheelchair.service");
    std::fs::write(&copy, text).unwrap();
    let out = std::process::Command::new("systemd-analyze")
        .args(["verify", "--man=no"])
        .arg(&copy)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    // Lines about the host's own units are not ours.
    let ours: Vec<&str> = err.lines().filter(|l| l.contains("wheelchair")).collect();
    assert!(
        out.status.success() && ours.is_empty(),
        "systemd-analyze verify: {err}"
    );
}

/// Services whose binary is built and implements the service contract (`check-config`).
fn real_services() -> Vec<&'static str> {
    ALL.iter()
        .chain(["console"].iter())
        .copied()
        .filter(|s| {
            let p = wheelchair_tests::bin_dir().join(format!("wheelchair-{s}"));
            p.exists()
                && std::process::Command::new(&p)
                    .arg("--help")
                    .output()
                    .is_ok_and(|o| String::from_utf8_lossy(&o.stdout).contains("check-config"))
        })
        .collect()
}

#[test]
fn every_built_service_accepts_the_deploy_configs() {
    let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config");
    let services = real_services();
    println!("services with check-config: {services:?}");
    for file in ["robot.toml", "sim.toml"] {
        let path = dir.join(file);
        for svc in &services {
            let out = std::process::Command::new(
                wheelchair_tests::bin_dir().join(format!("wheelchair-{svc}")),
            )
            .args(["check-config", "--config"])
            .arg(&path)
            .output()
            .unwrap();
            assert!(
                out.status.success(),
                "wheelchair-{svc} check-config {file}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
}

#[test]
fn install_sh_stages_binaries_configs_unit_and_rules() {
    let missing: Vec<_> = ALL
        .iter()
        .chain(["console"].iter())
        .filter(|s| {
            !wheelchair_tests::bin_dir()
                .join(format!("wheelchair-{s}"))
                .exists()
        })
        .collect();
    if !missing.is_empty() {
        wheelchair_tests::cannot_check(
            "install_sh_stages_binaries_configs_unit_and_rules",
            &format!("binaries not built for {missing:?} (cargo build --workspace --bins)"),
        );
        return;
    }
    let stage = tempfile::tempdir().unwrap();
    let script = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/install.sh");
    let out = std::process::Command::new("sh")
        .arg(&script)
        .arg("--bin-dir")
        .arg(wheelchair_tests::bin_dir())
        .env("DESTDIR", stage.path())
        .output()
        .unwrap();
    let log = format!(
        "{}{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(out.status.success(), "install.sh failed: {log}");
    for f in [
        "usr/local/bin/wheelchair",
        "usr/local/bin/wheelchair-sensor",
        "etc/wheelchair/config/robot.toml",
        "etc/wheelchair/config/sim.toml",
        "etc/wheelchair/worlds/flat.yaml",
        "etc/systemd/system/wheelchair.service",
        "etc/udev/rules.d/99-wheelchair.rules",
        "usr/lib/sysusers.d/wheelchair.conf",
        "usr/local/share/doc/wheelchair/README.md",
        "etc/profile.d/wheelchair.sh",
    ] {
        assert!(stage.path().join(f).exists(), "{f} not installed: {log}");
    }
    assert!(!stage.path().join("usr/local/bin/wheelchair-probe").exists());
    // A second install keeps an edited robot.toml and writes the new one beside it.
    let robot = stage.path().join("etc/wheelchair/config/robot.toml");
    std::fs::write(&robot, "# edited on the robot\n[launch]\n").unwrap();
    let out = std::process::Command::new("sh")
        .arg(&script)
        .arg("--bin-dir")
        .arg(wheelchair_tests::bin_dir())
        .env("DESTDIR", stage.path())
        .output()
        .unwrap();
    assert!(out.status.success());
    assert_eq!(
        std::fs::read_to_string(&robot).unwrap(),
        "# edited on the robot\n[launch]\n"
    );
    assert!(stage
        .path()
        .join("etc/wheelchair/config/robot.toml.new")
        .exists());
}

#[test]
fn the_real_simulated_pipeline_survives_kill_9_of_each_service() {
    let _g = serial();
    let services = [
        "world",
        "actuator",
        "sensor",
        "mapper",
        "planner",
        "controller",
    ];
    let real = real_services();
    if let Some(m) = services.iter().find(|s| !real.contains(s)) {
        wheelchair_tests::cannot_check(
            "the_real_simulated_pipeline_survives_kill_9_of_each_service",
            &format!("wheelchair-{m} is not built (cargo build --workspace --bins)"),
        );
        return;
    }
    let deploy = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy");
    let world = deploy.join("worlds/flat.yaml").canonicalize().unwrap();
    let scratch = tempfile::tempdir().unwrap();
    // deploy/config/sim.toml as it is, with the paths made absolute (the copy lives elsewhere),
    // the mapper's save file in a scratch directory, and the localizer left out: its first
    // global localization blocks its loop for over the 1 s hung timeout.
    let config = std::fs::read_to_string(deploy.join("config/sim.toml"))
        .unwrap()
        .replace("\"../worlds/flat.yaml\"", &format!("{world:?}"))
        .replace(
            "\"/tmp/wheelchair-sim/live_map.yaml\"",
            &format!("{:?}", scratch.path().join("live_map.yaml")),
        )
        .replace(
            "[launch.localizer]\nenabled = true",
            "[launch.localizer]\nenabled = false",
        );
    let mut sup = Sup::start("realsim", &config, &[]);
    sup.wait_all_running(&services, Duration::from_secs(30));
    for (k, victim) in services.iter().enumerate() {
        let before = sup.wait(Duration::from_secs(5), "every service running", |s| {
            services
                .iter()
                .all(|svc| state(&row(s, svc)) == SupervisedState::Running)
        });
        let pids: Vec<u32> = services.iter().map(|s| row(&before, s).pid).collect();
        let t0 = Instant::now();
        signal(pids[k], libc::SIGKILL);
        let after = sup.wait(
            Duration::from_secs(3),
            &format!("{victim} running again"),
            |s| {
                let r = row(s, victim);
                state(&r) == SupervisedState::Running && r.pid != pids[k] && r.pid != 0
            },
        );
        let took = t0.elapsed();
        println!("real {victim}: kill -9 to healthy again {took:?}");
        assert!(took < Duration::from_secs(1), "{victim} took {took:?}");
        for (j, other) in services.iter().enumerate() {
            if j != k {
                assert_eq!(row(&after, other).pid, pids[j], "{other} restarted");
            }
        }
    }
}
