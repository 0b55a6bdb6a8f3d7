//! The wheelchair's fast loop: wheel commands in, drive voltages out, odometry back.
//!
//! `wheelchair-actuator run` subscribes to `WheelCommand` (50 Hz, from the controller), runs one
//! PI wheel-speed loop per wheel at the design's sample period (T = 1/(20 × bandwidth) = 1.97 ms,
//! about 500 Hz; seed eq. 8.12 in Tustin form, ch. 9.2, from `wheelchair-model`), reads the
//! wheels' 8-bit encoder counters each period, integrates odometry from the ticks and publishes
//! `Odometry` and `MotorState` at 50 Hz. Two backends drive the motor boards the same way each
//! period (read the newest counters, send the voltages):
//!
//! * `--backend serial[:DEVICE]`: the motor output and input interface boards over a serial line,
//!   with the framed protocol of [`protocol`] (documented there: start byte, type, sequence,
//!   length, payload, CRC-16; Drive, Stop, ReadEncoders, EncoderReport; timeouts). Another board is
//!   supported by replacing that one module. [`serial`] reconnects with backoff and sends a Stop
//!   first after every (re)connect.
//! * `--backend sim`: `MotorDrive` out and `EncoderTicks` in, to and from `wheelchair-world`'s
//!   simulated boards (which have the real boards' 100 ms watchdog); [`sim_link`] judges that
//!   link by the age of the last report, with the serial backend's timeouts.
//!
//! Safety ([`deadman`]): zero at start-up until the first valid command; no valid command for
//! 100 ms (`deadman_timeout_s`, at most DESIGN.md's 200 ms) ramps the set-points to zero (over
//! 30 ms) and engages the parking brakes (sim: `MotorDrive.brake`); with −12 V on the motors
//! the chair then decelerates at about 2.0 m/s² (0.2 g; 2.3 m/s² from full speed), a hard but
//! seated-rider-safe stop: measured with real processes (`tests/tests/actuator_deadman.rs`),
//! a chair at 0.16 m/s is at rest about 0.18 s after its commander is killed with -9 (issue
//! limit 0.25 s). `WheelCommand.stop` ramps to zero; NaN or
//! infinite commands are rejected and counted; set-points are clamped to the configured limit and
//! slew-limited; on SIGTERM the loop brakes to a standstill (at most `shutdown_brake_s`), then
//! sends 0 V and (serial) a Stop frame. A restarted actuator reads the encoders for one speed window
//! without driving, then takes over bumplessly from what the boards apply (the previous actuator's
//! last `MotorState` voltages while the boards' watchdog has not yet zeroed them, else 0 V), with
//! the set-point starting at the measured wheel speeds ([`takeover`]). The loop on the topics,
//! its Health and the shutdown braking are in [`service`].
//!
//! One commander ([`deadman`]): drive commands are followed from one `wheel_command` publisher;
//! a second one's are ignored and counted ("foreign N" in the Health text), a leftover publisher
//! never inherits the chair when the commander dies, and a stop from another publisher holds
//! for 1 s ([`deadman::FOREIGN_STOP_HOLD_S`]).
//!
//! Wheel faults ([`fault`]): a stall (high voltage, no motion: a frozen encoder or a blocked
//! wheel) or a runaway (measured speed beyond the set-point that braking does not bring back)
//! latches 0 V with the brakes until the actuator is restarted; the state is `degraded` and the
//! Health text starts with the fault.
//!
//! Gains ([`wheel_loop::GainSet`]): the seed's design is made on the bare motor; on the chair the
//! wheel carries 150x the rotor's inertia and that design is damped ≈ 0.1, so by default the loop
//! places a critically damped double pole for the loaded wheel (`wheelchair_model::pi::loaded_gains`)
//! and runs it in the positional PI form those gains need (`wheelchair_model::pi::ClampedPi`);
//! the PI design and both PI forms live in `wheelchair-model`, which the controller uses too.
//! `wheelchair-actuator design --json` prints the seed design with rise and settling times
//! measured on a simulated step of the discretized loop, and the gains the loop runs.
//!
//! Health counters (slot: meaning), see [`counters`]: 0 commands accepted, 1 commands rejected
//! (NaN/inf), 2 deadman activations, 3 set-points clamped, 4 encoder reply timeouts, 5 bad replies
//! (garbled + late frames + encoder resyncs + implausible encoder reads), 6 board link downs,
//! 7 speed holds (episodes without a measured wheel speed, see below). `errors` = rejected +
//! foreign + timeouts + bad replies + link downs + a latched fault. State is `degraded` while
//! the boards are unreachable or a fault is latched. The Health text ends with "gaps R/B/I rc N
//! foreign F": encoder resyncs, gaps bridged by the predicted delta, implausible reads,
//! reconnects, ignored commands of a second publisher.
//!
//! Encoders ([`wheel_loop::WheelLoop::on_encoders`]): the 8-bit counters are unwrapped with the
//! tick delta predicted from the last measured speed (within its error and
//! `encoder_max_accel_rad_s2` times its age), so a read gap of up to ~45 ms keeps its motion;
//! beyond, the decoders resync. A read or window implying more than `encoder_max_speed_rad_s`
//! (1.5 x the motor's no-load speed at 12 V) is rejected and never drives the PI. While the speed
//! is unknown (window refilling, reads stale) the PI does not run: the last voltages are held for
//! `speed_hold_s`, then 0 V, and the PI resumes bumplessly once a full window is measured.
//!
//! Configuration: `[actuator]`, `[actuator.chair]`, `[actuator.serial]`, every key documented in
//! `services/actuator/config.toml`. Tests: `cargo test -p wheelchair-actuator` (unit, and the
//! serial backend against an emulated board on a pseudo-terminal); process tests in
//! `tests/tests/actuator_*.rs`; jitter benchmark: `cargo bench -p wheelchair-actuator`.

