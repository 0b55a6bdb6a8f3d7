//! The runtime between real processes: ordering and header integrity, history for late
//! subscribers, namespace isolation, and layout mismatch detection.
//!
//! These tests measure delivery between processes; they run one at a time
//! ([`wheelchair_tests::serial`]) so that their processes do not compete for the two cores with
//! each other (a descheduled subscriber overflows the scan topic's 4-sample queue, which is the
//! designed behaviour, not a transport loss).

use shared_types::topics;
use std::time::Duration;
use wheelchair_tests::{serial, wait_for, TestEnv};

/// Starts `wheelchair-probe` with the space-separated `args` in `env` as child `label`.
fn probe(env: &mut TestEnv, label: &str, args: &str) {
    let args: Vec<&str> = args.split_whitespace().collect();
    env.spawn(label, "wheelchair-probe", &args);
}

fn json(s: &str) -> serde_json::Value {
    let line = s
        .lines()
        .rev()
        .find(|l| l.starts_with('{'))
        .unwrap_or_else(|| panic!("no JSON in {s:?}"));
    serde_json::from_str(line).unwrap()
}

#[test]
fn a_thousand_scans_arrive_in_order_with_headers_intact() {
    let _serial = serial();
    let mut env = TestEnv::new("order");
    // A queue deep enough for the whole run: the real scan topic keeps 4 and drops the
    // oldest when its subscriber falls behind (designed), and this host stalls a process for
    // 20-150 ms more than once a second (the pipeline bench's host probe), which at one scan
    // per 8 ms overflowed 4 in one CI run. This test is about order and integrity.
    probe(
        &mut env,
        "sub",
        "subscribe-scans --count 1000 --buffer 1024",
    );
    wait_for(Duration::from_secs(10), "subscriber ready", || {
        env.stdout("sub").contains("ready").then_some(())
    });
    probe(
        &mut env,
        "pub",
        "publish-scans --count 1000 --interval-us 8000 --buffer 1024",
    );
    let status = env.wait_exit("sub", Duration::from_secs(40));
    assert!(status.success(), "subscriber failed: {}", env.stderr("sub"));
    let v = json(&env.stdout("sub"));
    assert_eq!(v["received"], 1000, "{v}");
    assert_eq!(v["first_seq"], 1, "{v}");
    assert_eq!(v["last_seq"], 1000, "{v}");
    assert_eq!(v["in_order"], true, "{v}");
    assert_eq!(v["headers_intact"], true, "{v}");
}

#[test]
fn a_late_subscriber_receives_the_last_grid_from_history() {
    let _serial = serial();
    let mut env = TestEnv::new("history");
    probe(&mut env, "pub", "publish-grid");
    wait_for(Duration::from_secs(10), "grid sent", || {
        env.stdout("pub").contains("sent").then_some(())
    });
    // Started after the only grid was sent.
    probe(&mut env, "sub", "subscribe-grid --timeout-s 10");
    let status = env.wait_exit("sub", Duration::from_secs(20));
    assert!(status.success(), "{}", env.stderr("sub"));
    let v = json(&env.stdout("sub"));
    assert_eq!(v["received"], true, "{v}");
    assert_eq!(v["width"], 2048);
    assert_eq!(v["height"], 2048);
    assert_eq!(v["cells_intact"], true, "{v}");
}

#[test]
fn parallel_namespaces_do_not_see_each_other() {
    let _serial = serial();
    let mut a = TestEnv::new("nsa");
    let mut b = TestEnv::new("nsb");
    // Queues deep enough for all 100 (one every 2 ms): a 4-deep one overflowed in a CI run
    // when this host stalled the subscriber (designed, see the ordering test); this test is
    // about the namespaces.
    probe(
        &mut a,
        "sub",
        "subscribe-scans --count 100 --timeout-s 15 --buffer 128",
    );
    probe(
        &mut b,
        "sub",
        "subscribe-scans --count 100 --timeout-s 3 --buffer 128",
    );
    wait_for(Duration::from_secs(10), "subscribers ready", || {
        (a.stdout("sub").contains("ready") && b.stdout("sub").contains("ready")).then_some(())
    });
    probe(&mut a, "pub", "publish-scans --count 100 --buffer 128");
    a.wait_exit("sub", Duration::from_secs(30));
    b.wait_exit("sub", Duration::from_secs(30));
    assert_eq!(
        json(&a.stdout("sub"))["received"],
        100,
        "namespace a lost scans"
    );
    assert_eq!(
        json(&b.stdout("sub"))["received"],
        0,
        "namespace b saw a's scans"
    );
}

#[test]
fn a_subscriber_with_another_layout_gets_an_error_naming_the_topic() {
    let _serial = serial();
    let mut env = TestEnv::new("layout");
    probe(
        &mut env,
        "pub",
        "publish-scans --count 100000 --interval-us 10000",
    );
    // Until a scan arrives the publisher's node may exist without its /scan service, and the
    // wrong layout would then create the service itself instead of meeting the real one.
    let rt = env.runtime("layout-test");
    let scans = rt
        .subscriber(&topics::SCAN)
        .expect("subscribe with the real layout");
    wait_for(Duration::from_secs(10), "a scan from the publisher", || {
        scans.take().ok().flatten().map(|_| ())
    });
    let out = env
        .command("wheelchair-probe")
        .arg("wrong-layout")
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "must fail, not crash: {err}");
    assert!(err.contains("/scan"), "error must name the topic: {err}");
    assert!(
        err.contains("IncompatibleTypes") || err.contains("layout"),
        "{err}"
    );
}

#[test]
fn only_sigint_and_sigterm_end_a_service_loop() {
    let _serial = serial();
    let mut env = TestEnv::new("signals");
    probe(&mut env, "svc", "idle --name sigtest");
    wait_for(Duration::from_secs(10), "probe running", || {
        wheelchair_runtime::namespace::node_count(&env.namespace)
            .ok()
            .filter(|&n| n >= 1)
    });
    std::thread::sleep(Duration::from_millis(200));
    // SIGCHLD, SIGCONT, SIGWINCH and SIGUSR2-like interruptions must not stop the loop.
    for sig in [libc::SIGCONT, libc::SIGWINCH, libc::SIGCHLD] {
        env.signal("svc", sig);
    }
    std::thread::sleep(Duration::from_millis(300));
    assert!(
        env.child("svc").try_wait().unwrap().is_none(),
        "loop ended on a harmless signal: {}",
        env.stderr("svc")
    );
    env.signal("svc", libc::SIGTERM);
    let status = env.wait_exit("svc", Duration::from_secs(5));
    assert!(
        status.success(),
        "SIGTERM must end the loop cleanly: {status:?}"
    );
}
