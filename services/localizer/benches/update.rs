//! One filter update (algorithm 4.1 loop plus the clustered estimate) on the simulated building
//! with a simulated URG-04LX scan (682 beams, 60 scored): while tracking (a converged set of
//! about 100-200 particles) and during global localization (30 000 particles uniform over free
//! space, the coarse likelihood). Targets: 1 ms and 50 ms on the 2-core build machine.

use criterion::{criterion_group, criterion_main, BatchSize, Criterion};
use rand::SeedableRng;
use wheelchair_localizer::filter::ParticleFilter;
use wheelchair_localizer::measurement::{MapField, PreparedScan, ScanBeams};
use wheelchair_localizer::motion::OdometryIncrement;
use wheelchair_localizer::sim::{building, LaserSim};
use wheelchair_localizer::{LocalizerConfig, Pose};

fn setup() -> (LocalizerConfig, MapField, ScanBeams, Pose) {
    let cfg = LocalizerConfig::default();
    let field = MapField::new(building(), cfg.measurement_params()).unwrap();
    let truth = Pose::new(6.0, 2.0, 0.1);
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    let scan = LaserSim::default().scan(&field.map, &truth, 0, &mut rng);
    (cfg, field, ScanBeams::from_laser_scan(&scan), truth)
}

fn bench(c: &mut Criterion) {
    let (cfg, mut field, beams, truth) = setup();
    field.ensure_range(beams.range_max_m);
    let mut prep = PreparedScan::default();
    prep.prepare(&beams, &Pose::default(), field.params());
    let u = OdometryIncrement {
        rot1: 0.0,
        trans: 0.05,
        rot2: 0.0,
    };

    // Tracking: converge on the scan first, then time one update + estimate.
    let mut f = ParticleFilter::new(cfg.filter_params(), 1);
    f.init_gaussian(truth, 0.1, 0.05, 1000);
    for _ in 0..5 {
        f.update(&u, &prep, &field, cfg.weight_exponent, 0.0);
    }
    let n = f
        .update(&u, &prep, &field, cfg.weight_exponent, 0.0)
        .particles;
    eprintln!("tracking update: {n} particles");
    // Realistic tracking steps without cloning the filter per iteration (a batch of clones of
    // its 30 000-particle buffers exhausts memory): alternate a 5 cm step forward, weighted with
    // the scan taken there, and the step back, weighted with the scan at `truth`, so the set
    // stays where the scans are however many iterations criterion runs.
    let ahead = truth.compose(Pose::new(0.05, 0.0, 0.0));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
    let next_scan =
        ScanBeams::from_laser_scan(&LaserSim::default().scan(&field.map, &ahead, 0, &mut rng));
    let mut next = PreparedScan::default();
    next.prepare(&next_scan, &Pose::default(), field.params());
    let back = OdometryIncrement {
        rot1: 0.0,
        trans: -0.05,
        rot2: 0.0,
    };
    let mut forward = true;
    c.bench_function("update_tracking", |b| {
        b.iter(|| {
            let (step, scan) = if forward { (&u, &next) } else { (&back, &prep) };
            forward = !forward;
            let s = f.update(step, scan, &field, cfg.weight_exponent, 0.0);
            std::hint::black_box((s, f.estimate()))
        })
    });
    eprintln!(
        "tracking set after the benchmark: {} particles, fit {:.2}",
        f.len(),
        f.fit_averages().w_fast
    );

    // Global localization: the first update of a uniform 30 000-particle set.
    let mut coarse = prep.clone();
    coarse.coarse = true;
    let mut g = ParticleFilter::new(cfg.filter_params(), 2);
    g.init_uniform(&field);
    let n = g
        .update(&u, &coarse, &field, cfg.global_weight_exponent, 0.0)
        .particles;
    eprintln!(
        "global update: {n} particles drawn from {} uniform",
        cfg.max_particles
    );
    let mut group = c.benchmark_group("global");
    group.sample_size(20);
    group.bench_function("update_global_30000", |b| {
        // A fresh uniform set per iteration (PerIteration: one set alive at a time).
        b.iter_batched_ref(
            || {
                let mut g = ParticleFilter::new(cfg.filter_params(), 2);
                g.init_uniform(&field);
                g
            },
            |g| {
                let s = g.update(&u, &coarse, &field, cfg.global_weight_exponent, 0.0);
                std::hint::black_box((s, g.estimate()))
            },
            BatchSize::PerIteration,
        )
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
