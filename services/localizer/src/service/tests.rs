//! Unit tests of the service logic in `service.rs`.

use super::*;

const S: u64 = 1_000_000_000;

fn hand(x: f64, y: f64, theta: f64, sxy: f64, st: f64) -> PoseEstimate {
    PoseEstimate::given_by_hand(x, y, theta, sxy, st)
}

#[test]
fn a_hand_pose_needs_finite_numbers_and_a_sane_spread() {
    assert_eq!(
        hand_pose_spread(&hand(1.0, 2.0, 0.5, 0.3, 0.3)),
        Ok((0.3, 0.3))
    );
    for (p, expect) in [
        (hand(f64::NAN, 2.0, 0.5, 0.3, 0.3), "not finite"),
        (hand(1.0, 2.0, f64::INFINITY, 0.3, 0.3), "not finite"),
        (hand(1.0, 2.0, 0.5, 0.0, 0.3), "position spread"),
        (hand(1.0, 2.0, 0.5, 50.0, 0.3), "position spread"),
        (hand(1.0, 2.0, 0.5, 0.3, 0.0), "heading spread"),
        (hand(1.0, 2.0, 0.5, f64::NAN, 0.3), "position spread"),
    ] {
        let e = hand_pose_spread(&p).unwrap_err();
        assert!(e.contains(expect), "{e}");
    }
}

fn tb3() -> String {
    concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/tb3_map.yaml").into()
}

#[test]
fn check_config_names_map_model_and_beams_and_refuses_a_bad_map() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(
        &cfg,
        format!("[localizer]\nmap = {:?}\nbeams = 30\n", tb3()),
    )
    .unwrap();
    assert_eq!(
        check_config(&cfg).unwrap(),
        format!(
            "{}: [localizer] ok (map {}, likelihood field model, 30 beams)",
            cfg.display(),
            tb3()
        )
    );
    std::fs::write(&cfg, "[localizer]\nmodel = \"beam\"\n").unwrap();
    assert!(check_config(&cfg)
        .unwrap()
        .ends_with("ok (map from the grid topic, beam model, 60 beams)"));
    std::fs::write(&cfg, "[localizer]\nmap = \"missing.yaml\"\n").unwrap();
    let e = check_config(&cfg).unwrap_err();
    assert!(e.is::<UsageError>(), "{e:#}");
    assert!(e.to_string().starts_with("[localizer] map:"), "{e:#}");
}

#[test]
fn a_bad_value_names_file_section_and_key_once() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = dir.path().join("c.toml");
    std::fs::write(&cfg, "[localizer]\nkld_delta = 1.5\n").unwrap();
    let e = check_config(&cfg).unwrap_err().to_string();
    assert_eq!(
        e,
        format!(
            "config {}: [localizer] kld_delta: must be in (0, 1)",
            cfg.display()
        )
    );
}

#[test]
fn status_codes_are_the_wire_values() {
    assert_eq!(status_code(PoseStatus::Initializing), 0);
    assert_eq!(status_code(PoseStatus::Global), 1);
    assert_eq!(status_code(PoseStatus::Tracking), 2);
    assert_eq!(status_code(PoseStatus::Lost), 3);
}

#[test]
fn only_a_usable_state_record_is_restored() {
    let fresh = SavedPose::now(Pose::new(1.0, 2.0, 0.5));
    assert!(matches!(
        FileRestore::decide(Ok(Some(fresh)), 60.0),
        FileRestore::Restore(s) if s == fresh
    ));
    let old = SavedPose {
        saved_unix_s: fresh.saved_unix_s - 3600.0,
        ..fresh
    };
    assert!(matches!(
        FileRestore::decide(Ok(Some(old)), 60.0),
        FileRestore::Unusable(why) if why.contains("older")
    ));
    assert!(matches!(
        FileRestore::decide(Ok(None), 60.0),
        FileRestore::Absent
    ));
    let dir = tempfile::tempdir().unwrap();
    let p = dir.path().join("pose.json");
    std::fs::write(&p, "{").unwrap();
    assert!(matches!(
        FileRestore::decide(SavedPose::load(&p), 60.0),
        FileRestore::Unreadable(_)
    ));
}

#[test]
fn a_grid_is_rebuilt_first_while_blank_or_after_the_rebuild_period() {
    let due = |static_map, changed, busy, first, blank, since| {
        grid_rebuild_due(static_map, changed, busy, first, blank, since, 5.0)
    };
    assert!(due(false, true, false, true, false, 0), "the first grid");
    assert!(due(false, true, false, false, true, 0), "a blank start");
    assert!(due(false, true, false, false, false, 5 * S), "the period");
    assert!(!due(false, true, false, false, false, 4 * S), "too soon");
    assert!(!due(false, false, false, true, true, 9 * S), "unchanged");
    assert!(!due(true, true, false, true, true, 9 * S), "static map");
    assert!(!due(false, true, true, true, true, 9 * S), "a build runs");
}

#[test]
fn status_is_logged_on_change_and_every_5_s_while_not_tracking() {
    use PoseStatus::*;
    assert!(status_log_due(None, Global, true, 0));
    assert!(status_log_due(Some(Global), Tracking, true, 0));
    assert!(
        !status_log_due(Some(Global), Tracking, false, 0),
        "no update"
    );
    assert!(!status_log_due(Some(Tracking), Tracking, true, 60 * S));
    assert!(!status_log_due(Some(Lost), Lost, true, 4 * S));
    assert!(status_log_due(Some(Lost), Lost, true, 5 * S));
}

#[test]
fn only_a_tracked_pose_is_saved_once_per_period() {
    assert!(save_due(PoseStatus::Tracking, 2 * S, 2 * S));
    assert!(!save_due(PoseStatus::Tracking, S, 2 * S));
    assert!(!save_due(PoseStatus::Lost, 9 * S, 2 * S));
    assert!(!save_due(PoseStatus::Global, 9 * S, 2 * S));
}

