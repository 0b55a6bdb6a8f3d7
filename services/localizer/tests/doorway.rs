//! The failure of the live mission (`wheelchair sim`), reproduced in one process: the chair
//! drives from the living room of the small flat through a 1.2 m doorway into the hall and on
//! to the study, with the simulated sensor's laser (URG-04LX, mounted 0.145 m ahead of the axle,
//! 3 % range noise, 1 % invalid) and the localizer settings of the mission (`lost_fit_min`
//! 0.3, `laser_offset` [0.145, 0, 0]).
//!
//! Two things went wrong live (recorded with `examples/record.rs`, replayed with
//! `examples/replay_live.rs`):
//!
//! * the fit of the scans drops from about 0.85 in the living room to 0.5 in the hall (the
//!   laser's noise grows with range); augmented MCL injected random particles for that dip,
//!   the random particles lowered the mean fit further (more injection), and KLD counted their
//!   bins: the tracked set grew to `M_max` = 30 000 particles, updates took 60-100 ms on the
//!   loaded machine, and the lost test fired at the doorway with the pose still right;
//! * the wheel odometry froze for 4.4 s (a stuck encoder resync in the actuator, reporting
//!   31.6 m/s and 129 rad/s) while the chair turned by 180 degrees: with no odometry motion no
//!   filter update ran, and the estimate kept the old heading (error 1 m, 177 degrees).

use shared_types::PoseStatus;
use wheelchair_localizer::motion::{MotionNoise, OdometryIncrement};
use wheelchair_localizer::pose::wrap_angle;
use wheelchair_localizer::sim::{flat, flat_mission, Drive, LaserSim};
use wheelchair_localizer::{Localizer, LocalizerConfig, Pose};

/// 50 Hz odometry, a scan every fifth step (10 Hz).
const DT: f64 = 0.02;
const SCAN_EVERY: usize = 5;
const SPEED: f64 = 0.5;

struct Outcome {
    rmse_m: f64,
    max_error_m: f64,
    lost_scans: usize,
    mean_tracking_particles: f64,
}

/// Drives the mission; `freeze` = (first, last) odometry step during which the odometry
/// reports its last pose with the garbage velocities seen live.
fn drive(cfg: &LocalizerConfig, freeze: Option<(usize, usize)>, seed: u64) -> Outcome {
    let world = flat();
    let waypoints = flat_mission();
    let goal = *waypoints.last().unwrap();
    let mut truth_drive = Drive::on_loop(waypoints, 0.0, SPEED, DT);
    let start = truth_drive.pose;
    let mut cfg = cfg.clone();
    cfg.seed = seed;
    cfg.initial_pose = Some([start.x, start.y, start.theta]);
    let mut loc = Localizer::new(&cfg);
    loc.set_map(world.clone()).unwrap();
    let laser = LaserSim {
        noise_m: 0.0,
        noise_fraction: 0.03,
        dropout: 0.01,
        mount: Pose::new(0.145, 0.0, 0.0),
        ..LaserSim::default()
    };
    // Wheel odometry: the true increments with a little motion-model noise.
    let noise = MotionNoise::from_array([0.01, 0.01, 0.01, 0.01]);
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed + 7);
    let (mut odom, mut last_truth) = (Pose::default(), start);
    let (mut se, mut n, mut max_e, mut lost) = (0.0, 0usize, 0.0f64, 0usize);
    let (mut parts, mut ups) = (0usize, 0usize);
    for k in 1..3000usize {
        let truth = truth_drive.step();
        let stamp = (k as f64 * DT * 1e9) as u64;
        let u = OdometryIncrement::between(&last_truth, &truth);
        odom = wheelchair_localizer::motion::perturb(&odom, &u, &noise, &mut rng);
        last_truth = truth;
        let frozen = freeze.is_some_and(|(a, b)| (a..=b).contains(&k));
        if frozen {
            // The odometry stops integrating and repeats its last pose with garbage speeds.
            let (a, _) = freeze.unwrap();
            if k == a {
                loc.on_odometry_reading(stamp, odom, Some((31.6, 129.2)));
            } else {
                let held = loc.odometry_at(stamp).unwrap();
                loc.on_odometry_reading(stamp, held, Some((31.6, 129.2)));
            }
            // When it resumes, it continues from the held pose.
            odom = loc.odometry_at(stamp).unwrap();
        } else {
            let v = u.trans / DT;
            let w = wrap_angle(u.rot1 + u.rot2) / DT;
            loc.on_odometry_reading(stamp, odom, Some((v, w)));
        }
        if k % SCAN_EVERY == 0 {
            let scan = laser.scan(&world, &truth, stamp, &mut rng);
            let out = loc.on_scan(&scan).expect("map is set");
            let e = out.pose.distance(truth);
            se += e * e;
            n += 1;
            max_e = max_e.max(e);
            lost += (out.status == PoseStatus::Lost) as usize;
            if out.update.is_some() && out.status == PoseStatus::Tracking {
                parts += out.particles;
                ups += 1;
            }
        }
        if (truth.x - goal.0).hypot(truth.y - goal.1) < 0.4 {
            break;
        }
    }
    assert!(n > 200, "the drive ended after {n} scans");
    Outcome {
        rmse_m: (se / n as f64).sqrt(),
        max_error_m: max_e,
        lost_scans: lost,
        mean_tracking_particles: parts as f64 / ups.max(1) as f64,
    }
}