pub mod boards;
pub mod config;
pub mod deadman;
pub mod fault;
pub mod protocol;
pub mod sched;
pub mod serial;
pub mod service;
pub mod sim_link;
pub mod takeover;
pub mod wheel_loop;

use serde::Serialize;
use wheelchair_model::pi;

/// Health counter slots of the actuator (`Health.counters[i]`).
pub mod counters {
    /// Valid wheel commands accepted (incl. clamped and stop).
    pub const COMMANDS_ACCEPTED: usize = 0;
    /// Wheel commands rejected for a NaN or infinite speed.
    pub const COMMANDS_REJECTED: usize = 1;
    /// Deadman activations (one per silence of `deadman_timeout_s`).
    pub const DEADMAN_ACTIVATIONS: usize = 2;
    /// Commands with a wheel clamped to `max_wheel_speed_rad_s`.
    pub const SETPOINTS_CLAMPED: usize = 3;
    /// Encoder requests unanswered within `reply_timeout_s` (sim: periods with no fresh EncoderTicks
    /// for that long).
    pub const REPLY_TIMEOUTS: usize = 4;
    /// Garbled frames, late reports, encoder gaps too long to unwrap the 8-bit counters with the
    /// predicted delta (resyncs), and encoder reads rejected for an implausible speed.
    pub const BAD_REPLIES: usize = 5;
    /// Times the board link went down (I/O error or `link_timeout_s` without a report).
    pub const LINK_DOWNS: usize = 6;
    /// Episodes in which the wheel speed was unknown (resync, rejected read, no read for
    /// `speed_hold_s`) and the loop held the voltages, then 0 V, instead of running the PI on a
    /// stale speed. (Slot 7 counted reconnects before; they are in the Health text, "rc N".)
    pub const SPEED_HOLDS: usize = 7;
}

/// Which boards the loop drives.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Backend {
    /// Serial motor boards; the device overrides `[actuator.serial] output_port`.
    Serial(Option<String>),
    /// wheelchair-world's simulated boards.
    Sim,
}

impl std::str::FromStr for Backend {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s.split_once(':') {
            None if s == "sim" => Ok(Backend::Sim),
            None if s == "serial" => Ok(Backend::Serial(None)),
            Some(("serial", dev)) if !dev.is_empty() => Ok(Backend::Serial(Some(dev.to_string()))),
            _ => Err(format!("unknown backend {s:?}: use serial[:DEVICE] or sim")),
        }
    }
}

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Backend::Sim => write!(f, "sim"),
            Backend::Serial(None) => write!(f, "serial"),
            Backend::Serial(Some(d)) => write!(f, "serial:{d}"),
        }
    }
}

/// The gains the loop runs with (part of [`DesignReport`]).
#[derive(Clone, Debug, Serialize)]
pub struct RunningGains {
    /// "loaded" or "seed".
    pub gains: String,
    /// V per rad/s.
    pub kp: f64,
    /// s.
    pub ti_s: f64,
    /// s.
    pub period_s: f64,
}

/// What `design --json` prints: the seed's design on the motor of `[actuator.chair.motor]`, with
/// rise and settling measured on a simulated step of the discretized loop (`pi::measured_step`:
/// 5 rad/s step, PI sampled at T with zero-order hold, motor integrated by RK2).
#[derive(Clone, Debug, Serialize)]
pub struct DesignReport {
    /// Open-loop poles [slow, fast], rad/s (eq. 8.10-8.11).
    pub open_loop_poles: [f64; 2],
    /// Proportional gain, V per rad/s.
    pub kp: f64,
    /// Integral time, s.
    pub ti_s: f64,
    /// Sample period, s.
    pub sample_period_s: f64,
    /// 10-90 % rise time measured on the discretized loop, s (seed 0.021).
    pub rise_time_s: f64,
    /// 2 % settling time measured on the discretized loop, s (seed 0.038).
    pub settling_time_s: f64,
    /// Closed-loop poles [dominant, fast], rad/s.
    pub closed_loop_poles: [f64; 2],
    /// Dominant closed-loop time constant, s (seed 0.00981).
    pub tau_cl_s: f64,
    /// Open-loop −3 dB bandwidth, rad/s.
    pub bandwidth_rad_s: f64,
    /// The gains the loop runs with this config.
    pub running: RunningGains,
}

