//! Synthetic maps for tests and benchmarks: a long straight corridor, a seeded maze, and a
//! seeded office floor (rooms off corridors, doors, furniture). All at 5 cm cells, values 0
//! (free) and 254 (occupied), origin (0, 0).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use shared_types::map::GridMap;
use shared_types::msg::CELL_MAX;

use crate::cspace::ConfigSpace;

/// Cell edge of every synthetic map, metres.
pub const RESOLUTION: f64 = 0.05;

fn filled(w: u32, h: u32, v: u8) -> GridMap {
    let mut m = GridMap::unknown(w, h, RESOLUTION, 0.0, 0.0);
    m.cells.fill(v);
    m
}

fn fill_rect(m: &mut GridMap, i0: u32, j0: u32, i1: u32, j1: u32, v: u8) {
    for j in j0..j1.min(m.height) {
        for i in i0..i1.min(m.width) {
            let k = m.index(i, j);
            m.cells[k] = v;
        }
    }
}

/// A straight corridor `length` cells long and `width` free cells wide, walled on all sides
/// (walls 2 cells thick). The free interior spans columns 2..2+length and rows 2..2+width.
pub fn corridor(length: u32, width: u32) -> GridMap {
    let mut m = filled(length + 4, width + 4, CELL_MAX);
    fill_rect(&mut m, 2, 2, 2 + length, 2 + width, 0);
    m
}

/// A perfect maze (recursive backtracker, seeded) of `nx` x `ny` maze cells, each a square
/// passage of `passage` cells with walls `wall` cells thick. Passage (a, b) spans columns
/// `wall + a * (passage + wall)` onward.
pub fn maze(nx: u32, ny: u32, passage: u32, wall: u32, seed: u64) -> GridMap {
    let pitch = passage + wall;
    let mut m = filled(nx * pitch + wall, ny * pitch + wall, CELL_MAX);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut visited = vec![false; (nx * ny) as usize];
    let mut stack = vec![(0u32, 0u32)];
    visited[0] = true;
    let open = |m: &mut GridMap, a: u32, b: u32| {
        let (i0, j0) = (wall + a * pitch, wall + b * pitch);
        fill_rect(m, i0, j0, i0 + passage, j0 + passage, 0);
    };
    open(&mut m, 0, 0);
    while let Some(&(a, b)) = stack.last() {
        let mut next = Vec::new();
        if a > 0 && !visited[(b * nx + a - 1) as usize] {
            next.push((a - 1, b));
        }
        if a + 1 < nx && !visited[(b * nx + a + 1) as usize] {
            next.push((a + 1, b));
        }
        if b > 0 && !visited[((b - 1) * nx + a) as usize] {
            next.push((a, b - 1));
        }
        if b + 1 < ny && !visited[((b + 1) * nx + a) as usize] {
            next.push((a, b + 1));
        }
        if next.is_empty() {
            stack.pop();
            continue;
        }
        let (c, d) = next[rng.random_range(0..next.len())];
        visited[(d * nx + c) as usize] = true;
        open(&mut m, c, d);
        // Knock out the wall between (a, b) and (c, d).
        let (i0, j0) = (wall + a.min(c) * pitch, wall + b.min(d) * pitch);
        if a != c {
            fill_rect(&mut m, i0 + passage, j0, i0 + pitch, j0 + passage, 0);
        } else {
            fill_rect(&mut m, i0, j0 + passage, i0 + passage, j0 + pitch, 0);
        }
        stack.push((c, d));
    }
    m
}

/// Centre (world metres) of maze cell `(a, b)` of a [`maze`] with these dimensions.
pub fn maze_cell_centre(a: u32, b: u32, passage: u32, wall: u32) -> [f64; 2] {
    let pitch = (passage + wall) as f64;
    [
        (wall as f64 + a as f64 * pitch + passage as f64 / 2.0) * RESOLUTION,
        (wall as f64 + b as f64 * pitch + passage as f64 / 2.0) * RESOLUTION,
    ]
}

