//! Robustness of the default solve beyond the benchmark's one floor and goal: office floors of
//! 400 x 400, 600 x 500 and 1200 x 1000 cells with seeds 1-4, each to the bench's goal, the
//! centre and two far corners (where free), printing cycles, convergence, residual and time.
//! `cargo run --release -p wheelchair-planner --example office_goals`.

use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::harmonic::{solve, SolverConfig};
use wheelchair_planner::synthetic;

fn main() {
    for (w, h) in [(400u32, 400u32), (600, 500), (1200, 1000)] {
        for seed in 1..5u64 {
            let cs = ConfigSpace::build(&synthetic::office(w, h, seed), 0.20, true);
            let goals = [
                synthetic::office_goal(&cs),
                (w / 2, h / 2),
                (30, h - 30),
                (w - 30, 30),
            ];
            for goal in goals {
                if !cs.is_free(goal.0 as i64, goal.1 as i64) {
                    continue;
                }
                let t = std::time::Instant::now();
                let p = solve(&cs, goal, &SolverConfig::default(), None);
                println!(
                    "{w}x{h} seed {seed} goal {goal:?}: {} cycles, converged {}, residual {:.1e}, \
                     {:.0} ms, min ln psi {:.0}",
                    p.cycles,
                    p.converged,
                    p.residual,
                    t.elapsed().as_secs_f64() * 1e3,
                    p.lowest_log_psi()
                );
            }
        }
    }
}
