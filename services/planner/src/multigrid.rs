//! Aggregation multigrid for the scaled harmonic system of [`crate::harmonic`].
//!
//! The fine level is the scaled eq. 5.5 on the (padded) map grid: for every unknown cell i,
//! `Ψ_i = Σ_j w_ij Ψ_j` with `w_ij = ¼ e^(g_i - g_j)` towards its four domain neighbours (the
//! goal among them, held at Ψ = 1). It is smoothed by red-black Gauss-Seidel in f32, each
//! colour in its own array ([`Field`]) so that a colour's half-sweep of a row is a vectorised
//! unit-stride loop; optionally the smoothing passes (cut in two halves of rows) and the
//! per-cell passes of a refresh, a fold and the prolongation run on two threads (same numbers
//! to the bit).
//!
//! Coarse levels are graphs. Each coarse node is one connected piece of a 2 x 2 block of the
//! level below (a block that straddles a wall gives two nodes, so a correction never leaks
//! through a wall), and two nodes only share an aggregate when their g differ by at most
//! `tau` nats (a piecewise-constant correction in Ψ is only right where the guess's shape
//! e^(-g) is, so aggregates do not span many nats). The prolongation is piecewise constant in
//! Ψ (in ψ it has the local shape e^(-g_i) of the guess) and the coarse operator is Galerkin
//! with the restriction the transpose of the prolongation in ψ, rescaled per coarse row so
//! its entries stay of order one: `M_c[I,J] = Σ_{i∈I, j∈J} e^(2(g_I - g_i)) M_ij` (g_I the
//! mean g of I's members). In ψ terms this is `P^T A P` with A the symmetric positive definite
//! eq. 5.5 matrix, so every coarse operator is similar to a symmetric positive definite one
//! (positive diagonal) whatever the dynamic range of ψ, and its entries are local ratios.
//!
//! The aggregation (which node goes where, the sparsity of every level) is computed once per
//! solve; [`Hierarchy::refresh`] recomputes only the numbers for a new g, and
//! [`Hierarchy::fold`] folds the solution into the guess (a Newton step in log space) with the
//! fine weights updated by Ψ ratios (no exp per link) and the coarse numbers recomputed: a few
//! passes, not a rebuild.
//! Coarsening stops as soon as a level is cheap to solve exactly by banded LU (about
//! `BAND_WORK` multiply-adds to factor; exact coarse solves also converge better than more
//! levels of piecewise-constant aggregation) or when it stalls (then the coarsest level gets
//! Gauss-Seidel sweeps).

// Index loops over several parallel arrays read more plainly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

/// Whether a level is small enough to be the coarsest and solved exactly: banded LU costs
/// about n b² to factor (once per refresh) and 4 n b per solve, b the half bandwidth in
/// reverse Cuthill-McKee order.
/// Returns the reverse Cuthill-McKee numbering when it is (computed once per hierarchy: the
/// structure does not change on a refresh).
fn direct_perm(g: &Graph) -> Option<Vec<u32>> {
    if g.n() > DENSE_MAX {
        // Cheap refusal first: in any numbering, the first and last node of node 0's
        // component (m nodes, eccentricity e of node 0, so diameter <= 2e) are joined by a
        // path of at most 2e links, each spanning at most b numbers, so b >= (m - 1) / 2e.
        let (m, e) = bfs_extent(g, 0);
        let b_min = (m - 1) / (2 * e).max(1);
        if (g.n() * b_min * b_min) as f64 > BAND_WORK {
            return None;
        }
    }
    let perm = rcm(g);
    if g.n() <= DENSE_MAX {
        return Some(perm);
    }
    let b = Banded::bandwidth(g, &perm);
    ((g.n() * b * b) as f64 <= BAND_WORK).then_some(perm)
}

/// Largest n b² (multiply-adds) of a banded LU coarsest solve.
const BAND_WORK: f64 = 4e6;

/// "No coarse node": cells that are not unknowns (walls, the goal, cells outside the domain).
pub const NONE: u32 = u32::MAX;
/// A coarsest level this small is always solved exactly (banded LU).
pub const DENSE_MAX: usize = 250;
/// A level counts as stalled (one visit instead of gamma) when the next one keeps more than
/// STALL_NUM / STALL_DEN of its nodes.
const STALL_NUM: usize = 9;
const STALL_DEN: usize = 10;
/// Symmetric Gauss-Seidel sweeps on a coarsest level too big for LU.
const COARSEST_SWEEPS: usize = 4;
/// Marks a fine link whose two ends fall in the same coarse node (it adds to the diagonal).
const DIAG: u32 = u32::MAX - 1;
/// [`Fine::tgt`]'s "no link" (towards a cell that is not an unknown).
const T_NONE: u8 = u8::MAX;
/// [`Fine::tgt`]'s [`DIAG`].
const T_DIAG: u8 = u8::MAX - 1;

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

/// One coarse level: `d_I x_I - Σ_J a_IJ x_J = f_I` in compressed rows, plus how its own
/// entries map into the next coarser level.
struct Graph {
    ptr: Vec<u32>,
    col: Vec<u32>,
    /// Off-diagonal entries a_IJ, in f32: they are local ratios of order one (module doc), so
    /// f32 keeps them to 6e-8 relative, and the coarse passes stream half the bytes per
    /// entry (products and sums stay in f64).
    val: Vec<f32>,
    diag: Vec<f64>,
    inv_diag: Vec<f64>,
    g: Vec<f64>,
    /// Node of the next coarser level (empty on the coarsest); always < the next level's n.
    parent: Vec<u32>,
    /// Restriction weight to the parent, e^(2(g_parent - g_self)) (aggregates span at most
    /// `tau` nats, so it is of order one and f32 is ample).
    rw: Vec<f32>,
    /// Entry of the next level each of this level's off-diagonal entries adds to (or DIAG).
    tgt: Vec<u32>,
    x: Vec<f64>,
    f: Vec<f64>,
    /// Largest `col - i` over the entries of row i (0 if none): a forward sweep has given
    /// node i's neighbours their new values once it has passed node i + `ahead`.
    ahead: usize,
    /// Largest `i - col` likewise: a backward sweep at node i reads nodes down to i - `behind`.
    behind: usize,
}

impl Graph {
    fn n(&self) -> usize {
        self.diag.len()
    }

    /// Checks the invariants that [`Self::relax`] relies on.
    fn check(&self) {
        let n = self.n();
        assert!(self.ptr.len() == n + 1 && self.col.len() == self.val.len());
        assert!(self.x.len() == n && self.f.len() == n && self.inv_diag.len() == n);
        assert!(self.diag.len() == n);
        assert!(self.ptr[n] as usize == self.col.len());
        debug_assert!(self.col.iter().all(|&c| (c as usize) < n));
    }

