//! The fine level's passes over one span row or one range of rows: the red-black half-sweep,
//! the residual with its restriction to level 1, the fine weights from g, the fold of Ψ into g
//! and the weights, and the prolongation. Each has an AVX2 build that gives the same numbers
//! to the bit (no FMA).

use super::field::{colour_run, rev, Field, Fine, Rhs, Rows, RowsRef};
use super::math::{exp_f32, ln_f32};
use super::NONE;

/// Colour `c` of one span row of a red-black half-sweep: every cell of that colour becomes
/// Σ_d w_d Ψ_d of its four neighbours (ω = 1, Gauss-Seidel), or moves ω of the way there.
/// Non-unknown cells inside a span have zero weights and stay at 0; the goal is put back to
/// 1 by the caller.
pub(super) fn sweep_split(f: &Fine, psi: &mut Rows, span: (u32, u32, u32), c: usize, omega: f32) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { sweep_split_avx2(f, psi, span, c, omega) };
        return;
    }
    sweep_split_generic(f, psi, span, c, omega);
}

/// [`sweep_split`] with 8 f32 lanes (no FMA: every product and sum rounds as in the SSE2
/// build, so the sweep is the same to the bit).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn sweep_split_avx2(f: &Fine, psi: &mut Rows, span: (u32, u32, u32), c: usize, omega: f32) {
    sweep_split_generic(f, psi, span, c, omega);
}

#[inline(always)]
fn sweep_split_generic(f: &Fine, psi: &mut Rows, span: (u32, u32, u32), c: usize, omega: f32) {
    let Some((m0, len, e)) = colour_run(f.hw, span, c) else {
        return;
    };
    let (hw, b) = (f.hw, psi.base);
    let [c0, c1] = &mut psi.c;
    let (p, q) = if c == 0 { (c0, &*c1) } else { (c1, &*c0) };
    let (w, v) = (&f.w[c], &f.w[1 - c]);
    let (we, wn) = (&w[0][m0..m0 + len], &w[1][m0..m0 + len]);
    // The west and south links are stored by the west and south neighbours.
    let (vw, vs) = (
        &v[0][m0 + e - 1..m0 + e - 1 + len],
        &v[1][m0 - hw..m0 - hw + len],
    );
    let mb = m0 - b;
    let qe = &q[mb + e..mb + e + len];
    let qw = &q[mb + e - 1..mb + e - 1 + len];
    let qn = &q[mb + hw..mb + hw + len];
    let qs = &q[mb - hw..mb - hw + len];
    let out = &mut p[mb..mb + len];
    if omega == 1.0 {
        for t in 0..len {
            let (ww, ws) = (rev(vw[t]), rev(vs[t]));
            out[t] = we[t] * qe[t] + ww * qw[t] + wn[t] * qn[t] + ws * qs[t];
        }
    } else {
        for t in 0..len {
            let (ww, ws) = (rev(vw[t]), rev(vs[t]));
            let s = we[t] * qe[t] + ww * qw[t] + wn[t] * qn[t] + ws * qs[t];
            out[t] += omega * (s - out[t]);
        }
    }
}

/// The residual of colour `c` (or both, `only` = None) of one span row (see
/// [`Hierarchy::residual`]), in f64 from the f32 values: adds `rw_k r_k` to level 1's
/// right-hand side when `coarse` is given and raises `worst` to the largest relative residual.
///
/// [`Hierarchy::residual`]: super::Hierarchy::residual
pub(super) fn residual_span(
    f: &Fine,
    psi: &RowsRef,
    span: (u32, u32, u32),
    only: Option<usize>,
    coarse: Option<&mut Rhs>,
    worst: &mut f64,
) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { residual_span_avx2(f, psi, span, only, coarse, worst) };
        return;
    }
    residual_span_generic(f, psi, span, only, coarse, worst);
}

/// [`residual_span`] with 4 f64 lanes for the residuals (no FMA: the same numbers to the bit
/// as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn residual_span_avx2(
    f: &Fine,
    psi: &RowsRef,
    span: (u32, u32, u32),
    only: Option<usize>,
    coarse: Option<&mut Rhs>,
    worst: &mut f64,
) {
    residual_span_generic(f, psi, span, only, coarse, worst);
}

/// Cells per block of [`residual_span_generic`]'s vectorised residual loop.
const RES_BLOCK: usize = 32;

