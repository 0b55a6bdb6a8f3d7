//! Unit tests of the multigrid's parts on an office floor, each against its reference
//! definition: the fine weights against f64, the fast level 1 against the generic
//! aggregation, and the fused and two-thread passes against one thread, sweep by sweep. (The
//! banded LU and the f32 math are tested beside their code.)

use super::aggregation::{aggregate, galerkin_pattern, level_one, Level1};
use super::field::Fine;
use super::galerkin::coarse_g;
use super::kernels::fine_weights;
use super::schedule::smooth_pass;
use super::{CycleConfig, Hierarchy, NONE};

/// A small office floor's padded grid: (padded width, padded cells, free cells as
/// (column, row, padded index)).
fn office_grid() -> (usize, usize, Vec<(usize, usize, usize)>) {
    let cs = crate::cspace::ConfigSpace::build(&crate::synthetic::office(200, 160, 5), 0.2, true);
    let (w, h) = (cs.width() as usize, cs.height() as usize);
    let pw = w + 2;
    let free = (0..h)
        .flat_map(|j| (0..w).map(move |i| (i, j)))
        .filter(|&(i, j)| cs.is_free(i as i64, j as i64))
        .map(|(i, j)| (i, j, (j + 1) * pw + i + 1))
        .collect();
    (pw, pw * (h + 2), free)
}

/// The branch-free fine weights are ¼ e^(g_i - g_j) on every east and north link between
/// two domain cells of the office grid (within 2 ulp of the f64 value) and exactly zero on
/// every other link and cell, as the per-cell definition gives.
#[test]
fn fine_weights_are_a_quarter_exp_of_the_g_difference_on_domain_links_only() {
    let (pw, n, free) = office_grid();
    let mut unknown = vec![false; n];
    let mut g = vec![f32::INFINITY; n];
    for &(i, j, k) in &free {
        unknown[k] = true;
        g[k] = 0.37 * i as f32 - 0.21 * j as f32 + (i * j % 7) as f32 * 0.3;
    }
    let goal_k = free[free.len() / 2].2;
    unknown[goal_k] = false;
    let mut fine = Hierarchy::structure(pw, &unknown, goal_k, Some(&g), 4.0).fine;
    fine.w.iter_mut().flatten().for_each(|v| v.fill(7.0));
    fine_weights(&mut fine, &g);
    let (mut links, mut worst) = (0, 0.0f64);
    for k in 0..n {
        let (c, m) = fine.at(k);
        let (i, j) = (k % pw, k / pw);
        for (d, nb) in [(0usize, k + 1), (1, k + pw)] {
            let got = fine.w[c][d][m];
            let inside = i >= 1 && i + 2 <= pw && j >= 1 && j + 2 <= n / pw;
            if inside && g[k].is_finite() && g[nb].is_finite() {
                let exact = 0.25 * ((g[k] - g[nb]) as f64).clamp(-80.0, 80.0).exp();
                let ulp = (exact as f32) as f64 * f32::EPSILON as f64;
                worst = worst.max((got as f64 - exact).abs() / ulp);
                links += 1;
            } else {
                assert_eq!(got, 0.0, "cell {k} link {d}: not a domain link");
            }
        }
    }
    assert!(links > 10_000, "only {links} links checked");
    assert!(worst <= 2.0, "worst error {worst} ulp");
}

