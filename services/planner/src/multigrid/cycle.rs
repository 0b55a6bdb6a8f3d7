//! One multigrid step: the fine-level smoothing fused with the residual and its restriction,
//! the recursive coarse cycle (V or W, over-corrected) down to the coarsest solve, and the
//! prolongation left pending for the next step.

use super::field::{Field, Rhs, Rows, RowsRef};
use super::galerkin::deeper_numbers;
use super::graph::empty_graph;
use super::hierarchy::{ms_since, Hierarchy};
use super::kernels::{prolong, residual_span, sweep_split};
use super::schedule::{run_pair, smooth_pass};

/// A level counts as stalled (one visit instead of gamma) when the next one keeps more than
/// STALL_NUM / STALL_DEN of its nodes.
const STALL_NUM: usize = 9;
const STALL_DEN: usize = 10;
/// Symmetric Gauss-Seidel sweeps on a coarsest level too big for LU.
const COARSEST_SWEEPS: usize = 4;

/// Settings of one multigrid cycle.
#[derive(Clone, Copy, Debug)]
pub struct CycleConfig {
    /// Fine-level red-black sweeps per cycle.
    pub fine_sweeps: u32,
    /// Relaxation of the fine-level smoother (1 = Gauss-Seidel).
    pub omega: f64,
    /// Coarse-level cycle index (1 = V-cycle, 2 = W-cycle).
    pub gamma: u32,
    /// Factor on every coarse correction. Aggregation with piecewise-constant prolongation
    /// makes each coarse operator twice too stiff on smooth errors (2 x 2 blocks: the Galerkin
    /// stencil is 2 x the rediscretised one), so the plain correction is half of what is
    /// needed, compounding over the levels; about 2 restores it (over-correction, Blaheta
    /// 1986). The default 1.8 measured best on the office floors (2.0 is at the edge of
    /// stability: 56 instead of 15 cycles to 1e-5 for one goal).
    pub over_correction: f64,
}

impl Hierarchy {
    /// `sweeps` red-black Gauss-Seidel sweeps (relaxation `omega`) of eq. 5.5 in Ψ on the fine
    /// level, Ψ held at 1 on the goal.
    pub fn smooth(&mut self, psi: &mut Field, sweeps: u32, omega: f64) {
        self.finish(psi);
        self.pin_goal(psi);
        let f = &self.fine;
        assert!(psi.c[0].len() == f.w[0][0].len() && psi.hw == f.hw);
        for _ in 0..sweeps {
            for color in 0..2 {
                let mut rows = Rows::all(psi);
                for &span in &f.spans {
                    sweep_split(f, &mut rows, span, color, omega as f32);
                }
                self.pin_goal(psi);
            }
        }
    }

    /// Residual `r = Σ w Ψ - Ψ` of every unknown; returns the largest relative residual
    /// |r_i| / Ψ_i (the relative residual of eq. 5.5 in ψ; infinite if some Ψ_i <= 0). With
    /// `restrict` the residual goes straight into level 1's right-hand side (`f_I = Σ rw_i
    /// r_i`, level 1's x zeroed) in the same pass, so it is never stored. With `only` =
    /// Some(colour) only the cells of that red-black colour are visited: right after a
    /// Gauss-Seidel (ω = 1) half-sweep of the other colour, every cell of that other colour
    /// satisfies its equation up to rounding (its neighbours are all of the visited colour
    /// and have not changed since), so its residual is zero and the pass costs half.
    pub(super) fn residual(&mut self, psi: &Field, restrict: bool, only: Option<usize>) -> f64 {
        let f = &self.fine;
        let mut coarse = if restrict {
            self.graphs.first_mut().map(Rhs::cleared)
        } else {
            None
        };
        let mut worst = 0.0f64;
        let rows = RowsRef::all(psi);
        for &span in &f.spans {
            residual_span(f, &rows, span, only, coarse.as_mut(), &mut worst);
        }
        worst
    }

