//! Whole simulated missions (`wheelchair sim`): starting one in a test's environment, and the
//! run-to-the-goal check every mission test shares.

use crate::TestEnv;
use std::path::Path;
use std::time::Duration;

/// Starts `wheelchair sim` with `args` (the world and the trip; none for the default mission) in
/// `env` as child `sim`, with a navigation timeout of `timeout_s`, its run directory (logs, the
/// launch config) in `run_dir` and, when given, its JSON report written to `report`.
pub fn spawn_sim(
    env: &mut TestEnv,
    args: &[&str],
    timeout_s: u32,
    report: Option<&Path>,
    run_dir: &Path,
) {
    let timeout = timeout_s.to_string();
    let mut a = vec!["sim"];
    a.extend_from_slice(args);
    a.extend(["--timeout", &timeout]);
    if let Some(report) = report {
        a.extend(["--report", report.to_str().expect("UTF-8 path")]);
    }
    a.extend(["--run-dir", run_dir.to_str().expect("UTF-8 path")]);
    env.spawn("sim", "wheelchair", &a);
}

/// Runs `wheelchair sim` on `world` from `start` (X,Y,THETA) to `goal` (X,Y) with a
/// navigation timeout of `timeout_s`, waits for it (bounded: the timeout plus two minutes for
/// start-up and shutdown) and asserts what every mission must show: a report, no collision
/// with clearance left, no service restarted, the goal reached and exit 0. Returns the
/// report; a failure message carries the sim's stderr.
pub fn mission(
    tag: &str,
    world: &Path,
    start: &str,
    goal: &str,
    timeout_s: u32,
) -> serde_json::Value {
    let mut env = TestEnv::new(tag);
    let report = env.dir.path().join("report.json");
    let run_dir = env.dir.path().join("run");
    let (start_arg, goal_arg) = (format!("--start={start}"), format!("--goal={goal}"));
    let world = world.to_str().expect("UTF-8 path");
    spawn_sim(
        &mut env,
        &["--world", world, &start_arg, &goal_arg],
        timeout_s,
        Some(&report),
        &run_dir,
    );
    let status = env.wait_exit("sim", Duration::from_secs(timeout_s as u64 + 120));
    let trip = format!("{tag} {start} -> {goal}");
    let text = std::fs::read_to_string(&report).unwrap_or_else(|e| {
        panic!(
            "{trip}: no report ({e}, exit {status:?}); sim stderr: {}",
            env.stderr("sim")
        )
    });
    let r: serde_json::Value = serde_json::from_str(&text).expect("report JSON");
    let num = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    eprintln!(
        "{trip}: reached {} in {:.1} s over {:.1} m, collisions {}, restarts {}, min clearance \
         {:.3} m, tracking RMSE {:.3} m, localization RMSE {:.3} m, planner {}% CPU, longest \
         planner Health gap {} ms",
        r["reached"],
        num("time_s"),
        num("path_length_m"),
        r["collisions"],
        r["restarts"],
        num("min_clearance_m"),
        num("tracking_rmse_m"),
        num("localization_rmse_m"),
        r["cpu_percent"]["planner"],
        r["longest_health_gap_ms"]["planner"],
    );
    assert_eq!(
        r["collisions"], 0,
        "{trip}: the footprint touched a wall: {r}"
    );
    assert!(
        num("min_clearance_m") > 0.0,
        "{trip}: no clearance left: {r}"
    );
    assert_eq!(
        r["reached"],
        true,
        "{trip}: goal not reached: {r}; sim stderr: {}",
        env.stderr("sim")
    );
    assert_eq!(r["restarts"], 0, "{trip}: a service was restarted: {r}");
    assert!(status.success(), "{trip}: sim exit {status:?}");
    r
}
