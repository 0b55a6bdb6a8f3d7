//! The harmonic potential of the seed's algorithm 5.1, solved so it is fast and keeps a usable
//! gradient at any distance from the goal.
//!
//! The seed holds obstacles at φ = 1 and the goal at φ = 0 and replaces every free cell by the
//! average of its four neighbours (eq. 5.5) until nothing changes. Two things go wrong with that
//! at building scale: it needs on the order of N² sweeps, and far from the goal φ is so close to
//! 1 that `1 - φ` falls below the f64 epsilon (after about a hundred cells of a narrow corridor,
//! where ψ = 1 - φ decays by a factor ~e^(-π/width) per cell), so the field is flat and has no
//! gradient to follow.
//!
//! What this module solves instead is the same Dirichlet problem for ψ = 1 - φ (goal 1,
//! obstacles 0), in the log space of Wray et al. (IROS 2016), but without paying an `exp`/`ln`
//! per cell update:
//!
//! * **Scaled variables.** With a guess `g ≈ -ln ψ` we write ψ = e^(-g) Ψ. Eq. 5.5,
//!   ψ_i = ¼ Σ_j ψ_j, becomes the linear system Ψ_i = Σ_j w_ij Ψ_j with w_ij = ¼ e^(g_i - g_j),
//!   a diagonal similarity transform of the same system (same solution). Ψ stays of order one
//!   where the guess is good and within e^(±700) everywhere, so nothing underflows or cancels
//!   however small ψ is, and `ln ψ = -g + ln Ψ` is exact to f64 relative precision at any
//!   distance (the field of a 600-cell corridor spans e^-170; a building floor e^-500).
//! * **Initial guess.** `g` comes from a Dijkstra pass from the goal over the free cells (which
//!   also gives the goal's connected component, i.e. reachability) with the local decay rate of
//!   the fundamental mode of a channel, (π / 2H) / sin(π c / 2H) per cell where c is the
//!   distance to the nearest blocked cell and H the half-width of the channel or room the cell
//!   is in (exact -ln ψ for a straight channel, see `decay_rates`); integer bucket queue
//!   (Dial), so it is linear in the cells. A warm
//!   start uses `g = -ln ψ` of the previous solution instead wherever it has one.
//! * **Multigrid** ([`crate::multigrid`]): red-black Gauss-Seidel on the fine grid, coarse
//!   levels by aggregating connected 2 x 2 blocks with Galerkin operators that stay local ratios
//!   (so they keep the log-space range), exact solve on the coarsest. A few cycles replace the
//!   thousands of sweeps of SOR.
//! * **Convergence** means the relative residual of eq. 5.5 in ψ, max_i |¼ Σ_j ψ_j - ψ_i| / ψ_i
//!   over every unknown cell, is at most the tolerance. It is relative, so the far end of the
//!   building counts as much as the goal's room. The default 1e-3 is chosen from the measured
//!   path quality (`examples/tolerance_quality.rs`, README): at 1e-3 the published paths lie
//!   within 4 mm of those of a 1e-9 solve (f64 field, before the fine level went to f32; the
//!   f32 field's floor is ~2e-7, and paths at 1e-4 to 1e-6 agree to the millimetre) on the
//!   TurtleBot3 map and the office floors; at 1e-2
//!   they move by up to half a cell; each decade below 1e-3 costs a few more cycles and
//!   changes nothing measurable.

use crate::cspace::ConfigSpace;
use crate::multigrid::{run_pair, CycleConfig, Hierarchy, PhaseTimes};
use std::time::{Duration, Instant};

/// Fold-ins stop once the relative residual is below this (the guess is then right to 1e-4).
const FOLD_ABOVE: f64 = 1e-4;

/// Smallest aggregate span (nats) for which level 1 can be built before the guess is known:
/// the geodesic guess differs across a link by at most the link's cost, at most
/// `geodesic_guess`'s largest edge cost (1/4 of twice the largest rate, π/2, in 1/256 nat:
/// 402/256 = 1.5703 nats), so every link inside a 2 x 2 block is within such a span.
const SPECULATE_TAU: f64 = 1.6;

