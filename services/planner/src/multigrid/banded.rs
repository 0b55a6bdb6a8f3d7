//! The exact solve of the coarsest level: the reverse Cuthill-McKee numbering that makes its
//! band narrow, the test of whether a level is cheap enough to factor, and the banded LU
//! (restricted to the envelope of the nonzeros) with its forward and back substitution.

use super::graph::Graph;

/// Whether a level is small enough to be the coarsest and solved exactly: banded LU costs
/// about n b² to factor (once per refresh) and 4 n b per solve, b the half bandwidth in
/// reverse Cuthill-McKee order.
/// Returns the reverse Cuthill-McKee numbering when it is (computed once per hierarchy: the
/// structure does not change on a refresh).
pub(super) fn direct_perm(g: &Graph) -> Option<Vec<u32>> {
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

/// A coarsest level this small is always solved exactly (banded LU).
pub const DENSE_MAX: usize = 250;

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
pub(super) struct Banded {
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
    pub(super) fn factor(g: &Graph, perm: &[u32], old: Option<Self>) -> Self {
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

    pub(super) fn solve(&mut self, f: &[f64], x: &mut [f64]) {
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

#[cfg(test)]
mod tests {
    use super::*;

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
}
