//! Full harmonic solve on synthetic office floors of 400 x 400 and 1200 x 1000 cells (5 cm:
//! 20 m x 20 m and 60 m x 50 m; 6 m x 5 m rooms with furniture, 1 m doors, 2 m corridors; see
//! `synthetic::office`), goal in the far corner from the origin, against the seed's plain
//! iteration (algorithm 5.1: lexicographic Gauss-Seidel of eq. 5.5 on φ, free cells starting
//! at 1) in the same run.
//!
//! Ours: the multigrid solve of `harmonic::solve` with the default settings (relative
//! residual of eq. 5.5 <= 1e-3), setup (guess, hierarchy) included, on one thread (the
//! default) and on two (`SolverConfig::threads`, the same field to the bit).
//!
//! The plain iteration runs until its largest change is below 1e-9 or for 10 s. At 400 x 400
//! it finishes (measured time); at 1200 x 1000 it does not, and the sweeps it would need are
//! extrapolated from the contraction of its largest change over its last 20 sweeps
//! (`PlainSolution::sweeps_to`). That contraction only creeps closer to 1 as the slow modes
//! take over, so the extrapolation is a lower bound on the plain time and the speed-up ratio
//! printed is a lower bound too. Its criterion line is the time of one plain sweep. (And the plain result would still be useless
//! far from the goal: in f64, φ rounds to 1 about a hundred cells down a corridor.)

use criterion::{criterion_group, criterion_main, Criterion};
use std::time::{Duration, Instant};
use wheelchair_planner::harmonic::{solve, solve_plain, Potential, SolverConfig};
use wheelchair_planner::synthetic;

fn bench(c: &mut Criterion) {
    // As the planner service does at start-up.
    wheelchair_planner::harmonic::keep_freed_memory();
    let mut group = c.benchmark_group("harmonic_solve");
    group.sample_size(10);
    group.measurement_time(Duration::from_secs(10));
    // Plain iteration caps: at 400 x 400 it is run to convergence (|Δφ| < 1e-9, a few thousand
    // sweeps, measured, not extrapolated); at 1200 x 1000 for 10 s, then extrapolated.
    for (w, h, plain_cap) in [(400u32, 400u32, 100_000u32), (1200, 1000, 100_000)] {
        let (cs, goal) = synthetic::benchmark_office(w, h);
        let cfgs = [
            SolverConfig::default(),
            SolverConfig {
                threads: 2,
                ..Default::default()
            },
        ];
        let mut one_shot = Vec::new();
        for cfg in &cfgs {
            // One-shot figures (median of 5 runs, to resist the shared machine's load spikes).
            let mut runs: Vec<(f64, Potential)> = (0..5)
                .map(|_| {
                    let t0 = Instant::now();
                    let p = solve(&cs, goal, cfg, None);
                    (t0.elapsed().as_secs_f64() * 1e3, p)
                })
                .collect();
            runs.sort_by(|a, b| a.0.total_cmp(&b.0));
            let (ours_ms, p) = &runs[2];
            let t = p.phases;
            println!(
                "{w}x{h}, {} thread(s): multigrid {ours_ms:.1} ms median of 5 (setup {:.1} ms; {} cycles, \
                 {} fine sweeps, {} levels, residual {:.1e}, converged {}); phases (ms): guess {:.1}, \
                 build {:.1}, refresh {:.1}, fold {:.1}, smooth {:.1}, coarse {:.1}, output {:.1}",
                cfg.threads,
                p.setup_ms,
                p.cycles,
                p.sweeps,
                p.levels,
                p.residual,
                p.converged,
                t.guess_ms,
                t.build_ms,
                t.refresh_ms,
                t.fold_ms,
                t.smooth_ms,
                t.coarse_ms,
                t.output_ms
            );
            one_shot.push(*ours_ms);
        }
        let plain = solve_plain(&cs, goal, 1e-9, plain_cap, Duration::from_secs(10), None);
        let per_sweep = plain.elapsed.as_secs_f64() / plain.sweeps.max(1) as f64;
        let need = plain.sweeps_to(1e-9);
        let plain_total = need * per_sweep;
        println!(
            "{w}x{h}: plain seed iteration {} sweeps in {:.0} ms ({:.2} ms/sweep, contraction {:.6}, \
             converged {}) -> needs >= {:.0} sweeps = {:.1} s; speed-up >= {:.0}x (1 thread), \
             >= {:.0}x (2 threads)",
            plain.sweeps,
            plain.elapsed.as_secs_f64() * 1e3,
            per_sweep * 1e3,
            plain.contraction,
            plain.converged,
            need,
            plain_total,
            plain_total / (one_shot[0] * 1e-3),
            plain_total / (one_shot[1] * 1e-3)
        );
        for cfg in &cfgs {
            let name = if cfg.threads > 1 {
                format!("multigrid_2threads_{w}x{h}")
            } else {
                format!("multigrid_{w}x{h}")
            };
            group.bench_function(name, |b| b.iter(|| solve(&cs, goal, cfg, None)));
        }
        group.bench_function(format!("plain_seed_sweep_{w}x{h}"), |b| {
            b.iter(|| solve_plain(&cs, goal, 0.0, 1, Duration::from_secs(10), None))
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