/// Settings of the harmonic solver.
#[derive(Clone, Debug)]
pub struct SolverConfig {
    /// Relaxation factor of the fine-level smoother; 0 picks 1 (Gauss-Seidel), which is what
    /// a multigrid smoother wants (it damps the rough error, the coarse levels do the rest).
    pub omega: f64,
    /// Largest relative residual of eq. 5.5 accepted as converged. The fine field is f32, whose
    /// rounding puts a floor of about 2e-7 under the relative residual: use 1e-6 or more.
    pub tolerance: f64,
    /// Cap on fine-level sweeps (a cycle costs `fine_sweeps` of them plus about one more for
    /// the residual, restriction and coarse levels).
    pub max_sweeps: u32,
    /// Fine-level red-black sweeps per cycle.
    pub fine_sweeps: u32,
    /// Coarse-level cycle index: 1 = V-cycle, 2 = W-cycle.
    pub gamma: u32,
    /// Factor on every coarse correction (see [`CycleConfig::over_correction`]).
    pub over_correction: f64,
    /// Cycles between fold-ins of the solution into the guess (g -= ln Ψ, Ψ = 1, hierarchy
    /// numbers recomputed): a Newton step in log space that makes the coarse levels' shape
    /// e^(-g) right; 0 never folds.
    pub fold_every: u32,
    /// Largest g difference (nats) inside one coarse aggregate.
    pub aggregate_nats: f64,
    /// Threads (1 or 2): with 2, the fine-level smoothing passes and the passes of the
    /// refreshes, fold-ins and output are split in halves of rows, the hierarchy's structure
    /// is built alongside the guess and its deeper levels alongside the first numbers, and
    /// after a fold-in the deeper levels' numbers are recomputed alongside the next smoothing
    /// pass. The second thread is kept between passes ([`crate::pair`]). The result is the
    /// same to the bit either way.
    pub threads: u32,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            omega: 0.0,
            tolerance: 1e-3,
            max_sweeps: 400,
            fine_sweeps: 3,
            gamma: 2,
            over_correction: 1.8,
            fold_every: 2,
            aggregate_nats: 4.0,
            threads: 1,
        }
    }
}

/// A solved harmonic field for one goal on one configuration space.
#[derive(Clone, Debug)]
pub struct Potential {
    /// Map width in cells.
    pub width: u32,
    /// Map height in cells.
    pub height: u32,
    /// The goal cell (Dirichlet ψ = 1).
    pub goal: (u32, u32),
    /// ln ψ for every map cell (row-major like the map); `-inf` outside the goal's component.
    pub log_psi: Vec<f64>,
    /// Fine-level smoothing sweeps run.
    pub sweeps: u32,
    /// Multigrid cycles run.
    pub cycles: u32,
    /// Multigrid levels (fine level included).
    pub levels: u32,
    /// Whether the relative residual reached the tolerance.
    pub converged: bool,
    /// Final largest relative residual.
    pub residual: f64,
    /// Smoother relaxation used.
    pub omega: f64,
    /// Whether this solve started from a previous solution.
    pub warm_started: bool,
    /// Time spent on the guess and the hierarchy (part of the solve), milliseconds.
    pub setup_ms: f64,
    /// Wall time of each phase of the solve.
    pub phases: PhaseTimes,
    /// The geodesic guess g (≈ -ln ψ) per map cell, +inf outside the goal's component: a warm
    /// start corrects the previous solution by how much it changed with the map.
    pub guess: Vec<f32>,
}

impl Potential {
    /// ln ψ of cell `(i, j)`; `-inf` outside the map or the goal's component.
    pub fn log_psi_at(&self, i: i64, j: i64) -> f64 {
        if i < 0 || j < 0 || i >= self.width as i64 || j >= self.height as i64 {
            return f64::NEG_INFINITY;
        }
        self.log_psi[j as usize * self.width as usize + i as usize]
    }

    /// Whether cell `(i, j)` is connected to the goal.
    pub fn reaches(&self, i: i64, j: i64) -> bool {
        self.log_psi_at(i, j).is_finite()
    }

    /// The lowest ln ψ of the goal's component (how many nats the field spans).
    pub fn lowest_log_psi(&self) -> f64 {
        self.log_psi
            .iter()
            .filter(|u| u.is_finite())
            .fold(0.0f64, |a, &b| a.min(b))
    }
}

