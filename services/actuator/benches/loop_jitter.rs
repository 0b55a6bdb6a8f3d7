//! Loop-period jitter of the actuator's cycle at the default rate (the seed's T = 1.97 ms) over
//! 10 s: the runtime's WaitSet interval drives the real per-period work (decode two encoder
//! counters, odometry, deadman, two PIs, publish a MotorDrive sample), and each period's
//! |actual − nominal| goes into a histogram. Prints p50, p99 and max. Scheduled as the actuator
//! is ([`wheelchair_actuator::sched`]): 1 ns timer slack, SCHED_FIFO only with `JITTER_FIFO`.
//!
//! `cargo bench -p wheelchair-actuator --bench loop_jitter` (set `JITTER_SECONDS` for another
//! duration, `JITTER_FIFO=50` to run under SCHED_FIFO at that priority like the robot config).
//! It is a plain binary (harness = false): a wall-clock figure, not a statistical micro-benchmark;
//! at normal priority it measures the host's load as much as the loop.

use hdrhistogram::Histogram;
use shared_types::time::monotonic_ns;
use shared_types::topics;
use shared_types::WheelCommand;
use std::time::Duration;
use wheelchair_actuator::config::ActuatorConfig;
use wheelchair_actuator::sched;
use wheelchair_actuator::wheel_loop::WheelLoop;
use wheelchair_runtime::{Cycle, Flow, Runtime, Wake};

fn main() -> anyhow::Result<()> {
    let seconds: f64 = std::env::var("JITTER_SECONDS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(10.0);
    let fifo: u8 = std::env::var("JITTER_FIFO")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(0);
    // As the actuator does: tight timers always, SCHED_FIFO when asked.
    if let Err(e) = sched::tight_timers() {
        eprintln!("timer slack not set: {e}");
    }
    if fifo > 0 {
        if let Err(e) = sched::fifo(fifo) {
            eprintln!("SCHED_FIFO {fifo} refused: {e}");
        }
    }
    let cfg = ActuatorConfig::default().loop_config()?;
    let nominal_ns = (cfg.gains.period_s * 1e9).round() as u64;
    let ns = format!("bench_jitter_{}", std::process::id());
    let rt = Runtime::with_namespace("actuator_bench", &ns)?;
    let drive = rt.publisher(&topics::MOTOR_DRIVE)?;
    let mut lp = WheelLoop::new(cfg);
    lp.on_command(
        &WheelCommand {
            omega: [2.0, 2.0],
            ..Default::default()
        },
        monotonic_ns(),
    );
    let mut hist = Histogram::<u64>::new_with_bounds(1, 1_000_000_000, 3)?;
    let (mut prev, mut ticks, mut counter) = (0u64, 0u64, 0u8);
    let end = monotonic_ns() + (seconds * 1e9) as u64;
    let mut late_1ms = 0u64;
    rt.run(Cycle::every(Duration::from_nanos(nominal_ns)), |wake| {
        if wake != Wake::Tick {
            return Ok(Flow::Continue);
        }
        let now = monotonic_ns();
        if prev != 0 {
            let dev = now.saturating_sub(prev).abs_diff(nominal_ns);
            hist.record(dev.max(1))?;
            late_1ms += (dev > 1_000_000) as u64;
        }
        prev = now;
        ticks += 1;
        counter = counter.wrapping_add(10);
        lp.on_encoders([counter, counter], now);
        if ticks.is_multiple_of(10) {
            lp.on_command(
                &WheelCommand {
                    omega: [2.0, 2.0],
                    ..Default::default()
                },
                now,
            );
        }
        let v = lp.control(now);
        drive.publish(None, now, |m| m.voltage = v)?;
        Ok(if now >= end {
            Flow::Stop
        } else {
            Flow::Continue
        })
    })?;
    drop(drive);
    drop(rt);
    wheelchair_runtime::namespace::remove_namespace_files(&ns);
    println!(
        "actuator loop jitter over {seconds} s at T = {:.3} ms (SCHED_FIFO {fifo}, {} periods): |period - T| p50 {:.1} us, p99 {:.1} us, max {:.1} us; {} periods off by > 1 ms",
        nominal_ns as f64 * 1e-6,
        hist.len(),
        hist.value_at_quantile(0.5) as f64 * 1e-3,
        hist.value_at_quantile(0.99) as f64 * 1e-3,
        hist.max() as f64 * 1e-3,
        late_1ms
    );
    Ok(())
}
