//! Inserting one URG-04LX scan (682 beams, 0.02..5.6 m) at 0.05 m cells: hits, lobes and free
//! rays by exact traversal, each cell updated once. Target <= 0.3 ms on the 2-core build host.
//!
//! The scan is ray cast in an 8 m x 6 m room with a pillar, from an off-centre pose, so the
//! beams have ranges from 1 m to the 5.6 m limit (max-range beams clear 3 m).

use criterion::{criterion_group, criterion_main, Criterion};
use shared_types::geometry::raycast;
use shared_types::map::GridMap;
use shared_types::{LaserScan, CELL_MAX};
use wheelchair_mapper::{MapperConfig, OccupancyMap, Pose2, ScanInserter};

fn world() -> GridMap {
    let (w, h) = (160u32, 120u32);
    let mut m = GridMap::unknown(w, h, 0.05, 0.0, 0.0);
    for j in 0..h {
        for i in 0..w {
            let wall = i == 0 || j == 0 || i == w - 1 || j == h - 1;
            let pillar = (100..108).contains(&i) && (40..48).contains(&j);
            let k = m.index(i, j);
            m.cells[k] = if wall || pillar { CELL_MAX } else { 0 };
        }
    }
    m
}

fn bench(c: &mut Criterion) {
    let world = world();
    let laser = Pose2::new(2.2, 2.6, 0.4);
    let mut s: LaserScan = bytemuck::Zeroable::zeroed();
    s.count = 682;
    s.angle_increment = (360.0f32 / 1024.0).to_radians();
    s.angle_min = -(s.angle_increment * 341.0);
    s.range_min_m = 0.02;
    s.range_max_m = 5.6;
    for i in 0..682 {
        let a = laser.theta + s.angle(i) as f64;
        let r = raycast(&world, laser.x, laser.y, a, 5.6, GridMap::is_occupied_value);
        s.ranges_mm[i] = (r * 1000.0).ceil() as u16;
    }
    let cfg = MapperConfig::default();
    let mut map = OccupancyMap::blank(0.05, cfg.clamp());
    map.ensure_contains(-6.0, -6.0, 12.0, 12.0);
    let mut ins = ScanInserter::new(cfg.sensor_model());
    let st = ins.insert(&mut map, &s, &laser);
    eprintln!("scan: {st:?}");
    c.bench_function("insert_682_beam_scan_5cm", |b| {
        b.iter(|| ins.insert(&mut map, std::hint::black_box(&s), &laser))
    });
    // The same work timed by this thread's CPU clock: the figure that does not depend on how
    // many other processes share the two cores of the build host while it runs.
    c.bench_function("insert_682_beam_scan_5cm_thread_cpu", |b| {
        b.iter_custom(|iters| {
            let t0 = thread_cpu();
            for _ in 0..iters {
                std::hint::black_box(ins.insert(&mut map, std::hint::black_box(&s), &laser));
            }
            thread_cpu() - t0
        })
    });
}

/// CPU time consumed by the calling thread (CLOCK_THREAD_CPUTIME_ID).
fn thread_cpu() -> std::time::Duration {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the pointer we pass.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    std::time::Duration::new(ts.tv_sec as u64, ts.tv_nsec as u32)
}

criterion_group!(benches, bench);
criterion_main!(benches);