/// Tells glibc's allocator, once per process, to keep the memory a solve frees for the next
/// one instead of returning it to the kernel. A solve allocates and frees ~12 MB at 400 x 400
/// cells (~90 MB at 1200 x 1000) in arrays of a few MB; by default glibc serves those with
/// fresh `mmap`s and unmaps them on free, so every solve paid for faulting in and zeroing
/// fresh pages again (~10 % of a solve at 400 x 400, ~15-20 % at 1200 x 1000). The planner
/// solves over and over on maps of the same size, so it keeps its peak footprint instead
/// (the mmap threshold goes to glibc's maximum of 32 MB, and the heap top is only trimmed
/// beyond 1 GB free). Other allocators and platforms are left alone.
///
/// This is process policy, so the library never calls it itself: the planner service calls it
/// at start-up, and so do the benchmark and the profiling example (their figures include it).
pub fn keep_freed_memory() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        #[cfg(all(target_os = "linux", target_env = "gnu"))]
        // SAFETY: mallopt only changes glibc allocator parameters; it is thread-safe and
        // is given valid parameter numbers and values.
        unsafe {
            libc::mallopt(libc::M_MMAP_THRESHOLD, 32 << 20);
            libc::mallopt(libc::M_TRIM_THRESHOLD, 1 << 30);
        }
    });
}

/// Solves the harmonic field of `goal` on `cs`. `goal` must be a free cell (the caller checks).
/// With `warm` (a previous solution for the same goal and map size) the solve starts from it,
/// otherwise from the geodesic guess.
pub fn solve(
    cs: &ConfigSpace,
    goal: (u32, u32),
    cfg: &SolverConfig,
    warm: Option<&Potential>,
) -> Potential {
    solve_unless(cs, goal, cfg, warm, &|| false).expect("a solve that is never cancelled ends")
}

