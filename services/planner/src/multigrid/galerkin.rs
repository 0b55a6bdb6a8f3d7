//! The numbers of the coarse levels on their fixed structure: the mean g of every aggregate,
//! the restriction weights and the Galerkin operators, level 1 in ranges of block rows (so two
//! threads can each own half), the deeper levels from level 1's, and the coarsest LU.

use super::banded::Banded;
use super::field::{rev, Fine, T_DIAG, T_NONE};
use super::graph::Graph;
use super::math::exp_all;
use super::{DIAG, NONE};

/// Mean g of each coarse node's members.
pub(super) fn coarse_g(parent: &[u32], g_fine: impl Fn(usize) -> f64, gc: &mut [f64]) {
    let mut count = vec![0u32; gc.len()];
    gc.iter_mut().for_each(|v| *v = 0.0);
    for (i, &p) in parent.iter().enumerate() {
        if p != NONE {
            gc[p as usize] += g_fine(i);
            count[p as usize] += 1;
        }
    }
    for (v, &c) in gc.iter_mut().zip(&count) {
        *v /= c.max(1) as f64;
    }
}

/// The level-1 numbers owned by a range of block rows: slices of level 1's g, diagonal and
/// entries starting at node `node0` / entry `entry0`, and of the fine restriction weights
/// starting at the range's first padded row.
pub(super) struct L1Part<'a> {
    pub(super) by: (usize, usize),
    pub(super) node0: usize,
    pub(super) entry0: usize,
    pub(super) g: &'a mut [f64],
    pub(super) diag: &'a mut [f64],
    pub(super) val: &'a mut [f32],
    pub(super) rw: [&'a mut [f32]; 2],
    pub(super) cnt: &'a mut [u32],
}

/// Level 1's mean g, diagonal and entries and the fine restriction weights for the block rows
/// of `part` (the Galerkin product of the module doc, `M_c[I,J] = Σ e^(2(g_I - g_i)) M_ij`).
pub(super) fn level_one_numbers(f: &Fine, ptr: &[u32], g: &[f32], part: L1Part) {
    let L1Part {
        by,
        node0,
        entry0,
        g: cg,
        diag,
        val,
        rw,
        cnt,
    } = part;
    let (pw, hw) = (f.pw, f.hw);
    let ph = f.parent.len() / pw;
    let rows = 2 * by.0..(2 * by.1).min(ph);
    let (n0, n1) = (f.block_start[by.0] as usize, f.block_start[by.1] as usize);
    debug_assert!(n0 == node0 && n1 - n0 == cg.len());
    cg.iter_mut().for_each(|v| *v = 0.0);
    cnt.iter_mut().for_each(|v| *v = 0);
    // Only the spans' columns hold unknowns (every other cell has no parent).
    let lo = f.spans.partition_point(|sp| (sp.0 as usize) < rows.start);
    let hi = f.spans.partition_point(|sp| (sp.0 as usize) < rows.end);
    let spans = &f.spans[lo..hi];
    let cols = |&(j, a, b): &(u32, u32, u32)| (j as usize, a as usize..b as usize + 1);
    for (j, is) in spans.iter().map(cols) {
        for k in j * pw + is.start..j * pw + is.end {
            let p = f.parent[k];
            if p != NONE {
                cg[p as usize - node0] += g[k] as f64;
                cnt[p as usize - node0] += 1;
            }
        }
    }
    for (v, &c) in cg.iter_mut().zip(cnt.iter()) {
        *v /= c.max(1) as f64;
    }
    debug_assert!(ptr[n1] as usize - entry0 == val.len());
    val.iter_mut().for_each(|v| *v = 0.0);
    diag.iter_mut().for_each(|v| *v = 0.0);
    let [rw0, rw1] = rw;
    let m_off = rows.start * hw;
    // One row's restriction weights e^(2(g_I - g_i)), computed ahead of the row's pass so the
    // exps vectorise. Members of a level-1 node are at most two cells apart, so the exponent
    // is a few nats and f32 is exact enough.
    let mut rfs = vec![0f32; pw];
    for (j, is) in spans.iter().map(cols) {
        let (t0, t1) = (
            &f.tgt[j * pw..(j + 1) * pw],
            &f.parent[j * pw..(j + 1) * pw],
        );
        for i in is.clone() {
            let p = t1[i];
            rfs[i] = if p == NONE {
                0.0
            } else {
                (2.0 * (cg[p as usize - node0] - g[j * pw + i] as f64) as f32).clamp(-80.0, 80.0)
            };
        }
        exp_all(&mut rfs[is.clone()]);
        let (w0, w1) = (&f.w[j & 1], &f.w[1 - (j & 1)]);
        for i in is {
            let p = t1[i];
            if p == NONE {
                continue;
            }
            let pl = p as usize - node0;
            let (cc, m) = ((i + j) & 1, j * hw + i / 2);
            let rf = rfs[i];
            let wc = if i & 1 == 0 { w0 } else { w1 };
            if cc == 0 {
                rw0[m - m_off] = rf;
            } else {
                rw1[m - m_off] = rf;
            }
            let r = rf as f64;
            let mut dg = diag[pl] + r;
            let row = &mut val[ptr[p as usize] as usize - entry0..];
            // East, west, north, south (the west and south links are stored by those cells).
            let vc = if i & 1 == 0 { w1 } else { w0 };
            let e = i & 1;
            let ws4 = [
                wc[0][m],
                rev(vc[0][m + e - 1]),
                wc[1][m],
                rev(vc[1][m - hw]),
            ];
            for d in 0..4 {
                let w = ws4[d] as f64;
                match t0[i][d] {
                    T_NONE => {}
                    T_DIAG => dg -= r * w,
                    // (Summed in f32: at most four cells add to an entry.)
                    o => row[o as usize] += (r * w) as f32,
                }
            }
            diag[pl] = dg;
        }
    }
}