    /// Gauss-Seidel update of node i: x_i = (f_i + Σ_j a_ij x_j) / d_i.
    ///
    /// # Safety
    /// `i < n` and [`Self::check`] holds (every column is a node of this level and the row
    /// pointers are non-decreasing up to `ptr[n]` = nnz, as `galerkin_pattern` builds them).
    #[inline(always)]
    unsafe fn relax(&mut self, i: usize) {
        let (a, b) = (
            *self.ptr.get_unchecked(i) as usize,
            *self.ptr.get_unchecked(i + 1) as usize,
        );
        let mut s = *self.f.get_unchecked(i);
        for e in a..b {
            s += *self.val.get_unchecked(e) as f64
                * self.x.get_unchecked(*self.col.get_unchecked(e) as usize);
        }
        *self.x.get_unchecked_mut(i) = s * self.inv_diag.get_unchecked(i);
    }

    /// Residual f_i - d_i x_i + Σ_j a_ij x_j of node i.
    ///
    /// # Safety
    /// As for [`Self::relax`], and `diag.len() == n`.
    #[inline(always)]
    unsafe fn residual_at(&self, i: usize) -> f64 {
        let (a, b) = (
            *self.ptr.get_unchecked(i) as usize,
            *self.ptr.get_unchecked(i + 1) as usize,
        );
        let mut r = self.f.get_unchecked(i) - self.diag.get_unchecked(i) * self.x.get_unchecked(i);
        for e in a..b {
            r += *self.val.get_unchecked(e) as f64
                * self.x.get_unchecked(*self.col.get_unchecked(e) as usize);
        }
        r
    }

    fn gauss_seidel(&mut self, forward: bool) {
        let n = self.n();
        self.check();
        // SAFETY: i < n, invariants checked above.
        if forward {
            (0..n).for_each(|i| unsafe { self.relax(i) });
        } else {
            (0..n).rev().for_each(|i| unsafe { self.relax(i) });
        }
    }
}

/// Breadth-first search of a level from `start`: (nodes reached, eccentricity of `start`).
fn bfs_extent(g: &Graph, start: usize) -> (usize, usize) {
    let n = g.n();
    let mut depth = vec![u32::MAX; n];
    let mut queue = Vec::with_capacity(n);
    depth[start] = 0;
    queue.push(start as u32);
    let mut head = 0;
    let mut ecc = 0;
    while head < queue.len() {
        let i = queue[head] as usize;
        head += 1;
        let d = depth[i];
        ecc = ecc.max(d as usize);
        for e in g.ptr[i] as usize..g.ptr[i + 1] as usize {
            let j = g.col[e] as usize;
            if depth[j] == u32::MAX {
                depth[j] = d + 1;
                queue.push(j as u32);
            }
        }
    }
    (queue.len(), ecc)
}

/// Reverse Cuthill-McKee numbering of a level (new index -> node): breadth-first from a
/// far-out node, neighbours by increasing degree, reversed. A level whose coarsening stalled
/// is a long chain of aggregates along the paths, and this numbering makes its band a few
/// nodes wide.
fn rcm(g: &Graph) -> Vec<u32> {
    let n = g.n();
    let deg = |i: usize| (g.ptr[i + 1] - g.ptr[i]) as usize;
    let mut seen = vec![false; n];
    let mut order: Vec<u32> = Vec::with_capacity(n);
    let mut nbs: Vec<u32> = Vec::new();
    let bfs_last = |start: usize, seen: &mut Vec<bool>| {
        let mut q = std::collections::VecDeque::from([start]);
        let mut local = vec![start];
        seen[start] = true;
        let mut last = start;
        while let Some(i) = q.pop_front() {
            last = i;
            for e in g.ptr[i] as usize..g.ptr[i + 1] as usize {
                let j = g.col[e] as usize;
                if !seen[j] {
                    seen[j] = true;
                    local.push(j);
                    q.push_back(j);
                }
            }
        }
        for &i in &local {
            seen[i] = false;
        }
        last
    };
    for s0 in 0..n {
        if seen[s0] {
            continue;
        }
        let start = bfs_last(s0, &mut seen);
        let first = order.len();
        seen[start] = true;
        order.push(start as u32);
        let mut head = first;
        while head < order.len() {
            let i = order[head] as usize;
            head += 1;
            nbs.clear();
            for e in g.ptr[i] as usize..g.ptr[i + 1] as usize {
                let j = g.col[e];
                if !seen[j as usize] {
                    seen[j as usize] = true;
                    nbs.push(j);
                }
            }
            nbs.sort_by_key(|&j| deg(j as usize));
            order.extend_from_slice(&nbs);
        }
    }
    order.reverse();
    order
}

/// ln x in f32 for x > 0 (subnormals included), branch-free so that a loop over it
/// vectorises (libm's `logf` is one call per element): x = 2^e m with m in [√½, √2), ln m =
/// 2 atanh(s) with s = (m - 1) / (m + 1), |s| <= 0.172, by its series to s^9 (truncation
/// 4e-9 relative), plus e ln 2 with ln 2 split in two. Within 2 ulp of the exact value, and
/// relatively that accurate near x = 1 too (m - 1 is exact there). For x <= 0 or NaN the
/// result is meaningless (callers only use it for x > 0).
#[inline(always)]
pub fn ln_f32(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // Subnormals scaled into the normal range (exactly), their exponent corrected.
    let tiny = x < f32::MIN_POSITIVE;
    let x = if tiny { x * 16_777_216.0 } else { x };
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xff) as i32 - 127 - if tiny { 24 } else { 0 };
    let mut m = f32::from_bits((bits & 0x007f_ffff) | 0x3f80_0000);
    let big = m > std::f32::consts::SQRT_2;
    m = if big { m * 0.5 } else { m };
    e += big as i32;
    let s = (m - 1.0) / (m + 1.0);
    let z = s * s;
    let series = 1.0 + z * (1.0 / 3.0 + z * (1.0 / 5.0 + z * (1.0 / 7.0 + z * (1.0 / 9.0))));
    let ef = e as f32;
    (2.0 * s * series + ef * LN2_LO) + ef * LN2_HI
}

/// e^x in f32 for x in [-80, 80] (callers clamp), branch-free so that a loop over it
/// vectorises (libm's `expf` is one call per element, 7 % of a solve's time at 400 x 400):
/// x = n ln 2 + r with n = round(x / ln 2) (by the 1.5 · 2^23 shift, which also leaves n in
/// the low bits of the sum) and |r| <= ½ ln 2, ln 2 split in two so that n ln 2 is exact;
/// e^r by Cephes' `expf` polynomial, then scaled by 2^n built from its bits. Within 2 ulp of
/// the exact value over the whole range (unit-tested against f64 `exp`); the weights it
/// gives are stored in f32 anyway. No FMA is used, so every build gives the same bits.
#[inline(always)]
pub fn exp_f32(x: f32) -> f32 {
    const SHIFT: f32 = 12_582_912.0;
    // 355 / 512 exactly (9 bits), so n · LN2_HI is exact for |n| <= 2^15.
    const LN2_HI: f32 = 0.693_359_4;
    const LN2_LO: f32 = -2.121_944_4e-4;
    let t = x * std::f32::consts::LOG2_E + SHIFT;
    let n = t - SHIFT;
    let r = (x - n * LN2_HI) - n * LN2_LO;
    let p = ((((1.987_569_1e-4 * r + 1.398_199_9e-3) * r + 8.333_452e-3) * r + 4.166_579_6e-2) * r
        + 1.666_666_5e-1)
        * r
        + 0.5;
    let y = p * (r * r) + r + 1.0;
    let ni = (t.to_bits() as i32).wrapping_sub(0x4b40_0000);
    y * f32::from_bits(((ni + 127) << 23) as u32)
}

