//! Which node goes where: level 1 straight from the fine grid, the deeper levels by the
//! generic aggregation of a graph, and the Galerkin sparsity of every level (which entry each
//! link adds to). Computed once per solve; the numbers on it are [`super::galerkin`]'s.

use super::banded::direct_perm;
use super::field::{Fine, T_DIAG, T_NONE};
use super::galerkin::coarse_g;
use super::graph::{empty_graph, Graph};
use super::{DIAG, NONE};

/// Aggregation of one level: parent of each node, the number of coarse nodes, and each coarse
/// node's block position. `nbs(i, out)` lists node i's neighbours.
pub(super) fn aggregate(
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
///
/// [`Hierarchy::structure`]: super::Hierarchy::structure
pub(super) fn level_one(fine: &mut Fine, unknown: &[bool], g: Option<&[f32]>, tau: f64) -> Level1 {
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
pub(super) struct Level1 {
    pub(super) ptr: Vec<u32>,
    pub(super) col: Vec<u32>,
    pub(super) cpos: Vec<(u32, u32)>,
}

/// The fine level's and level 1's structure (which cells and links go where), before any
/// number: the part of a hierarchy's build that [`Hierarchy::structure`] can compute while
/// the guess is still being computed.
///
/// [`Hierarchy::structure`]: super::Hierarchy::structure
pub struct Structure {
    pub(super) fine: Fine,
    pub(super) level1: Option<Level1>,
    pub(super) tau: f64,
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
pub(super) fn coarse_levels(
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
pub(super) fn galerkin_pattern(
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