#[test]
fn only_the_newest_queued_message_is_kept() {
    let mut queue = vec![3, 2, 1];
    assert_eq!(newest(|| Ok(queue.pop())).unwrap(), (Some(3), 2));
    assert_eq!(newest(|| Ok(None::<u8>)).unwrap(), (None, 0));
    assert!(newest(|| Err::<Option<u8>, _>(anyhow::anyhow!("gone"))).is_err());
}

#[test]
fn the_output_fills_every_pose_field() {
    let out = LocalizerOutput {
        pose: Pose::new(1.0, 2.0, 0.5),
        covariance: [0.1; 9],
        status: PoseStatus::Tracking,
        particles: 500,
        update: None,
    };
    let mut m: PoseEstimate = bytemuck::Zeroable::zeroed();
    m._pad = [7; 3];
    out.fill(&mut m);
    assert_eq!((m.x, m.y, m.theta), (1.0, 2.0, 0.5));
    assert_eq!((m.covariance, m.particles, m._pad), ([0.1; 9], 500, [0; 3]));
    assert_eq!(m.status(), PoseStatus::Tracking);
}

#[test]
fn without_a_map_the_service_is_degraded_and_says_it_waits() {
    let mut svc = LocalizerService::start(&LocalizerConfig::default(), None, 0).unwrap();
    assert_eq!(svc.start_text(), "waiting for the grid");
    let r = svc.report(3);
    assert_eq!(r.state, ServiceState::Degraded);
    assert!(r.text.starts_with("waiting for a map"), "{}", r.text);
    assert_eq!(r.errors, 3);
    assert_eq!(r.counters[4], status_code(svc.localizer().status()));
    svc.input_silent(5);
    assert_eq!(svc.silent, [false, true]);
    svc.scans_arrived();
    svc.odometry_arrived();
    assert_eq!(svc.silent, [false, false]);
}

#[test]
fn a_static_map_is_loaded_at_start_and_a_bad_one_is_a_usage_error() {
    let cfg = LocalizerConfig {
        map: Some(tb3()),
        ..LocalizerConfig::default()
    };
    let svc = LocalizerService::start(&cfg, None, 0).unwrap();
    assert_eq!(svc.start_text(), "static map");
    assert!(svc.localizer().field().is_some());
    let bad = LocalizerConfig {
        map: Some("/nonexistent/map.yaml".into()),
        ..cfg
    };
    let e = LocalizerService::start(&bad, None, 0).err().unwrap();
    assert!(e.is::<UsageError>(), "{e:#}");
}

#[test]
fn a_hand_pose_on_the_map_restarts_converging_and_one_off_it_is_refused_and_counted() {
    let cfg = LocalizerConfig {
        map: Some(tb3()),
        ..LocalizerConfig::default()
    };
    let mut svc = LocalizerService::start(&cfg, None, 0).unwrap();
    let errors = svc.report(0).errors;
    let e = svc
        .on_hand_pose(&hand(500.0, 0.0, 0.0, 0.3, 0.3))
        .unwrap_err();
    assert!(e.contains("outside the map"), "{e}");
    assert!(svc
        .on_hand_pose(&hand(0.0, f64::NAN, 0.0, 0.3, 0.3))
        .is_err());
    assert_eq!(svc.report(0).errors, errors + 2);
    svc.on_hand_pose(&hand(-2.0, -0.5, 0.0, 0.3, 0.3)).unwrap();
    assert_eq!(svc.localizer().status(), PoseStatus::Global);
    assert_eq!(svc.report(0).errors, errors + 2);
}

#[test]
fn the_topic_history_restores_only_until_the_first_scan() {
    let cfg = LocalizerConfig {
        map: Some(tb3()),
        ..LocalizerConfig::default()
    };
    let mut p: PoseEstimate = bytemuck::Zeroable::zeroed();
    p.header.sent_ns = 9 * S;
    p.status = PoseStatus::Tracking as u8;
    let mut svc = LocalizerService::start(&cfg, None, 10 * S).unwrap();
    let before = svc.localizer().status();
    svc.scans_arrived();
    svc.on_topic_pose(&p, 11 * S);
    assert_eq!(svc.localizer().status(), before, "restored after a scan");
    let mut svc = LocalizerService::start(&cfg, None, 10 * S).unwrap();
    svc.on_topic_pose(&p, 11 * S);
    assert_eq!(svc.localizer().status(), PoseStatus::Tracking);
}

#[test]
fn a_saved_pose_is_restored_at_start_and_carried_by_the_first_odometry() {
    let dir = tempfile::tempdir().unwrap();
    let state = dir.path().join("pose.json");
    SavedPose::now(Pose::new(1.0, 0.0, 0.0))
        .with_odom(10, [5.0, 0.0, 0.0])
        .save(&state)
        .unwrap();
    let cfg = LocalizerConfig {
        map: Some(tb3()),
        state_file: Some(state.display().to_string()),
        ..LocalizerConfig::default()
    };
    let mut svc = LocalizerService::start(&cfg, None, 0).unwrap();
    assert_eq!(svc.localizer().status(), PoseStatus::Tracking);
    assert!(svc.pending_restore.is_some());
    svc.carry_restore();
    assert!(svc.pending_restore.is_some(), "no odometry yet");
    let mut o: Odometry = bytemuck::Zeroable::zeroed();
    o.header.seq = 12;
    o.x = 5.5;
    svc.on_odometry(&o);
    svc.carry_restore();
    assert!(svc.pending_restore.is_none());
    assert_eq!(svc.last_odom, Some((12, [5.5, 0.0, 0.0])));
}