#[inline(always)]
fn residual_span_generic(
    f: &Fine,
    psi: &RowsRef,
    span: (u32, u32, u32),
    only: Option<usize>,
    mut coarse: Option<&mut Rhs>,
    worst: &mut f64,
) {
    let (hw, base) = (f.hw, psi.base);
    for c in 0..2 {
        if only.is_some_and(|o| o != c) {
            continue;
        }
        let Some((m0, len, e)) = colour_run(hw, span, c) else {
            continue;
        };
        let (p, q, w, v) = (psi.c[c], psi.c[1 - c], &f.w[c], &f.w[1 - c]);
        let mut rbuf = [0f64; RES_BLOCK];
        for b0 in (m0..m0 + len).step_by(RES_BLOCK) {
            let nb = RES_BLOCK.min(m0 + len - b0);
            // The residuals of a block in one unit-stride loop (vectorised), summed in the
            // same order as cell by cell.
            {
                let bb = b0 - base;
                let (pb, rb) = (&p[bb..bb + nb], &mut rbuf[..nb]);
                let (we, wn) = (&w[0][b0..b0 + nb], &w[1][b0..b0 + nb]);
                let vw = &v[0][b0 + e - 1..b0 + e - 1 + nb];
                let vs = &v[1][b0 - hw..b0 - hw + nb];
                let (qe, qw) = (&q[bb + e..bb + e + nb], &q[bb + e - 1..bb + e - 1 + nb]);
                let (qn, qs) = (&q[bb + hw..bb + hw + nb], &q[bb - hw..bb - hw + nb]);
                for t in 0..nb {
                    rb[t] = we[t] as f64 * qe[t] as f64
                        + rev(vw[t]) as f64 * qw[t] as f64
                        + wn[t] as f64 * qn[t] as f64
                        + rev(vs[t]) as f64 * qs[t] as f64
                        - pb[t] as f64;
                }
            }
            for (t, &r) in rbuf[..nb].iter().enumerate() {
                let m = b0 + t;
                let par = f.parent_split[c][m];
                if par == NONE {
                    continue;
                }
                let pm = p[m - base] as f64;
                residual_cell(&mut coarse, f.rw[c][m], par, pm, r, worst);
            }
        }
    }
}

/// One cell's part of [`residual_span`]: adds `rw r` to its parent's right-hand side and
/// raises `worst` to |r| / Ψ (infinite for Ψ <= 0).
#[inline(always)]
fn residual_cell(
    coarse: &mut Option<&mut Rhs>,
    rw: f32,
    par: u32,
    pm: f64,
    r: f64,
    worst: &mut f64,
) {
    if let Some(cg) = coarse.as_deref_mut() {
        cg.f[par as usize - cg.base] += rw as f64 * r;
    }
    // No division unless the cell may be the new worst (worst only grows).
    if pm > 0.0 && r.abs() <= *worst * pm {
        return;
    }
    // Ψ <= 0 (or NaN) is as far from converged as it gets.
    let rel = if pm > 0.0 {
        r.abs() / pm
    } else {
        f64::INFINITY
    };
    *worst = if rel.is_nan() {
        f64::INFINITY
    } else {
        worst.max(rel)
    };
}

/// Fine weights from g: one exp per link, w_ij = ¼ e^(g_i - g_j) (eq. 5.5 in ψ = e^-g Ψ),
/// zero where either cell is not in the domain (g infinite), stored by its west or south cell
/// (w_ji = 1 / (16 w_ij) is implied, see [`rev`]).
pub(super) fn fine_weights(f: &mut Fine, g: &[f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { fine_weights_avx2(f, g) };
        return;
    }
    fine_weights_generic(f, g);
}

/// [`fine_weights`] with 8 f32 lanes (no FMA: the same bits as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fine_weights_avx2(f: &mut Fine, g: &[f32]) {
    fine_weights_generic(f, g);
}

#[inline(always)]
fn fine_weights_generic(f: &mut Fine, g: &[f32]) {
    let (pw, hw) = (f.pw, f.hw);
    let ph = g.len() / pw;
    f.w.iter_mut()
        .flatten()
        .for_each(|v| v.iter_mut().for_each(|x| *x = 0.0));
    // ¼ e^d for a link between two domain cells (d finite), else 0 (d = ±inf or NaN).
    let weight = |d: f32| {
        let ok = d.is_finite();
        let e = 0.25 * exp_f32(if ok { d.clamp(-80.0, 80.0) } else { 0.0 });
        if ok {
            e
        } else {
            0.0
        }
    };
    for j in 1..ph - 1 {
        for c in 0..2 {
            // Colour c's cells of row j, i = i0, i0 + 2, .. <= pw - 2, at split index
            // j hw + i / 2. The goal's links too: its neighbours use them.
            let i0 = if (c ^ j) & 1 == 0 { 2 } else { 1 };
            if pw < i0 + 2 {
                continue;
            }
            let len = (pw - 2 - i0) / 2 + 1;
            let k0 = j * pw + i0;
            let (here, above) = (&g[k0..k0 + 2 * len], &g[k0 + pw..k0 + pw + 2 * len]);
            let m0 = j * hw + i0 / 2;
            let [we, wn] = &mut f.w[c];
            let (we, wn) = (&mut we[m0..m0 + len], &mut wn[m0..m0 + len]);
            for (((p, q), e), n) in here
                .chunks_exact(2)
                .zip(above.chunks_exact(2))
                .zip(we.iter_mut())
                .zip(wn.iter_mut())
            {
                *e = weight(p[0] - p[1]);
                *n = weight(p[0] - q[0]);
            }
        }
    }
}

