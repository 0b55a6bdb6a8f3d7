//! Unit tests of the localizer service logic: status rules, restores, blank start, time-based updates.

use super::*;

/// A localizer tracking at `truth` in the simulated building, and a scan source there.
fn tracking_at(truth: Pose) -> (Localizer, impl FnMut(u64) -> ScanBeams) {
    let world = crate::sim::building();
    let cfg = LocalizerConfig {
        initial_pose: Some([truth.x, truth.y, truth.theta]),
        ..Default::default()
    };
    let mut loc = Localizer::new(&cfg);
    loc.set_map(world.clone()).unwrap();
    let laser = crate::sim::LaserSim::default();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(3);
    let mut scan = move |k: u64| {
        ScanBeams::from_laser_scan(&laser.scan(&world, &truth, k * 100_000_000, &mut rng))
    };
    for k in 0..20 {
        loc.on_beams(&scan(k), Pose::default()).unwrap();
    }
    assert_eq!(loc.status(), PoseStatus::Tracking, "set up: not tracking");
    (loc, scan)
}

#[test]
fn a_lost_localizer_that_stopped_short_of_an_update_keeps_updating_and_recovers() {
    let truth = Pose::new(2.0, 2.0, 0.3);
    let (mut loc, mut scan) = tracking_at(truth);
    // Lost where the place fits worse than the set did before (a reference no fit can
    // reach); the chair braked to a stop 1 cm and 0.5 degrees past the last update (below
    // update_min_d_m and update_min_a_rad) and stands there.
    loc.status = PoseStatus::Lost;
    loc.tracked_w_slow = 2.0;
    loc.filter.reset_averages();
    let stopped = Pose::new(0.01, 0.0, 0.0087);
    let mut lost_updates = 0;
    let mut first_tracking = None;
    for k in 0..(LOST_RECOVER_UPDATES as u64 + 20) {
        let was_lost = loc.status() == PoseStatus::Lost;
        let out = loc.on_beams(&scan(20 + k), stopped).unwrap();
        if was_lost {
            lost_updates += out.update.is_some() as u32;
            // The first scan at the stop moved (1 cm) since the previous one: no update;
            // from then on the chair stands, and a standing lost chair updates every scan.
            assert_eq!(
                out.update.is_some(),
                k > 0,
                "scan {k} while lost: update {:?}",
                out.update.is_some()
            );
        }
        if out.status == PoseStatus::Tracking && first_tracking.is_none() {
            first_tracking = Some(k);
            assert!(
                out.pose.distance(truth) < 0.1,
                "tracking again {:.3} m off",
                out.pose.distance(truth)
            );
        }
    }
    // The ratio test cannot pass, so it is the streak: LOST_RECOVER_UPDATES updates of a
    // converged cluster that fits at least lost_fit_min.
    assert_eq!(
        first_tracking,
        Some(LOST_RECOVER_UPDATES as u64),
        "lost updates {lost_updates}; decision: {:?}",
        loc.last_decision()
    );
}