/// The numbers of the levels below level 1 (from level 1's), the inverse diagonals and the
/// coarsest LU (`perm`: its numbering, when it is solved by LU).
pub(super) fn deeper_numbers(
    graphs: &mut [Graph],
    dense: &mut Option<Banded>,
    perm: Option<&[u32]>,
) {
    if graphs.is_empty() {
        return;
    }
    // Deeper levels.
    for l in 0..graphs.len() - 1 {
        let (lo, hi) = graphs.split_at_mut(l + 1);
        let (g1, c) = (&mut lo[l], &mut hi[0]);
        coarse_g(&g1.parent, |i| g1.g[i], &mut c.g);
        c.val.iter_mut().for_each(|v| *v = 0.0);
        c.diag.iter_mut().for_each(|v| *v = 0.0);
        // The restriction weights e^(2(g_parent - g_i)) first, in one vectorised pass. An
        // aggregate's members lie within a few tau of its mean g, so the exponent is far
        // inside f32's range (the clamp only guards against overflow) and, in f32, within
        // ~1e-6 relative (the weight itself is stored in f32; the Galerkin product below
        // uses the same rounded weight, so R A P stays consistent).
        g1.rw.resize(g1.n(), 0.0);
        for (r, (&p, &gi)) in g1.rw.iter_mut().zip(g1.parent.iter().zip(&g1.g)) {
            *r = ((2.0 * (c.g[p as usize] - gi)) as f32).clamp(-80.0, 80.0);
        }
        exp_all(&mut g1.rw);
        for i in 0..g1.n() {
            let p = g1.parent[i] as usize;
            let r = g1.rw[i] as f64;
            c.diag[p] += r * g1.diag[i];
            for e in g1.ptr[i] as usize..g1.ptr[i + 1] as usize {
                let a = r * g1.val[e] as f64;
                match g1.tgt[e] {
                    DIAG => c.diag[p] -= a,
                    t => c.val[t as usize] += a as f32,
                }
            }
        }
    }
    for gr in graphs.iter_mut() {
        for i in 0..gr.n() {
            gr.inv_diag[i] = if gr.diag[i] > 0.0 {
                1.0 / gr.diag[i]
            } else {
                0.0
            };
        }
    }
    let last = graphs.last().expect("non-empty");
    let old = dense.take();
    *dense = perm.map(|p| Banded::factor(last, p, old));
}