/// [`solve`], abandoned when `cancelled()` says so: it is asked after the setup and at every
/// multigrid cycle boundary (a cycle of a 1.7 M-cell floor is tens of milliseconds), so a
/// planner whose goal changed mid-solve drops the stale field within one cycle instead of
/// finishing it. `None` when cancelled.
pub fn solve_unless(
    cs: &ConfigSpace,
    goal: (u32, u32),
    cfg: &SolverConfig,
    warm: Option<&Potential>,
    cancelled: &dyn Fn() -> bool,
) -> Option<Potential> {
    let t0 = Instant::now();
    let (w, h) = (cs.width() as usize, cs.height() as usize);
    let pw = w + 2;
    let n = pw * (h + 2);
    let pad = |i: usize, j: usize| (j + 1) * pw + (i + 1);
    let goal_k = pad(goal.0 as usize, goal.1 as usize);
    let tau = cfg.aggregate_nats;
    // With two threads and a cold start, the fine level's and level 1's structure is built on
    // the second thread while this one runs the guess's Dijkstra (the decay rates before it
    // use both threads): for the geodesic guess it does not depend on g (see
    // `Hierarchy::structure`), only on the domain (the goal's component, which the second
    // thread finds by a flood fill of its own).
    let speculate = cfg.threads > 1 && warm.is_none() && tau >= SPECULATE_TAU;
    let rate = decay_rates(cs, pw, cfg.threads > 1);
    let (mut g, early) = if speculate {
        let (mut g, mut early) = (Vec::new(), None);
        run_pair(
            true,
            || {
                // The goal's component: what the guess's Dijkstra reaches (the free cells
                // 4-connected to the goal), by a flood fill.
                let mut free = vec![false; n];
                for j in 0..h {
                    let row = &cs.grid.cells[j * w..(j + 1) * w];
                    for (i, &v) in row.iter().enumerate() {
                        free[pad(i, j)] = v == crate::cspace::FREE;
                    }
                }
                let mut unknown = vec![false; n];
                let mut stack = vec![goal_k];
                free[goal_k] = false;
                let mut count = 0usize;
                while let Some(k) = stack.pop() {
                    for nb in [k + 1, k - 1, k + pw, k - pw] {
                        if free[nb] {
                            free[nb] = false;
                            unknown[nb] = true;
                            count += 1;
                            stack.push(nb);
                        }
                    }
                }
                early = Some((Hierarchy::structure(pw, &unknown, goal_k, None, tau), count));
            },
            || g = geodesic_guess(&rate, pw, goal_k),
        );
        (g, early)
    } else {
        (geodesic_guess(&rate, pw, goal_k), None)
    };
    let mut guess = vec![f32::INFINITY; w * h];
    for j in 0..h {
        for i in 0..w {
            guess[j * w + i] = g[pad(i, j)];
        }
    }
    let warm = warm.filter(|p| {
        p.width == cs.width()
            && p.height == cs.height()
            && p.goal == goal
            && p.guess.len() == guess.len()
    });
    if let Some(prev) = warm {
        // The previous solution, corrected by how much the geodesic guess changed with the map
        // (a new obstacle lengthens the geodesics behind it and lowers ψ there, far beyond the
        // cells it touches).
        for j in 0..h {
            for i in 0..w {
                let (k, c) = (pad(i, j), j * w + i);
                let (u, old) = (prev.log_psi[c], prev.guess[c]);
                if g[k].is_finite() && u.is_finite() && old.is_finite() {
                    g[k] = (-u + (guess[c] - old) as f64) as f32;
                }
            }
        }
    }
    let unknown: Vec<bool> = (0..n).map(|k| g[k].is_finite() && k != goal_k).collect();
    let omega = if cfg.omega > 0.0 { cfg.omega } else { 1.0 };
    let cycle = CycleConfig {
        fine_sweeps: cfg.fine_sweeps.max(1),
        omega,
        gamma: cfg.gamma.max(1),
        over_correction: cfg.over_correction,
    };
    let guess_ms = t0.elapsed().as_secs_f64() * 1e3;
    let threads = cfg.threads as usize;
    // The early structure's unknowns are the goal's component by a flood fill; the guess's
    // are the cells it reached, a subset of the free cells 4-connected to the goal, so equal
    // counts mean equal sets (and they always are: a safety net, not a branch that runs).
    let n_unknown = unknown.iter().filter(|&&u| u).count();
    let structure = match early {
        Some((s, count)) if count == n_unknown => {
            debug_assert!(s.same_as(&Hierarchy::structure(pw, &unknown, goal_k, Some(&g), tau)));
            s
        }
        _ => Hierarchy::structure(pw, &unknown, goal_k, Some(&g), tau),
    };
    let mut mg = Hierarchy::from_structure(structure, &g, threads);
    let setup_ms = t0.elapsed().as_secs_f64() * 1e3;
    let ones: Vec<f64> = (0..n).map(|k| g[k].is_finite() as u8 as f64).collect();
    let mut psi = mg.field(&ones);
    let mut sweeps = 0u32;
    let mut cycles = 0u32;
    let mut residual = f64::INFINITY;
    let fold_every = cfg.fold_every;
    while sweeps < cfg.max_sweeps {
        if cancelled() {
            return None;
        }
        residual = mg.step(&mut psi, &cycle, cfg.tolerance);
        sweeps += cycle.fine_sweeps;
        if residual <= cfg.tolerance {
            break;
        }
        cycles += 1;
        // Fold only in the Newton phase: each refresh rounds the weights to f32 anew, which
        // would put a floor of ~1e-7 under the relative residual.
        if fold_every > 0 && cycles.is_multiple_of(fold_every) && residual > FOLD_ABOVE {
            mg.fold(&mut psi, &mut g);
        }
    }
    // A last correction is still pending when the sweeps ran out before convergence.
    mg.finish(&mut psi);
    let t_out = Instant::now();
    let mut log_psi = vec![f64::NEG_INFINITY; w * h];
    let out_rows = |rows: &mut [f64], j0: usize| {
        for (dj, out) in rows.chunks_mut(w).enumerate() {
            let j = j0 + dj;
            let row = psi.row(j + 1);
            for (i, o) in out.iter_mut().enumerate() {
                let k = pad(i, j);
                if g[k].is_finite() {
                    // An unconverged solve may leave a cell at Ψ <= 0: keep it in the domain
                    // (finite) at the guess's value so extraction still sees it as reachable.
                    // ln in f32 like the fold's (Ψ is f32; 1e-7 nat is far below what the
                    // path extraction can see).
                    let p = row(i + 1);
                    *o = -(g[k] as f64) + if p > 0.0 { p.ln() as f64 } else { -690.8 };
                }
            }
        }
    };
    let half = if cfg.threads > 1 { h / 2 } else { 0 };
    let (top, bottom) = log_psi.split_at_mut(half * w);
    run_pair(half > 0, || out_rows(top, 0), || out_rows(bottom, half));
    log_psi[goal.1 as usize * w + goal.0 as usize] = 0.0;
    let phases = PhaseTimes {
        guess_ms,
        build_ms: setup_ms - guess_ms,
        output_ms: t_out.elapsed().as_secs_f64() * 1e3,
        ..mg.times
    };
    Some(Potential {
        width: cs.width(),
        height: cs.height(),
        goal,
        log_psi,
        sweeps,
        cycles,
        levels: mg.levels() as u32,
        converged: residual <= cfg.tolerance,
        residual,
        omega,
        warm_started: warm.is_some(),
        setup_ms,
        phases,
        guess,
    })
}

