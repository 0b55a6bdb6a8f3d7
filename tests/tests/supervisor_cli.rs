//! The `wheelchair` command line against a running supervisor and without one: backends
//! swapped at launch (`--replace`) and at run time (`wheelchair restart --backend`) without
//! touching the other services, refused requests and bad launch input as one line with a
//! non-zero exit that starts nothing, and `wheelchair goal` refusing bad numbers and reporting
//! the planner's answer; `wheelchair places` and `goal PLACE` with the places file, and
//! `wheelchair pose` refusing malformed poses.
//!
//! Services are played by probe stand-ins ([`wheelchair_tests::supervisor`]).

use shared_types::msg::{read_str, Path, PathStatus};
use shared_types::supervisor::SupervisedState;
use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_tests::process::{assert_exit_code, environ, wait_with_output_bounded};
use wheelchair_tests::supervisor::{probe_config, row, state, Sup};
use wheelchair_tests::{serial, wait_for, TestEnv};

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
    let err = assert_exit_code(&out, 2);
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
    let err = assert_exit_code(&out, 1);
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
    let out = wait_with_output_bounded(&mut cli, Duration::from_secs(5));
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        out.status.success(),
        "{stdout} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(stdout.contains("2 waypoints, 2.50 m"), "{stdout}");
}

#[test]
fn places_are_listed_by_name_and_an_unknown_place_exits_2_with_the_list() {
    let env = TestEnv::new("places");
    let places = wheelchair_tests::data_dir().join("maps/small-house.places.yaml");
    let out = env
        .command("wheelchair")
        .args(["places", "--places"])
        .arg(&places)
        .output()
        .unwrap();
    assert_exit_code(&out, 0);
    let listed = String::from_utf8_lossy(&out.stdout).into_owned();
    let names: Vec<&str> = listed
        .lines()
        .map(|l| l.split("  (").next().unwrap().trim())
        .collect();
    assert_eq!(
        names,
        ["kitchen", "dining room", "living room", "bedroom", "study"],
        "{listed}"
    );
    assert!(
        listed.contains("kitchen      (1.00, 3.50)  heading 1.57 rad"),
        "{listed}"
    );

    // By name from the environment; an unknown name lists the places, one line, exit 2.
    let out = env
        .command("wheelchair")
        .args(["goal", "nowhere", "--wait-s", "0.5"])
        .env("WHEELCHAIR_PLACES", &places)
        .output()
        .unwrap();
    let err = assert_exit_code(&out, 2);
    assert_eq!(
        err.trim(),
        "wheelchair: error: no place named \"nowhere\" (known: kitchen, dining room, living room, bedroom, study)"
    );
    // No places file at all: says how to give one.
    let out = env
        .command("wheelchair")
        .args(["goal", "kitchen"])
        .env_remove("WHEELCHAIR_PLACES")
        .output()
        .unwrap();
    let err = assert_exit_code(&out, 2);
    assert!(
        err.contains("give --places FILE or set WHEELCHAIR_PLACES"),
        "{err}"
    );
    // A known place with no planner running: sent, then no answer (exit 1).
    let out = env
        .command("wheelchair")
        .args(["goal", "kitchen", "--wait-s", "0.5", "--places"])
        .arg(&places)
        .output()
        .unwrap();
    let err = assert_exit_code(&out, 1);
    assert!(
        String::from_utf8_lossy(&out.stdout).contains("kitchen: (1.000, 3.500)"),
        "{err}"
    );
    assert!(err.contains("no planner answered"), "{err}");
}

#[test]
fn a_pose_by_hand_is_refused_when_malformed_and_says_when_no_localizer_takes_it() {
    let env = TestEnv::new("pose");
    for bad in [
        vec!["pose", "1", "2"],
        vec!["pose", "nan", "2", "0"],
        vec!["pose", "1", "2", "0", "--std-xy", "0"],
    ] {
        let out = env.command("wheelchair").args(&bad).output().unwrap();
        assert_eq!(out.status.code(), Some(2), "{bad:?}");
    }
    let t0 = Instant::now();
    let out = env
        .command("wheelchair")
        .args(["pose", "1", "2", "0", "--wait-s", "0.5"])
        .output()
        .unwrap();
    let err = assert_exit_code(&out, 1);
    assert!(err.contains("no localizer took the pose"), "{err}");
    assert!(t0.elapsed() < Duration::from_secs(5));
}