    /// [`Self::smooth`] and then [`Self::residual`] (restricted to level 1, `only` colour 0
    /// when the smoother is Gauss-Seidel) in one pass over the grid: a wavefront that runs
    /// half-sweep s (colour s mod 2) on padded row r at step r + s, and the residual of row r
    /// at step r + 2 `sweeps`. Each half-sweep of a row then sees exactly the values the
    /// sweep-by-sweep order gives it (its neighbour rows have had the previous half-sweep and
    /// not the next), so the result is the same to the bit, but the rows are read from cache
    /// instead of streaming the whole grid 2 `sweeps` + 1 times. A coarse correction pending
    /// from the previous step is added one row ahead of the first half-sweep (the same
    /// numbers as a prolongation pass of its own).
    pub(super) fn smooth_and_residual(&mut self, psi: &mut Field, sweeps: u32, omega: f64) -> f64 {
        let pending = self.pending.take();
        if self.deeper_pending {
            // A fold left the deeper levels' numbers and the coarsest LU to be recomputed:
            // do that on a second thread during this pass (compute-bound and small against a
            // memory-bound pass over the fine grid; the pass only touches level 1's f and x,
            // moved out here, and the refresh never reads them).
            self.deeper_pending = false;
            let mut l1 = empty_graph(vec![0], Vec::new());
            let g0 = &mut self.graphs[0];
            l1.f = std::mem::take(&mut g0.f);
            l1.x = std::mem::take(&mut g0.x);
            let mut worst = 0.0;
            let (fine, graphs, dense, perm) = (
                &self.fine,
                &mut self.graphs,
                &mut self.dense,
                &self.dense_perm,
            );
            run_pair(
                true,
                || deeper_numbers(graphs, dense, perm.as_deref()),
                || worst = smooth_pass(fine, psi, sweeps, omega, &pending, Some(&mut l1), true),
            );
            let g0 = &mut self.graphs[0];
            (g0.f, g0.x) = (l1.f, l1.x);
            if let Some((x, _)) = pending {
                self.spare_x = x;
            }
            return worst;
        }
        let worst = smooth_pass(
            &self.fine,
            psi,
            sweeps,
            omega,
            &pending,
            self.graphs.first_mut(),
            self.threads > 1,
        );
        if let Some((x, _)) = pending {
            self.spare_x = x;
        }
        worst
    }

    /// Adds a coarse correction still pending from the last [`Self::step`] to `psi` (the
    /// next step does this itself, fused with its smoothing): call it before reading `psi`
    /// after a step that returned a residual above the tolerance.
    pub fn finish(&mut self, psi: &mut Field) {
        let Some((x, alpha)) = self.pending.take() else {
            return;
        };
        let t0 = std::time::Instant::now();
        let f = &self.fine;
        // Per cell: halves of each colour on two threads when asked.
        let [p0, p1] = &mut psi.c;
        let [q0, q1] = &f.parent_split;
        let h = if self.threads > 1 { p0.len() / 2 } else { 0 };
        let (a0, b0) = p0.split_at_mut(h);
        let (a1, b1) = p1.split_at_mut(h);
        run_pair(
            h > 0,
            || {
                prolong(a0, &q0[..h], &x, alpha);
                prolong(a1, &q1[..h], &x, alpha);
            },
            || {
                prolong(b0, &q0[h..], &x, alpha);
                prolong(b1, &q1[h..], &x, alpha);
            },
        );
        self.spare_x = x;
        self.times.coarse_ms += ms_since(t0);
    }

    /// Largest relative residual of `psi`.
    pub fn relative_residual(&mut self, psi: &mut Field) -> f64 {
        self.finish(psi);
        self.residual(psi, false, None)
    }

    /// One multigrid step on `psi`: `cfg.fine_sweeps` smoothing sweeps, the residual check,
    /// and (unless the residual is already at or below `tolerance`) one coarse correction.
    /// Returns the largest relative residual measured after the smoothing, i.e. of the state
    /// the caller gets back when it is at or below the tolerance.
    pub fn step(&mut self, psi: &mut Field, cfg: &CycleConfig, tolerance: f64) -> f64 {
        let t0 = std::time::Instant::now();
        let res = self.smooth_and_residual(psi, cfg.fine_sweeps, cfg.omega);
        self.times.smooth_ms += ms_since(t0);
        if res <= tolerance || self.graphs.is_empty() {
            return res;
        }
        let t2 = std::time::Instant::now();
        self.cycle(0, cfg.gamma.max(1), cfg.over_correction);
        // The prolongation is left pending: the next step adds it fused with its smoothing
        // (one pass over the fine grid less per cycle), a fold or `finish` adds it on its own.
        let mut x = std::mem::take(&mut self.spare_x);
        x.clear();
        x.resize(self.graphs[0].n(), 0.0);
        std::mem::swap(&mut x, &mut self.graphs[0].x);
        self.pending = Some((x, cfg.over_correction));
        self.times.coarse_ms += ms_since(t2);
        res
    }

