//! The supervisor under systemd: with a datagram socket playing systemd's notify socket it
//! sends READY=1 only once every service is healthy, WATCHDOG=1 while healthy and not after a
//! failure, STATUS= lines, and STOPPING=1 on SIGTERM; and `systemd-analyze verify` accepts the
//! deployed unit.
//!
//! Services are played by probe stand-ins ([`wheelchair_tests::supervisor`]).

use shared_types::supervisor::{self as sv, SupervisedState};
use std::os::unix::net::UnixDatagram;
use std::time::{Duration, Instant};
use wheelchair_tests::process::{signal, tail, wait_bounded};
use wheelchair_tests::supervisor::{probe_config, row, state};
use wheelchair_tests::{deploy_dir, serial, wait_for, TestEnv};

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
    let exit = wait_bounded(
        &mut sup.0,
        Duration::from_secs(10),
        "supervisor did not exit",
    );
    assert_eq!(exit.code(), Some(0));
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
    let unit = deploy_dir().join("systemd/wheelchair.service");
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
