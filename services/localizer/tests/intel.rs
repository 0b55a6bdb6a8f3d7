//! Real data: the Intel Research Lab log (tests/data/intel-corrected.log.gz, 910 FLASER scans
//! with SLAM-corrected poses). The mapper's offline builder maps the even-numbered scans; the
//! localizer then runs on the odd-numbered scans with odometry made from the reference pose
//! increments plus seeded noise, and is compared with the reference poses.

use shared_types::carmen::read_flaser;
use wheelchair_localizer::eval::{evaluate, EvalOptions, ScanSelection};
use wheelchair_localizer::LocalizerConfig;
use wheelchair_mapper::build::build_from_records;
use wheelchair_mapper::MapperConfig;

const LOG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/data/intel-corrected.log.gz"
);

/// Odometry noise for the odd scans (motion-model alphas `[rad²/rad², rad²/m², m²/m², m²/rad²]`):
/// 10 % std of each rotation and translation, 1.8 degrees per metre. Consecutive odd scans are
/// 1.1 m apart in the median and up to 6.3 m and 2 rad (the corrected log keeps 910 scans of a
/// long run), so a step's odometry is off by up to 0.6 m and 20 degrees.
const ODOM_NOISE: [f64; 4] = [0.01, 0.001, 0.01, 0.001];

/// The filter's motion model assumes twice the variance of the odometry it gets.
const FILTER_ALPHA: [f64; 4] = [0.02, 0.002, 0.02, 0.002];

fn even_map() -> shared_types::map::GridMap {
    let records = read_flaser(std::path::Path::new(LOG)).unwrap();
    let even: Vec<_> = records.iter().step_by(2).cloned().collect();
    build_from_records(&even, &MapperConfig::default())
        .map()
        .view()
        .clone()
}

#[test]
fn odd_scans_localize_within_10_cm_in_a_map_of_the_even_scans() {
    let map = even_map();
    let log = read_flaser(std::path::Path::new(LOG)).unwrap();
    // A real map fits worse than the simulated building (mean per-beam fit 0.3 instead of 0.9),
    // so "lost" needs a lower absolute threshold; correlated real beams want a flatter product.
    let cfg = LocalizerConfig {
        odom_alpha: FILTER_ALPHA,
        lost_fit_min: 0.15,
        weight_exponent: 0.5,
        ..Default::default()
    };
    for seed in [1, 2, 3] {
        let opts = EvalOptions {
            scans: ScanSelection::Odd,
            odom_noise: ODOM_NOISE,
            seed,
            global: false,
        };
        let r = evaluate(map.clone(), &log, &cfg, &opts).unwrap();
        eprintln!(
            "intel odd scans, seed {seed}: {}",
            serde_json::to_string(&r).unwrap()
        );
        assert_eq!(r.scans, 455);
        // The issue: position RMSE <= 10 cm and no divergence.
        assert!(
            r.rmse_m <= 0.10,
            "seed {seed}: position RMSE {:.3} m > 0.10 m",
            r.rmse_m
        );
        assert_eq!(
            r.diverged_scans, 0,
            "seed {seed}: {} scans more than 1 m off",
            r.diverged_scans
        );
        assert!(
            r.max_error_m < 0.5,
            "seed {seed}: max error {:.2} m",
            r.max_error_m
        );
    }
}