/// Local decay rate |∇ ln ψ| of the guess per padded cell, 0 on cells that are not free.
///
/// In a straight channel of half-width H (cells from a wall to the centre line) the slowest
/// harmonic mode is ψ = sin(π c / 2H) e^(-π x / 2H), c the distance to the nearer wall and x
/// the distance along the channel, so |∇ ln ψ| = (π / 2H) / sin(π c / 2H): π / 2H on the centre
/// line and 1 / c next to a wall. That is the rate used here, with c the distance to the
/// nearest blocked cell (obstacle distance minus the dilation, at least one cell) and H the
/// clearance reached by climbing the clearance from the cell (cells in decreasing order of c,
/// each takes the largest H of its neighbours with a larger c): the half-width of the channel
/// or room the cell belongs to. With this metric the eikonal distance of [`geodesic_guess`] is
/// the exact -ln ψ of a straight channel; the former rate π / 2c (right on the centre line,
/// π/2 too steep at a wall) left the guess several nats off across the office floors and cost
/// 12 instead of 7 cycles at 400 x 400 and 21 instead of 11 at 1200 x 1000 (README).
///
/// With `parallel` the per-cell passes (c, the counting sort's histogram and scatter, the
/// rates) run in two halves of rows on two threads; only the climb stays on one. The sort
/// keeps each half's cells in their own bucketed array, the upper half's bucket read after the
/// lower's in the climb (it goes from the top bucket down, each bucket backwards): the order
/// of one array sorted over the whole grid, so the rates are the same to the bit.
fn decay_rates(cs: &ConfigSpace, pw: usize, parallel: bool) -> Vec<f32> {
    let (w, h) = (cs.width() as usize, cs.height() as usize);
    let n = pw * (h + 2);
    // Padded rows 0..mid are the upper half, mid.. the lower one (all of them with one
    // thread: the lower half is then empty and every pass below runs on the caller).
    let mid = if parallel && h >= 4 { h / 2 + 1 } else { h + 2 };
    let (split, cut) = (mid < h + 2, mid * pw);
    let mut c = vec![0f32; n];
    // Distance to the nearest blocked cell of the free cells of padded rows from `row0` on
    // (`out` starts at padded row `row0`); returns the largest.
    let clearances = |out: &mut [f32], row0: usize| {
        let mut top = 0f32;
        for (dj, out_row) in out.chunks_mut(pw).enumerate() {
            let pj = row0 + dj;
            if pj == 0 || pj > h {
                continue;
            }
            let j = pj - 1;
            let row = &cs.grid.cells[j * w..(j + 1) * w];
            let clear = &cs.clearance_cells[j * w..(j + 1) * w];
            for i in 0..w {
                if row[i] == crate::cspace::FREE {
                    let v = (clear[i] as f64 - cs.dilation_cells + 1.0).max(1.0) as f32;
                    out_row[i + 1] = v;
                    top = top.max(v);
                }
            }
        }
        top
    };
    let (mut top_a, mut top_b) = (0f32, 0f32);
    {
        let (ca, cb) = c.split_at_mut(cut);
        run_pair(
            split,
            || top_b = clearances(cb, mid),
            || top_a = clearances(ca, 0),
        );
    }
    // Counting sort of the free cells by c (1/8 cell buckets), one array per half, then the
    // climb from the top.
    const PER_CELL: f32 = 8.0;
    let bucket = |v: f32| (v * PER_CELL) as usize;
    let nb = bucket(top_a.max(top_b)) + 1;
    let sort = |part: &[f32], k0: usize| -> (Vec<u32>, Vec<u32>) {
        let mut start = vec![0u32; nb + 1];
        for &v in part {
            if v > 0.0 {
                start[bucket(v) + 1] += 1;
            }
        }
        for b in 0..nb {
            start[b + 1] += start[b];
        }
        let mut order = vec![0u32; start[nb] as usize];
        let mut next = start.clone();
        for (k, &v) in part.iter().enumerate() {
            if v > 0.0 {
                let b = bucket(v);
                order[next[b] as usize] = (k0 + k) as u32;
                next[b] += 1;
            }
        }
        (start, order)
    };
    let (mut sorted_a, mut sorted_b) = ((Vec::new(), Vec::new()), (Vec::new(), Vec::new()));
    run_pair(
        split,
        || sorted_b = sort(&c[cut..], cut),
        || sorted_a = sort(&c[..cut], 0),
    );
    let mut half = c.clone();
    for b in (0..nb).rev() {
        for (start, order) in [&sorted_b, &sorted_a] {
            if start.is_empty() {
                continue;
            }
            for &k in order[start[b] as usize..start[b + 1] as usize].iter().rev() {
                let k = k as usize;
                let mut m = c[k];
                for j in [k + 1, k - 1, k + pw, k - pw] {
                    if c[j] > c[k] {
                        m = m.max(half[j]);
                    }
                }
                half[k] = m;
            }
        }
    }
    let rates = |out: &mut [f32], k0: usize| {
        for (t, o) in out.iter_mut().enumerate() {
            let (ck, hk) = (c[k0 + t], half[k0 + t]);
            *o = if ck > 0.0 {
                let a = std::f32::consts::FRAC_PI_2 / hk;
                a / (a * ck).sin().max(1e-3)
            } else {
                0.0
            };
        }
    };
    let mut out = vec![0f32; n];
    let (oa, ob) = out.split_at_mut(cut);
    run_pair(split, || rates(ob, cut), || rates(oa, 0));
    out
}

