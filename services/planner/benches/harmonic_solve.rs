//! Full harmonic solve on synthetic office floors of 400 x 400 and 1200 x 1000 cells (5 cm),
//! against the seed's plain iteration (algorithm 5.1: lexicographic Gauss-Seidel of eq. 5.5 on
//! φ, free cells starting at 1) in the same run.
//!
//! The plain iteration cannot finish at these sizes inside a benchmark, so it runs for a capped
//! number of sweeps; its per-sweep time is measured and the sweeps it would need to reach an
//! absolute change below 1e-9 are extrapolated from the contraction of its largest change over
//! its last 20 sweeps (`PlainSolution::sweeps_to`). That contraction only creeps closer to 1
//! as the slow modes take over, so the extrapolation is a lower bound on the plain time and the
//! speed-up ratio printed is a lower bound too.

use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};
use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::harmonic::{solve, solve_plain, SolverConfig};
use wheelchair_planner::synthetic;

fn office_goal(cs: &ConfigSpace) -> (u32, u32) {
    // The most open free cell near the far corner.
    let (w, h) = (cs.width(), cs.height());
    let mut best = (0, 0);
    let mut c_best = 0.0;
    for j in h - 120..h - 20 {
        for i in w - 120..w - 20 {
            let c = cs.clearance_cells[cs.grid.index(i, j)];
            if cs.is_free(i as i64, j as i64) && c > c_best {
                c_best = c;
                best = (i, j);
            }
        }
    }
    best
}

fn bench(c: &mut Criterion) {
    let mut group = c.benchmark_group("harmonic_solve");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(20));
    for (w, h, plain_cap) in [(400u32, 400u32, 300u32), (1200, 1000, 60)] {
        let cs = ConfigSpace::build(&synthetic::office(w, h, 3), 0.20, true);
        let goal = office_goal(&cs);
        let cfg = SolverConfig::default();
        let t0 = Instant::now();
        let p = solve(&cs, goal, &cfg, None);
        let ours = t0.elapsed().as_secs_f64();
        let plain = solve_plain(&cs, goal, 1e-9, plain_cap, Duration::from_secs(60), None);
        let per_sweep = plain.elapsed.as_secs_f64() / plain.sweeps.max(1) as f64;
        let need = plain.sweeps_to(1e-9);
        let plain_total = need * per_sweep;
        println!(
            "{w}x{h}: scaled-log SOR {:.0} ms ({} sweeps, converged {}, residual {:.1e}, omega {:.3}); \
             plain {} sweeps in {:.0} ms ({:.2} ms/sweep, contraction {:.6}) -> needs >= {:.0} sweeps = {:.1} s; speed-up >= {:.0}x",
            ours * 1e3,
            p.sweeps,
            p.converged,
            p.residual,
            p.omega,
            plain.sweeps,
            plain.elapsed.as_secs_f64() * 1e3,
            per_sweep * 1e3,
            plain.contraction,
            need,
            plain_total,
            plain_total / ours
        );
        group.bench_function(format!("scaled_log_sor_{w}x{h}"), |b| {
            b.iter(|| solve(&cs, goal, &cfg, None))
        });
        group.bench_function(format!("plain_seed_sweep_{w}x{h}"), |b| {
            b.iter(|| solve_plain(&cs, goal, 0.0, 1, Duration::from_secs(10), None))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
