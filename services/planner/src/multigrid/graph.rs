//! A coarse level as a graph in compressed rows, with its Gauss-Seidel relaxation and the
//! links into the next coarser level.

/// One coarse level: `d_I x_I - Σ_J a_IJ x_J = f_I` in compressed rows, plus how its own
/// entries map into the next coarser level.
pub(super) struct Graph {
    pub(super) ptr: Vec<u32>,
    pub(super) col: Vec<u32>,
    /// Off-diagonal entries a_IJ, in f32: they are local ratios of order one (module doc), so
    /// f32 keeps them to 6e-8 relative, and the coarse passes stream half the bytes per
    /// entry (products and sums stay in f64).
    pub(super) val: Vec<f32>,
    pub(super) diag: Vec<f64>,
    pub(super) inv_diag: Vec<f64>,
    pub(super) g: Vec<f64>,
    /// Node of the next coarser level (empty on the coarsest); always < the next level's n.
    pub(super) parent: Vec<u32>,
    /// Restriction weight to the parent, e^(2(g_parent - g_self)) (aggregates span at most
    /// `tau` nats, so it is of order one and f32 is ample).
    pub(super) rw: Vec<f32>,
    /// Entry of the next level each of this level's off-diagonal entries adds to (or DIAG).
    pub(super) tgt: Vec<u32>,
    pub(super) x: Vec<f64>,
    pub(super) f: Vec<f64>,
    /// Largest `col - i` over the entries of row i (0 if none): a forward sweep has given
    /// node i's neighbours their new values once it has passed node i + `ahead`.
    pub(super) ahead: usize,
    /// Largest `i - col` likewise: a backward sweep at node i reads nodes down to i - `behind`.
    pub(super) behind: usize,
}

impl Graph {
    pub(super) fn n(&self) -> usize {
        self.diag.len()
    }

    /// Checks the invariants that [`Self::relax`] relies on.
    pub(super) fn check(&self) {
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
    pub(super) unsafe fn relax(&mut self, i: usize) {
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
    pub(super) unsafe fn residual_at(&self, i: usize) -> f64 {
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

    pub(super) fn gauss_seidel(&mut self, forward: bool) {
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

pub(super) fn empty_graph(ptr: Vec<u32>, col: Vec<u32>) -> Graph {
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