/// Dijkstra from the goal over 4-connected free cells (`rate > 0`) with edge cost = mean decay
/// rate of its ends, in an integer bucket queue (costs in 1/256 nat, exact enough for a
/// guess; the rates are rounded to 1/512 nat once, so the edge cost is integer arithmetic).
/// Returns g (0 at the goal, +inf outside the goal's component).
fn geodesic_guess(rate: &[f32], pw: usize, goal_k: usize) -> Vec<f32> {
    const Q: f64 = 256.0;
    const B: usize = 1024; // a power of two > the largest edge cost, π/2 * 256
                           // Per cell (tentative distance, 2 Q × rate rounded) side by side, so a relaxation touches
                           // one cache line per neighbour instead of two (the grid outgrows the caches at
                           // 1200 x 1000). The edge cost (r_k + r_j) / 4 is then Q × the mean rate.
    let mut cell: Vec<(u32, u32)> = rate
        .iter()
        .map(|&v| (u32::MAX, (v as f64 * 2.0 * Q).round() as u16 as u32))
        .collect();
    let mut buckets: Vec<Vec<u32>> = vec![Vec::new(); B];
    cell[goal_k].0 = 0;
    buckets[0].push(goal_k as u32);
    let mut pending = 1usize;
    let mut cur = 0u32;
    while pending > 0 {
        let b = cur as usize & (B - 1);
        while let Some(k) = buckets[b].pop() {
            pending -= 1;
            let k = k as usize;
            let (dk, rk) = cell[k];
            if dk != cur {
                continue;
            }
            for nb in [k + 1, k - 1, k + pw, k - pw] {
                let (dn, rn) = cell[nb];
                if rn > 0 {
                    let d = cur + ((rk + rn + 2) >> 2).max(1);
                    if d < dn {
                        cell[nb].0 = d;
                        buckets[d as usize & (B - 1)].push(nb as u32);
                        pending += 1;
                    }
                }
            }
        }
        cur += 1;
    }
    cell.iter()
        .map(|&(d, _)| {
            // Exact in f32: a multiple of 1/256 below 2^16 nats.
            if d == u32::MAX {
                f32::INFINITY
            } else {
                (d as f64 / Q) as f32
            }
        })
        .collect()
}

/// Result of the seed's plain iteration.
#[derive(Clone, Debug)]
pub struct PlainSolution {
    /// φ per map cell (obstacles 1, goal 0).
    pub phi: Vec<f64>,
    /// Sweeps run.
    pub sweeps: u32,
    /// Largest |Δφ| of the last sweep.
    pub last_change: f64,
    /// Contraction of the largest change per sweep over the last sweeps (geometric mean).
    pub contraction: f64,
    /// Whether the largest change fell below the tolerance.
    pub converged: bool,
    /// Wall time spent.
    pub elapsed: Duration,
}

