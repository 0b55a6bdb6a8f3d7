//! Times building the likelihood field from a large grid (the mapper's grid topic case):
//! `cargo run --release --example field_time [W H]`. Prints the distance transform alone and
//! the whole `MapField::new` (+ `Localizer::set_map`).

use shared_types::map::GridMap;
use std::time::Instant;
use wheelchair_localizer::measurement::MapField;
use wheelchair_localizer::{Localizer, LocalizerConfig};

fn main() {
    let args: Vec<u32> = std::env::args()
        .skip(1)
        .filter_map(|a| a.parse().ok())
        .collect();
    let (w, h) = (
        *args.first().unwrap_or(&1200),
        *args.get(1).unwrap_or(&1000),
    );
    // A mostly unknown grid with mapped rooms, like a mapper's grid early on.
    let mut m = GridMap::unknown(w, h, 0.05, 0.0, 0.0);
    for j in 100..h.min(600) {
        for i in 100..w.min(700) {
            let wall = i % 80 == 0 || j % 60 == 0;
            let k = m.index(i, j);
            m.cells[k] = if wall { 254 } else { 0 };
        }
    }
    let t = Instant::now();
    let d = shared_types::geometry::obstacle_distance_m(&m);
    println!(
        "obstacle_distance_m {w}x{h}: {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    std::hint::black_box(d);
    let cfg = LocalizerConfig::default();
    let t = Instant::now();
    let f = MapField::new(m.clone(), cfg.measurement_params()).unwrap();
    println!("MapField::new: {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
    std::hint::black_box(f);
    let mut loc = Localizer::new(&cfg);
    let t = Instant::now();
    loc.set_map(m.clone()).unwrap();
    println!(
        "set_map (first, global init): {:.1} ms",
        t.elapsed().as_secs_f64() * 1e3
    );
    let t = Instant::now();
    loc.set_map(m).unwrap();
    println!("set_map (again): {:.1} ms", t.elapsed().as_secs_f64() * 1e3);
}
