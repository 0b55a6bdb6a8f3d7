//! Solve time, cycles and residual of the harmonic solve on a synthetic office floor, per
//! tolerance: `[TOL=1e-5,1e-6] cargo run -p wheelchair-planner --example convergence -- W H [GAMMA] [SWEEPS] [FOLD_EVERY] [OVER_CORRECTION] [AGGREGATE_NATS]`.

use std::time::Instant;
use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::harmonic::{solve, SolverConfig};
use wheelchair_planner::synthetic;

fn main() {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (w, h) = (*args.first().unwrap_or(&400), *args.get(1).unwrap_or(&400));
    let d = SolverConfig::default();
    let gamma = *args.get(2).unwrap_or(&d.gamma);
    let fine_sweeps = *args.get(3).unwrap_or(&d.fine_sweeps);
    let fargs: Vec<f64> = std::env::args()
        .skip(5)
        .filter_map(|a| a.parse().ok())
        .collect();
    let fold_every = fargs.first().map_or(d.fold_every, |&v| v as u32);
    let over_correction = *fargs.get(1).unwrap_or(&d.over_correction);
    let aggregate_nats = *fargs.get(2).unwrap_or(&d.aggregate_nats);
    let cs = ConfigSpace::build(&synthetic::office(w, h, 3), 0.20, true);
    let goal = match std::env::var("GOAL_XY") {
        Ok(v) => {
            let xy: Vec<f64> = v.split(',').filter_map(|t| t.parse().ok()).collect();
            cs.grid.cell_of(xy[0], xy[1]).expect("goal inside the map")
        }
        Err(_) => synthetic::office_goal(&cs),
    };
    let tols: Vec<f64> = match std::env::var("TOL") {
        Ok(v) => v.split(',').filter_map(|t| t.parse().ok()).collect(),
        Err(_) => vec![1e-2, 1e-3, 1e-4, 1e-5, 1e-6, 1e-8],
    };
    for tol in tols {
        let t0 = Instant::now();
        let p = solve(
            &cs,
            goal,
            &SolverConfig {
                tolerance: tol,
                gamma,
                fine_sweeps,
                fold_every,
                over_correction,
                aggregate_nats,
                max_sweeps: 100_000,
                ..Default::default()
            },
            None,
        );
        let lo = p.lowest_log_psi();
        println!(
            "tol {tol:.0e}: {} cycles, {} sweeps, {} levels, residual {:.2e}, converged {}, setup {:.1} ms, total {:.1} ms, min ln psi {lo:.1}",
            p.cycles,
            p.sweeps,
            p.levels,
            p.residual,
            p.converged,
            p.setup_ms,
            t0.elapsed().as_secs_f64() * 1e3
        );
    }
}
