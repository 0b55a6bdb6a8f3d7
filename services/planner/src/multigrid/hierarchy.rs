//! The multigrid hierarchy of one field: its build on the padded grid, the refresh of its
//! numbers for a new guess, the fold of a solution into the guess, and the phase times.

use super::aggregation::{coarse_levels, level_one, Level1, Structure};
use super::banded::Banded;
use super::field::{colour_run, Field, Fine};
use super::galerkin::{coarse_g, deeper_numbers, level_one_numbers, L1Part};
use super::graph::{empty_graph, Graph};
use super::kernels::{fine_weights, fold_rows, FoldPart};
use super::schedule::run_pair;

/// Wall time per phase of one solve, milliseconds (measured with `Instant`, a few tens of ns
/// per phase boundary), so the cost of each part can be reported and attacked.
#[derive(Clone, Copy, Debug, Default)]
pub struct PhaseTimes {
    /// Decay rates and the Dial/Dijkstra geodesic guess (and the warm start's ln ψ copy).
    pub guess_ms: f64,
    /// Aggregation, sparsity patterns and the first numbers of the hierarchy.
    pub build_ms: f64,
    /// Recomputing the coarse numbers after a fold-in (Galerkin operators, coarsest LU).
    pub refresh_ms: f64,
    /// Folding Ψ into the guess and the fine weights (g -= ln Ψ, w_ij *= Ψ_j / Ψ_i, Ψ = 1).
    pub fold_ms: f64,
    /// Fine-level red-black sweeps, and (fused with them in one wavefront pass, see
    /// `Hierarchy::smooth_and_residual`) the previous cycle's prolongation, the fine residual,
    /// its convergence check and its restriction to level 1.
    pub smooth_ms: f64,
    /// Fine-level residual computed on its own (not fused with the sweeps; 0 in a solve).
    pub residual_ms: f64,
    /// The coarse levels (cycles, coarsest solve), and the prolongation to the fine level
    /// where it is not fused with the next smoothing (before a fold or the output).
    pub coarse_ms: f64,
    /// Converting Ψ back to ln ψ on the map grid.
    pub output_ms: f64,
}

pub(super) fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// A multigrid hierarchy for one field.
pub struct Hierarchy {
    pub(super) fine: Fine,
    pub(super) graphs: Vec<Graph>,
    pub(super) dense: Option<Banded>,
    /// Reverse Cuthill-McKee numbering of the coarsest level when it is solved by banded LU.
    pub(super) dense_perm: Option<Vec<u32>>,
    /// Scratch of the level-1 refresh (member counts per node).
    scratch_cnt: Vec<u32>,
    /// Level 1's correction x of the last cycle and its factor, not yet added to the fine
    /// level: the next smoothing pass adds it row by row just ahead of its wavefront (see
    /// [`Self::smooth_and_residual`]), and [`Self::finish`] adds it on demand.
    pub(super) pending: Option<(Vec<f64>, f64)>,
    /// A spare level-1-sized vector (the previous cycle's correction buffer).
    pub(super) spare_x: Vec<f64>,
    /// Threads for the fine-level passes of a refresh and a fold (1 or 2).
    pub(super) threads: usize,
    /// The last fold left the numbers below level 1 (and the coarsest LU) to be recomputed by
    /// the next smoothing pass on a second thread (`threads` = 2 only).
    pub(super) deeper_pending: bool,
    /// Time spent in this hierarchy's phases so far.
    pub times: PhaseTimes,
}

impl Hierarchy {
    /// Builds the hierarchy on the padded grid (`pw` wide) whose unknowns are the cells with
    /// `unknown[k]` (the goal `goal_k` and non-domain cells are not; domain cells have a finite
    /// `g`), aggregating across at most `tau` nats, with the numbers for guess `g`. With
    /// `threads` = 2 the fine-level passes of every refresh and fold run on two threads (same
    /// numbers to the bit as one), and so do the first fine weights and level-1 numbers
    /// alongside the deeper levels' aggregation.
    pub fn new(
        pw: usize,
        unknown: &[bool],
        goal_k: usize,
        g: &[f32],
        tau: f64,
        threads: usize,
    ) -> Self {
        Self::from_structure(
            Self::structure(pw, unknown, goal_k, Some(g), tau),
            g,
            threads,
        )
    }

