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
//!   ψ_i = ¼ Σ_j ψ_j, becomes the linear iteration Ψ_i = Σ_j w_ij Ψ_j with w_ij = ¼ e^(g_i - g_j),
//!   a diagonal similarity transform of the same system (same convergence, same solution). Ψ
//!   stays of order one everywhere, so nothing underflows or cancels however small ψ is, and
//!   `ln ψ = -g + ln Ψ` is exact to f64 relative precision at any distance. If Ψ ever drifts far
//!   from 1 the guess is folded in (`g -= ln Ψ`, Ψ = 1) and the weights recomputed.
//! * **Initial guess.** `g` comes from a Dijkstra pass from the goal over the free cells (which
//!   also gives the goal's connected component, i.e. reachability) with the local decay rate of
//!   the fundamental mode of a channel, π / (2 c) per cell where c is the distance to the
//!   nearest blocked cell. A warm start uses `g = -ln ψ` of the previous solution instead.
//! * **Red-black SOR** with ω from the largest free disk in the map (a square room of that
//!   diameter sets the slowest mode): ω = 2 / (1 + sin(π / (D + 1))).
//! * **Convergence** is judged in relative terms: the largest |Σ w Ψ - Ψ| / Ψ over the domain,
//!   i.e. the relative residual of eq. 5.5 in ψ, must fall below the tolerance.

use crate::cspace::ConfigSpace;
use std::cmp::Reverse;
use std::collections::BinaryHeap;
use std::time::{Duration, Instant};

/// Settings of the harmonic solver.
#[derive(Clone, Debug)]
pub struct SolverConfig {
    /// Over-relaxation factor; 0 picks it from the map (see the module doc).
    pub omega: f64,
    /// Largest relative residual of eq. 5.5 accepted as converged.
    pub tolerance: f64,
    /// Sweep cap (one sweep = one red and one black half-sweep).
    pub max_sweeps: u32,
    /// Sweeps between residual checks.
    pub check_every: u32,
}

