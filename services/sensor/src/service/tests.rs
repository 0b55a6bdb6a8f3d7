//! Unit tests of the service logic in `service.rs`.

use super::*;

const S: u64 = 1_000_000_000;

fn data(name: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name)
}

fn truth(stamp_ns: u64, theta: f64, v: f64, omega: f64) -> TruthPose {
    let mut t: TruthPose = bytemuck::Zeroable::zeroed();
    t.header.stamp_ns = stamp_ns;
    (t.x, t.y, t.theta, t.v, t.omega) = (1.0, 2.0, theta, v, omega);
    t
}

fn close(a: (f64, f64, f64), b: (f64, f64, f64)) -> bool {
    (a.0 - b.0).abs() < 1e-9 && (a.1 - b.1).abs() < 1e-9 && (a.2 - b.2).abs() < 1e-9
}

#[test]
fn the_true_pose_is_carried_along_its_arc_to_the_measurement_time() {
    // Straight ahead at 0.5 m/s for 0.2 s, facing +y.
    let half_pi = std::f64::consts::FRAC_PI_2;
    let p = extrapolate(&truth(S, half_pi, 0.5, 0.0), S + S / 5);
    assert!(close(p, (1.0, 2.1, half_pi)), "{p:?}");
    // A quarter circle of radius 1 m: from (1, 2) facing +x to (2, 3) facing +y.
    let p = extrapolate(&truth(0, 0.0, half_pi, half_pi), S);
    assert!(close(p, (2.0, 3.0, half_pi)), "{p:?}");
    // Turning on the spot moves nothing but the heading.
    let p = extrapolate(&truth(0, 0.0, 0.0, 1.0), S / 2);
    assert!(close(p, (1.0, 2.0, 0.5)), "{p:?}");
    // A stamp after now (clock skew) is not extrapolated backwards.
    let p = extrapolate(&truth(2 * S, 0.3, 1.0, 1.0), S);
    assert!(close(p, (1.0, 2.0, 0.3)), "{p:?}");
}

#[test]
fn the_flag_overrides_the_configured_backend_and_a_bad_name_is_refused() {
    let cfg = SensorConfig {
        backend: "laser".into(),
        ..SensorConfig::default()
    };
    assert!(cfg
        .select_backend(None)
        .unwrap_err()
        .starts_with("backend: unknown backend \"laser\""));
    assert_eq!(cfg.select_backend(Some(Backend::Sim)), Ok(Backend::Sim));
    assert_eq!(
        SensorConfig::default().select_backend(None),
        Ok(Backend::Sim)
    );
}

#[test]
fn run_checks_values_but_leaves_the_backend_files_to_opening() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("s.toml");
    // The sim backend without a map: fine for run with another backend.
    std::fs::write(&f, "[sensor]\nbackend = \"sim\"\n").unwrap();
    let (cfg, b) = load_for_run(Some(&f), Some(Backend::Urg(None))).unwrap();
    assert_eq!((cfg.backend.as_str(), b), ("sim", Backend::Urg(None)));
    // ...and for run with the sim backend it is a usage error when it opens.
    let e = open_backend(&cfg, Some(&f), Backend::Sim, None, false)
        .err()
        .unwrap();
    assert!(e.is::<UsageError>(), "{e:#}");
    assert_eq!(
        e.to_string(),
        format!(
            "config {}: [sensor] sim.map: the sim backend needs a world map",
            f.display()
        )
    );
    std::fs::write(&f, "[sensor]\nbackend = \"laser\"\n").unwrap();
    let e = load_for_run(Some(&f), None).unwrap_err().to_string();
    assert!(e.contains("[sensor] backend: unknown backend"), "{e}");
    std::fs::write(&f, "[sensor.sim]\nrate_hz = 0.0\n").unwrap();
    let e = load_for_run(Some(&f), Some(Backend::Urg(None)))
        .unwrap_err()
        .to_string();
    assert!(e.contains("[sensor] sim: "), "{e}");
}