    /// One cycle on coarse level `l` from its current x and f.
    fn cycle(&mut self, l: usize, gamma: u32, over_correction: f64) {
        let last = self.graphs.len() - 1;
        if l == last {
            let g = &mut self.graphs[l];
            match &mut self.dense {
                Some(d) => d.solve(&g.f, &mut g.x),
                None => {
                    for _ in 0..COARSEST_SWEEPS {
                        g.gauss_seidel(true);
                        g.gauss_seidel(false);
                    }
                }
            }
            return;
        }
        {
            // Forward Gauss-Seidel and the restriction of its residual in one pass: node
            // i - ahead's residual is taken once the sweep has passed all its neighbours, so
            // it sees exactly the values of a separate pass after the sweep (same numbers to
            // the bit, summed in the same order), while its row is still in cache.
            let (lo, hi) = self.graphs.split_at_mut(l + 1);
            let (g, c) = (&mut lo[l], &mut hi[0]);
            c.f.iter_mut().for_each(|v| *v = 0.0);
            c.x.iter_mut().for_each(|v| *v = 0.0);
            g.check();
            assert!(g.parent.len() == g.n() && g.rw.len() == g.n() && c.f.len() == c.n());
            let (n, ahead) = (g.n(), g.ahead);
            for t in 0..n + ahead {
                if t < n {
                    // SAFETY: t < n, invariants checked above.
                    unsafe { g.relax(t) };
                }
                if t >= ahead {
                    let i = t - ahead;
                    // SAFETY: i < n = parent.len() = rw.len(), invariants checked above, and
                    // every parent is a node of the next level (asserted at build).
                    unsafe {
                        let r = g.residual_at(i);
                        let p = *g.parent.get_unchecked(i) as usize;
                        *c.f.get_unchecked_mut(p) += *g.rw.get_unchecked(i) as f64 * r;
                    }
                }
            }
        }
        // W-cycle only where the next level is much smaller: where coarsening has stalled
        // (aggregates may not span more than tau nats, so a long path keeps many nodes) a
        // second visit would multiply the cost of every level below without shrinking it.
        // And once where the next level is the exactly solved coarsest: a second solve of the
        // same right-hand side would give the same x.
        let exact_next = l + 1 == last && self.dense.is_some();
        let visits =
            if !exact_next && self.graphs[l + 1].n() * STALL_DEN < self.graphs[l].n() * STALL_NUM {
                gamma
            } else {
                1
            };
        for _ in 0..visits {
            self.cycle(l + 1, gamma, over_correction);
        }
        {
            // The coarse correction and the backward Gauss-Seidel sweep in one pass: the
            // correction runs `behind` nodes ahead of the sweep, so every node the sweep reads
            // is already corrected (same numbers to the bit as two passes).
            let (lo, hi) = self.graphs.split_at_mut(l + 1);
            let (g, c) = (&mut lo[l], &hi[0]);
            g.check();
            assert!(g.parent.len() == g.n() && c.x.len() == c.n());
            let (n, behind) = (g.n(), g.behind);
            for t in 0..n + behind {
                if t < n {
                    let i = n - 1 - t;
                    // SAFETY: i < n = parent.len() = x.len(), and every parent is a node of
                    // the next level (asserted when the hierarchy was built; never changed).
                    unsafe {
                        let p = *g.parent.get_unchecked(i) as usize;
                        *g.x.get_unchecked_mut(i) += over_correction * c.x.get_unchecked(p);
                    }
                }
                if t >= behind {
                    // SAFETY: t - behind < n, invariants checked above.
                    unsafe { g.relax(n - 1 - (t - behind)) };
                }
            }
        }
    }
}