/// An office floor of `w` x `h` cells: a 2 m corridor every other row of rooms, rooms of about
/// 6 m x 5 m with 1 m doors onto the corridor (and between back-to-back rooms), 0.1 m walls,
/// and a few seeded furniture blocks in every room.
pub fn office(w: u32, h: u32, seed: u64) -> GridMap {
    let mut m = filled(w, h, 0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let wall = 2u32;
    // Outer walls.
    fill_rect(&mut m, 0, 0, w, wall, CELL_MAX);
    fill_rect(&mut m, 0, h - wall, w, h, CELL_MAX);
    fill_rect(&mut m, 0, 0, wall, h, CELL_MAX);
    fill_rect(&mut m, w - wall, 0, w, h, CELL_MAX);
    let (room_w, room_h, corridor) = (120u32, 100u32, 40u32);
    // Bands: room row, corridor, room row, room row, corridor, ...
    let mut j = wall;
    let mut band = 0;
    while j + room_h < h - wall {
        let is_corridor = band % 3 == 1;
        if is_corridor {
            j += corridor;
            // Wall between this corridor and the next room row.
            fill_rect(&mut m, 0, j, w, j + wall, CELL_MAX);
            j += wall;
        } else {
            let top = j + room_h;
            // Room partitions and the wall at the top of the band.
            fill_rect(&mut m, 0, top, w, top + wall, CELL_MAX);
            let mut i = wall;
            while i < w - wall {
                let right = (i + room_w).min(w - wall);
                fill_rect(&mut m, right, j, right + wall, top, CELL_MAX);
                // Door to the corridor side (above for band 0 mod 3, below for band 2 mod 3).
                let door_row = if band % 3 == 0 {
                    top
                } else {
                    j.saturating_sub(wall)
                };
                let d0 = i + rng.random_range(10..room_w.saturating_sub(30).max(11));
                fill_rect(
                    &mut m,
                    d0,
                    door_row,
                    (d0 + 20).min(right),
                    door_row + wall,
                    0,
                );
                // Rooms of the second row of a pair also open into the room behind them, so
                // every pair of room rows (and the whole floor) is connected.
                if band % 3 == 2 {
                    let d1 = i + rng.random_range(10..room_w.saturating_sub(30).max(11));
                    fill_rect(&mut m, d1, top, (d1 + 20).min(right), top + wall, 0);
                }
                // Furniture: two or three blocks away from the door wall.
                for _ in 0..rng.random_range(2..4) {
                    let (bw, bh) = (rng.random_range(10..30), rng.random_range(10..25));
                    let bi = i + rng.random_range(15..room_w.saturating_sub(bw + 15).max(16));
                    let bj = j + rng.random_range(25..room_h.saturating_sub(bh + 25).max(26));
                    fill_rect(
                        &mut m,
                        bi,
                        bj,
                        (bi + bw).min(right),
                        (bj + bh).min(top),
                        CELL_MAX,
                    );
                }
                i = right + wall;
            }
            j = top + wall;
        }
        band += 1;
    }
    m
}

/// The benchmark's office floor of `w` x `h` cells (seed 3, dilated by the 0.20 m robot
/// radius, unknown cells blocked) with its goal ([`office_goal`]): what the `harmonic_solve`
/// bench and the profiling examples solve, in one place so they solve the same problem.
pub fn benchmark_office(w: u32, h: u32) -> (ConfigSpace, (u32, u32)) {
    let cs = ConfigSpace::build(&office(w, h, 3), 0.20, true);
    let goal = office_goal(&cs);
    (cs, goal)
}

/// The goal the benchmark and the examples use on an [`office`] floor: the most open free cell
/// of the 100 x 100-cell square 20 cells in from the top right corner (the far end of the
/// floor from a start near the origin).
pub fn office_goal(cs: &ConfigSpace) -> (u32, u32) {
    let (w, h) = (cs.width(), cs.height());
    let mut best = (0, 0);
    let mut c_best = 0.0;
    for j in h.saturating_sub(120)..h.saturating_sub(20) {
        for i in w.saturating_sub(120)..w.saturating_sub(20) {
            let c = cs.clearance_cells[cs.grid.index(i, j)];
            if cs.is_free(i as i64, j as i64) && c > c_best {
                c_best = c;
                best = (i, j);
            }
        }
    }
    best
}
