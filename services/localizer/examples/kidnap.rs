//! The kidnapping scenario of `tests/simulation.rs` for parameter exploration (not a test):
//! `TUNE='lost_injection = 0.3' cargo run --release --example kidnap` prints, per seed, the
//! scans until the estimate settled within 25 cm / 10 degrees after a 5 m teleport.

use shared_types::PoseStatus;
use wheelchair_localizer::measurement::ScanBeams;
use wheelchair_localizer::motion::MotionNoise;
use wheelchair_localizer::pose::wrap_angle;
use wheelchair_localizer::sim::{building, building_loop, Drive, LaserSim, OdometrySim};
use wheelchair_localizer::{Localizer, LocalizerConfig};

fn main() {
    let text = std::env::var("TUNE").unwrap_or_default();
    let base: LocalizerConfig = toml::from_str(&text).expect("TUNE is a [localizer] TOML body");
    let world = building();
    let laser = LaserSim::default();
    let mut ok = 0;
    for seed in 0..10u64 {
        let along = 0.5 + (seed % 2) as f64 * 24.0 + (seed / 2) as f64 * 1.5;
        let mut drive = Drive::on_loop(building_loop(), along, 0.5, 0.1);
        let start = drive.pose;
        let mut cfg = base.clone();
        cfg.seed = seed;
        cfg.initial_pose = Some([start.x, start.y, start.theta]);
        let mut loc = Localizer::new(&cfg);
        loc.set_map(world.clone()).unwrap();
        let mut odom = OdometrySim::new(start, MotionNoise::from_array([0.02; 4]), seed + 1000);
        let mut rng = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed + 2000);
        let mut travelled = along;
        let mut settled: Option<usize> = None;
        let mut trace = String::new();
        let t0 = std::time::Instant::now();
        for k in 0..140usize {
            if k == 40 {
                drive = Drive::on_loop(building_loop(), travelled + 5.0, 0.5, 0.1);
                odom.teleport(&drive.pose);
            }
            let truth = drive.step();
            travelled += 0.05;
            let o = odom.step(&truth);
            let scan = laser.scan(&world, &truth, k as u64 * 100_000_000, &mut rng);
            let out = loc.on_beams(&ScanBeams::from_laser_scan(&scan), o).unwrap();
            let e = out.pose.distance(truth);
            let a = wrap_angle(out.pose.theta - truth.theta).to_degrees();
            if k >= 40 {
                if e <= 0.25 && a.abs() <= 10.0 {
                    settled.get_or_insert(k - 40);
                } else {
                    settled = None;
                }
                if k % 5 == 0 {
                    let c = match out.status {
                        PoseStatus::Tracking => 'T',
                        PoseStatus::Lost => 'L',
                        PoseStatus::Global => 'G',
                        PoseStatus::Initializing => 'I',
                    };
                    let st = loc.last_update();
                    trace.push_str(&format!(
                        "{c}{}:{:.1}:{:.2} ",
                        out.particles,
                        e,
                        st.w_fast / st.w_slow.max(1e-9)
                    ));
                }
            }
        }
        ok += settled.is_some_and(|k| k <= 50) as usize;
        println!(
            "seed {seed}: settled {settled:?} ({:.0} ms) {trace}",
            t0.elapsed().as_secs_f64() * 1e3
        );
    }
    println!("recovered {ok}/10");
}
