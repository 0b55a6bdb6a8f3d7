//! Cost of one control tick (reference, linearizing law, limits, obstacle check on a
//! 682-beam scan) and of turning a planner path into a curve and speed profile.

use criterion::{criterion_group, criterion_main, Criterion};
use shared_types::msg::{
    Header, LaserScan, Path, PathStatus, PoseEstimate, PoseStatus, StopRequest,
};
use wheelchair_controller::track::SeedPath;
use wheelchair_controller::{Controller, ControllerConfig};
use wheelchair_model::ChairParams;

fn setup() -> (Controller, Box<Path>) {
    let mut ctl = Controller::new(ControllerConfig::default(), ChairParams::default()).unwrap();
    let pts = SeedPath::Cosine.points();
    let mut path: Box<Path> = bytemuck::zeroed_box();
    path.status = PathStatus::Ok as u8;
    path.goal_id = 1;
    path.count = pts.len() as u32;
    path.points[..pts.len()].copy_from_slice(&pts);
    path.goal_x = pts.last().unwrap()[0];
    path.goal_y = pts.last().unwrap()[1];
    let mut scan: LaserScan = bytemuck::Zeroable::zeroed();
    scan.count = 682;
    scan.angle_min = -2.094;
    scan.angle_increment = 0.006136;
    scan.range_min_m = 0.02;
    scan.range_max_m = 5.6;
    scan.ranges_mm[..682].fill(4000);
    scan.header.stamp_ns = 1;
    ctl.on_scan(&scan);
    ctl.on_stop(&StopRequest::default());
    ctl.on_pose(&PoseEstimate {
        header: Header {
            stamp_ns: 1,
            ..Default::default()
        },
        x: -0.27,
        y: 0.5,
        status: PoseStatus::Tracking as u8,
        ..Default::default()
    });
    ctl.on_path(&path);
    (ctl, path)
}

fn bench(c: &mut Criterion) {
    let (ctl, path) = setup();
    c.bench_function("tick_with_682_beam_obstacle_check", |b| {
        let mut ctl = ctl.clone();
        let mut t = 1u64;
        b.iter(|| {
            t += 1_000; // 1 µs per tick keeps pose and scan fresh
            ctl.tick(t)
        })
    });
    c.bench_function("on_path_cosine_401_points", |b| {
        let mut ctl = ctl.clone();
        b.iter(|| ctl.on_path(&path))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
