//! Repeated full solves on the bench's office floors, for a profiler (`perf record`):
//! `cargo run --release -p wheelchair-planner --example profile_solve -- 400 20`.
use std::time::Instant;
use wheelchair_planner::harmonic::{solve, SolverConfig};
use wheelchair_planner::synthetic;

fn main() {
    // As the planner service does at start-up.
    wheelchair_planner::harmonic::keep_freed_memory();
    let args: Vec<String> = std::env::args().collect();
    let size: u32 = args.get(1).and_then(|s| s.parse().ok()).unwrap_or(400);
    let reps: u32 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(10);
    let (w, h) = if size == 400 {
        (400, 400)
    } else {
        (1200, 1000)
    };
    let (cs, goal) = synthetic::benchmark_office(w, h);
    let mut cfg = SolverConfig::default();
    let env = |k: &str| std::env::var(k).ok().and_then(|v| v.parse::<f64>().ok());
    if let Some(v) = env("FOLD_EVERY") {
        cfg.fold_every = v as u32;
    }
    if let Some(v) = env("FINE_SWEEPS") {
        cfg.fine_sweeps = v as u32;
    }
    if let Some(v) = env("GAMMA") {
        cfg.gamma = v as u32;
    }
    if let Some(v) = env("OVER") {
        cfg.over_correction = v;
    }
    if let Some(v) = env("OMEGA") {
        cfg.omega = v;
    }
    if let Some(v) = env("TOL") {
        cfg.tolerance = v;
    }
    if let Some(v) = env("MAX_SWEEPS") {
        cfg.max_sweeps = v as u32;
    }
    if let Some(v) = env("THREADS") {
        cfg.threads = v as u32;
    }
    if let Some(v) = env("TAU") {
        cfg.aggregate_nats = v;
    }
    let mut times = Vec::new();
    for _ in 0..reps {
        let (t0, c0) = (Instant::now(), cpu_ms());
        let p = solve(&cs, goal, &cfg, None);
        let ms = t0.elapsed().as_secs_f64() * 1e3;
        let cpu = cpu_ms() - c0;
        times.push(ms);
        // A checksum of ln ψ, to see that two builds or thread counts give the same field.
        let sum: f64 = p.log_psi.iter().filter(|v| v.is_finite()).sum();
        println!(
            "{w}x{h}: {ms:.1} ms, cpu {cpu:.1} ms, setup {:.1} ms, {} cycles, {} sweeps, {} levels, residual {:.1e}, sum ln psi {sum:.9e}",
            p.setup_ms, p.cycles, p.sweeps, p.levels, p.residual
        );
        let t = p.phases;
        println!(
            "  guess {:.1} build {:.1} refresh {:.1} fold {:.1} smooth {:.1} residual {:.1} coarse {:.1} output {:.1}",
            t.guess_ms, t.build_ms, t.refresh_ms, t.fold_ms, t.smooth_ms, t.residual_ms, t.coarse_ms, t.output_ms
        );
    }
    times.sort_by(f64::total_cmp);
    println!("median {:.1} ms", times[times.len() / 2]);
}

/// CPU time of this process (all its threads), milliseconds: on a shared machine it leaves
/// out the time the solve waited for a core, which the wall time includes.
fn cpu_ms() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec to write into and a clock id the kernel knows.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 * 1e3 + ts.tv_nsec as f64 * 1e-6
}
