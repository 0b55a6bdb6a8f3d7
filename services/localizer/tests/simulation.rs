//! Simulation checks of the "must show" list, in one process, seeded and deterministic:
//! a synthetic building (`sim::building`), URG-04LX scans ray cast in it with 1 cm noise and 2 %
//! dropouts, and odometry that drifts (motion-model noise on every true increment).

use shared_types::PoseStatus;
use wheelchair_localizer::measurement::ScanBeams;
use wheelchair_localizer::motion::MotionNoise;
use wheelchair_localizer::pose::wrap_angle;
use wheelchair_localizer::sim::{building, building_loop, Drive, LaserSim, OdometrySim};
use wheelchair_localizer::{Localizer, LocalizerConfig, Pose};

/// 0.5 m/s at the 10 Hz scan rate: 5 cm between scans.
const SPEED: f64 = 0.5;
const DT: f64 = 0.1;
/// Odometry drift of the simulated chair: per 5 cm step, 7 mm and 0.4 degrees of std, i.e.
/// about 14 cm and 8 degrees accumulated over a 20 m drive.
const ODOM_NOISE: [f64; 4] = [0.02, 0.02, 0.02, 0.02];
/// "Converged" / "recovered": position within 25 cm and heading within 10 degrees of the truth
/// (half a histogram bin, one heading bin), and staying there to the end of the run.
const CONVERGED_M: f64 = 0.25;
const CONVERGED_DEG: f64 = 10.0;

struct Run {
    errors: Vec<(f64, f64)>,
    statuses: Vec<PoseStatus>,
    /// (status, particles) of every filter update.
    updates: Vec<(PoseStatus, usize)>,
}

/// Drives `scans` steps from `along_m` on the loop; `kidnap` = (scan index, metres to jump
/// ahead along the loop without telling the odometry).
fn run(
    seed: u64,
    along_m: f64,
    scans: usize,
    known_start: bool,
    kidnap: Option<(usize, f64)>,
) -> Run {
    let world = building();
    let mut drive = Drive::on_loop(building_loop(), along_m, SPEED, DT);
    let start = drive.pose;
    let cfg = LocalizerConfig {
        seed,
        initial_pose: known_start.then_some([start.x, start.y, start.theta]),
        ..Default::default()
    };
    let mut loc = Localizer::new(&cfg);
    loc.set_map(world.clone()).unwrap();
    let mut odom = OdometrySim::new(start, MotionNoise::from_array(ODOM_NOISE), seed + 1000);
    let laser = LaserSim::default();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed + 2000);
    let mut r = Run {
        errors: Vec::new(),
        statuses: Vec::new(),
        updates: Vec::new(),
    };
    let mut travelled = along_m;
    for k in 0..scans {
        if let Some((at, jump)) = kidnap {
            if k == at {
                drive = Drive::on_loop(building_loop(), travelled + jump, SPEED, DT);
                odom.teleport(&drive.pose);
            }
        }
        let truth = drive.step();
        travelled += SPEED * DT;
        let o = odom.step(&truth);
        let scan = laser.scan(&world, &truth, k as u64 * 100_000_000, &mut rng);
        let out = loc
            .on_beams(&ScanBeams::from_laser_scan(&scan), o)
            .expect("map is set");
        r.errors.push((
            out.pose.distance(truth),
            wrap_angle(out.pose.theta - truth.theta).to_degrees(),
        ));
        r.statuses.push(out.status);
        if out.update.is_some() {
            r.updates.push((out.status, out.particles));
        }
    }
    r
}

fn rmse(v: impl Iterator<Item = f64>) -> f64 {
    let (mut s, mut n) = (0.0, 0usize);
    for x in v {
        s += x * x;
        n += 1;
    }
    (s / n.max(1) as f64).sqrt()
}

/// First scan index from which the error stays within the convergence bounds to the end.
fn settled_from(errors: &[(f64, f64)], from: usize) -> Option<usize> {
    let mut first = None;
    for (k, &(e, a)) in errors.iter().enumerate().skip(from) {
        if e <= CONVERGED_M && a.abs() <= CONVERGED_DEG {
            first.get_or_insert(k);
        } else {
            first = None;
        }
    }
    first
}

fn mean(v: &[usize]) -> f64 {
    v.iter().sum::<usize>() as f64 / v.len().max(1) as f64
}

#[test]
fn tracking_over_a_20_m_drive_is_within_5_cm_and_2_degrees() {
    // 400 scans at 5 cm = 20 m. The seed reports 13 to 34 cm (table 11.1); the issue asks <= 5 cm
    // and <= 2 degrees RMSE for each of 10 seeds.
    let mut worst = (0.0f64, 0.0f64);
    let mut particles = Vec::new();
    for seed in 0..10 {
        let r = run(seed, seed as f64 * 4.8, 400, true, None);
        let pos = rmse(r.errors.iter().map(|e| e.0));
        let deg = rmse(r.errors.iter().map(|e| e.1));
        let tracking = r
            .statuses
            .iter()
            .filter(|s| **s == PoseStatus::Tracking)
            .count();
        particles.extend(r.updates.iter().map(|u| u.1));
        eprintln!(
            "seed {seed}: rmse {:.1} mm, {deg:.2} deg, tracking {tracking}/400",
            pos * 1e3
        );
        assert!(pos <= 0.05, "seed {seed}: position RMSE {pos:.3} m > 5 cm");
        assert!(deg <= 2.0, "seed {seed}: heading RMSE {deg:.2} deg > 2 deg");
        assert!(
            tracking >= 390,
            "seed {seed}: status tracking on only {tracking}/400 scans"
        );
        worst = (worst.0.max(pos), worst.1.max(deg));
    }
    eprintln!(
        "tracking: worst RMSE {:.1} mm / {:.2} deg; mean particles {:.0}",
        worst.0 * 1e3,
        worst.1,
        mean(&particles)
    );
}