/// `level_one` must build exactly the level 1 of the generic `aggregate` +
/// `galerkin_pattern` (same nodes in the same order, same sparsity and link targets).
#[test]
fn level_one_matches_the_generic_aggregation() {
    let (pw, n, free) = office_grid();
    let mut unknown = vec![false; n];
    let mut g = vec![f32::INFINITY; n];
    for &(i, j, k) in &free {
        unknown[k] = true;
        // Steep enough in places that tau = 1 cuts links inside blocks.
        g[k] = (0.7 * i as f64 + 3.0 * (0.05 * (i * j) as f64).sin()) as f32;
    }
    for tau in [1.0, 4.0] {
        let mut fine = Fine::new(pw, n, Vec::new(), 0);
        let Level1 { ptr, col, cpos } = level_one(&mut fine, &unknown, Some(&g), tau);
        let mut gc = vec![0.0; cpos.len()];
        coarse_g(&fine.parent, |k| g[k] as f64, &mut gc);
        let cells: Vec<usize> = (0..n).filter(|&k| unknown[k]).collect();
        let mut id = vec![NONE; n];
        for (i, &k) in cells.iter().enumerate() {
            id[k] = i as u32;
        }
        let pos: Vec<(u32, u32)> = cells
            .iter()
            .map(|&k| ((k % pw) as u32, (k / pw) as u32))
            .collect();
        let gf: Vec<f64> = cells.iter().map(|&k| g[k] as f64).collect();
        let links = |i: usize, out: &mut Vec<u32>| {
            let k = cells[i];
            for nb in [k + 1, k - 1, k + pw, k - pw] {
                out.push(id[nb]);
            }
        };
        let nbs = |i: usize, out: &mut Vec<u32>| {
            links(i, out);
            out.retain(|&j| j != NONE);
        };
        let (parent, cpos2) = aggregate(&pos, &gf, tau, &nbs);
        let (ptr2, col2, tgt2) =
            galerkin_pattern(&parent, cpos2.len(), &links, &|i| 4 * i, 4 * cells.len());
        let mut gc2 = vec![0.0; cpos2.len()];
        coarse_g(&parent, |i| gf[i], &mut gc2);
        assert_eq!(cpos, cpos2);
        assert_eq!((&ptr, &col), (&ptr2, &col2));
        assert_eq!(gc, gc2);
        for (i, &k) in cells.iter().enumerate() {
            assert_eq!(fine.parent[k], parent[i]);
            for d in 0..4 {
                assert_eq!(fine.target(k, d, &ptr), tgt2[4 * i + d]);
            }
        }
        // Some blocks must have been cut by tau = 1 for the test to mean anything.
        if tau < 2.0 {
            let blocks: std::collections::HashSet<_> = cpos.iter().collect();
            assert!(blocks.len() < cpos.len(), "no block split into pieces");
        }
    }
}

/// Level 1 built without g (as the solver does while the guess is computed) is the one
/// built with g when no link inside a block spans more than tau, and differs when some do.
#[test]
fn level_one_without_g_matches_when_links_are_within_tau() {
    let (pw, n, free) = office_grid();
    let mut unknown = vec![false; n];
    let mut g = vec![f32::INFINITY; n];
    for &(i, j, k) in &free {
        unknown[k] = true;
        // At most 1.3 nats per link, like the geodesic guess (at most π/2).
        g[k] = (1.2 * i as f64 + 0.3 * j as f64 + 0.2 * (0.3 * i as f64).sin()) as f32;
    }
    let build = |g: Option<&[f32]>, tau: f64| {
        let mut fine = Fine::new(pw, n, Vec::new(), 0);
        let l1 = level_one(&mut fine, &unknown, g, tau);
        (fine.parent, fine.tgt, l1.ptr, l1.col, l1.cpos)
    };
    let free_of_g = build(None, 4.0);
    assert!(free_of_g == build(Some(&g), 4.0), "structure differs");
    assert!(
        free_of_g != build(Some(&g), 1.0),
        "tau = 1 should cut some blocks"
    );
}

/// Two threads for the fine passes of a refresh and a fold give the same numbers, to the
/// bit, as one: same Ψ, g and residuals after steps with fold-ins.
#[test]
fn two_threads_match_one_to_the_bit() {
    let (pw, n, free) = office_grid();
    let mut g = vec![f32::INFINITY; n];
    for &(i, j, k) in &free {
        g[k] = (0.1 * (i + j) as f64 + 0.5 * (0.3 * i as f64).sin()) as f32;
    }
    let goal_k = free[free.len() / 2].2;
    let unknown: Vec<bool> = (0..n).map(|k| g[k].is_finite() && k != goal_k).collect();
    let cfg = CycleConfig {
        fine_sweeps: 3,
        omega: 1.0,
        gamma: 2,
        over_correction: 1.8,
    };
    let run = |threads: usize| {
        let mut g = g.clone();
        let mut mg = Hierarchy::new(pw, &unknown, goal_k, &g, 4.0, threads);
        let ones: Vec<f64> = g.iter().map(|v| v.is_finite() as u8 as f64).collect();
        let mut psi = mg.field(&ones);
        let mut res = Vec::new();
        for c in 0..4 {
            res.push(mg.step(&mut psi, &cfg, 0.0).to_bits());
            if c % 2 == 1 {
                mg.fold(&mut psi, &mut g);
            }
        }
        let bits: Vec<u32> = g.iter().map(|v| v.to_bits()).collect();
        (psi, bits, res)
    };
    let (a, b) = (run(1), run(2));
    assert!(a.0 == b.0, "psi differs");
    assert!(a.1 == b.1, "g differs");
    assert_eq!(a.2, b.2);
    assert!(
        f64::from_bits(a.2[2]) < f64::from_bits(a.2[0]),
        "no progress: {:?}",
        a.2
    );
}

