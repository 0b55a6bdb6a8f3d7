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
//!
//! The module is laid out by idea:
//!
//! * `hierarchy.rs` — [`Hierarchy`]: the build on a padded grid, the refresh for a new g, the
//!   fold of a solution into the guess, [`PhaseTimes`].
//! * `cycle.rs` — one multigrid step ([`Hierarchy::step`], [`CycleConfig`]): fused smoothing
//!   and residual, the recursive coarse cycle, the coarsest solve.
//! * `aggregation.rs` — which node goes where: level 1 from the fine grid, the deeper levels'
//!   aggregates and their Galerkin sparsity ([`Structure`]).
//! * `galerkin.rs` — the numbers on that structure: mean g, restriction weights, coarse
//!   operators, in block-row halves that two threads can own.
//! * `graph.rs` — a coarse level in compressed rows and its Gauss-Seidel relaxation.
//! * `banded.rs` — reverse Cuthill-McKee ordering and the banded LU of the coarsest level.
//! * `field.rs` — the red-black storage: Ψ ([`Field`]) and the fine level's weights, parents
//!   and link targets in the split layout, and the row views that passes own.
//! * `kernels.rs` — the fine level's per-row passes: half-sweeps, residual and restriction,
//!   fine weights, fold, prolongation (each with an AVX2 build of the same numbers).
//! * `schedule.rs` — two-thread scheduling: [`run_pair`] and the wavefront smoothing pass,
//!   cut in two halves of rows.
//! * `math.rs` — branch-free f32 `ln` and `exp` that vectorise.

// Index loops over several parallel arrays read more plainly than zipped iterators here.
#![allow(clippy::needless_range_loop)]

mod aggregation;
mod banded;
mod cycle;
mod field;
mod galerkin;
mod graph;
mod hierarchy;
mod kernels;
mod math;
mod schedule;
#[cfg(test)]
mod tests;

pub use aggregation::Structure;
pub use banded::DENSE_MAX;
pub use cycle::CycleConfig;
pub use field::Field;
pub use hierarchy::{Hierarchy, PhaseTimes};
pub use math::{exp_f32, ln_f32};
pub use schedule::run_pair;

/// "No coarse node": cells that are not unknowns (walls, the goal, cells outside the domain).
pub const NONE: u32 = u32::MAX;

/// Marks a fine link whose two ends fall in the same coarse node (it adds to the diagonal).
const DIAG: u32 = u32::MAX - 1;
