//! Prints the seed PI design and the step figures of the discretized loop at a few periods.
//! `cargo run -p wheelchair-model --example step_figures`
use wheelchair_model::{pi, MotorParams};

fn main() {
    let m = MotorParams::SEED;
    let d = pi::design(&m).expect("seed design");
    println!("{d:#?}");
    for t in [1e-5, 1e-4, 5e-4, 1e-3, d.sample_period_s] {
        let dd = pi::PiDesign {
            sample_period_s: t,
            ..d
        };
        let r = pi::simulate_step(&m, &dd, 2.0, 0.3, ((t / 1e-5).ceil() as usize).max(1), 0.0);
        println!("T = {t:.6}: {:?}", pi::measure(&r));
    }
}
