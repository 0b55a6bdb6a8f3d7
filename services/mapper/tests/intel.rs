//! The map built from the Intel Research Lab corrected log (`tests/data/intel-corrected.log.gz`).

use shared_types::map::GridMap;
use std::path::Path;
use wheelchair_mapper::build::{build_from_log, endpoint_hit_fraction};
use wheelchair_mapper::MapperConfig;

const LOG: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/data/intel-corrected.log.gz"
);

#[test]
fn intel_map_walls_hold_at_least_90_percent_of_the_beam_endpoints() {
    let (mapper, records) = build_from_log(Path::new(LOG), &MapperConfig::default()).unwrap();
    assert_eq!(records.len(), 910);
    let map = mapper.map().view();
    let (on, total) = endpoint_hit_fraction(map, &records);
    let frac = on as f64 / total as f64;
    eprintln!(
        "intel: {} x {} cells, {on} of {total} endpoints on occupied cells ({:.1}%)",
        map.width,
        map.height,
        100.0 * frac
    );
    // Issue 6: at least 90% of the scans' beam endpoints on cells the map marks occupied.
    assert!(
        frac >= 0.90,
        "only {:.1}% of endpoints on occupied cells",
        100.0 * frac
    );
    // Thin walls: in a wall t cells thick a fraction 2/t of its occupied cells lie on its
    // surface (a 4-neighbour not occupied). Measured 57% (mean thickness ~3.5 cells, 0.17 m:
    // the corrected poses scatter the endpoints by a few cm); require >= 50%, walls at most
    // 4 cells (0.2 m) thick on average. The occupied lobe (2 sigma, 3% of range) is what lifts
    // the endpoint fraction above 90%: without it 68% of endpoints hit and 97% are surface.
    let occ = |i: i64, j: i64| {
        i >= 0
            && j >= 0
            && i < map.width as i64
            && j < map.height as i64
            && GridMap::is_occupied_value(map.get(i as u32, j as u32))
    };
    let (mut occupied, mut surface) = (0usize, 0usize);
    for j in 0..map.height as i64 {
        for i in 0..map.width as i64 {
            if occ(i, j) {
                occupied += 1;
                if !(occ(i - 1, j) && occ(i + 1, j) && occ(i, j - 1) && occ(i, j + 1)) {
                    surface += 1;
                }
            }
        }
    }
    let thin = surface as f64 / occupied as f64;
    eprintln!(
        "intel: {occupied} occupied cells, {:.1}% on a wall surface",
        100.0 * thin
    );
    assert!(
        thin >= 0.5,
        "walls are thick: only {:.1}% of occupied cells on a surface",
        100.0 * thin
    );
}