#[test]
fn a_blank_start_carries_the_origin_by_odometry_then_tracks_on_the_first_map() {
    let world = crate::sim::building();
    let mut loc = Localizer::new(&LocalizerConfig::default());
    let laser = crate::sim::LaserSim::default();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(4);
    // The chair starts at the building's (2, 2, 0.3): a scan at odometry pose o is taken
    // at start * o. With no initial pose the map frame of a blank start is the odometry's.
    let start = Pose::new(2.0, 2.0, 0.3);
    let mut scan = |o: Pose, k: u64| {
        let truth = start.compose(o);
        ScanBeams::from_laser_scan(&laser.scan(&world, &truth, k * 100_000_000, &mut rng))
    };
    // No grid yet: nothing to publish (no pose the mapper could fuse at).
    assert!(loc
        .on_beams(&scan(Pose::default(), 0), Pose::default())
        .is_none());
    assert!(!loc.mapping_from_blank());
    // A blank grid: the pose is the origin carried by the odometry, not confirmed.
    loc.set_blank_map();
    assert!(loc.mapping_from_blank());
    for k in 1..=10u64 {
        let o = Pose::new(0.05 * k as f64, 0.0, 0.01 * k as f64);
        let out = loc.on_beams(&scan(o, k), o).expect("a dead-reckoned pose");
        assert_eq!(out.status, PoseStatus::Initializing);
        assert!(out.update.is_none());
        assert!(out.pose.distance(o) < 1e-9 && (out.pose.theta - o.theta).abs() < 1e-9);
    }
    // With an initial pose (the building's frame), the same start carries that pose; the
    // first map starts tracking around the carried pose and the next scans confirm it.
    let cfg = LocalizerConfig {
        initial_pose: Some([start.x, start.y, start.theta]),
        ..Default::default()
    };
    let mut loc = Localizer::new(&cfg);
    loc.set_blank_map();
    // The initial pose is the chair's at the first scan (odometry zero here).
    for k in 0..=10u64 {
        let o = Pose::new(0.05 * k as f64, 0.0, 0.01 * k as f64);
        let truth = start.compose(o);
        let out = loc.on_beams(&scan(o, k), o).unwrap();
        assert!(
            out.pose.distance(truth) < 1e-9,
            "carried from the initial pose"
        );
    }
    loc.set_map(world.clone()).unwrap();
    assert!(!loc.mapping_from_blank());
    assert_eq!(loc.status(), PoseStatus::Tracking);
    let mut err = f64::INFINITY;
    for k in 11..=30u64 {
        let o = Pose::new(0.05 * k as f64, 0.0, 0.01 * k as f64);
        let truth = start.compose(o);
        let out = loc.on_beams(&scan(o, k), o).unwrap();
        err = out.pose.distance(truth);
    }
    assert_eq!(loc.status(), PoseStatus::Tracking);
    assert!(err < 0.1, "tracking {err:.3} m off after the first map");
    // A blank grid after a real one is ignored: the map that was seen is kept.
    loc.set_blank_map();
    assert!(!loc.mapping_from_blank());
}

/// Scans of the building every 100 ms with the odometry frozen at zero, the chair standing
/// at `start` for 1 s and then moving ahead at `speed`; returns the statuses and the
/// number of filter updates.
fn frozen_odometry_run(speed: f64) -> (Vec<PoseStatus>, u64) {
    let world = crate::sim::building();
    let start = Pose::new(2.0, 2.0, 0.3);
    let cfg = LocalizerConfig {
        initial_pose: Some([start.x, start.y, start.theta]),
        ..Default::default()
    };
    let mut loc = Localizer::new(&cfg);
    loc.set_map(world.clone()).unwrap();
    let laser = crate::sim::LaserSim::default();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(6);
    let mut statuses = Vec::new();
    for k in 0..80u64 {
        let stamp = 1_000_000_000 + k * 100_000_000;
        let d = speed * (k.saturating_sub(10) as f64 * 0.1);
        let truth = start.compose(Pose::new(d, 0.0, 0.0));
        loc.on_odometry(stamp, Pose::default());
        let scan = laser.scan(&world, &truth, stamp, &mut rng);
        if let Some(out) = loc.on_scan(&scan) {
            statuses.push(out.status);
        }
    }
    (statuses, loc.counters().updates)
}

#[test]
fn a_frozen_odometry_under_a_moving_chair_turns_lost_on_the_time_based_updates() {
    // Standing still with still odometry: checked every update_max_interval_s, tracking.
    let (statuses, updates) = frozen_odometry_run(0.0);
    assert!(updates >= 6, "{updates} updates in 8 s of standing");
    assert_eq!(statuses.last(), Some(&PoseStatus::Tracking), "{statuses:?}");
    // Moving at 0.3 m/s while the odometry says it stands: lost within the 7 s.
    let (statuses, _) = frozen_odometry_run(0.3);
    assert!(
        statuses.contains(&PoseStatus::Lost),
        "still {:?} after 2 m of travel the odometry did not see",
        statuses.last()
    );
}