#[test]
fn check_config_loads_the_backend_files() {
    let dir = tempfile::tempdir().unwrap();
    let f = dir.path().join("s.toml");
    std::fs::write(
        &f,
        format!("[sensor.sim]\nmap = {:?}\n", data("tb3_map.yaml")),
    )
    .unwrap();
    assert_eq!(
        check_config(&f).unwrap(),
        format!("{}: [sensor] ok (backend sim)", f.display())
    );
    std::fs::write(&f, "[sensor]\nbackend = \"sim\"\n").unwrap();
    let e = check_config(&f).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "config {}: [sensor] sim.map: the sim backend needs a world map",
            f.display()
        )
    );
    std::fs::write(
        &f,
        "[sensor]\nbackend = \"replay\"\n[sensor.replay]\nlog = \"missing.log\"\n",
    )
    .unwrap();
    let e = check_config(&f).unwrap_err().to_string();
    assert!(e.contains("[sensor] replay.log: "), "{e}");
    // A replay without a log in the config takes it from the command line: nothing to load.
    std::fs::write(&f, "[sensor]\nbackend = \"replay\"\n").unwrap();
    assert!(check_config(&f).unwrap().ends_with("ok (backend replay)"));
}

#[test]
fn replay_needs_a_log_and_a_valid_speed() {
    let cfg = SensorConfig::default();
    let e = open_backend(&cfg, None, Backend::Replay(None), None, false)
        .err()
        .unwrap();
    assert!(e.is::<UsageError>());
    assert!(e.to_string().starts_with("replay needs a log"), "{e}");
    let log = data("exp1.dat").display().to_string();
    let e = open_backend(
        &cfg,
        None,
        Backend::Replay(Some(log.clone())),
        Some(-1.0),
        false,
    )
    .err()
    .unwrap();
    assert_eq!(e.to_string(), "--speed -1: must be 0 or positive");
    let Ok(Source::Replay(mut run)) =
        open_backend(&cfg, None, Backend::Replay(Some(log)), Some(1e6), false)
    else {
        panic!("the log opens");
    };
    assert!(
        run.start_text().starts_with("replay: "),
        "{}",
        run.start_text()
    );
    let (mut n, mut now) = (0u64, 0u64);
    while !run.finished() && now < 100 * S {
        match run.next_due(now) {
            Some(_) => n += 1,
            None => now += S / 10,
        }
    }
    assert!(n > 0 && run.finished());
    let r = run.report();
    assert_eq!(r.counters[0].1 + r.counters[2].1, n);
    assert_eq!(r.text.as_deref(), Some("replay: end of log"));
    assert_eq!(r.errors, None);
}

#[test]
fn run_options_follow_run_and_are_refused_elsewhere() {
    use clap::{Parser, Subcommand};
    #[derive(Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: Cmd,
        #[command(flatten)]
        run: RunOptions,
    }
    #[derive(Subcommand)]
    enum Cmd {
        #[command(flatten)]
        Service(wheelchair_runtime::cli::ServiceCmd),
    }
    let c = Cli::try_parse_from(["s", "run", "--backend", "replay:a.log", "--speed", "2"]);
    let c = c.unwrap();
    assert_eq!(
        c.run,
        RunOptions {
            backend: Some(Backend::Replay(Some("a.log".into()))),
            speed: Some(2.0),
            looped: false,
        }
    );
    assert!(Cli::try_parse_from(["s", "run", "--backend", "laser"]).is_err());
    let c = Cli::try_parse_from(["s", "check-config", "--config", "a.toml", "--loop"]);
    assert!(c.unwrap().run.refuse().is_err());
    assert!(RunOptions::default().refuse().is_ok());
    let opts = RunOptions {
        backend: Some(Backend::Urg(Some("/dev/ttyS9".into()))),
        ..RunOptions::default()
    };
    assert!(matches!(opts.open(None), Ok(Source::Urg(u)) if u.device == "/dev/ttyS9"));
}

#[test]
fn urg_device_comes_from_the_backend_argument() {
    let cfg = SensorConfig::default();
    let Ok(Source::Urg(u)) = open_backend(
        &cfg,
        None,
        Backend::Urg(Some("/dev/ttyUSB3".into())),
        None,
        false,
    ) else {
        panic!("urg");
    };
    assert_eq!(u.device, "/dev/ttyUSB3");
    assert_eq!(
        UrgStream::connecting_text(&u),
        "urg: connecting to /dev/ttyUSB3"
    );
    let Ok(Source::Urg(u)) = open_backend(&cfg, None, Backend::Urg(None), None, false) else {
        panic!("urg");
    };
    assert_eq!(u.device, cfg.urg.device);
}

