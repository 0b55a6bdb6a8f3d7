//! Two-thread scheduling: [`run_pair`] on the solver's kept second thread, and the wavefront
//! smoothing pass that fuses the half-sweeps, the residual and the pending prolongation, cut
//! in two halves of rows when two threads are asked for.

use super::field::{Field, Fine, Rhs, Rows};
use super::graph::Graph;
use super::kernels::{prolong, residual_span, sweep_split};
use super::NONE;

/// Runs `a` and `b` (which own disjoint data) on two threads when `parallel` (`a` on the
/// solver's kept second thread, [`crate::pair`]), else one after the other.
pub fn run_pair(parallel: bool, a: impl FnOnce() + Send, b: impl FnOnce()) {
    if parallel {
        crate::pair::join(a, b);
    } else {
        a();
        b();
    }
}

/// The pass of [`Hierarchy::smooth_and_residual`] on the fine level `f`, restricting into
/// `coarse` (level 1, of which only f and x are used), with the coarse correction `pending`.
///
/// With `parallel` (and Gauss-Seidel, `omega` = 1) the rows are cut in two at an even padded
/// row and the halves run on two threads, the upper one's wavefront forward from its first
/// row and the lower one's backward from its last, each stopping short of the cut where a
/// half-sweep would read a row of the other half that has not had the previous half-sweep
/// yet (row r at half-sweep s with r + s within two rows of the cut). The rows left around the
/// cut (2 `sweeps` + 1 on each side) are then swept half-sweep by half-sweep, and their
/// residuals taken, on one thread. Every half-sweep of a row still sees exactly the values
/// of the sweep-by-sweep order, the halves' level-1 nodes are disjoint (the cut is between
/// two block rows), and with ω = 1 only one colour's residual is restricted, at most two
/// cells to a level-1 node, so their sum is the same in either order: the numbers are the
/// same to the bit as one thread's.
///
/// [`Hierarchy::smooth_and_residual`]: super::Hierarchy::smooth_and_residual
pub(super) fn smooth_pass(
    f: &Fine,
    psi: &mut Field,
    sweeps: u32,
    omega: f64,
    pending: &Option<(Vec<f64>, f64)>,
    coarse: Option<&mut Graph>,
    parallel: bool,
) -> f64 {
    let only = (omega == 1.0 && sweeps > 0).then_some(0);
    assert!(psi.c[0].len() == f.w[0][0].len() && psi.hw == f.hw);
    let mut rhs = coarse.map(Rhs::cleared);
    let (Some(first), Some(last)) = (f.spans.first(), f.spans.last()) else {
        return 0.0;
    };
    let (j0, rows) = (first.0 as usize, (last.0 - first.0) as usize + 1);
    let mut row_span = vec![NONE; rows];
    for (i, sp) in f.spans.iter().enumerate() {
        row_span[sp.0 as usize - j0] = i as u32;
    }
    let halves = 2 * sweeps as usize;
    // The goal is held at Ψ = 1 from the start (it is put back after every half-sweep of its
    // row): a half-sweep next to it then reads 1 whichever half runs first.
    let (gc, gm) = f.at(f.goal_k);
    psi.c[gc][gm] = 1.0;
    let wave = Wave {
        f,
        j0,
        row_span: &row_span,
        halves,
        only,
        omega: omega as f32,
        pending,
    };
    // The cut: the middle row, moved to an even padded row (a 2 x 2 block boundary).
    let m = rows / 2 + ((j0 + rows / 2) & 1);
    if !parallel || only.is_none() || m < 2 * halves + 4 || rows - m < 2 * halves + 4 {
        let mut all = Rows::all(psi);
        return wave.run(&mut all, rhs.as_mut(), 0, false, rows, usize::MAX);
    }
    let (mut top, mut bottom) = Rows::split(psi, j0 + m);
    // Level-1 nodes are numbered by block rows: the cut's block row splits them.
    let (mut rhs_top, mut rhs_bottom) = match rhs.as_mut() {
        Some(r) => {
            let cut = f.block_start[(j0 + m) / 2] as usize;
            let (a, b) = r.f.split_at_mut(cut);
            (Some(Rhs { f: a, base: 0 }), Some(Rhs { f: b, base: cut }))
        }
        None => (None, None),
    };
    let (mut w_top, mut w_bottom) = (0.0, 0.0);
    run_pair(
        true,
        || w_top = wave.run(&mut top, rhs_top.as_mut(), 0, false, m, m - 2),
        || {
            w_bottom = wave.run(
                &mut bottom,
                rhs_bottom.as_mut(),
                rows - 1,
                true,
                rows - m,
                rows - m - 2,
            )
        },
    );
    // The rows around the cut that neither half could finish.
    let mut all = Rows::all(psi);
    for s in 0..halves {
        for r in (m + 1).saturating_sub(s + 2)..(m + s + 1).min(rows) {
            wave.sweep(&mut all, r, s);
        }
    }
    let mut worst = w_top.max(w_bottom);
    for r in (m + 1).saturating_sub(halves + 2)..(m + halves + 1).min(rows) {
        wave.residual(&all, rhs.as_mut(), r, &mut worst);
    }
    worst
}