/// `v[i] = exp_f32(v[i])` for every element (8 lanes with AVX2).
fn exp_all(v: &mut [f32]) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { exp_all_avx2(v) };
        return;
    }
    v.iter_mut().for_each(|x| *x = exp_f32(*x));
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn exp_all_avx2(v: &mut [f32]) {
    v.iter_mut().for_each(|x| *x = exp_f32(*x));
}

/// Dot product with four partial sums (so it vectorises; the order of the additions is not
/// the sequential one, which only changes rounding).
#[inline(always)]
fn dot(a: &[f64], b: &[f64]) -> f64 {
    let n = a.len().min(b.len());
    let (a, b) = (&a[..n], &b[..n]);
    let mut acc = [0.0f64; 4];
    let mut ca = a.chunks_exact(4);
    let mut cb = b.chunks_exact(4);
    for (x, y) in (&mut ca).zip(&mut cb) {
        for l in 0..4 {
            acc[l] += x[l] * y[l];
        }
    }
    let mut s = (acc[0] + acc[1]) + (acc[2] + acc[3]);
    for (x, y) in ca.remainder().iter().zip(cb.remainder()) {
        s += x * y;
    }
    s
}

/// Banded LU elimination in place (no pivoting) of `n` rows of half bandwidth `b`: row i holds
/// columns i - b ..= i + b at offsets 0 ..= 2b (column j at j + b - i). With AVX2 where the
/// CPU has it (4 f64 lanes instead of SSE2's 2; no FMA, so every multiply and subtract rounds
/// as in the SSE2 build and the factors are the same to the bit).
///
/// Only inside the envelope ([`Envelope`]): step k updates rows k + 1 ..= `env.rows[k]` in
/// columns k + 1 ..= `env.cols[k]`. Outside it the multipliers and row k's entries are zero
/// and stay zero (elimination without pivoting fills nothing left of a row's first entry or
/// above a column's first entry), so the skipped updates would subtract exact zeros: the
/// factors are those of the whole band, in about a third fewer instructions on the office
/// floors' coarsest levels (their rows fill two thirds of the band's width on average).
fn eliminate(lu: &mut [f64], n: usize, b: usize, env: &Envelope) {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2 (checked just above).
        unsafe { eliminate_avx2(lu, n, b, env) };
        return;
    }
    eliminate_generic(lu, n, b, env);
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn eliminate_avx2(lu: &mut [f64], n: usize, b: usize, env: &Envelope) {
    eliminate_generic(lu, n, b, env);
}

#[inline(always)]
fn eliminate_generic(lu: &mut [f64], n: usize, b: usize, env: &Envelope) {
    let wdt = 2 * b + 1;
    assert!(env.rows.len() == n && env.cols.len() == n);
    for k in 0..n {
        let d = lu[k * wdt + b];
        if d == 0.0 {
            continue;
        }
        // Within the band: rows[k] <= k + b (row i's first column is at least i - b) and
        // cols[k] <= k + b (row i <= k ends by column i + b).
        let end = env.cols[k] as usize + 1;
        for i in k + 1..=env.rows[k] as usize {
            let (head, tail) = lu.split_at_mut(i * wdt);
            let m = tail[k + b - i] / d;
            if m == 0.0 {
                continue;
            }
            tail[k + b - i] = m;
            // Columns k + 1 .. end of rows k and i, as slices (vectorised).
            let row_k = &head[k * wdt + b + 1..k * wdt + b + end - k];
            let row_i = &mut tail[k + b + 1 - i..end + b - i];
            for (a, &c) in row_i.iter_mut().zip(row_k) {
                *a -= m * c;
            }
        }
    }
}

/// Banded LU factors (no pivoting) of the coarsest level in reverse Cuthill-McKee order. Its
/// operator is similar to a symmetric positive definite one (module doc), so elimination
/// without pivoting is stable.
struct Banded {
    n: usize,
    b: usize,
    lu: Vec<f64>,
    /// New index -> node.
    perm: Vec<u32>,
    /// Scratch of the solve (no allocation per coarsest visit).
    y: Vec<f64>,
    env: Envelope,
}

/// Where a banded matrix's nonzeros can be, before and after elimination without pivoting:
/// row i's lower part starts at column `first[i]` and column j's upper part at the first row
/// with a nonzero in it, and LU fills in only inside those bounds. Kept as the bounds of each
/// elimination step k: the rows below k with a nonzero in column k end at `rows[k]`, the
/// columns right of k with a nonzero in row k at `cols[k]` (both k when there are none).
#[derive(Default)]
struct Envelope {
    first: Vec<u32>,
    rows: Vec<u32>,
    cols: Vec<u32>,
}

impl Envelope {
    /// The envelope of the assembled band `lu` (`n` rows, half bandwidth `b`), from its
    /// nonzero values, reusing the buffers of `self`.
    fn of(mut self, lu: &[f64], n: usize, b: usize) -> Self {
        let wdt = 2 * b + 1;
        let (first, rows, cols) = (&mut self.first, &mut self.rows, &mut self.cols);
        first.clear();
        rows.clear();
        cols.clear();
        rows.extend(0..n as u32);
        cols.extend(0..n as u32);
        for i in 0..n {
            let row = &lu[i * wdt..(i + 1) * wdt];
            // Lower part, columns i - b .. i at offsets 0 .. b (those left of column 0 are 0).
            let f = row[..b]
                .iter()
                .position(|&v| v != 0.0)
                .map_or(i, |o| i + o - b);
            first.push(f as u32);
            // rows[k] = the largest i whose first column is <= k: raised here at f, then
            // a running maximum below.
            rows[f] = rows[f].max(i as u32);
            // cols[k] = the largest j with a nonzero (r, j) in a row r <= k (that is, whose
            // column starts at or above row k): the running maximum of each row's last
            // nonzero column.
            if let Some(o) = row[b + 1..].iter().rposition(|&v| v != 0.0) {
                cols[i] = (i + 1 + o) as u32;
            }
        }
        for k in 1..n {
            rows[k] = rows[k].max(rows[k - 1]).max(k as u32);
            cols[k] = cols[k].max(cols[k - 1]).max(k as u32);
        }
        self
    }
}

impl Banded {
    /// Half bandwidth of a level in the numbering `perm` (new index -> node).
    fn bandwidth(g: &Graph, perm: &[u32]) -> usize {
        let mut inv = vec![0usize; g.n()];
        for (new, &old) in perm.iter().enumerate() {
            inv[old as usize] = new;
        }
        let mut b = 0;
        for i in 0..g.n() {
            for e in g.ptr[i] as usize..g.ptr[i + 1] as usize {
                b = b.max(inv[g.col[e] as usize].abs_diff(inv[i]));
            }
        }
        b
    }

