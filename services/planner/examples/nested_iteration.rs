//! Would nested iteration (full multigrid) or a better guess cut the cycles of a solve? How
//! many cycles the default solve of the 400 x 400 office floor (`synthetic::office`) needs
//! when it starts (through the warm-start path, with the guess unchanged) from:
//!
//! * the converged field plus a fraction α of the geodesic guess's error (α = 0: the answer;
//!   α = 1: the default cold start), i.e. what a guess α times as wrong would buy;
//! * the converged field averaged over 2 x 2 blocks and prolonged back bilinearly (the best a
//!   coarse-grid start could be);
//! * a real nested start: the C-space coarsened 2 x 2 (a coarse cell free if any / all of its
//!   cells are), solved with the default solver, its ln ψ prolonged bilinearly; and the fine
//!   geodesic guess plus the prolonged coarse correction (coarse -ln ψ - coarse guess).
//!
//! `cargo run --release -p wheelchair-planner --example nested_iteration [400|1200]`.
//! Measured (README): the averaged exact field still takes 6 of 7 cycles, and the real
//! nested starts 6-15 cycles plus the coarse solve; the guess would have to be ~10x better
//! (α = 0.1: 2 cycles) to halve the cycles.
use shared_types::map::GridMap;
use std::time::Instant;
use wheelchair_planner::cspace::{ConfigSpace, BLOCKED, FREE};
use wheelchair_planner::harmonic::{solve, Potential, SolverConfig};
use wheelchair_planner::synthetic;

fn coarsen(cs: &ConfigSpace, any: bool) -> ConfigSpace {
    let (w, h) = (cs.width() as usize, cs.height() as usize);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut grid = GridMap::unknown(
        cw as u32,
        ch as u32,
        cs.grid.resolution * 2.0,
        cs.grid.origin_x,
        cs.grid.origin_y,
    );
    let mut clear = vec![0f32; cw * ch];
    for jc in 0..ch {
        for ic in 0..cw {
            let (mut nfree, mut tot, mut sum) = (0, 0, 0f32);
            for dj in 0..2 {
                for di in 0..2 {
                    let (i, j) = (2 * ic + di, 2 * jc + dj);
                    if i < w && j < h {
                        tot += 1;
                        nfree += (cs.grid.cells[j * w + i] == FREE) as i32;
                        sum += cs.clearance_cells[j * w + i];
                    }
                }
            }
            let free = if any { nfree > 0 } else { nfree == tot };
            grid.cells[jc * cw + ic] = if free { FREE } else { BLOCKED };
            clear[jc * cw + ic] = sum / tot as f32 / 2.0;
        }
    }
    ConfigSpace {
        grid,
        obstacle: vec![0; cw * ch],
        clearance_cells: clear,
        robot_radius_m: cs.robot_radius_m,
        dilation_cells: cs.dilation_cells / 2.0,
    }
}

/// Bilinear prolongation of a coarse per-cell field to the fine grid (finite values only).
fn prolong(cw: usize, ch: usize, coarse: &[f64], w: usize, h: usize) -> Vec<f64> {
    let mut out = vec![f64::NEG_INFINITY; w * h];
    for j in 0..h {
        for i in 0..w {
            let xc = i as f64 / 2.0 - 0.25;
            let yc = j as f64 / 2.0 - 0.25;
            let (x0, y0) = (xc.floor(), yc.floor());
            let (fx, fy) = (xc - x0, yc - y0);
            let (mut s, mut ws) = (0.0, 0.0);
            for (dx, dy, wt) in [
                (0, 0, (1.0 - fx) * (1.0 - fy)),
                (1, 0, fx * (1.0 - fy)),
                (0, 1, (1.0 - fx) * fy),
                (1, 1, fx * fy),
            ] {
                let (a, b) = (x0 as i64 + dx, y0 as i64 + dy);
                if a >= 0 && b >= 0 && (a as usize) < cw && (b as usize) < ch {
                    let v = coarse[b as usize * cw + a as usize];
                    if v.is_finite() && wt > 0.0 {
                        s += wt * v;
                        ws += wt;
                    }
                }
            }
            if ws > 0.0 {
                out[j * w + i] = s / ws;
            } else {
                let v = coarse[(j / 2) * cw + i / 2];
                out[j * w + i] = v;
            }
        }
    }
    out
}

