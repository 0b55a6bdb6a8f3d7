//! How good the geodesic guess g of `harmonic::solve` is: g against -ln ψ of a converged
//! (1e-8) solve, per cell, on the TurtleBot3 map and the 400 x 400 office floor, with the
//! cycles the default solve needs. The Newton phase of the solver (the first cycles and
//! fold-ins) exists to remove this error, so it predicts the cycle count; a negative mean
//! (guess too low, Ψ < 1) makes the over-corrected first cycles overshoot to Ψ <= 0.
//! `cargo run --release -p wheelchair-planner --example guess_quality`.

use shared_types::map::GridMap;
use wheelchair_planner::cspace::ConfigSpace;
use wheelchair_planner::harmonic::{solve, SolverConfig};
use wheelchair_planner::synthetic;

fn report(name: &str, cs: &ConfigSpace, goal: (u32, u32)) {
    let reference = SolverConfig {
        tolerance: 1e-8,
        max_sweeps: 4000,
        ..Default::default()
    };
    let p = solve(cs, goal, &reference, None);
    let q = solve(cs, goal, &SolverConfig::default(), None);
    let w = p.width as usize;
    let mut errs: Vec<(f64, usize)> = (0..p.log_psi.len())
        .filter(|&k| p.log_psi[k].is_finite())
        .map(|k| (p.guess[k] as f64 + p.log_psi[k], k))
        .collect();
    let mean = errs.iter().map(|e| e.0).sum::<f64>() / errs.len().max(1) as f64;
    errs.sort_by(|a, b| a.0.abs().total_cmp(&b.0.abs()));
    let pct = |f: f64| errs[((errs.len() - 1) as f64 * f) as usize].0.abs();
    let (worst, k) = errs[errs.len() - 1];
    let lo = p.lowest_log_psi();
    println!(
        "{name}: {} cells, min ln psi {lo:.1}; g + ln psi: mean {mean:.2}, |.| median {:.2}, \
         90 % {:.2}, max {worst:.2} at ({}, {}); default solve {} cycles",
        errs.len(),
        pct(0.5),
        pct(0.9),
        k % w,
        k / w,
        q.cycles
    );
}

fn main() {
    let tb3 = GridMap::load_yaml(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/tb3_map.yaml"
    ))
    .expect("tb3 map");
    let cs = ConfigSpace::build(&tb3, 0.20, true);
    for (x, y) in [(-0.78, -1.92), (1.53, 1.53), (0.38, -0.78)] {
        let goal = cs.grid.cell_of(x, y).expect("goal inside the map");
        report(&format!("tb3 goal ({x}, {y})"), &cs, goal);
    }
    let (cs, goal) = synthetic::benchmark_office(400, 400);
    report("office 400 x 400", &cs, goal);
}
