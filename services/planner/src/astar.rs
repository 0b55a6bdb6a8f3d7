//! A* shortest paths on the same configuration space, for comparison only: the harmonic planner
//! trades some length for clearance, and this gives the length it is compared against.
//!
//! 8-connected with the octile heuristic (admissible and consistent, so the result is optimal on
//! the cell graph); a diagonal move needs both orthogonal cells free, so it never cuts a corner
//! and reaches exactly the 4-connected component the harmonic field lives on.

use crate::cspace::ConfigSpace;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// Shortest cell path from `start` to `goal` as cell-centre world points, or `None` when the
/// goal is not reachable (or either end is blocked).
pub fn shortest_path(
    cs: &ConfigSpace,
    start: (u32, u32),
    goal: (u32, u32),
) -> Option<Vec<[f64; 2]>> {
    let (w, h) = (cs.width() as i64, cs.height() as i64);
    let (si, sj) = (start.0 as i64, start.1 as i64);
    let (gi, gj) = (goal.0 as i64, goal.1 as i64);
    if !cs.is_free(si, sj) || !cs.is_free(gi, gj) {
        return None;
    }
    let n = (w * h) as usize;
    let idx = |i: i64, j: i64| (j * w + i) as usize;
    let heuristic = |i: i64, j: i64| {
        let (dx, dy) = ((i - gi).abs() as f64, (j - gj).abs() as f64);
        dx.max(dy) + (std::f64::consts::SQRT_2 - 1.0) * dx.min(dy)
    };
    let mut cost = vec![f64::INFINITY; n];
    let mut parent = vec![u32::MAX; n];
    let mut closed = vec![false; n];
    let mut heap = BinaryHeap::new();
    cost[idx(si, sj)] = 0.0;
    heap.push(Reverse((heuristic(si, sj).to_bits(), idx(si, sj) as u32)));
    while let Some(Reverse((_, k))) = heap.pop() {
        let k = k as usize;
        if closed[k] {
            continue;
        }
        closed[k] = true;
        let (i, j) = ((k as i64) % w, (k as i64) / w);
        if (i, j) == (gi, gj) {
            let mut cells = vec![k];
            let mut c = k;
            while c != idx(si, sj) {
                c = parent[c] as usize;
                cells.push(c);
            }
            cells.reverse();
            return Some(
                cells
                    .into_iter()
                    .map(|c| {
                        let (x, y) = cs
                            .grid
                            .center_of((c as i64 % w) as u32, (c as i64 / w) as u32);
                        [x, y]
                    })
                    .collect(),
            );
        }
        for dj in -1i64..=1 {
            for di in -1i64..=1 {
                if (di, dj) == (0, 0) {
                    continue;
                }
                let (ni, nj) = (i + di, j + dj);
                if !cs.is_free(ni, nj) {
                    continue;
                }
                let diagonal = di != 0 && dj != 0;
                if diagonal && !(cs.is_free(i + di, j) && cs.is_free(i, j + dj)) {
                    continue;
                }
                let nk = idx(ni, nj);
                if closed[nk] {
                    continue;
                }
                let step = if diagonal {
                    std::f64::consts::SQRT_2
                } else {
                    1.0
                };
                let c = cost[k] + step;
                if c < cost[nk] {
                    cost[nk] = c;
                    parent[nk] = k as u32;
                    heap.push(Reverse(((c + heuristic(ni, nj)).to_bits(), nk as u32)));
                }
            }
        }
    }
    None
}
