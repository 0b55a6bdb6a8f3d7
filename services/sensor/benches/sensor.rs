//! Costs of the sensor's per-scan work: decoding a real MD/GD reply (splitting, sums, 682
//! 3-character values) and casting a simulated 682-beam scan in the TurtleBot3 house map.

use criterion::{criterion_group, criterion_main, Criterion};
use shared_types::map::GridMap;
use shared_types::LaserScan;
use std::hint::black_box;
use wheelchair_sensor::scip::{decode_scan, parse_reply, ReplySplitter};
use wheelchair_sensor::sim::{SimConfig, SimLaser};

const CAPTURE: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/data/urg04lx_gd_scan.bin"
));

fn decode(c: &mut Criterion) {
    c.bench_function("decode 682-beam GD reply (split + sums + values)", |b| {
        let mut splitter = ReplySplitter::new();
        b.iter(|| {
            let mut n = 0;
            splitter.push(black_box(CAPTURE), |lines| {
                let r = parse_reply(&lines).unwrap();
                n += decode_scan(&r).unwrap().ranges_mm.len();
            });
            assert_eq!(n, 682);
        })
    });
}

fn simulate(c: &mut Criterion) {
    let map = GridMap::load_yaml(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/data/tb3_map.yaml"
    ))
    .unwrap();
    let mut laser = SimLaser::new(map, SimConfig::default()).unwrap();
    let mut msg: Box<LaserScan> = bytemuck::allocation::zeroed_box();
    c.bench_function("simulate 682-beam scan in tb3 map (5.6 m)", |b| {
        b.iter(|| laser.scan(black_box(-2.0), black_box(-0.5), 0.3, 0, &mut msg))
    });
}

criterion_group!(benches, decode, simulate);
criterion_main!(benches);