#[test]
fn global_localization_converges_within_30_scans_and_kld_adapts() {
    let mut converged = 0;
    let (mut global_counts, mut tracking_counts) = (Vec::new(), Vec::new());
    for seed in 0..10 {
        let r = run(seed, 3.7 + seed as f64 * 4.9, 80, false, None);
        let at = settled_from(&r.errors, 0);
        let ok = at.is_some_and(|k| k < 30) && *r.statuses.last().unwrap() == PoseStatus::Tracking;
        converged += ok as usize;
        eprintln!(
            "seed {seed}: settled from scan {at:?}, final status {:?}",
            r.statuses.last().unwrap()
        );
        for &(s, n) in &r.updates {
            match s {
                PoseStatus::Global => global_counts.push(n),
                PoseStatus::Tracking => tracking_counts.push(n),
                _ => {}
            }
        }
    }
    let (g, t) = (mean(&global_counts), mean(&tracking_counts));
    eprintln!("global localization: {converged}/10 converged within 30 scans");
    eprintln!(
        "KLD: mean particles {g:.0} during global localization, {t:.0} while tracking ({:.1} %)",
        100.0 * t / g
    );
    assert!(
        converged >= 9,
        "only {converged}/10 seeds converged within 30 scans"
    );
    assert!(!global_counts.is_empty() && !tracking_counts.is_empty());
    // The issue: tracking uses at most 10 % of the particles of global localization.
    assert!(
        t <= 0.1 * g,
        "tracking {t:.0} particles vs global {g:.0}: KLD did not adapt"
    );
}

#[test]
fn a_kidnapped_robot_recovers_within_50_scans() {
    let mut recovered = 0;
    for seed in 0..10u64 {
        // Start on the long bottom or top corridor so that a 5 m jump ahead stays on it.
        let along = 0.5 + (seed % 2) as f64 * 24.0 + (seed / 2) as f64 * 1.5;
        let r = run(seed, along, 140, true, Some((40, 5.0)));
        let before = &r.errors[..40];
        assert!(
            before.iter().all(|e| e.0 < 0.1),
            "seed {seed}: not tracking before the kidnapping"
        );
        assert!(
            r.errors[40].0 > 4.0,
            "seed {seed}: the kidnapping did not move the robot 5 m"
        );
        let at = settled_from(&r.errors, 40).map(|k| k - 40);
        let lost = r.statuses[40..].contains(&PoseStatus::Lost);
        eprintln!("seed {seed}: recovered after {at:?} scans, lost reported {lost}");
        recovered += at.is_some_and(|k| k <= 50) as usize;
    }
    eprintln!("kidnapping: {recovered}/10 recovered within 50 scans");
    assert!(
        recovered >= 8,
        "only {recovered}/10 recovered within 50 scans"
    );
}

#[test]
fn the_published_pose_follows_odometry_between_updates() {
    // With updates every 10 cm and scans every 5 cm, every other scan is propagated with
    // odometry only; the error of those scans must stay as small as that of updated scans.
    let world = building();
    let mut drive = Drive::on_loop(building_loop(), 1.0, SPEED, DT);
    let start = drive.pose;
    let cfg = LocalizerConfig {
        initial_pose: Some([start.x, start.y, start.theta]),
        update_min_d_m: 0.1,
        ..Default::default()
    };
    let mut loc = Localizer::new(&cfg);
    loc.set_map(world.clone()).unwrap();
    let laser = LaserSim::default();
    let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(5);
    let (mut propagated, mut updated) = (Vec::new(), Vec::new());
    let mut odom_pose = Pose::default();
    let mut last = start;
    for k in 0..100 {
        let truth = drive.step();
        odom_pose = odom_pose.compose(last.between(truth)); // exact odometry
        last = truth;
        let scan = laser.scan(&world, &truth, k * 100_000_000, &mut rng);
        let out = loc
            .on_beams(&ScanBeams::from_laser_scan(&scan), odom_pose)
            .unwrap();
        let e = out.pose.distance(truth);
        if out.update.is_some() {
            updated.push(e)
        } else {
            propagated.push(e)
        }
    }
    assert!(
        propagated.len() >= 30 && updated.len() >= 30,
        "{} / {}",
        propagated.len(),
        updated.len()
    );
    let (p, u) = (rmse(propagated.into_iter()), rmse(updated.into_iter()));
    assert!(
        p < 0.05 && p < u + 0.01,
        "propagated {p:.3} m vs updated {u:.3} m"
    );
}