    /// The fine level's and level 1's structure for [`Self::from_structure`]. With `g` = None
    /// level 1 joins every pair of linked unknowns of a 2 x 2 block, without looking at g:
    /// the same structure as with `g` whenever every link inside a block spans at most `tau`
    /// nats, which is always so for the geodesic guess with `tau` >= π/2 (its g differs
    /// across a link by at most the link's cost, at most π/2 nats: see `harmonic`). That is
    /// what lets the solver build it on a second thread while the guess is computed.
    pub fn structure(
        pw: usize,
        unknown: &[bool],
        goal_k: usize,
        g: Option<&[f32]>,
        tau: f64,
    ) -> Structure {
        let n_pad = unknown.len();
        let ph = n_pad / pw;
        let mut spans = Vec::new();
        for j in 1..ph.saturating_sub(1) {
            let row = &unknown[j * pw..(j + 1) * pw];
            if let (Some(a), Some(b)) = (row.iter().position(|&d| d), row.iter().rposition(|&d| d))
            {
                spans.push((j as u32, a as u32, b as u32));
            }
        }
        let mut fine = Fine::new(pw, n_pad, spans, goal_k);
        let mut level1 = None;
        if unknown.iter().any(|&u| u) {
            let l1 = level_one(&mut fine, unknown, g, tau);
            fine.split_parents();
            let nbr = (n_pad / pw).div_ceil(2);
            fine.block_start = vec![0; nbr + 1];
            for &(_, by) in &l1.cpos {
                fine.block_start[by as usize + 1] += 1;
            }
            for b in 0..nbr {
                fine.block_start[b + 1] += fine.block_start[b];
            }
            level1 = Some(l1);
        }
        Structure { fine, level1, tau }
    }

    /// The rest of the hierarchy (the deeper levels) and every number for guess `g` on top of
    /// `s`. With `threads` = 2 the deeper levels' aggregation runs on a second thread while
    /// the fine weights and level 1's numbers are computed (independent work; the numbers
    /// are the same to the bit either way).
    pub fn from_structure(s: Structure, g: &[f32], threads: usize) -> Self {
        let Structure {
            mut fine,
            level1,
            tau,
        } = s;
        assert!(g.len() == fine.parent.len());
        let mut graphs: Vec<Graph> = Vec::new();
        let mut dense_perm = None;
        let threads = threads.clamp(1, 2);
        let mut scratch_cnt = Vec::new();
        match level1 {
            Some(Level1 { ptr, col, cpos }) => {
                let mut graph = empty_graph(ptr, col);
                // Level 1's g: the mean g of each node's members, summed in cell order (as
                // the refresh's level-1 pass sums them: the same numbers to the bit).
                coarse_g(&fine.parent, |k| g[k] as f64, &mut graph.g);
                let (ptr1, n1) = (graph.ptr.clone(), graph.n());
                let mut val = std::mem::take(&mut graph.val);
                // (The graph keeps its diagonal: its length is the graph's node count.)
                let mut diag = vec![0.0; n1];
                let mut g1 = vec![0.0; n1];
                scratch_cnt.resize(n1, 0);
                let mut deeper = None;
                let nbr = fine.block_start.len() - 1;
                run_pair(
                    threads > 1,
                    || deeper = Some(coarse_levels(graph, cpos, tau)),
                    || {
                        fine_weights(&mut fine, g);
                        let mut rw = std::mem::take(&mut fine.rw);
                        let [rw0, rw1] = &mut rw;
                        let part = L1Part {
                            by: (0, nbr),
                            node0: 0,
                            entry0: 0,
                            g: &mut g1,
                            diag: &mut diag,
                            val: &mut val,
                            rw: [rw0, rw1],
                            cnt: &mut scratch_cnt,
                        };
                        level_one_numbers(&fine, &ptr1, g, part);
                        fine.rw = rw;
                    },
                );
                let (gs, perm) = deeper.expect("coarse levels built");
                graphs = gs;
                dense_perm = perm;
                let l1 = &mut graphs[0];
                (l1.val, l1.diag, l1.g) = (val, diag, g1);
            }
            None => fine_weights(&mut fine, g),
        }
        let mut h = Self {
            fine,
            graphs,
            dense: None,
            dense_perm,
            scratch_cnt,
            pending: None,
            spare_x: Vec::new(),
            threads,
            deeper_pending: false,
            times: PhaseTimes::default(),
        };
        h.refresh_deeper();
        h
    }