impl PlainSolution {
    /// Sweeps the plain iteration would need to reach `tolerance`, extrapolated from the
    /// measured contraction (a lower bound: the contraction only gets closer to 1 as the slow
    /// modes take over).
    pub fn sweeps_to(&self, tolerance: f64) -> f64 {
        if self.converged || self.last_change <= tolerance {
            return self.sweeps as f64;
        }
        if !(self.contraction > 0.0 && self.contraction < 1.0) {
            return f64::INFINITY;
        }
        self.sweeps as f64 + (tolerance / self.last_change).ln() / self.contraction.ln()
    }
}

/// The seed's algorithm 5.1 as written: φ = 1 on blocked cells and outside the map, φ = 0 at the
/// goal, free cells start at 1, and lexicographic Gauss-Seidel sweeps of the four-neighbour
/// average (eq. 5.5) run until the largest change is below `tolerance`, or until `max_sweeps` or
/// `time_limit` is hit. Kept as the baseline for the benchmark and the flatness test.
pub fn solve_plain(
    cs: &ConfigSpace,
    goal: (u32, u32),
    tolerance: f64,
    max_sweeps: u32,
    time_limit: Duration,
    initial_phi: Option<&[f64]>,
) -> PlainSolution {
    let t0 = Instant::now();
    let (w, h) = (cs.width() as usize, cs.height() as usize);
    let pw = w + 2;
    let ph = h + 2;
    let mut phi = vec![1.0f64; pw * ph];
    let mut free = vec![false; pw * ph];
    for j in 0..h {
        for i in 0..w {
            let k = (j + 1) * pw + i + 1;
            free[k] = cs.grid.cells[j * w + i] == 0;
            if let Some(init) = initial_phi {
                phi[k] = init[j * w + i];
            }
        }
    }
    let goal_k = (goal.1 as usize + 1) * pw + goal.0 as usize + 1;
    free[goal_k] = false;
    phi[goal_k] = 0.0;
    let mut sweeps = 0;
    let mut history: Vec<f64> = Vec::new();
    let mut last_change = f64::INFINITY;
    while sweeps < max_sweeps && t0.elapsed() < time_limit {
        let mut change = 0.0f64;
        for j in 1..ph - 1 {
            for k in j * pw + 1..j * pw + pw - 1 {
                if !free[k] {
                    continue;
                }
                // eq. 5.5
                let v = 0.25 * (phi[k + 1] + phi[k - 1] + phi[k + pw] + phi[k - pw]);
                change = change.max((v - phi[k]).abs());
                phi[k] = v;
            }
        }
        sweeps += 1;
        last_change = change;
        history.push(change);
        if change < tolerance {
            break;
        }
    }
    let m = history.len().min(20);
    let contraction = if m >= 2 {
        let a = history[history.len() - m];
        let b = history[history.len() - 1];
        if a > 0.0 && b > 0.0 {
            (b / a).powf(1.0 / (m - 1) as f64)
        } else {
            0.0
        }
    } else {
        f64::NAN
    };
    let mut out = vec![1.0; w * h];
    for j in 0..h {
        for i in 0..w {
            out[j * w + i] = phi[(j + 1) * pw + i + 1];
        }
    }
    PlainSolution {
        phi: out,
        sweeps,
        last_change,
        contraction,
        converged: last_change < tolerance,
        elapsed: t0.elapsed(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Two threads (the structure built while the guess is computed, the deeper levels'
    /// aggregation alongside the first numbers, the split refreshes and folds) give the same
    /// field, to the bit, as one.
    #[test]
    fn two_threads_give_the_same_field_to_the_bit() {
        let cs = ConfigSpace::build(&crate::synthetic::office(200, 160, 5), 0.2, true);
        let goal = crate::synthetic::office_goal(&cs);
        let run = |threads: u32| {
            let cfg = SolverConfig {
                threads,
                ..Default::default()
            };
            solve(&cs, goal, &cfg, None)
        };
        let (a, b) = (run(1), run(2));
        assert!(
            a.converged && a.cycles >= 2,
            "a trivial solve would not test anything"
        );
        assert_eq!((a.sweeps, a.cycles), (b.sweeps, b.cycles));
        let bits = |p: &Potential| p.log_psi.iter().map(|v| v.to_bits()).collect::<Vec<_>>();
        assert!(bits(&a) == bits(&b), "ln psi differs");
    }
}
