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

/// The bounds every mission is held to, from the simulation config's physics (not from a run):
/// the reference speed (`[controller] max_speed_m_s`) and the planner's robot radius
/// (`[planner] robot_radius_m`).
#[derive(Clone, Copy, Debug)]
pub struct MissionBounds {
    /// The reference speed along the path, m/s.
    pub reference_speed_m_s: f64,
    /// The planner's dilation, m.
    pub robot_radius_m: f64,
}

impl MissionBounds {
    /// Read from `deploy/config/sim.toml`, the config `wheelchair sim` embeds.
    pub fn of_sim_config() -> Self {
        let text = std::fs::read_to_string(crate::deploy_dir().join("config/sim.toml"))
            .expect("deploy/config/sim.toml");
        let cfg: toml::Table = text.parse().expect("sim.toml is TOML");
        let num = |section: &str, key: &str| {
            cfg[section][key]
                .as_float()
                .unwrap_or_else(|| panic!("sim.toml has no [{section}] {key}"))
        };
        Self {
            reference_speed_m_s: num("controller", "max_speed_m_s"),
            robot_radius_m: num("planner", "robot_radius_m"),
        }
    }

    /// The longest a trip of `path_m` may take: on average at least half the reference speed
    /// (curves, doors and the final approach are slower), plus 10 s to start and settle.
    pub fn max_time_s(&self, path_m: f64) -> f64 {
        path_m / (0.5 * self.reference_speed_m_s) + 10.0
    }

    /// The largest tracking or localization RMSE, m: half the robot radius. The dilation is the
    /// margin between the planned path and the walls, and it has to hold both errors at once.
    pub fn max_rmse_m(&self) -> f64 {
        0.5 * self.robot_radius_m
    }
}

/// Runs `wheelchair sim` on `world` from `start` (X,Y,THETA) to `goal` (X,Y) with a
/// navigation timeout of `timeout_s`, waits for it (bounded: the timeout plus two minutes for
/// start-up and shutdown) and asserts what every mission must show: a report, no collision
/// with clearance left, no service restarted, the goal reached within the time
/// [`MissionBounds`] allows for the path, tracking and localization RMSE within its bound, and
/// exit 0. Returns the report; a failure message carries the sim's stderr.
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
    let bounds = MissionBounds::of_sim_config();
    let max_time = bounds.max_time_s(num("path_length_m"));
    assert!(
        num("time_s") <= max_time,
        "{trip}: {:.1} s for {:.1} m, more than the {max_time:.1} s that half the reference speed \
         ({} m/s) allows: {r}",
        num("time_s"),
        num("path_length_m"),
        bounds.reference_speed_m_s
    );
    for key in ["tracking_rmse_m", "localization_rmse_m"] {
        assert!(
            num(key) <= bounds.max_rmse_m(),
            "{trip}: {key} {:.3} m over half the robot radius ({:.3} m): {r}",
            num(key),
            bounds.max_rmse_m()
        );
    }
    assert!(status.success(), "{trip}: sim exit {status:?}");
    r
}