    /// Recomputes every number of the hierarchy (fine weights, restriction weights, Galerkin
    /// operators, the coarsest LU) for a new guess `g` on the same domain.
    pub fn refresh(&mut self, g: &[f32]) {
        let t0 = std::time::Instant::now();
        self.refresh_numbers(g);
        self.times.refresh_ms += ms_since(t0);
    }

    fn refresh_numbers(&mut self, g: &[f32]) {
        fine_weights(&mut self.fine, g);
        self.refresh_coarse(g);
    }

    /// Folds the solution into the guess, a Newton step in log space, in one pass over the
    /// fine grid: g_i -= ln Ψ_i, the fine weights without an exp per link (with g'_i = g_i -
    /// ln Ψ_i, w'_ij = ¼ e^(g'_i - g'_j) = w_ij Ψ_j / Ψ_i, rounded to f32 again as a refresh
    /// from g would) and Ψ_i = 1; cells with Ψ <= 0 are not folded (they count as Ψ = 1 and
    /// keep their Ψ), nor is the goal. A row's Ψ is reset once the next row has used it. Then
    /// the coarse numbers are recomputed for the new g.
    ///
    /// g is folded with an f32 `ln` and kept in f32: the fine weights are folded by the exact
    /// ratio, g only scales the output and the restriction, so the rounding of g (half an f32
    /// ulp per fold, 8e-6 nat at g = 250, the far end of the 1200 x 1000 floor) is all this
    /// costs, and the fold and refresh passes stream 4 bytes of g per cell instead of 8.
    pub fn fold(&mut self, psi: &mut Field, g: &mut [f32]) {
        self.finish(psi);
        let t0 = std::time::Instant::now();
        {
            let Fine {
                w,
                parent,
                spans,
                pw,
                hw,
                ..
            } = &mut self.fine;
            let (pw, hw) = (*pw, *hw);
            assert!(g.len() == parent.len() && psi.c[0].len() == w[0][0].len());
            // Two halves of the rows on two threads when asked: each owns its rows' g and
            // weights and only reads Ψ (reset below, once every row has been read), so the
            // numbers are the same to the bit either way.
            let mid = if self.threads > 1 {
                spans.len() / 2
            } else {
                spans.len()
            };
            let row_mid = spans.get(mid).map_or(parent.len() / pw, |sp| sp.0 as usize);
            let (g0, g1) = g.split_at_mut(row_mid * pw);
            let mut w0: Vec<&mut [f32]> = Vec::with_capacity(4);
            let mut w1: Vec<&mut [f32]> = Vec::with_capacity(4);
            for v in w.iter_mut().flatten() {
                let (a, b) = v.split_at_mut(row_mid * hw);
                w0.push(a);
                w1.push(b);
            }
            let (s0, s1) = spans.split_at(mid);
            let psi_r = &*psi;
            let top = FoldPart {
                spans: s0,
                row0: 0,
                g: g0,
                w: w0,
            };
            let bottom = FoldPart {
                spans: s1,
                row0: row_mid,
                g: g1,
                w: w1,
            };
            run_pair(
                mid > 0 && mid < spans.len(),
                || fold_rows(pw, hw, psi_r, top),
                || fold_rows(pw, hw, psi_r, bottom),
            );
            // Ψ = 1 on every folded cell. Inside a span only unknowns and the goal (Ψ = 1
            // already) have Ψ > 0, so a colour run needs no parent test (and vectorises).
            for &span in spans.iter() {
                for c in 0..2 {
                    if let Some((m0, len, _)) = colour_run(hw, span, c) {
                        for v in &mut psi.c[c][m0..m0 + len] {
                            if *v > 0.0 {
                                *v = 1.0;
                            }
                        }
                    }
                }
            }
        }
        let t1 = std::time::Instant::now();
        self.times.fold_ms += (t1 - t0).as_secs_f64() * 1e3;
        if self.threads > 1 && self.graphs.len() > 1 {
            // The deeper levels are recomputed alongside the next smoothing pass.
            self.refresh_level_one(g);
            self.deeper_pending = true;
        } else {
            self.refresh_coarse(g);
        }
        self.times.refresh_ms += ms_since(t1);
    }

