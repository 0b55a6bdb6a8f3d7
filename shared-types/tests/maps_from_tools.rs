//! A map saved by another tool (a PNG image with a block-style YAML: comments, a quoted image
//! name, block lists, an unknown key) loads cell for cell as the map_server PGM it was made from.

use shared_types::map::GridMap;
use std::path::Path;

fn maps() -> &'static Path {
    Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/maps"))
}

#[test]
fn the_png_small_house_with_a_block_yaml_is_the_pgm_small_house() {
    let pgm = GridMap::load_yaml(maps().join("small-house.yaml")).unwrap();
    let png = GridMap::load_yaml(maps().join("small-house-png.yaml")).unwrap();
    assert_eq!((png.width, png.height), (pgm.width, pgm.height));
    assert_eq!((png.origin_x, png.origin_y), (pgm.origin_x, pgm.origin_y));
    assert!((png.resolution - pgm.resolution).abs() < 1e-12);
    assert_eq!(
        png.cells, pgm.cells,
        "a cell differs between the PNG and the PGM map"
    );
    // Not a blank map: walls and floor both there.
    let walls = png
        .cells
        .iter()
        .filter(|&&c| GridMap::is_occupied_value(c))
        .count();
    let floor = png
        .cells
        .iter()
        .filter(|&&c| GridMap::is_free_value(c))
        .count();
    assert!(
        walls > 1000 && floor > 10000,
        "walls {walls}, floor {floor}"
    );
}