    /// Factors level `g` in the numbering `perm`, reusing the buffers of `old` (a previous
    /// factorisation of the same level) when given: a refresh then touches no new memory.
    fn factor(g: &Graph, perm: &[u32], old: Option<Self>) -> Self {
        let n = g.n();
        let (b, mut lu, y, env) = match old {
            Some(o) if o.n == n => (o.b, o.lu, o.y, o.env),
            _ => (
                Self::bandwidth(g, perm),
                Vec::new(),
                Vec::with_capacity(n),
                Envelope::default(),
            ),
        };
        let perm = perm.to_vec();
        let mut inv = vec![0usize; n];
        for (new, &old) in perm.iter().enumerate() {
            inv[old as usize] = new;
        }
        let wdt = 2 * b + 1;
        lu.clear();
        lu.resize(n * wdt, 0.0);
        for old in 0..n {
            let i = inv[old];
            lu[i * wdt + b] = g.diag[old];
            for e in g.ptr[old] as usize..g.ptr[old + 1] as usize {
                let j = inv[g.col[e] as usize];
                lu[i * wdt + j + b - i] -= g.val[e] as f64;
            }
        }
        let env = env.of(&lu, n, b);
        eliminate(&mut lu, n, b, &env);
        Self {
            n,
            b,
            lu,
            perm,
            y,
            env,
        }
    }

    fn solve(&mut self, f: &[f64], x: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            unsafe { self.solve_avx2(f, x) };
            return;
        }
        self.solve_generic(f, x);
    }

    /// [`Self::solve`] with 4 f64 lanes in the dot products (the same four partial sums, so
    /// the same numbers to the bit).
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn solve_avx2(&mut self, f: &[f64], x: &mut [f64]) {
        self.solve_generic(f, x);
    }

    #[inline(always)]
    fn solve_generic(&mut self, f: &[f64], x: &mut [f64]) {
        let (n, b) = (self.n, self.b);
        let wdt = 2 * b + 1;
        let mut y = std::mem::take(&mut self.y);
        y.clear();
        y.extend(self.perm.iter().map(|&o| f[o as usize]));
        let env = &self.env;
        for i in 0..n {
            // Row i of L is zero left of column first[i]: the dot starts there, rounded down
            // to a whole number of 4-term chunks from the band's edge, so every term keeps
            // its partial sum and the skipped terms (exact zeros) change nothing.
            let lo = i.saturating_sub(b);
            let lo = lo + (env.first[i] as usize).saturating_sub(lo) / 4 * 4;
            let row = &self.lu[i * wdt + lo + b - i..i * wdt + b];
            y[i] -= dot(row, &y[lo..i]);
        }
        for i in (0..n).rev() {
            // Row i of U is zero right of column cols[i]. The dot's trailing terms past its
            // whole 4-term chunks are summed one by one after them, so it can only be cut
            // to whole chunks when all of them are zero (else it keeps its full length).
            let hi = (i + b + 1).min(n);
            let (len, need) = (hi - i - 1, env.cols[i] as usize - i);
            let hi = if need <= len / 4 * 4 {
                i + 1 + need.div_ceil(4) * 4
            } else {
                hi
            };
            let row = &self.lu[i * wdt + b + 1..i * wdt + hi + b - i];
            let s = y[i] - dot(row, &y[i + 1..hi]);
            let d = self.lu[i * wdt + b];
            y[i] = if d != 0.0 { s / d } else { 0.0 };
        }
        for (new, &old) in self.perm.iter().enumerate() {
            x[old as usize] = y[new];
        }
        self.y = y;
    }
}

/// Ψ on the fine level, in f32 and split by red-black colour: padded cell k = j pw + i has
/// colour c = (i + j) mod 2 and lives at `c[c][j hw + i / 2]` (hw = ⌈pw / 2⌉). All the
/// neighbours of a cell have the other colour, and along a row the cells of one colour are
/// contiguous, so a colour's half-sweep of a row is a unit-stride loop over five arrays that
/// the compiler vectorises. f32 is ample: Ψ is of order one (the guess carries the dynamic
/// range) and its rounding, 6e-8 relative, is far below the 1e-3 tolerance.
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    c: [Vec<f32>; 2],
    pw: usize,
    hw: usize,
}

impl Field {
    /// (colour, index) of padded cell `k`.
    fn at(&self, k: usize) -> (usize, usize) {
        let (j, i) = (k / self.pw, k % self.pw);
        ((i + j) & 1, j * self.hw + i / 2)
    }

    /// Ψ of padded cell `k`.
    pub fn get(&self, k: usize) -> f64 {
        let (c, m) = self.at(k);
        self.c[c][m] as f64
    }

    /// Ψ along padded row `j`, by padded column.
    pub fn row(&self, j: usize) -> impl Fn(usize) -> f32 + '_ {
        let base = j * self.hw;
        move |i| self.c[(i + j) & 1][base + i / 2]
    }

    /// The padded-grid values (as f64).
    pub fn to_padded(&self, n: usize) -> Vec<f64> {
        (0..n).map(|k| self.get(k)).collect()
    }
}

/// Padded rows of a [`Field`] that one pass owns: both colours' arrays from split index `base`
/// (the first owned row times `hw`) on. The serial passes own every row; the two threads of a
/// split smoothing pass each own the rows on their side of the cut, so they write Ψ without
/// sharing a borrow. Indices into a view are the [`Field`]'s minus `base`.
struct Rows<'a> {
    c: [&'a mut [f32]; 2],
    base: usize,
}

impl<'a> Rows<'a> {
    /// Every row of `psi`.
    fn all(psi: &'a mut Field) -> Self {
        let [a, b] = &mut psi.c;
        Rows { c: [a, b], base: 0 }
    }

    /// The rows of `psi` above padded row `row` and those from it on.
    fn split(psi: &'a mut Field, row: usize) -> (Self, Self) {
        let cut = row * psi.hw;
        let [a, b] = &mut psi.c;
        let (a0, a1) = a.split_at_mut(cut);
        let (b0, b1) = b.split_at_mut(cut);
        (
            Rows {
                c: [a0, b0],
                base: 0,
            },
            Rows {
                c: [a1, b1],
                base: cut,
            },
        )
    }
}

impl Rows<'_> {
    /// The same rows, read only.
    fn get(&self) -> RowsRef<'_> {
        RowsRef {
            c: [&*self.c[0], &*self.c[1]],
            base: self.base,
        }
    }
}

/// [`Rows`] read only (for the residual).
struct RowsRef<'a> {
    c: [&'a [f32]; 2],
    base: usize,
}

impl<'a> RowsRef<'a> {
    /// Every row of `psi`.
    fn all(psi: &'a Field) -> Self {
        RowsRef {
            c: [&psi.c[0], &psi.c[1]],
            base: 0,
        }
    }
}

/// Level 1's right-hand side from node `base` on, as far as one pass owns it (see [`Rows`]).
struct Rhs<'a> {
    f: &'a mut [f64],
    base: usize,
}

