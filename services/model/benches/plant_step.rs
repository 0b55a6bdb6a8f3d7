//! Cost of the simulation's inner loop: one 1 ms RK2 substep of the chair with its motors, and
//! one Tustin PI step. `cargo bench -p wheelchair-model`
use criterion::{criterion_group, criterion_main, Criterion};
use std::hint::black_box;
use wheelchair_model::{pi, ChairParams, MotorParams, Plant, SlipParams, WheelSpeedPi};

fn bench(c: &mut Criterion) {
    let slip = SlipParams {
        mean: 0.0,
        std: 0.01,
        correlation_time_s: 2.0,
    };
    let mut p = Plant::new(ChairParams::default(), slip, 1).unwrap();
    c.bench_function("plant_step_1ms_with_slip", |b| {
        b.iter(|| p.step(black_box(1e-3), black_box([6.0, 5.0])))
    });
    let d = pi::design(&MotorParams::SEED).unwrap();
    let mut ctl = WheelSpeedPi::new(&d);
    c.bench_function("wheel_speed_pi_step", |b| {
        b.iter(|| ctl.step(black_box(5.0), black_box(4.9)))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