impl Default for SolverConfig {
    fn default() -> Self {
        Self {
            omega: 0.0,
            tolerance: 1e-6,
            max_sweeps: 20_000,
            check_every: 10,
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
    /// Sweeps run.
    pub sweeps: u32,
    /// Whether the relative residual reached the tolerance.
    pub converged: bool,
    /// Final largest relative residual.
    pub residual: f64,
    /// Over-relaxation factor used.
    pub omega: f64,
    /// Whether this solve started from a previous solution.
    pub warm_started: bool,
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
}

/// One grid level of the solve: which cells are free, and each cell's distance to the nearest
/// obstacle and the dilation, in this level's cells (for the decay-rate guess).
struct Level {
    w: usize,
    h: usize,
    free: Vec<bool>,
    clearance: Vec<f32>,
    dilation: f64,
}

impl Level {
    fn of(cs: &ConfigSpace) -> Self {
        Self {
            w: cs.width() as usize,
            h: cs.height() as usize,
            free: cs.grid.cells.iter().map(|&v| v == 0).collect(),
            clearance: cs.clearance_cells.clone(),
            dilation: cs.dilation_cells,
        }
    }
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
    let fine = Level::of(cs);
    let warm = warm.filter(|p| p.width == cs.width() && p.height == cs.height() && p.goal == goal);
    let (u, sweeps, converged, residual, omega) = match warm {
        Some(prev) => solve_level(&fine, goal, cfg, Some(&prev.log_psi)),
        None => solve_level(&fine, goal, cfg, None),
    };
    Potential {
        width: cs.width(),
        height: cs.height(),
        goal,
        log_psi: u,
        sweeps,
        converged,
        residual,
        omega,
        warm_started: warm.is_some(),
    }
}

type LevelSolution = (Vec<f64>, u32, bool, f64, f64);

/// Red-black SOR on one level from a guess of ln ψ (cells without one get the geodesic guess
/// continued from their neighbours). Returns (ln ψ, sweeps, converged, residual, ω).
fn solve_level(
    level: &Level,
    goal: (u32, u32),
    cfg: &SolverConfig,
    guess_log_psi: Option<&[f64]>,
) -> LevelSolution {
    let (w, h) = (level.w, level.h);
    let pw = w + 2;
    let ph = h + 2;
    let n = pw * ph;
    let pad = |i: usize, j: usize| (j + 1) * pw + (i + 1);
    let free: Vec<bool> = (0..n)
        .map(|k| {
            let (i, j) = (k % pw, k / pw);
            i > 0 && j > 0 && i <= w && j <= h && level.free[(j - 1) * w + (i - 1)]
        })
        .collect();
    // Local decay rate of the channel mode: π / (2 c), c = distance to the nearest blocked
    // cell, estimated from the obstacle distance minus the dilation.
    let rate = |k: usize| {
        let (i, j) = (k % pw - 1, k / pw - 1);
        let c = (level.clearance[j * w + i] as f64 - level.dilation + 1.0).max(1.0);
        std::f64::consts::FRAC_PI_2 / c
    };
    let goal_k = pad(goal.0 as usize, goal.1 as usize);
    let seeds: Vec<(usize, f64)> = match guess_log_psi {
        Some(u) => (0..h)
            .flat_map(|j| (0..w).map(move |i| (i, j)))
            .filter(|&(i, j)| u[j * w + i].is_finite())
            .map(|(i, j)| (pad(i, j), -u[j * w + i]))
            .collect(),
        None => Vec::new(),
    };
    let (mut g, domain, max_c) = geodesic_guess(&free, pw, goal_k, &seeds, rate);
    let omega: f64 = if cfg.omega > 0.0 {
        cfg.omega
    } else {
        let d = 2.0 * max_c;
        2.0 / (1.0 + (std::f64::consts::PI / (d + 1.0)).sin())
    };
    // Rows that hold domain cells, and each row's column span, so sweeps skip walls.
    let mut spans = Vec::new();
    for j in 1..ph - 1 {
        let row = &domain[j * pw..(j + 1) * pw];
        if let (Some(a), Some(b)) = (row.iter().position(|&d| d), row.iter().rposition(|&d| d)) {
            spans.push((j, a, b));
        }
    }
    let mut weights = vec![[0f32; 4]; n];
    compute_weights(&mut weights, &g, &domain, pw);
    let mut psi: Vec<f64> = domain.iter().map(|&d| d as u8 as f64).collect();
    psi[goal_k] = 1.0;

    let mut sweeps = 0u32;
    let mut residual = relative_residual(&psi, &weights, &spans, pw, goal_k);
    let mut best = residual;
    let mut omega = omega;
    let check = cfg.check_every.max(1);
    while residual > cfg.tolerance && sweeps < cfg.max_sweeps {
        for _ in 0..check {
            for color in 0..2 {
                sor_half_sweep(&mut psi, &weights, &spans, pw, color, omega);
                psi[goal_k] = 1.0;
            }
        }
        sweeps += check;
        // Fold the correction into the guess before Ψ can leave a comfortable range.
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for &(j, a, b) in &spans {
            for k in j * pw + a..=j * pw + b {
                if domain[k] {
                    lo = lo.min(psi[k]);
                    hi = hi.max(psi[k]);
                }
            }
        }
        let drift = hi.ln().max(-lo.ln());
        if drift > 50.0 || !drift.is_finite() {
            for k in 0..n {
                if domain[k] && psi[k] > 0.0 {
                    g[k] -= psi[k].ln();
                    psi[k] = 1.0;
                }
            }
            compute_weights(&mut weights, &g, &domain, pw);
        }
        residual = relative_residual(&psi, &weights, &spans, pw, goal_k);
        // Over-relaxation contracts in the energy norm, which weighs far cells by ψ², but not
        // in the relative (ψ-weighted max) norm that matters here: along paths of thousands
        // of cells its transient can grow without bound. Gauss-Seidel (ω = 1) is a
        // non-negative iteration and never expands relative errors, so when the relative
        // residual blows up (x1000 over the best seen, or overflow), ω backs off towards 1 (and the state is folded into the guess).
        if !residual.is_finite() || residual > 1e3 * best.max(cfg.tolerance) {
            omega = 1.0 + (omega - 1.0) * 0.5;
            if omega < 1.01 {
                omega = 1.0;
            }
            for k in 0..n {
                if domain[k] {
                    if psi[k].is_finite() && psi[k] > 0.0 {
                        g[k] -= psi[k].ln();
                    }
                    psi[k] = 1.0;
                }
            }
            psi[goal_k] = 1.0;
            compute_weights(&mut weights, &g, &domain, pw);
            residual = relative_residual(&psi, &weights, &spans, pw, goal_k);
            best = residual;
        }
        best = best.min(residual);
    }
    let mut log_psi = vec![f64::NEG_INFINITY; w * h];
    for j in 0..h {
        for i in 0..w {
            let k = pad(i, j);
            if domain[k] && psi[k] > 0.0 {
                log_psi[j * w + i] = -g[k] + psi[k].ln();
            }
        }
    }
    log_psi[goal.1 as usize * w + goal.0 as usize] = 0.0;
    (log_psi, sweeps, residual <= cfg.tolerance, residual, omega)
}

/// Dijkstra from the goal over 4-connected free cells with edge cost = mean decay rate of its
/// ends. The goal's component is found first (breadth-first); `seeds` (cell, g) inside it
/// keep their value and the search continues from them, so a coarse-level guess is only
/// filled in where it has holes. Returns g (0 at the goal), the goal's component, and the
/// largest clearance proxy (π / (2 rate)) seen in it.
fn geodesic_guess(
    free: &[bool],
    pw: usize,
    goal_k: usize,
    seeds: &[(usize, f64)],
    rate: impl Fn(usize) -> f64,
) -> (Vec<f64>, Vec<bool>, f64) {
    let n = free.len();
    let mut component = vec![false; n];
    let mut queue = std::collections::VecDeque::from([goal_k]);
    component[goal_k] = true;
    while let Some(k) = queue.pop_front() {
        for nb in [k + 1, k - 1, k + pw, k - pw] {
            if free[nb] && !component[nb] {
                component[nb] = true;
                queue.push_back(nb);
            }
        }
    }
    let mut g = vec![f64::INFINITY; n];
    let mut done = vec![false; n];
    let mut heap = BinaryHeap::new();
    g[goal_k] = 0.0;
    heap.push(Reverse((0u64, goal_k as u32)));
    let mut fixed = vec![false; n];
    for &(k, v) in seeds {
        if component[k] && k != goal_k && v.is_finite() {
            fixed[k] = true;
            // Shift so every key is positive (f64 bit order is monotone only for positives).
            g[k] = v.max(0.0);
            heap.push(Reverse((g[k].to_bits(), k as u32)));
        }
    }
    let mut max_c = 1.0f64;
    while let Some(Reverse((key, k))) = heap.pop() {
        let k = k as usize;
        if done[k] || f64::from_bits(key) > g[k] {
            continue;
        }
        done[k] = true;
        let rk = rate(k);
        max_c = max_c.max(std::f64::consts::FRAC_PI_2 / rk);
        for nb in [k + 1, k - 1, k + pw, k - pw] {
            if !free[nb] || done[nb] || fixed[nb] {
                continue;
            }
            let cand = g[k] + 0.5 * (rk + rate(nb));
            if cand < g[nb] {
                g[nb] = cand;
                heap.push(Reverse((cand.to_bits(), nb as u32)));
            }
        }
    }
    (g, component, max_c)
}

/// w_ij = ¼ e^(g_i - g_j) towards domain neighbours (east, west, north, south), 0 otherwise.
fn compute_weights(weights: &mut [[f32; 4]], g: &[f64], domain: &[bool], pw: usize) {
    for k in 0..weights.len() {
        if !domain[k] {
            weights[k] = [0.0; 4];
            continue;
        }
        let mut wk = [0f32; 4];
        for (d, nb) in [k + 1, k - 1, k + pw, k - pw].into_iter().enumerate() {
            if domain[nb] {
                wk[d] = (0.25 * (g[k] - g[nb]).clamp(-80.0, 80.0).exp()) as f32;
            }
        }
        weights[k] = wk;
    }
}

/// One colour of red-black SOR on the scaled system (eq. 5.5 in Ψ), kept positive. Cells
/// outside the domain have zero weights and Ψ = 0, so they stay 0 without a branch.
fn sor_half_sweep(
    psi: &mut [f64],
    weights: &[[f32; 4]],
    spans: &[(usize, usize, usize)],
    pw: usize,
    color: usize,
    omega: f64,
) {
    for &(j, a, b) in spans {
        let start = a + ((a + j + color) & 1);
        let mut k = j * pw + start;
        let end = j * pw + b;
        while k <= end {
            let wk = weights[k];
            let s = wk[0] as f64 * psi[k + 1]
                + wk[1] as f64 * psi[k - 1]
                + wk[2] as f64 * psi[k + pw]
                + wk[3] as f64 * psi[k - pw];
            // Over-relaxation can overshoot below zero when the guess is far off (Ψ >> s);
            // never step below a tenth of the Gauss-Seidel value. At the fixed point s = Ψ, so
            // the clamp is inactive and the solution is that of eq. 5.5.
            psi[k] = (psi[k] + omega * (s - psi[k])).max(0.1 * s);
            k += 2;
        }
    }
}

/// Largest |Σ_j w_ij Ψ_j - Ψ_i| / Ψ_i over the domain without the goal.
fn relative_residual(
    psi: &[f64],
    weights: &[[f32; 4]],
    spans: &[(usize, usize, usize)],
    pw: usize,
    goal_k: usize,
) -> f64 {
    let mut worst = 0.0f64;
    for &(j, a, b) in spans {
        for k in j * pw + a..=j * pw + b {
            let wk = weights[k];
            if k == goal_k || wk == [0.0; 4] {
                continue;
            }
            let s = wk[0] as f64 * psi[k + 1]
                + wk[1] as f64 * psi[k - 1]
                + wk[2] as f64 * psi[k + pw]
                + wk[3] as f64 * psi[k - pw];
            let r = ((s - psi[k]) / psi[k]).abs();
            if r > worst || r.is_nan() {
                worst = if r.is_nan() { f64::INFINITY } else { r };
            }
        }
    }
    worst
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