impl<'a> Rhs<'a> {
    /// All of level `c`'s right-hand side, zeroed for a new restriction, with its correction
    /// x zeroed too (the next visit of the level starts from zero).
    fn cleared(c: &'a mut Graph) -> Self {
        c.f.iter_mut().for_each(|v| *v = 0.0);
        c.x.iter_mut().for_each(|v| *v = 0.0);
        Rhs {
            f: &mut c.f,
            base: 0,
        }
    }
}

/// The run of colour `c` in span row (j, a, b): (first split index, length, parity e of its
/// columns); its east neighbours are at m + e, west at m + e - 1, north/south at m ± hw.
fn colour_run(hw: usize, (j, a, b): (u32, u32, u32), c: usize) -> Option<(usize, usize, usize)> {
    let (j, a, b) = (j as usize, a as usize, b as usize);
    let i0 = a + ((a + j + c) & 1);
    if i0 > b {
        return None;
    }
    let i1 = b - ((b + j + c) & 1);
    Some((j * hw + i0 / 2, (i1 - i0) / 2 + 1, i0 & 1))
}

/// The weight w_ji = ¼ e^(g_j - g_i) = 1 / (16 w_ij) of a link stored as w_ij (0 for no
/// link). Branch-free, so the loops that use it vectorise (a division and a select).
#[inline(always)]
fn rev(w: f32) -> f32 {
    if w > 0.0 {
        0.0625 / w
    } else {
        0.0
    }
}