/// The piecewise-constant prolongation in Ψ: every cell with a level-1 parent gets
/// `alpha` times its parent's correction.
pub(super) fn prolong(p: &mut [f32], parents: &[u32], x: &[f64], alpha: f64) {
    for (p, &par) in p.iter_mut().zip(parents) {
        if par != NONE {
            *p += (alpha * x[par as usize]) as f32;
        }
    }
}

/// The rows of a fold owned by one thread: its spans, and g and the fine weights (colour-major,
/// `w[2 c + d]`) from padded row `row0` on.
pub(super) struct FoldPart<'a, 'b> {
    pub(super) spans: &'a [(u32, u32, u32)],
    pub(super) row0: usize,
    pub(super) g: &'b mut [f32],
    pub(super) w: Vec<&'b mut [f32]>,
}

/// Cells per block of the fold's vectorised ln Ψ.
const FOLD_BLOCK: usize = 32;

/// The fold of [`Hierarchy::fold`] on the rows of `part`: g_i -= ln Ψ_i and w_ij *= Ψ_j / Ψ_i
/// (Ψ read only; cells with Ψ <= 0 count as Ψ = 1), for the east and north link each cell
/// stores (the reverse weights follow: w_ji Ψ_i / Ψ_j = 1 / (16 w_ij Ψ_j / Ψ_i)).
///
/// [`Hierarchy::fold`]: super::Hierarchy::fold
pub(super) fn fold_rows(pw: usize, hw: usize, psi: &Field, part: FoldPart) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { fold_rows_avx2(pw, hw, psi, part) };
        return;
    }
    fold_rows_generic(pw, hw, psi, part);
}

/// [`fold_rows`] with 4 f64 lanes for the weight updates (no FMA: the same numbers to the
/// bit as the SSE2 build).
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fold_rows_avx2(pw: usize, hw: usize, psi: &Field, part: FoldPart) {
    fold_rows_generic(pw, hw, psi, part);
}

#[inline(always)]
fn fold_rows_generic(pw: usize, hw: usize, psi: &Field, part: FoldPart) {
    let FoldPart {
        spans,
        row0,
        g,
        mut w,
    } = part;
    let (k_off, m_off) = (row0 * pw, row0 * hw);
    for &span in spans {
        for c in 0..2 {
            let Some((m0, len, e)) = colour_run(hw, span, c) else {
                continue;
            };
            let (p, q) = (&psi.c[c][m0..m0 + len], &psi.c[1 - c]);
            // Only unknowns have Ψ > 0 or nonzero weights (walls stay at 0, the goal has no
            // weights and Ψ = 1, ln 1 = 0), so the run needs no parent test.
            let i0 = 2 * (m0 - span.0 as usize * hw) + e;
            let k0 = span.0 as usize * pw + i0 - k_off;
            // ln Ψ of the run in blocks (a vectorised loop), then g by it where Ψ > 0.
            let mut lbuf = [0f32; FOLD_BLOCK];
            for (bi, pb) in p.chunks(FOLD_BLOCK).enumerate() {
                for (l, &pv) in lbuf.iter_mut().zip(pb) {
                    *l = ln_f32(pv);
                }
                for (t, (&pv, &l)) in pb.iter().zip(&lbuf).enumerate() {
                    if pv > 0.0 {
                        g[k0 + 2 * (bi * FOLD_BLOCK + t)] -= l;
                    }
                }
            }
            let qs = [&q[m0 + e..m0 + e + len], &q[m0 + hw..m0 + hw + len]];
            let lo = m0 - m_off;
            let [we, wn] = &mut w[2 * c..2 * c + 2] else {
                unreachable!("two weights per colour")
            };
            let (we, wn) = (&mut we[lo..lo + len], &mut wn[lo..lo + len]);
            // Ψ of a cell, 1 where it is not folded (Ψ <= 0).
            let s = |v: f32| if v > 0.0 { v as f64 } else { 1.0 };
            let fold = |wv: &mut f32, sn: f64, inv: f64| {
                let v = *wv;
                let nv = ((v as f64 * sn * inv) as f32).clamp(1e-35, 1e35);
                *wv = if v != 0.0 { nv } else { 0.0 };
            };
            for t in 0..len {
                let inv = 1.0 / s(p[t]);
                fold(&mut we[t], s(qs[0][t]), inv);
                fold(&mut wn[t], s(qs[1][t]), inv);
            }
        }
    }
}