/// The localizer settings the mission uses (`supervisor/src/sim.rs`).
fn mission_config() -> LocalizerConfig {
    LocalizerConfig {
        laser_offset: [0.145, 0.0, 0.0],
        lost_fit_min: 0.3,
        ..Default::default()
    }
}

#[test]
fn through_the_doorway_the_set_stays_small_and_the_pose_tracked() {
    let cfg = mission_config();
    for seed in 0..3 {
        let o = drive(&cfg, None, seed);
        eprintln!(
            "seed {seed}: rmse {:.1} mm, max {:.1} mm, lost scans {}, tracking particles {:.0}",
            o.rmse_m * 1e3,
            o.max_error_m * 1e3,
            o.lost_scans,
            o.mean_tracking_particles
        );
        // 3 % range noise (9 cm at 3 m) instead of the 1 cm of tests/simulation.rs: the flat's
        // tracking error is 4-5 cm RMSE (the live replays: 3-4 cm).
        assert!(o.rmse_m <= 0.06, "seed {seed}: RMSE {:.3} m", o.rmse_m);
        assert!(
            o.max_error_m <= 0.2,
            "seed {seed}: max {:.3} m",
            o.max_error_m
        );
        assert_eq!(o.lost_scans, 0, "seed {seed}: reported lost");
        // Live, the set grew to 30 000 in the hall; a tracked set needs a few hundred.
        assert!(
            o.mean_tracking_particles <= 1000.0,
            "seed {seed}: {:.0} particles while tracking",
            o.mean_tracking_particles
        );
    }
}

#[test]
fn a_frozen_odometry_during_the_turn_into_the_hall_is_survived() {
    // The turn from the doorway into the hall starts about 6 s in (300 odometry steps); the
    // odometry freezes for 4.4 s from 5.5 s, as it did live.
    let freeze = Some((275, 495));
    let cfg = mission_config();
    for seed in 0..3 {
        let o = drive(&cfg, freeze, seed);
        eprintln!(
            "seed {seed} (frozen odometry): rmse {:.1} mm, max {:.1} mm, lost scans {}",
            o.rmse_m * 1e3,
            o.max_error_m * 1e3,
            o.lost_scans
        );
        assert!(o.rmse_m <= 0.07, "seed {seed}: RMSE {:.3} m", o.rmse_m);
        assert!(
            o.max_error_m <= 0.25,
            "seed {seed}: max {:.3} m",
            o.max_error_m
        );
        assert_eq!(o.lost_scans, 0, "seed {seed}: reported lost");
    }
    // Without the plausibility test (limits too high to trip) the frozen odometry is believed
    // and the estimate is left behind, as it was live.
    let blind = LocalizerConfig {
        odom_max_speed_m_s: 1e6,
        odom_max_rate_rad_s: 1e6,
        ..mission_config()
    };
    let o = drive(&blind, freeze, 0);
    eprintln!(
        "believing the frozen odometry: rmse {:.1} mm, max {:.1} mm",
        o.rmse_m * 1e3,
        o.max_error_m * 1e3
    );
    assert!(
        o.max_error_m > 0.3,
        "the scenario no longer reproduces the live failure (max error {:.3} m)",
        o.max_error_m
    );
}