/// The smoothing pass cut in two halves on two threads gives the same Ψ, residual and
/// level-1 right-hand side, to the bit, as on one thread: with and without a pending coarse
/// correction, for heights that put the first span row and the cut at either parity,
/// and down to the smallest height that is cut at all.
#[test]
fn the_split_smoothing_pass_matches_one_thread_to_the_bit() {
    let mut cut_heights = 0;
    for h in [30usize, 32, 33, 34, 35, 47, 60, 61] {
        // A room with a wall across it (a door at the right) and a pillar.
        let (w, pw) = (23usize, 25usize);
        let n = pw * (h + 2);
        let mut g = vec![f32::INFINITY; n];
        for j in 0..h {
            for i in 0..w {
                let wall = j == h / 3 && i < w - 4;
                let pillar = (5..8).contains(&i) && (2 * h / 3..2 * h / 3 + 3).contains(&j);
                if !wall && !pillar {
                    g[(j + 1) * pw + i + 1] = (0.07 * (i + 2 * j) as f64) as f32;
                }
            }
        }
        let goal_k = (h / 2 + 1) * pw + 3;
        let unknown: Vec<bool> = (0..n).map(|k| g[k].is_finite() && k != goal_k).collect();
        let mut mg = Hierarchy::new(pw, &unknown, goal_k, &g, 4.0, 1);
        let psi0: Vec<f64> = (0..n)
            .map(|k| {
                let v = 1.0 + 0.3 * (k as f64 * 0.37).sin();
                if g[k].is_finite() {
                    v
                } else {
                    0.0
                }
            })
            .collect();
        let psi0 = mg.field(&psi0);
        let n1 = mg.graphs[0].n();
        let x: Vec<f64> = (0..n1).map(|i| 0.01 * (i as f64 * 0.71).cos()).collect();
        for pending in [None, Some((x, 1.8))] {
            let mut run = |parallel: bool| {
                let mut psi = psi0.clone();
                let worst = smooth_pass(
                    &mg.fine,
                    &mut psi,
                    3,
                    1.0,
                    &pending,
                    mg.graphs.first_mut(),
                    parallel,
                );
                (psi, worst.to_bits(), mg.graphs[0].f.clone())
            };
            let (a, b) = (run(false), run(true));
            assert!(a.0 == b.0, "height {h}: psi differs");
            assert_eq!(a.1, b.1, "height {h}: residual differs");
            assert!(a.2 == b.2, "height {h}: restricted residual differs");
            assert!(
                f64::from_bits(a.1) > 0.0,
                "a trivial residual tests nothing"
            );
        }
        // Cut when both halves have at least 2 (2 sweeps) + 4 rows: 33 rows and more here.
        cut_heights += (h >= 33) as u32;
    }
    assert!(cut_heights >= 4, "too few heights that are actually cut");
}

/// The wavefront `smooth_and_residual` gives the same Ψ, residual and level-1 right-hand
/// side, to the bit, as `smooth` followed by `residual`.
#[test]
fn fused_smoothing_matches_sweep_by_sweep() {
    let (pw, n, free) = office_grid();
    let mut g = vec![f32::INFINITY; n];
    for &(i, j, k) in &free {
        g[k] = (0.1 * (i + j) as f64) as f32;
    }
    let goal_k = free.last().expect("free cells").2;
    let unknown: Vec<bool> = (0..n).map(|k| g[k].is_finite() && k != goal_k).collect();
    let mut mg = Hierarchy::new(pw, &unknown, goal_k, &g, 4.0, 1);
    let psi0: Vec<f64> = (0..n)
        .map(|k| {
            if g[k].is_finite() {
                1.0 + 0.3 * (k as f64 * 0.37).sin()
            } else {
                0.0
            }
        })
        .collect();
    for (sweeps, omega) in [(3, 1.0), (2, 1.3)] {
        let psi0 = mg.field(&psi0);
        let mut a = psi0.clone();
        mg.smooth(&mut a, sweeps, omega);
        let only = (omega == 1.0).then_some(0);
        let ra = mg.residual(&a, true, only);
        let fa = mg.graphs[0].f.clone();
        let mut b = psi0.clone();
        let rb = mg.smooth_and_residual(&mut b, sweeps, omega);
        assert!(a == b, "psi differs");
        assert_eq!(ra.to_bits(), rb.to_bits());
        assert!(fa == mg.graphs[0].f, "restricted residual differs");
        assert!(ra > 0.0, "a trivial residual would not test anything");
    }
}