#[test]
fn urg_health_counts_errors_and_degrades_without_fresh_scans() {
    let st = UrgStatsSnapshot {
        dropped: 1,
        timeouts: 2,
        io_errors: 3,
        connect_failures: 4,
        checksum_errors: 1,
        reconnects: 5,
        baud: 115_200,
        ..Default::default()
    };
    let r = urg_report(&st, "/dev/ttyACM0", 9, true);
    assert_eq!(r.errors, Some(10));
    assert_eq!(r.state, Some(ServiceState::Running));
    assert_eq!(
        r.text.as_deref(),
        Some("urg /dev/ttyACM0: streaming at 115200 bit/s")
    );
    assert!(r.counters.contains(&(c::SCANS, 9)));
    assert!(r.counters.contains(&(c::RECONNECTS, 5)));
    let r = urg_report(&st, "/dev/ttyACM0", 9, false);
    assert_eq!(r.state, Some(ServiceState::Degraded));
    assert_eq!(
        r.text.as_deref(),
        Some("urg /dev/ttyACM0: no scans (5 reconnects)")
    );
}

#[test]
fn sim_scans_only_at_a_fresh_pose_and_counts_the_stale_spells() {
    let map = GridMap::load_yaml(data("tb3_map.yaml")).unwrap();
    let cfg = crate::sim::SimConfig::default();
    let max_age = cfg.max_pose_age_ms * 1_000_000;
    let mut sim = SimScanner::new(SimLaser::new(map, cfg).unwrap());
    assert!(sim.tick(S).is_none(), "no true pose yet");
    sim.on_truth(&truth(S, 0.0, 0.0, 0.0));
    let pose = sim.tick(S + max_age).expect("fresh");
    assert!(close(pose, (1.0, 2.0, 0.0)));
    let mut m: LaserScan = bytemuck::Zeroable::zeroed();
    sim.scan(pose, S + max_age, &mut m);
    assert_eq!(sim.report().state, Some(ServiceState::Running));
    assert!(sim.tick(S + max_age + 1).is_none(), "stale");
    assert!(sim.tick(S + 2 * max_age).is_none());
    let r = sim.report();
    assert_eq!(r.state, Some(ServiceState::Degraded));
    assert_eq!(
        r.counters,
        vec![(c::SCANS, 1), (c::DROPPED, 3), (c::TIMEOUTS, 1)]
    );
    assert_eq!(r.errors, Some(3));
    // A covered laser reads every beam as invalid.
    let mut f: WorldFault = bytemuck::Zeroable::zeroed();
    f.blind_laser = 1;
    sim.on_fault(&f);
    sim.scan(pose, S, &mut m);
    assert!(m.count > 0);
    assert!(m.ranges_mm[..m.count as usize]
        .iter()
        .all(|&r| r == shared_types::RANGE_INVALID));
}

#[test]
fn check_file_summarises_a_capture_and_names_a_missing_file() {
    let line = check_file(&data("urg04lx_gd_scan.bin"), false).unwrap();
    assert_eq!(
        line,
        "GD0044072501: 682 ranges (3 chars each), 0 invalid, 0 checksum errors, timestamp 4106836 ms"
    );
    let json: serde_json::Value =
        serde_json::from_str(&check_file(&data("urg04lx_gd_scan.bin"), true).unwrap()).unwrap();
    assert_eq!(json["ranges"], 682);
    let e = check_file(Path::new("/nonexistent.bin"), false).unwrap_err();
    assert!(e.is::<UsageError>());
    assert!(e.to_string().starts_with("/nonexistent.bin: "), "{e}");
}

#[test]
fn dump_reads_identity_and_one_scan_from_an_emulated_urg() {
    let capture = std::fs::read(data("urg04lx_gd_scan.bin")).unwrap();
    let emu = crate::emulator::UrgEmulator::start(&capture, Vec::new(), 4_106_836).expect("pty");
    let text = dump(&emu.device_path(), None, false).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines[1], "product   SOKUIKI Sensor URG-04LX");
    assert!(text.contains("\nwarning   VV lines with a wrong sum: [\"SERI\"]\n"));
    assert!(lines.iter().any(|l| l.starts_with("scan      682 ranges")));
    assert!(lines.last().unwrap().starts_with("ranges_mm 161 "));
}