/// What one smoothing pass sweeps: the fine level, its span rows (`row_span[r]`: the span of
/// padded row `j0 + r`, or NONE), the half-sweeps per row and the pending coarse correction.
struct Wave<'a> {
    f: &'a Fine,
    j0: usize,
    row_span: &'a [u32],
    halves: usize,
    only: Option<usize>,
    omega: f32,
    pending: &'a Option<(Vec<f64>, f64)>,
}

impl Wave<'_> {
    /// Half-sweep `s` (colour s mod 2) of row `r`, and the goal back to Ψ = 1 on its row.
    fn sweep(&self, psi: &mut Rows, r: usize, s: usize) {
        let f = self.f;
        if self.row_span[r] == NONE {
            return;
        }
        sweep_split(
            f,
            psi,
            f.spans[self.row_span[r] as usize],
            s & 1,
            self.omega,
        );
        if self.j0 + r == f.goal_k / f.pw {
            let (gc, gm) = f.at(f.goal_k);
            psi.c[gc][gm - psi.base] = 1.0;
        }
    }

    /// The residual of row `r` (restricted into `rhs`), raising `worst`.
    fn residual(&self, psi: &Rows, rhs: Option<&mut Rhs>, r: usize, worst: &mut f64) {
        if self.row_span[r] != NONE {
            let span = self.f.spans[self.row_span[r] as usize];
            residual_span(self.f, &psi.get(), span, self.only, rhs, worst);
        }
    }

    /// Adds the pending coarse correction to row `r`.
    fn prolong(&self, psi: &mut Rows, r: usize) {
        if let Some((x, alpha)) = self.pending {
            let (f, j) = (self.f, self.j0 + r);
            let hw = f.hw;
            for c in 0..2 {
                let p = &mut psi.c[c][j * hw - psi.base..(j + 1) * hw - psi.base];
                prolong(p, &f.parent_split[c][j * hw..(j + 1) * hw], x, *alpha);
            }
        }
    }

    /// The wavefront over `count` rows from row `start` (backward, towards row 0, when
    /// `backward`): at step t, half-sweep s of the row t - s rows from the start, then the
    /// residual of the row t - halves rows from it; the correction one row ahead. Only the
    /// pairs (d rows from the start, half-sweep s) with d + s <= `limit` are swept and only
    /// rows whose neighbours are then finished get their residual (`limit` = usize::MAX:
    /// every row). Returns the largest relative residual of the rows it took.
    fn run(
        &self,
        psi: &mut Rows,
        mut rhs: Option<&mut Rhs>,
        start: usize,
        backward: bool,
        count: usize,
        limit: usize,
    ) -> f64 {
        let row = |d: usize| if backward { start - d } else { start + d };
        let mut worst = 0.0f64;
        let halves = self.halves;
        // The last cycle's coarse correction, row d + 1 added at step d (rows 0 and 1 at step
        // 0): half-sweep 0 of a row reads its two neighbours, so every value a half-sweep
        // reads is already corrected, and the correction is per cell, so the numbers are
        // those of a separate prolongation pass before the sweeps, to the bit.
        if self.pending.is_some() && count > 0 {
            self.prolong(psi, row(0));
        }
        for step in 0..count + halves {
            if step + 1 < count {
                self.prolong(psi, row(step + 1));
            }
            for s in 0..halves.min(step + 1) {
                let d = step - s;
                if d < count && d.saturating_add(s) <= limit {
                    self.sweep(psi, row(d), s);
                }
            }
            if step >= halves {
                let d = step - halves;
                if d < count && d.saturating_add(halves) <= limit {
                    self.residual(psi, rhs.as_deref_mut(), row(d), &mut worst);
                }
            }
        }
        worst
    }
}