#[test]
fn the_fit_averages_are_running_means_until_their_smoothing_takes_over() {
    let truth = Pose::new(2.0, 2.0, 0.3);
    let (mut loc, mut scan) = tracking_at(truth);
    loc.filter.reset_averages();
    // Ten updates (each a 6 cm move, over update_min_d_m): w_slow is their mean, not the
    // first fit smoothed by alpha_slow = 0.001.
    let mut fits = Vec::new();
    for k in 0..10u64 {
        let out = loc
            .on_beams(&scan(40 + k), Pose::new(0.06 * (k + 1) as f64, 0.0, 0.0))
            .unwrap();
        fits.push(out.update.expect("a 6 cm move updates").fit);
    }
    let mean = fits.iter().sum::<f64>() / fits.len() as f64;
    let a = loc.filter().fit_averages();
    assert_eq!(a.updates, 10);
    assert!(
        (a.w_slow - mean).abs() < 1e-9,
        "w_slow {} vs mean {mean}",
        a.w_slow
    );
}

#[test]
fn the_field_builder_hands_over_one_build_at_a_time() {
    let cfg = LocalizerConfig::default();
    let mut b = FieldBuilder::default();
    assert!(b.poll().is_none(), "nothing started");
    assert!(b.start(7, crate::sim::building(), cfg.measurement_params()));
    assert!(
        !b.start(8, crate::sim::building(), cfg.measurement_params()),
        "a second build while one runs"
    );
    let t0 = std::time::Instant::now();
    let (version, field) = loop {
        if let Some(r) = b.poll() {
            break r;
        }
        assert!(
            t0.elapsed() < std::time::Duration::from_secs(20),
            "the build did not finish in 20 s"
        );
        std::thread::sleep(std::time::Duration::from_millis(5));
    };
    assert_eq!(version, 7);
    let mut loc = Localizer::new(&cfg);
    loc.set_field(field.expect("the building has free space and walls"));
    assert_eq!(
        loc.status(),
        PoseStatus::Global,
        "no pose: global localization"
    );
    assert!(!b.busy());
}

#[test]
fn a_pose_given_by_hand_converges_before_it_tracks_even_from_lost() {
    let truth = Pose::new(2.0, 2.0, 0.3);
    let (mut loc, mut scan) = tracking_at(truth);
    loc.status = PoseStatus::Lost;
    // The carer's press is 0.2 m and 0.15 rad off, with the default spread of a press.
    loc.set_pose_converging(Pose::new(2.2, 1.9, 0.45), 0.3, 0.3);
    assert_eq!(
        loc.status(),
        PoseStatus::Global,
        "a hand pose is not tracked at once"
    );
    let mut statuses = Vec::new();
    for k in 0..40 {
        let out = loc.on_beams(&scan(100 + k), Pose::default()).unwrap();
        statuses.push(out.status);
        if out.status == PoseStatus::Tracking {
            assert!(
                out.pose.distance(truth) < 0.15,
                "tracking {:.3} m off after scan {k}",
                out.pose.distance(truth)
            );
            break;
        }
    }
    let first = statuses.iter().position(|s| *s == PoseStatus::Tracking);
    assert!(
        matches!(first, Some(k) if k + 1 >= HAND_CONFIRM_UPDATES as usize),
        "statuses after the hand pose: {statuses:?}, decision {:?}",
        loc.last_decision()
    );
    assert!(statuses[..first.unwrap()]
        .iter()
        .all(|s| *s == PoseStatus::Global));
}

#[test]
fn a_restored_pose_is_still_tracked_at_once() {
    let truth = Pose::new(2.0, 2.0, 0.3);
    let (mut loc, _) = tracking_at(truth);
    loc.set_pose_converging(Pose::new(2.2, 1.9, 0.45), 0.3, 0.3);
    loc.set_pose(truth, 0.1, 0.05);
    assert_eq!(loc.status(), PoseStatus::Tracking);
}