fn main() {
    let size: u32 = std::env::args()
        .nth(1)
        .and_then(|s| s.parse().ok())
        .unwrap_or(400);
    let (w, h) = if size == 400 {
        (400, 400)
    } else {
        (1200, 1000)
    };
    let (cs, goal) = synthetic::benchmark_office(w, h);
    let cfg = SolverConfig::default();
    let (w, h) = (w as usize, h as usize);
    let q = solve(&cs, goal, &cfg, None);
    println!("default: {} cycles {} sweeps", q.cycles, q.sweeps);
    let reference = SolverConfig {
        tolerance: 1e-6,
        max_sweeps: 4000,
        ..Default::default()
    };
    let r = solve(&cs, goal, &reference, None);
    let warm_from = |lp: Vec<f64>| Potential {
        log_psi: lp,
        guess: q.guess.clone(),
        ..q.clone()
    };
    for alpha in [0.0, 0.1, 0.25, 0.5, 0.75] {
        let lp: Vec<f64> = (0..w * h)
            .map(|k| {
                let u = r.log_psi[k];
                if u.is_finite() {
                    u + alpha * (-(q.guess[k] as f64) - u)
                } else {
                    u
                }
            })
            .collect();
        let p = solve(&cs, goal, &cfg, Some(&warm_from(lp)));
        println!(
            "exact + {alpha} x guess error: {} cycles {} sweeps res {:.1e}",
            p.cycles, p.sweeps, p.residual
        );
    }
    // Oracle: the exact field averaged to 2x2 blocks and prolonged back.
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let mut co = vec![f64::NEG_INFINITY; cw * ch];
    for jc in 0..ch {
        for ic in 0..cw {
            let (mut s, mut n) = (0.0, 0);
            for dj in 0..2 {
                for di in 0..2 {
                    let (i, j) = (2 * ic + di, 2 * jc + dj);
                    if i < w && j < h && r.log_psi[j * w + i].is_finite() {
                        s += r.log_psi[j * w + i];
                        n += 1;
                    }
                }
            }
            if n > 0 {
                co[jc * cw + ic] = s / n as f64;
            }
        }
    }
    let p = solve(
        &cs,
        goal,
        &cfg,
        Some(&warm_from(prolong(cw, ch, &co, w, h))),
    );
    println!(
        "oracle 2x2 mean: {} cycles {} sweeps res {:.1e}",
        p.cycles, p.sweeps, p.residual
    );
    for any in [true, false] {
        let t0 = Instant::now();
        let ccs = coarsen(&cs, any);
        let cgoal = (goal.0 / 2, goal.1 / 2);
        if !ccs.is_free(cgoal.0 as i64, cgoal.1 as i64) {
            println!("any={any}: coarse goal blocked");
            continue;
        }
        let c = solve(&ccs, cgoal, &cfg, None);
        let tc = t0.elapsed().as_secs_f64() * 1e3;
        let lp = prolong(cw, ch, &c.log_psi, w, h);
        // error stats vs reference
        let errs: Vec<f64> = (0..w * h)
            .filter(|&k| r.log_psi[k].is_finite() && lp[k].is_finite())
            .map(|k| lp[k] - r.log_psi[k])
            .collect();
        let missing = (0..w * h)
            .filter(|&k| r.log_psi[k].is_finite() && !lp[k].is_finite())
            .count();
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let maxe = errs.iter().fold(0f64, |a, &b| a.max(b.abs()));
        let t1 = Instant::now();
        let p = solve(&cs, goal, &cfg, Some(&warm_from(lp.clone())));
        let tf = t1.elapsed().as_secs_f64() * 1e3;
        println!(
            "any={any}: coarse {} cycles {tc:.1} ms; err mean {mean:.2} max {maxe:.2} missing {missing}; fine {} cycles {} sweeps {tf:.1} ms res {:.1e}",
            c.cycles, p.cycles, p.sweeps, p.residual
        );
        // Correction variant: fine geodesic guess + prolonged coarse correction.
        let corr: Vec<f64> = (0..cw * ch)
            .map(|k| {
                let (u, g) = (c.log_psi[k], c.guess[k] as f64);
                if u.is_finite() && g.is_finite() {
                    -u - g
                } else {
                    f64::NEG_INFINITY
                }
            })
            .collect();
        let pc = prolong(cw, ch, &corr, w, h);
        let lp2: Vec<f64> = (0..w * h)
            .map(|k| {
                let g = q.guess[k] as f64;
                if g.is_finite() {
                    -(g + if pc[k].is_finite() { pc[k] } else { 0.0 })
                } else {
                    f64::NEG_INFINITY
                }
            })
            .collect();
        let errs: Vec<f64> = (0..w * h)
            .filter(|&k| r.log_psi[k].is_finite() && lp2[k].is_finite())
            .map(|k| lp2[k] - r.log_psi[k])
            .collect();
        let mean = errs.iter().sum::<f64>() / errs.len() as f64;
        let maxe = errs.iter().fold(0f64, |a, &b| a.max(b.abs()));
        let p = solve(&cs, goal, &cfg, Some(&warm_from(lp2)));
        println!(
            "any={any} correction: err mean {mean:.2} max {maxe:.2}; fine {} cycles {} sweeps res {:.1e}",
            p.cycles, p.sweeps, p.residual
        );
    }
    let errs: Vec<f64> = (0..w * h)
        .filter(|&k| r.log_psi[k].is_finite())
        .map(|k| -(q.guess[k] as f64) - r.log_psi[k])
        .collect();
    let mean = errs.iter().sum::<f64>() / errs.len() as f64;
    let maxe = errs.iter().fold(0f64, |a, &b| a.max(b.abs()));
    println!("geodesic guess: err mean {mean:.2} max {maxe:.2}");
}