impl DesignReport {
    /// The two lines `design` prints without `--json`: the seed design, then the running gains.
    pub fn text(&self) -> String {
        format!(
            "seed design: open-loop poles {:.4} {:.4} rad/s, Kp {:.4} V/(rad/s), Ti {:.5} s, T {:.5} s, \
             rise {:.4} s, settling {:.4} s (measured on the discretized loop)\n\
             loop ({}): Kp {:.3} V/(rad/s), Ti {:.4} s, T {:.5} s",
            self.open_loop_poles[0],
            self.open_loop_poles[1],
            self.kp,
            self.ti_s,
            self.sample_period_s,
            self.rise_time_s,
            self.settling_time_s,
            self.running.gains,
            self.running.kp,
            self.running.ti_s,
            self.running.period_s
        )
    }
}

/// Builds the [`DesignReport`] for a config.
pub fn design_report(
    cfg: &config::ActuatorConfig,
) -> Result<DesignReport, config::ConfigValueError> {
    let d = pi::design(&cfg.chair.motor).map_err(config::ConfigValueError::Model)?;
    let m = pi::measured_step(&cfg.chair.motor, &d);
    let lc = cfg.loop_config()?;
    Ok(DesignReport {
        open_loop_poles: d.open_loop_poles,
        kp: d.kp,
        ti_s: d.ti_s,
        sample_period_s: d.sample_period_s,
        rise_time_s: m.rise_time_s,
        settling_time_s: m.settling_time_s,
        closed_loop_poles: d.closed_loop_poles,
        tau_cl_s: d.tau_cl_s,
        bandwidth_rad_s: d.bandwidth_rad_s,
        running: RunningGains {
            gains: match cfg.gains {
                wheel_loop::GainSet::Seed => "seed".into(),
                wheel_loop::GainSet::Loaded => "loaded".into(),
            },
            kp: lc.gains.kp,
            ti_s: lc.gains.ti_s,
            period_s: lc.gains.period_s,
        },
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backends_parse_and_print() {
        assert_eq!("sim".parse::<Backend>().unwrap(), Backend::Sim);
        assert_eq!("serial".parse::<Backend>().unwrap(), Backend::Serial(None));
        let b: Backend = "serial:/dev/ttyS1".parse().unwrap();
        assert_eq!(b.to_string(), "serial:/dev/ttyS1");
        assert!("urg"
            .parse::<Backend>()
            .unwrap_err()
            .contains("serial[:DEVICE] or sim"));
        assert!("serial:".parse::<Backend>().is_err());
    }

    #[test]
    fn design_report_reproduces_the_seed() {
        let r = design_report(&config::ActuatorConfig::default()).unwrap();
        // eq. 8.10-8.11: -25.4056 and -872.7764, to 4 significant digits.
        assert!(
            (r.open_loop_poles[0] + 25.4056).abs() < 0.5e-4 * 25.4056,
            "{:?}",
            r.open_loop_poles
        );
        assert!(
            (r.open_loop_poles[1] + 872.7764).abs() < 0.5e-4 * 872.7764,
            "{:?}",
            r.open_loop_poles
        );
        // Seed ch. 13.2: rise 0.021 s, settling 0.038 s; within 10 % on the discretized loop.
        assert!(
            (r.rise_time_s - 0.021).abs() < 0.1 * 0.021,
            "rise {}",
            r.rise_time_s
        );
        assert!(
            (r.settling_time_s - 0.038).abs() < 0.1 * 0.038,
            "settling {}",
            r.settling_time_s
        );
        assert!((r.sample_period_s - 0.002).abs() < 0.05 * 0.002);
        let j = serde_json::to_value(&r).unwrap();
        let text = r.text();
        assert_eq!(text.lines().count(), 2, "{text}");
        assert!(text.starts_with("seed design: open-loop poles -25.4056 -872.7764 rad/s"));
        assert!(text
            .lines()
            .nth(1)
            .unwrap()
            .starts_with("loop (loaded): Kp "));
        for k in [
            "open_loop_poles",
            "kp",
            "ti_s",
            "sample_period_s",
            "rise_time_s",
            "settling_time_s",
        ] {
            assert!(j.get(k).is_some(), "missing {k}");
        }
    }
}
