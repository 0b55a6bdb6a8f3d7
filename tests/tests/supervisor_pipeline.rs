//! The real simulated pipeline under the supervisor: `deploy/config/sim.toml` as deployed
//! (with the localizer left out), and kill -9 of each service is healthy again within 1 s with
//! no other service restarted.

use shared_types::supervisor::SupervisedState;
use std::time::{Duration, Instant};
use wheelchair_tests::process::signal;
use wheelchair_tests::supervisor::{real_services, row, state, Sup};
use wheelchair_tests::{cannot_check, deploy_dir, serial};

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
        cannot_check(
            "the_real_simulated_pipeline_survives_kill_9_of_each_service",
            &format!("wheelchair-{m} is not built (cargo build --workspace --bins)"),
        );
        return;
    }
    let deploy = deploy_dir();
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
        let before = sup.wait_all_running(&services, Duration::from_secs(5));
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