    /// Every coarse number (restriction weights, Galerkin operators, coarsest LU) for guess g.
    fn refresh_coarse(&mut self, g: &[f32]) {
        self.refresh_level_one(g);
        self.refresh_deeper();
    }

    /// Level 1's numbers and the fine restriction weights for guess g.
    fn refresh_level_one(&mut self, g: &[f32]) {
        if self.graphs.is_empty() {
            return;
        }
        let f = &mut self.fine;
        // Level 1 from the fine level, in two halves of block rows on two threads when asked
        // (each half owns its nodes, their entries and its cells' restriction weights; every
        // sum is taken in the same order either way, so the numbers are the same to the bit).
        {
            let c = &mut self.graphs[0];
            let nbr = f.block_start.len() - 1;
            let mid = if self.threads > 1 { nbr / 2 } else { nbr };
            let (n_mid, e_mid) = {
                let nm = f.block_start[mid] as usize;
                (nm, c.ptr[nm] as usize)
            };
            let (g0, g1) = c.g.split_at_mut(n_mid);
            let (d0, d1) = c.diag.split_at_mut(n_mid);
            let (v0, v1) = c.val.split_at_mut(e_mid);
            let cut = 2 * mid * f.hw;
            // The restriction weights are written while the rest of the fine level is read.
            let mut rw = std::mem::take(&mut f.rw);
            let [rw_a, rw_b] = &mut rw;
            let cut = cut.min(rw_a.len());
            let (ra0, ra1) = rw_a.split_at_mut(cut);
            let (rb0, rb1) = rw_b.split_at_mut(cut);
            let fr: &Fine = &*f;
            let (ptr, cnt) = (&c.ptr, &mut self.scratch_cnt);
            cnt.clear();
            cnt.resize(n_mid, 0);
            let mut cnt1 = vec![0u32; g1.len()];
            let top = L1Part {
                by: (0, mid),
                node0: 0,
                entry0: 0,
                g: g0,
                diag: d0,
                val: v0,
                rw: [ra0, rb0],
                cnt,
            };
            let bottom = L1Part {
                by: (mid, nbr),
                node0: n_mid,
                entry0: e_mid,
                g: g1,
                diag: d1,
                val: v1,
                rw: [ra1, rb1],
                cnt: &mut cnt1,
            };
            run_pair(
                mid < nbr && mid > 0,
                || level_one_numbers(fr, ptr, g, top),
                || level_one_numbers(fr, ptr, g, bottom),
            );
            f.rw = rw;
        }
    }

    /// The numbers of the levels below level 1 (from level 1's), the inverse diagonals and
    /// the coarsest LU.
    fn refresh_deeper(&mut self) {
        self.deeper_pending = false;
        deeper_numbers(
            &mut self.graphs,
            &mut self.dense,
            self.dense_perm.as_deref(),
        );
    }

    /// Unknowns per coarse level (finest first).
    pub fn coarse_sizes(&self) -> Vec<usize> {
        self.graphs.iter().map(|g| g.n()).collect()
    }

    /// Number of levels, the fine one included.
    pub fn levels(&self) -> usize {
        1 + self.graphs.len()
    }

    /// Ψ in the fine level's split layout from padded-grid values.
    pub fn field(&self, padded: &[f64]) -> Field {
        let f = &self.fine;
        assert!(padded.len() == f.parent.len());
        let ns = f.w[0][0].len();
        let mut out = Field {
            c: [vec![0.0; ns], vec![0.0; ns]],
            pw: f.pw,
            hw: f.hw,
        };
        for (j, row) in padded.chunks_exact(f.pw).enumerate() {
            for (i, &v) in row.iter().enumerate() {
                out.c[(i + j) & 1][j * f.hw + i / 2] = v as f32;
            }
        }
        out
    }

    /// Puts the goal back to Ψ = 1 after a half-sweep of its row.
    pub(super) fn pin_goal(&self, psi: &mut Field) {
        let (c, m) = self.fine.at(self.fine.goal_k);
        psi.c[c][m] = 1.0;
    }
}
