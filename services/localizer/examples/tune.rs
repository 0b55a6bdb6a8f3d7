//! Parameter exploration on the simulated building (not a test): prints tracking RMSE, global
//! convergence and particle counts for the config given as TOML in the `TUNE` variable,
//! e.g. `TUNE='beams = 30
//! sigma_hit_m = 0.05' cargo run --example tune`.

use shared_types::PoseStatus;
use wheelchair_localizer::measurement::ScanBeams;
use wheelchair_localizer::motion::MotionNoise;
use wheelchair_localizer::pose::wrap_angle;
use wheelchair_localizer::sim::{building, building_loop, Drive, LaserSim, OdometrySim};
use wheelchair_localizer::{Localizer, LocalizerConfig};

fn main() {
    let text = std::env::var("TUNE").unwrap_or_default();
    let base: LocalizerConfig = toml::from_str(&text).expect("TUNE is a [localizer] TOML body");
    let mode = std::env::var("MODE").unwrap_or_else(|_| "track".into());
    let seeds: u64 = std::env::var("SEEDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10);
    let world = building();
    let laser = LaserSim::default();
    let mut all = Vec::new();
    for seed in 0..seeds {
        let along = if mode == "track" {
            seed as f64 * 4.8
        } else {
            3.7 + seed as f64 * 4.9
        };
        let scans = if mode == "track" { 400 } else { 80 };
        let mut drive = Drive::on_loop(building_loop(), along, 0.5, 0.1);
        let start = drive.pose;
        let mut cfg = base.clone();
        cfg.seed = seed;
        cfg.initial_pose = (mode == "track").then_some([start.x, start.y, start.theta]);
        let mut loc = Localizer::new(&cfg);
        loc.set_map(world.clone()).unwrap();
        let mut odom = OdometrySim::new(start, MotionNoise::from_array([0.02; 4]), seed + 1000);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed + 2000);
        let (mut se, mut sa, mut n, mut parts, mut ups) = (0.0, 0.0, 0, 0, 0);
        let (mut sal, mut scr, mut mal, mut mcr) = (0.0, 0.0, 0.0, 0.0);
        let mut conv = None;
        let t0 = std::time::Instant::now();
        for k in 0..scans {
            let truth = drive.step();
            let o = odom.step(&truth);
            let scan = laser.scan(&world, &truth, k as u64, &mut rng);
            let out = loc.on_beams(&ScanBeams::from_laser_scan(&scan), o).unwrap();
            let e = out.pose.distance(truth);
            let a = wrap_angle(out.pose.theta - truth.theta).to_degrees();
            if e < 0.25 && a.abs() < 10.0 {
                conv.get_or_insert(k);
            } else {
                conv = None;
            }
            let d = truth.between(out.pose);
            sal += d.x * d.x;
            scr += d.y * d.y;
            mal += d.x;
            mcr += d.y;
            se += e * e;
            sa += a * a;
            n += 1;
            if out.update.is_some() && out.status == PoseStatus::Tracking {
                parts += out.particles;
                ups += 1;
            }
        }
        let r = ((se / n as f64).sqrt(), (sa / n as f64).sqrt());
        all.push(r.0);
        let nf = n as f64;
        let st = loc.last_update();
        println!(
            "  final fit {:.3} fast {:.3} slow {:.3} status {:?}",
            st.fit,
            st.w_fast,
            st.w_slow,
            loc.status()
        );
        println!(
            "  along rms {:.1} mean {:.1}, cross rms {:.1} mean {:.1} mm",
            (sal / nf).sqrt() * 1e3,
            mal / nf * 1e3,
            (scr / nf).sqrt() * 1e3,
            mcr / nf * 1e3
        );
        println!(
            "seed {seed}: rmse {:.1} mm {:.2} deg, converged {conv:?}, tracking particles {:.0}, {:.0} ms",
            r.0 * 1e3,
            r.1,
            parts as f64 / ups.max(1) as f64,
            t0.elapsed().as_secs_f64() * 1e3
        );
    }
    all.sort_by(|a, b| a.total_cmp(b));
    println!(
        "worst {:.1} mm, median {:.1} mm",
        all.last().unwrap() * 1e3,
        all[all.len() / 2] * 1e3
    );
}
