//! The red-black storage of the fine level: Ψ split by colour ([`Field`]), the views of its
//! rows that one pass owns, and the fine level's weights, parents and link targets in the
//! same split layout.

use super::graph::Graph;
#[cfg(test)]
use super::DIAG;
use super::NONE;

/// [`Fine::tgt`]'s "no link" (towards a cell that is not an unknown).
pub(super) const T_NONE: u8 = u8::MAX;
/// [`Fine::tgt`]'s [`DIAG`](super::DIAG).
pub(super) const T_DIAG: u8 = u8::MAX - 1;

/// Ψ on the fine level, in f32 and split by red-black colour: padded cell k = j pw + i has
/// colour c = (i + j) mod 2 and lives at `c[c][j hw + i / 2]` (hw = ⌈pw / 2⌉). All the
/// neighbours of a cell have the other colour, and along a row the cells of one colour are
/// contiguous, so a colour's half-sweep of a row is a unit-stride loop over five arrays that
/// the compiler vectorises. f32 is ample: Ψ is of order one (the guess carries the dynamic
/// range) and its rounding, 6e-8 relative, is far below the 1e-3 tolerance.
#[derive(Clone, Debug, PartialEq)]
pub struct Field {
    pub(super) c: [Vec<f32>; 2],
    pub(super) pw: usize,
    pub(super) hw: usize,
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
pub(super) struct Rows<'a> {
    pub(super) c: [&'a mut [f32]; 2],
    pub(super) base: usize,
}

impl<'a> Rows<'a> {
    /// Every row of `psi`.
    pub(super) fn all(psi: &'a mut Field) -> Self {
        let [a, b] = &mut psi.c;
        Rows { c: [a, b], base: 0 }
    }

    /// The rows of `psi` above padded row `row` and those from it on.
    pub(super) fn split(psi: &'a mut Field, row: usize) -> (Self, Self) {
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
    pub(super) fn get(&self) -> RowsRef<'_> {
        RowsRef {
            c: [&*self.c[0], &*self.c[1]],
            base: self.base,
        }
    }
}

/// [`Rows`] read only (for the residual).
pub(super) struct RowsRef<'a> {
    pub(super) c: [&'a [f32]; 2],
    pub(super) base: usize,
}

impl<'a> RowsRef<'a> {
    /// Every row of `psi`.
    pub(super) fn all(psi: &'a Field) -> Self {
        RowsRef {
            c: [&psi.c[0], &psi.c[1]],
            base: 0,
        }
    }
}

/// Level 1's right-hand side from node `base` on, as far as one pass owns it (see [`Rows`]).
pub(super) struct Rhs<'a> {
    pub(super) f: &'a mut [f64],
    pub(super) base: usize,
}

impl<'a> Rhs<'a> {
    /// All of level `c`'s right-hand side, zeroed for a new restriction, with its correction
    /// x zeroed too (the next visit of the level starts from zero).
    pub(super) fn cleared(c: &'a mut Graph) -> Self {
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
pub(super) fn colour_run(
    hw: usize,
    (j, a, b): (u32, u32, u32),
    c: usize,
) -> Option<(usize, usize, usize)> {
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
pub(super) fn rev(w: f32) -> f32 {
    if w > 0.0 {
        0.0625 / w
    } else {
        0.0
    }
}

/// The fine level: numbers in the red-black split layout of [`Field`], structure (spans,
/// parents, link targets) on the padded grid.
pub(super) struct Fine {
    pub(super) pw: usize,
    /// Split row length, ⌈pw / 2⌉.
    pub(super) hw: usize,
    /// `[east, north]` weights w_ij per colour, split layout, from each cell i to its east
    /// and north neighbour j; zero towards non-domain cells. Each link is stored once, by
    /// its west or south cell: the weight the other way is w_ji = 1 / (16 w_ij) (see
    /// [`rev`]), so the passes over the fine level stream 8 bytes of weights per cell
    /// instead of 16. The goal's own links are kept (its neighbours need their reverse; the
    /// goal itself is put back to Ψ = 1 after every half-sweep).
    pub(super) w: [[Vec<f32>; 2]; 2],
    /// Rows holding unknowns: (padded row, first, last padded column).
    pub(super) spans: Vec<(u32, u32, u32)>,
    pub(super) goal_k: usize,
    /// Coarse node of each padded cell, [`NONE`] where the cell is not an unknown.
    pub(super) parent: Vec<u32>,
    /// The same per colour in the split layout.
    pub(super) parent_split: [Vec<u32>; 2],
    /// Restriction weight of each cell to its parent, split layout (an f32 `exp`, so f32
    /// storage loses nothing).
    pub(super) rw: [Vec<f32>; 2],
    /// Coarse entry each of the four links of a cell adds to (DIAG, or NONE: no link).
    /// (Compact: [`T_NONE`], [`T_DIAG`] or the entry's offset in the parent's row, so the
    /// refreshes stream 4 bytes per cell instead of 16.)
    pub(super) tgt: Vec<[u8; 4]>,
    /// First level-1 node of each block row (pair of padded rows), plus the node count: level-1
    /// nodes are numbered block row by block row, so a range of block rows owns a contiguous
    /// range of nodes and of their entries.
    pub(super) block_start: Vec<u32>,
}

impl Fine {
    pub(super) fn new(pw: usize, n_pad: usize, spans: Vec<(u32, u32, u32)>, goal_k: usize) -> Self {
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
    pub(super) fn at(&self, k: usize) -> (usize, usize) {
        let (j, i) = (k / self.pw, k % self.pw);
        ((i + j) & 1, j * self.hw + i / 2)
    }

    /// The level-1 target of link `d` of padded cell `k` as [`NONE`], [`DIAG`] or an entry
    /// index (`ptr`: level 1's row pointers).
    #[cfg(test)]
    pub(super) fn target(&self, k: usize, d: usize, ptr: &[u32]) -> u32 {
        match self.tgt[k][d] {
            T_NONE => NONE,
            T_DIAG => DIAG,
            o => ptr[self.parent[k] as usize] + o as u32,
        }
    }

    /// `parent_split` from `parent`.
    pub(super) fn split_parents(&mut self) {
        let (pw, hw) = (self.pw, self.hw);
        for (j, row) in self.parent.chunks_exact(pw).enumerate() {
            for (i, &p) in row.iter().enumerate() {
                self.parent_split[(i + j) & 1][j * hw + i / 2] = p;
            }
        }
    }
}
