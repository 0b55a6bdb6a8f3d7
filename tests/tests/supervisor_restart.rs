//! The supervisor's restart policy with real processes: kill -9 of any service is healthy
//! again within 1 s with nothing else restarted, a crash loop is capped and failed while the
//! wheels are commanded to stop, and a SIGSTOPped (hung) service is killed and restarted.
//!
//! Services are played by probe stand-ins ([`wheelchair_tests::supervisor`]). Tests run one at
//! a time ([`wheelchair_tests::serial`]): each starts up to eight processes and the timing
//! assertions (healthy again within 1 s) need the CPU.

use shared_types::msg::WheelCommand;
use shared_types::supervisor::SupervisedState;
use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_tests::process::{alive, assert_success, signal, tail};
use wheelchair_tests::serial;
use wheelchair_tests::supervisor::{probe_config, row, state, Sup, ALL};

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
    assert_success(&out);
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
