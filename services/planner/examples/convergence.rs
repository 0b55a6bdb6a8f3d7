//! Prints the relative residual of the harmonic solve against the sweep cap on a synthetic
//! office floor: `cargo run -p wheelchair-planner --example convergence -- W H`.

use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::harmonic::{solve, SolverConfig};
use wheelchair_planner::synthetic;

fn main() {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (w, h) = (*args.first().unwrap_or(&400), *args.get(1).unwrap_or(&400));
    let cs = ConfigSpace::build(&synthetic::office(w, h, 3), 0.20, true);
    let target = cs
        .grid
        .cell_of(w as f64 * 0.05 - 5.0, h as f64 * 0.05 - 5.0)
        .unwrap();
    // The most open free cell near the target.
    let mut goal = target;
    let mut best = 0.0;
    for j in target.1 - 40..target.1 + 40 {
        for i in target.0 - 40..target.0 + 40 {
            let c = cs.clearance_cells[cs.grid.index(i, j)];
            if cs.is_free(i as i64, j as i64) && c > best {
                best = c;
                goal = (i, j);
            }
        }
    }
    let omega: f64 = std::env::var("OMEGA")
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(0.0);
    for cap in [200, 800, 3200] {
        let t0 = std::time::Instant::now();
        let p = solve(
            &cs,
            goal,
            &SolverConfig {
                max_sweeps: cap,
                tolerance: 1e-9,
                omega,
                ..Default::default()
            },
            None,
        );
        println!(
            "cap {cap:5}: residual {:.3e} omega {:.4} {:.0} ms",
            p.residual,
            p.omega,
            t0.elapsed().as_secs_f64() * 1e3
        );
    }
}
