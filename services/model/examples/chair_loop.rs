//! The wheel-speed loop on the loaded chair: seed design (bare motor) vs. a design on the motor
//! with the chair's reflected inertia. `cargo run -p wheelchair-model --example chair_loop`
use wheelchair_model::{pi, ChairParams, Plant, SlipParams, WheelSpeedPi};

fn run(name: &str, d: &pi::PiDesign, period: f64) {
    let mut p = Plant::new(ChairParams::default(), SlipParams::default(), 0).unwrap();
    let mut c = [WheelSpeedPi::new(d), WheelSpeedPi::new(d)];
    let sp = 5.0;
    let n = (10.0 / period) as usize;
    let (mut t10, mut t90, mut peak, mut sat) = (None, None, 0.0f64, 0usize);
    for k in 0..n {
        let w = p.wheel_speeds();
        let u = [c[0].step(sp, w[0]), c[1].step(sp, w[1])];
        sat += c[0].saturated() as usize;
        p.step(period, u);
        let w = p.wheel_speeds()[0];
        let t = (k + 1) as f64 * period;
        if t10.is_none() && w >= 0.1 * sp {
            t10 = Some(t)
        }
        if t90.is_none() && w >= 0.9 * sp {
            t90 = Some(t)
        }
        peak = peak.max(w);
        if k % (n / 20) == 0 {
            print!("{w:.2} ")
        }
    }
    println!();
    // Then a stop command: how long until the wheels are below 0.05 rad/s (the 12 V limit and
    // the chair's inertia bound the deceleration to about 0.5 m/s²).
    let mut t_stop = None;
    for k in 0..(5.0 / period) as usize {
        let w = p.wheel_speeds();
        let u = [c[0].step(0.0, w[0]), c[1].step(0.0, w[1])];
        p.step(period, u);
        if t_stop.is_none() && p.wheel_speeds()[0].abs() < 0.05 {
            t_stop = Some((k + 1) as f64 * period);
        }
    }
    println!("{name}: stop from {sp} rad/s to < 0.05 rad/s in {t_stop:?} s");
    println!("{name}: kp {:.3} ti {:.3}s T {:.4}s: t10 {t10:?} t90 {t90:?} peak {peak:.2} final {:.3} saturated {:.0}% of samples", d.kp, d.ti_s, period, p.wheel_speeds()[0], 100.0 * sat as f64 / n as f64);
}

fn main() {
    let c = ChairParams::default();
    let seed = pi::design(&c.motor).unwrap();
    run("seed design on chair", &seed, seed.sample_period_s);
    let loaded = c.loaded_motor_params();
    println!(
        "loaded Jm {:.4} poles {:?}",
        loaded.jm,
        loaded.open_loop_poles()
    );
    let ld = pi::design(&loaded).unwrap();
    println!("{ld:?}");
    run(
        "loaded design on chair (at seed T)",
        &ld,
        seed.sample_period_s,
    );
}
