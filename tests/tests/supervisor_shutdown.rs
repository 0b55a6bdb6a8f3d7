//! The supervisor's ordered shutdown with real processes: SIGTERM stops the controller, then the
//! actuator, then the rest in reverse start order, and leaves no process, shared-memory file or
//! node behind.
//!
//! Services are played by probe stand-ins ([`wheelchair_tests::supervisor`]).

use shared_types::supervisor as sv;
use std::time::Duration;
use wheelchair_tests::process::{alive, signal, tail, wait_bounded};
use wheelchair_tests::supervisor::{all_running, probe_config, row, ALL};
use wheelchair_tests::{serial, wait_for, TestEnv};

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
                .filter(|s| all_running(s, &ALL))
                .map(|s| *s)
        });
        ALL.iter().map(|s| row(&st, s).pid).collect()
    };
    // The test's own node is gone (dropped) before the supervisor cleans up.
    signal(child.id(), libc::SIGTERM);
    let code = wait_bounded(
        &mut child,
        Duration::from_secs(10),
        "supervisor did not exit within 10 s after SIGTERM",
    );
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