/// Colour `c` of one span row of a red-black half-sweep: every cell of that colour becomes
/// Σ_d w_d Ψ_d of its four neighbours (ω = 1, Gauss-Seidel), or moves ω of the way there.
/// Non-unknown cells inside a span have zero weights and stay at 0; the goal is put back to
/// 1 by the caller.
fn sweep_split(f: &Fine, psi: &mut Rows, span: (u32, u32, u32), c: usize, omega: f32) {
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
fn residual_span(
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

/// The fine level: numbers in the red-black split layout of [`Field`], structure (spans,
/// parents, link targets) on the padded grid.
struct Fine {
    pw: usize,
    /// Split row length, ⌈pw / 2⌉.
    hw: usize,
    /// `[east, north]` weights w_ij per colour, split layout, from each cell i to its east
    /// and north neighbour j; zero towards non-domain cells. Each link is stored once, by
    /// its west or south cell: the weight the other way is w_ji = 1 / (16 w_ij) (see
    /// [`rev`]), so the passes over the fine level stream 8 bytes of weights per cell
    /// instead of 16. The goal's own links are kept (its neighbours need their reverse; the
    /// goal itself is put back to Ψ = 1 after every half-sweep).
    w: [[Vec<f32>; 2]; 2],
    /// Rows holding unknowns: (padded row, first, last padded column).
    spans: Vec<(u32, u32, u32)>,
    goal_k: usize,
    /// Coarse node of each padded cell, [`NONE`] where the cell is not an unknown.
    parent: Vec<u32>,
    /// The same per colour in the split layout.
    parent_split: [Vec<u32>; 2],
    /// Restriction weight of each cell to its parent, split layout (an f32 `exp`, so f32
    /// storage loses nothing).
    rw: [Vec<f32>; 2],
    /// Coarse entry each of the four links of a cell adds to (DIAG, or NONE: no link).
    /// (Compact: [`T_NONE`], [`T_DIAG`] or the entry's offset in the parent's row, so the
    /// refreshes stream 4 bytes per cell instead of 16.)
    tgt: Vec<[u8; 4]>,
    /// First level-1 node of each block row (pair of padded rows), plus the node count: level-1
    /// nodes are numbered block row by block row, so a range of block rows owns a contiguous
    /// range of nodes and of their entries.
    block_start: Vec<u32>,
}

impl Fine {
    fn new(pw: usize, n_pad: usize, spans: Vec<(u32, u32, u32)>, goal_k: usize) -> Self {
        let hw = pw.div_ceil(2);
        let ns = hw * (n_pad / pw);
        let z = || vec![0f32; ns];
        Self {
            pw,
            hw,
            w: [[z(), z()], [z(), z()]],
            spans,
            goal_k,
            parent: vec![NONE; n_pad],
            parent_split: [vec![NONE; ns], vec![NONE; ns]],
            rw: [vec![0.0; ns], vec![0.0; ns]],
            tgt: vec![[T_NONE; 4]; n_pad],
            block_start: Vec::new(),
        }
    }

    /// (colour, split index) of padded cell `k`.
    fn at(&self, k: usize) -> (usize, usize) {
        let (j, i) = (k / self.pw, k % self.pw);
        ((i + j) & 1, j * self.hw + i / 2)
    }

    /// The level-1 target of link `d` of padded cell `k` as [`NONE`], [`DIAG`] or an entry
    /// index (`ptr`: level 1's row pointers).
    #[cfg(test)]
    fn target(&self, k: usize, d: usize, ptr: &[u32]) -> u32 {
        match self.tgt[k][d] {
            T_NONE => NONE,
            T_DIAG => DIAG,
            o => ptr[self.parent[k] as usize] + o as u32,
        }
    }

    /// `parent_split` from `parent`.
    fn split_parents(&mut self) {
        let (pw, hw) = (self.pw, self.hw);
        for (j, row) in self.parent.chunks_exact(pw).enumerate() {
            for (i, &p) in row.iter().enumerate() {
                self.parent_split[(i + j) & 1][j * hw + i / 2] = p;
            }
        }
    }
}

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

fn ms_since(t: std::time::Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

/// A multigrid hierarchy for one field.
pub struct Hierarchy {
    fine: Fine,
    graphs: Vec<Graph>,
    dense: Option<Banded>,
    /// Reverse Cuthill-McKee numbering of the coarsest level when it is solved by banded LU.
    dense_perm: Option<Vec<u32>>,
    /// Scratch of the level-1 refresh (member counts per node).
    scratch_cnt: Vec<u32>,
    /// Level 1's correction x of the last cycle and its factor, not yet added to the fine
    /// level: the next smoothing pass adds it row by row just ahead of its wavefront (see
    /// [`Self::smooth_and_residual`]), and [`Self::finish`] adds it on demand.
    pending: Option<(Vec<f64>, f64)>,
    /// A spare level-1-sized vector (the previous cycle's correction buffer).
    spare_x: Vec<f64>,
    /// Threads for the fine-level passes of a refresh and a fold (1 or 2).
    threads: usize,
    /// The last fold left the numbers below level 1 (and the coarsest LU) to be recomputed by
    /// the next smoothing pass on a second thread (`threads` = 2 only).
    deeper_pending: bool,
    /// Time spent in this hierarchy's phases so far.
    pub times: PhaseTimes,
}

/// Aggregation of one level: parent of each node, the number of coarse nodes, and each coarse
/// node's block position. `nbs(i, out)` lists node i's neighbours.
fn aggregate(
    pos: &[(u32, u32)],
    g: &[f64],
    tau: f64,
    nbs: &dyn Fn(usize, &mut Vec<u32>),
) -> (Vec<u32>, Vec<(u32, u32)>) {
    let n = pos.len();
    let bw = pos.iter().map(|p| p.0 / 2).max().unwrap_or(0) as usize + 1;
    let bh = pos.iter().map(|p| p.1 / 2).max().unwrap_or(0) as usize + 1;
    let key = |i: usize| (pos[i].1 / 2) as usize * bw + (pos[i].0 / 2) as usize;
    // Counting sort of the nodes by block.
    let mut start = vec![0u32; bw * bh + 1];
    for i in 0..n {
        start[key(i) + 1] += 1;
    }
    for b in 0..bw * bh {
        start[b + 1] += start[b];
    }
    let mut fill = start.clone();
    let mut order = vec![0u32; n];
    for i in 0..n {
        let b = key(i);
        order[fill[b] as usize] = i as u32;
        fill[b] += 1;
    }
    fn root(uf: &mut [usize], mut a: usize) -> usize {
        while uf[a] != a {
            uf[a] = uf[uf[a]];
            a = uf[a];
        }
        a
    }
    let mut parent = vec![NONE; n];
    let mut nbuf = Vec::with_capacity(8);
    let mut uf: Vec<usize> = Vec::new();
    let mut coarse_pos = Vec::new();
    let mut next = 0u32;
    for b in 0..bw * bh {
        let members = &order[start[b] as usize..start[b + 1] as usize];
        if members.is_empty() {
            continue;
        }
        uf.clear();
        uf.extend(0..members.len());
        for (li, &i) in members.iter().enumerate() {
            nbuf.clear();
            nbs(i as usize, &mut nbuf);
            for &j in &nbuf {
                if key(j as usize) != b || (g[i as usize] - g[j as usize]).abs() > tau {
                    continue;
                }
                if let Some(lj) = members.iter().position(|&m| m == j) {
                    let (ra, rb) = (root(&mut uf, li), root(&mut uf, lj));
                    uf[ra] = rb;
                }
            }
        }
        for li in 0..members.len() {
            let r = root(&mut uf, li);
            let ri = members[r] as usize;
            if parent[ri] == NONE {
                parent[ri] = next;
                coarse_pos.push(((b % bw) as u32, (b / bw) as u32));
                next += 1;
            }
            parent[members[li] as usize] = parent[ri];
        }
    }
    (parent, coarse_pos)
}

/// Level 1 straight from the fine grid: the same aggregation as [`aggregate`] (connected
/// pieces of 2 x 2 blocks of padded cells, links within `tau` nats; blocks in row-major order,
/// pieces in the order of their first cell) and the same sparsity as [`galerkin_pattern`]
/// (members in cell order, links east, west, north, south), without the generic node lists:
/// sets `fine.parent` and `fine.tgt` and returns level 1's row pointers, columns and block
/// positions. With `g` = None every link inside a block counts as within `tau` (the
/// aggregation is then independent of g: see [`Hierarchy::structure`]).
fn level_one(fine: &mut Fine, unknown: &[bool], g: Option<&[f32]>, tau: f64) -> Level1 {
    let pw = fine.pw;
    let ph = unknown.len() / pw;
    let mut cpos: Vec<(u32, u32)> = Vec::new();
    // Pass 1: pieces of every block.
    for by in 0..ph.div_ceil(2) {
        for bx in 0..pw.div_ceil(2) {
            let (x, y) = (2 * bx, 2 * by);
            let mut ks = [usize::MAX; 4];
            let mut any = false;
            for (m, (dx, dy)) in [(0, 0), (1, 0), (0, 1), (1, 1)].into_iter().enumerate() {
                if x + dx < pw && y + dy < ph {
                    let k = (y + dy) * pw + x + dx;
                    if unknown[k] {
                        ks[m] = k;
                        any = true;
                    }
                }
            }
            if !any {
                continue;
            }
            // Union-find over the four corners (0 1 / 2 3), links within tau.
            let mut uf = [0usize, 1, 2, 3];
            fn root(uf: &mut [usize; 4], mut a: usize) -> usize {
                while uf[a] != a {
                    a = uf[a];
                }
                a
            }
            for (a, b) in [(0, 1), (2, 3), (0, 2), (1, 3)] {
                if ks[a] != usize::MAX
                    && ks[b] != usize::MAX
                    && g.is_none_or(|g| ((g[ks[a]] - g[ks[b]]).abs() as f64) <= tau)
                {
                    let (ra, rb) = (root(&mut uf, a), root(&mut uf, b));
                    if ra != rb {
                        uf[ra.max(rb)] = ra.min(rb);
                    }
                }
            }
            let mut label = [NONE; 4];
            for m in 0..4 {
                if ks[m] == usize::MAX {
                    continue;
                }
                let r = root(&mut uf, m);
                if label[r] == NONE {
                    label[r] = cpos.len() as u32;
                    cpos.push((bx as u32, by as u32));
                }
                fine.parent[ks[m]] = label[r];
            }
        }
    }
    // Pass 2: the sparsity, node by node (a node's cells all lie in its block).
    let nc = cpos.len();
    let mut ptr = Vec::with_capacity(nc + 1);
    ptr.push(0u32);
    let mut col: Vec<u32> = Vec::with_capacity(nc * 5);
    for c in 0..nc {
        let (bx, by) = (cpos[c].0 as usize, cpos[c].1 as usize);
        let row0 = col.len();
        for (dx, dy) in [(0, 0), (1, 0), (0, 1), (1, 1)] {
            let (x, y) = (2 * bx + dx, 2 * by + dy);
            if x >= pw || y >= ph {
                continue;
            }
            let k = y * pw + x;
            if fine.parent[k] as usize != c {
                continue;
            }
            for (d, nb) in [k + 1, k - 1, k + pw, k - pw].into_iter().enumerate() {
                let pj = fine.parent[nb];
                fine.tgt[k][d] = if pj == NONE {
                    T_NONE
                } else {
                    match link_target(pj, c, &mut col, row0) {
                        DIAG => T_DIAG,
                        // A node has at most 4 cells with 4 links each, so at most 16 entries.
                        e => u8::try_from(e as usize - row0).expect("short row"),
                    }
                };
            }
        }
        ptr.push(col.len() as u32);
    }
    Level1 { ptr, col, cpos }
}

/// Level 1's structure as [`level_one`] returns it.
struct Level1 {
    ptr: Vec<u32>,
    col: Vec<u32>,
    cpos: Vec<(u32, u32)>,
}

/// The fine level's and level 1's structure (which cells and links go where), before any
/// number: the part of a hierarchy's build that [`Hierarchy::structure`] can compute while
/// the guess is still being computed.
pub struct Structure {
    fine: Fine,
    level1: Option<Level1>,
    tau: f64,
}

impl Structure {
    /// Whether two structures aggregate the same way (same parents, link targets, level-1
    /// rows); for checking the solver's early structure in debug builds.
    pub fn same_as(&self, other: &Structure) -> bool {
        let l1 = |s: &Structure| {
            s.level1
                .as_ref()
                .map(|l| (l.ptr.clone(), l.col.clone(), l.cpos.clone()))
        };
        self.fine.parent == other.fine.parent
            && self.fine.tgt == other.fine.tgt
            && self.fine.spans == other.fine.spans
            && l1(self) == l1(other)
    }
}

/// The coarse levels below level 1 (`graph`, whose `g` is set): aggregation and sparsity
/// level by level until a level is small enough for the banded LU or coarsening stalls.
/// Returns every level from level 1 on (their `parent` and `tgt` set, no numbers) and the
/// coarsest level's RCM numbering when it is solved by LU.
fn coarse_levels(
    mut graph: Graph,
    mut cpos: Vec<(u32, u32)>,
    tau: f64,
) -> (Vec<Graph>, Option<Vec<u32>>) {
    let mut graphs = Vec::new();
    let dense_perm;
    loop {
        // The numbering of the level that ends the coarsening is kept (computed once).
        let perm = direct_perm(&graph);
        if perm.is_some() {
            dense_perm = perm;
            break;
        }
        let gr = &graph;
        let links = |i: usize, out: &mut Vec<u32>| {
            out.extend_from_slice(&gr.col[gr.ptr[i] as usize..gr.ptr[i + 1] as usize]);
        };
        let (parent, pos2) = aggregate(&cpos, &gr.g, tau, &links);
        if pos2.len() * 10 > gr.n() * 9 {
            dense_perm = None;
            break; // coarsening stalled (aggregates would span more than tau)
        }
        let (ptr, col, tgt) = galerkin_pattern(
            &parent,
            pos2.len(),
            &links,
            &|i| gr.ptr[i] as usize,
            gr.col.len(),
        );
        let mut coarse = empty_graph(ptr, col);
        coarse_g(&parent, |i| gr.g[i], &mut coarse.g);
        graph.tgt = tgt;
        // Every parent is a node of the next level (`Graph::parent`'s invariant, relied
        // on by the unchecked restriction and correction of `cycle`).
        assert!(parent.iter().all(|&p| (p as usize) < pos2.len()));
        graph.parent = parent;
        graphs.push(graph);
        graph = coarse;
        cpos = pos2;
    }
    graphs.push(graph);
    (graphs, dense_perm)
}

/// Fine weights from g: one exp per link, w_ij = ¼ e^(g_i - g_j) (eq. 5.5 in ψ = e^-g Ψ),
/// zero where either cell is not in the domain (g infinite), stored by its west or south cell
/// (w_ji = 1 / (16 w_ij) is implied, see [`rev`]).
fn fine_weights(f: &mut Fine, g: &[f32]) {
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

/// Where a link from coarse node `c` to a member of coarse node `pj` adds: [`DIAG`] inside
/// `c`, else the entry of `pj` in `c`'s row (which starts at `row0` of `col`), appended if new.
fn link_target(pj: u32, c: usize, col: &mut Vec<u32>, row0: usize) -> u32 {
    if pj as usize == c {
        DIAG
    } else if let Some(e) = col[row0..].iter().position(|&x| x == pj) {
        (row0 + e) as u32
    } else {
        col.push(pj);
        (col.len() - 1) as u32
    }
}

/// The sparsity of a coarse level from its members' links: row pointers and columns, and for
/// every link (`links(i, out)` gives node i's neighbour list in entry order) its target entry.
fn galerkin_pattern(
    parent: &[u32],
    nc: usize,
    links: &dyn Fn(usize, &mut Vec<u32>),
    offset: &dyn Fn(usize) -> usize,
    n_links: usize,
) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
    let n_fine = parent.len();
    // Members of each coarse node.
    let mut mstart = vec![0u32; nc + 1];
    for &p in parent {
        mstart[p as usize + 1] += 1;
    }
    for c in 0..nc {
        mstart[c + 1] += mstart[c];
    }
    let mut mfill = mstart.clone();
    let mut members = vec![0u32; n_fine];
    for (i, &p) in parent.iter().enumerate() {
        members[mfill[p as usize] as usize] = i as u32;
        mfill[p as usize] += 1;
    }
    let mut ptr = Vec::with_capacity(nc + 1);
    ptr.push(0u32);
    let mut col: Vec<u32> = Vec::with_capacity(nc * 5);
    let mut tgt: Vec<u32> = vec![NONE; n_links];
    let mut nbuf = Vec::with_capacity(8);
    for c in 0..nc {
        let row0 = col.len();
        for &i in &members[mstart[c] as usize..mstart[c + 1] as usize] {
            let i = i as usize;
            nbuf.clear();
            links(i, &mut nbuf);
            let o = offset(i);
            for (d, &j) in nbuf.iter().enumerate() {
                tgt[o + d] = if j == NONE {
                    NONE
                } else {
                    link_target(parent[j as usize], c, &mut col, row0)
                };
            }
        }
        ptr.push(col.len() as u32);
    }
    (ptr, col, tgt)
}

fn empty_graph(ptr: Vec<u32>, col: Vec<u32>) -> Graph {
    let nc = ptr.len() - 1;
    let nnz = col.len();
    let (mut ahead, mut behind) = (0usize, 0usize);
    for i in 0..nc {
        for &c in &col[ptr[i] as usize..ptr[i + 1] as usize] {
            ahead = ahead.max((c as usize).saturating_sub(i));
            behind = behind.max(i.saturating_sub(c as usize));
        }
    }
    Graph {
        ptr,
        col,
        val: vec![0.0; nnz],
        diag: vec![0.0; nc],
        inv_diag: vec![0.0; nc],
        g: vec![0.0; nc],
        parent: Vec::new(),
        rw: Vec::new(),
        tgt: Vec::new(),
        x: vec![0.0; nc],
        f: vec![0.0; nc],
        ahead,
        behind,
    }
}

/// Mean g of each coarse node's members.
fn coarse_g(parent: &[u32], g_fine: impl Fn(usize) -> f64, gc: &mut [f64]) {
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

/// The piecewise-constant prolongation in Ψ: every cell with a level-1 parent gets
/// `alpha` times its parent's correction.
fn prolong(p: &mut [f32], parents: &[u32], x: &[f64], alpha: f64) {
    for (p, &par) in p.iter_mut().zip(parents) {
        if par != NONE {
            *p += (alpha * x[par as usize]) as f32;
        }
    }
}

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

/// The rows of a fold owned by one thread: its spans, and g and the fine weights (colour-major,
/// `w[2 c + d]`) from padded row `row0` on.
struct FoldPart<'a, 'b> {
    spans: &'a [(u32, u32, u32)],
    row0: usize,
    g: &'b mut [f32],
    w: Vec<&'b mut [f32]>,
}

/// Cells per block of the fold's vectorised ln Ψ.
const FOLD_BLOCK: usize = 32;

/// The fold of [`Hierarchy::fold`] on the rows of `part`: g_i -= ln Ψ_i and w_ij *= Ψ_j / Ψ_i
/// (Ψ read only; cells with Ψ <= 0 count as Ψ = 1), for the east and north link each cell
/// stores (the reverse weights follow: w_ji Ψ_i / Ψ_j = 1 / (16 w_ij Ψ_j / Ψ_i)).
fn fold_rows(pw: usize, hw: usize, psi: &Field, part: FoldPart) {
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

/// The level-1 numbers owned by a range of block rows: slices of level 1's g, diagonal and
/// entries starting at node `node0` / entry `entry0`, and of the fine restriction weights
/// starting at the range's first padded row.
struct L1Part<'a> {
    by: (usize, usize),
    node0: usize,
    entry0: usize,
    g: &'a mut [f64],
    diag: &'a mut [f64],
    val: &'a mut [f32],
    rw: [&'a mut [f32]; 2],
    cnt: &'a mut [u32],
}

/// Level 1's mean g, diagonal and entries and the fine restriction weights for the block rows
/// of `part` (the Galerkin product of the module doc, `M_c[I,J] = Σ e^(2(g_I - g_i)) M_ij`).
fn level_one_numbers(f: &Fine, ptr: &[u32], g: &[f32], part: L1Part) {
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
fn deeper_numbers(graphs: &mut [Graph], dense: &mut Option<Banded>, perm: Option<&[u32]>) {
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
    fn pin_goal(&self, psi: &mut Field) {
        let (c, m) = self.fine.at(self.fine.goal_k);
        psi.c[c][m] = 1.0;
    }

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
    fn residual(&mut self, psi: &Field, restrict: bool, only: Option<usize>) -> f64 {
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
    fn smooth_and_residual(&mut self, psi: &mut Field, sweeps: u32, omega: f64) -> f64 {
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
fn smooth_pass(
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

impl Hierarchy {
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

#[cfg(test)]
mod tests {
    use super::*;

    /// A small office floor's padded grid: (padded width, padded cells, free cells as
    /// (column, row, padded index)).
    fn office_grid() -> (usize, usize, Vec<(usize, usize, usize)>) {
        let cs =
            crate::cspace::ConfigSpace::build(&crate::synthetic::office(200, 160, 5), 0.2, true);
        let (w, h) = (cs.width() as usize, cs.height() as usize);
        let pw = w + 2;
        let free = (0..h)
            .flat_map(|j| (0..w).map(move |i| (i, j)))
            .filter(|&(i, j)| cs.is_free(i as i64, j as i64))
            .map(|(i, j)| (i, j, (j + 1) * pw + i + 1))
            .collect();
        (pw, pw * (h + 2), free)
    }

    /// The banded LU restricted to the envelope gives the factors and solutions of the whole
    /// band to the bit, on matrices whose rows start and end anywhere inside the band (and
    /// one row with no off-diagonal entry), for band widths around the solve's 4-term chunks.
    #[test]
    fn envelope_lu_matches_the_whole_band_to_the_bit() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut next = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            seed
        };
        for (n, b) in [(1, 0), (7, 3), (40, 4), (61, 9), (200, 17), (300, 39)] {
            let wdt = 2 * b + 1;
            // A structurally symmetric matrix: row i reaches back to column start[i] (a
            // random point of the band), the mirror entries likewise; diagonally dominant.
            let mut band = vec![0.0f64; n * wdt];
            for i in 0..n {
                let lo = i.saturating_sub(b);
                let start = if i == n / 2 {
                    i
                } else {
                    lo + (next() as usize) % (i - lo + 1)
                };
                for j in start..i {
                    if next() % 3 != 0 || j == start {
                        let v = -((next() % 1000) as f64) / 1000.0 - 0.01;
                        band[i * wdt + j + b - i] = v;
                        band[j * wdt + i + b - j] = v * 0.9;
                    }
                }
            }
            for i in 0..n {
                let off: f64 = band[i * wdt..(i + 1) * wdt].iter().map(|v| v.abs()).sum();
                band[i * wdt + b] = off + 1.0;
            }
            let full = Envelope {
                first: (0..n).map(|i| i.saturating_sub(b) as u32).collect(),
                rows: (0..n).map(|k| (k + b).min(n - 1) as u32).collect(),
                cols: (0..n).map(|k| (k + b).min(n - 1) as u32).collect(),
            };
            let env = Envelope::default().of(&band, n, b);
            let (mut a, mut c) = (band.clone(), band.clone());
            eliminate(&mut a, n, b, &env);
            eliminate(&mut c, n, b, &full);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&a), bits(&c), "factors, n {n} b {b}");
            let f: Vec<f64> = (0..n)
                .map(|_| (next() % 2000) as f64 / 1000.0 - 1.0)
                .collect();
            let solve = |lu: Vec<f64>, env: Envelope| {
                let mut m = Banded {
                    n,
                    b,
                    lu,
                    perm: (0..n as u32).collect(),
                    y: Vec::new(),
                    env,
                };
                let mut x = vec![0.0; n];
                m.solve(&f, &mut x);
                x
            };
            let (xa, xc) = (solve(a, env), solve(c, full));
            assert_eq!(bits(&xa), bits(&xc), "solution, n {n} b {b}");
            // And it is a solution: A x = f to rounding.
            for i in 0..n {
                let lo = i.saturating_sub(b);
                let hi = (i + b + 1).min(n);
                let ax: f64 = (lo..hi).map(|j| band[i * wdt + j + b - i] * xa[j]).sum();
                assert!((ax - f[i]).abs() < 1e-9, "row {i}: {ax} against {}", f[i]);
            }
        }
    }

    /// The vectorisable `ln_f32` is within 2 ulp (f32) of the exact logarithm, from
    /// subnormals to 1e30, and relatively as accurate next to 1.
    #[test]
    fn ln_f32_is_within_two_ulp() {
        let mut worst = 0.0f64;
        let mut check = |x: f32| {
            let exact = (x as f64).ln();
            let got = ln_f32(x) as f64;
            let ulp = ((exact as f32).abs() as f64 * f32::EPSILON as f64).max(f64::MIN_POSITIVE);
            worst = worst.max((got - exact).abs() / ulp);
        };
        // Every 997th f32 bit pattern from the smallest subnormal to 1e30.
        let mut b = 1u32;
        while f32::from_bits(b) < 1e30 {
            check(f32::from_bits(b));
            b += 997;
        }
        for i in 1..100_000 {
            check(1.0 + i as f32 * 1e-7);
            check(1.0 - i as f32 * 1e-7);
        }
        assert!(worst <= 2.0, "worst error {worst} ulp");
    }

    /// The vectorisable `exp_f32` is within 2 ulp (f32) of the exact exponential over the
    /// callers' range [-80, 80] (every 61st f32 bit pattern, both signs) and exact at 0.
    #[test]
    fn exp_f32_is_within_two_ulp() {
        let mut worst = 0.0f64;
        let mut check = |x: f32| {
            let exact = (x as f64).exp();
            let got = exp_f32(x) as f64;
            let ulp = (exact as f32) as f64 * f32::EPSILON as f64;
            worst = worst.max((got - exact).abs() / ulp);
        };
        let mut b = 0u32;
        while f32::from_bits(b) <= 80.0 {
            check(f32::from_bits(b));
            check(-f32::from_bits(b));
            b += 61;
        }
        check(80.0);
        check(-80.0);
        assert!(worst <= 2.0, "worst error {worst} ulp");
        assert_eq!(exp_f32(0.0), 1.0);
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
}
