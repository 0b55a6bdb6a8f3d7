//! The `[actuator]` configuration section (documented key by key in `services/actuator/config.toml`).

use crate::deadman::DeadmanConfig;
use crate::fault::FaultConfig;
use crate::serial::SerialConfig;
use crate::wheel_loop::{loaded_gains, GainSet, LoopConfig, LoopGains};
use serde::{Deserialize, Serialize};
use wheelchair_model::{pi, ChairParams, ModelError};

/// `[actuator]`: loop, deadman, publication rates, the chair as the actuator believes it is
/// (`[actuator.chair]`, same keys as `[world.chair]`) and the serial boards (`[actuator.serial]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ActuatorConfig {
    /// Backend when `--backend` is not given: `"serial[:DEVICE]"` or `"sim"`. Default "serial".
    pub backend: String,
    /// Loop period, s; 0 = the seed's rule on the motor model, T = 1/(20 × bandwidth) = 1.97 ms.
    /// Default 0.
    pub period_s: f64,
    /// PI gains: "loaded" (placed for the chair's inertia, the default) or "seed" (the seed's
    /// bare-motor design, badly damped on the chair; for comparison).
    pub gains: GainSet,
    /// Closed-loop double pole of the "loaded" gains, rad/s. Default 10 (time constant 0.1 s; the
    /// 12 V limit, not the gains, bounds how fast the 115 kg chair can change speed).
    pub loaded_bandwidth_rad_s: f64,
    /// Deadman: no valid wheel command for this long ramps the wheels to zero (and engages the
    /// brakes), s. Default 0.1; at most 0.2 (DESIGN.md's stop rule).
    pub deadman_timeout_s: f64,
    /// Duration of the set-point ramp to zero (deadman, stop, shutdown), s. Default 0.03; at
    /// most 0.1.
    pub stop_ramp_s: f64,
    /// Set-point limit per wheel, rad/s. Default 10 (1.6 m/s with 0.16 m wheels); at most the
    /// wheel's no-load speed at the voltage limit (15.2 rad/s for the default motor).
    pub max_wheel_speed_rad_s: f64,
    /// Slew limit of followed set-points, rad/s²; 0 = none. Default 5.
    pub max_accel_rad_s2: f64,
    /// Window over which wheel speed is differenced from encoder ticks, s. Default 0.02 (one tick
    /// in the window is 0.038 rad/s at 8192 ticks/rev).
    pub speed_window_s: f64,
    /// The fastest a wheel can plausibly turn, rad/s; encoder reads implying more are rejected
    /// and never drive the PI. 0 = 1.5 x the no-load wheel speed at 12 V from the motor model
    /// (`12·Km/(bm·Rm + Km²)/gear_ratio` = 15.2 rad/s -> 22.8 rad/s, 3.6 m/s). Default 0.
    pub encoder_max_speed_rad_s: f64,
    /// The largest wheel acceleration allowed for when the 8-bit counters are unwrapped across a
    /// read gap with the predicted delta, rad/s². Default 30 (twice the 15 rad/s² that the
    /// parking brake and full reverse voltage give the loaded wheel): gaps up to ~45 ms keep
    /// their motion; longer ones resync.
    pub encoder_max_accel_rad_s2: f64,
    /// While the wheel speed is unknown after a resync (speed window refilling), hold the last
    /// voltages for at most this long, then 0 V until it is measured again, s. Default 0.01; at
    /// most 0.05.
    pub speed_hold_s: f64,
    /// Stall detection: a wheel driven at this voltage or more must turn, V. Default 6 (half
    /// the 12 V limit); at most 0.9 x the limit (above the limit it would never trigger).
    pub stall_volts: f64,
    /// Stall and runaway detection: length of a judged block, s. Default 0.2; at most 0.3.
    pub fault_time_s: f64,
    /// Stall and runaway detection: the weakest acceleration a driven or braked wheel shows,
    /// rad/s². Default 0.25 (a tenth of what 12 V gives the loaded wheel); in (0, 2.5].
    pub fault_min_accel_rad_s2: f64,
    /// Runaway detection: the measured speed beyond the set-point by more than this (or a
    /// quarter of the set-point) is a runaway unless it comes back, rad/s. Default 1; in (0, 3].
    pub runaway_margin_rad_s: f64,
    /// Odometry publication rate, Hz. Default 50.
    pub odometry_rate_hz: f64,
    /// MotorState publication rate, Hz. Default 50.
    pub motor_state_rate_hz: f64,
    /// On SIGTERM, keep braking under closed loop for at most this long before the final 0 V (and
    /// the serial Stop frame), s. Default 0.5.
    pub shutdown_brake_s: f64,
    /// At start-up, the previous actuator's last MotorState voltages are taken over if it is younger
    /// than this (the boards' watchdog has not zeroed them yet), s. Default 0.1.
    pub takeover_max_age_s: f64,
    /// SCHED_FIFO priority of the loop thread (1-99), 0 = normal scheduling. Default 0; the
    /// robot should use one (e.g. 50): the 100 ms deadman and the 2 ms period assume the loop is
    /// scheduled on time. Needs CAP_SYS_NICE; without it a warning is logged and the loop runs
    /// normally.
    pub realtime_priority: u8,
    /// The chair (geometry, encoders, motors). Default: `ChairParams::default()`, as `[world.chair]`.
    pub chair: ChairParams,
    /// The serial boards.
    pub serial: SerialConfig,
}

impl Default for ActuatorConfig {
    fn default() -> Self {
        let d = DeadmanConfig::default();
        Self {
            backend: "serial".into(),
            period_s: 0.0,
            gains: GainSet::Loaded,
            loaded_bandwidth_rad_s: 10.0,
            deadman_timeout_s: d.timeout_s,
            stop_ramp_s: d.ramp_s,
            max_wheel_speed_rad_s: d.max_wheel_speed_rad_s,
            max_accel_rad_s2: d.max_accel_rad_s2,
            speed_window_s: 0.02,
            encoder_max_speed_rad_s: 0.0,
            encoder_max_accel_rad_s2: 30.0,
            speed_hold_s: 0.01,
            stall_volts: FaultConfig::default().stall_volts,
            fault_time_s: FaultConfig::default().time_s,
            fault_min_accel_rad_s2: FaultConfig::default().min_accel_rad_s2,
            runaway_margin_rad_s: FaultConfig::default().runaway_margin_rad_s,
            odometry_rate_hz: 50.0,
            motor_state_rate_hz: 50.0,
            shutdown_brake_s: 0.5,
            takeover_max_age_s: 0.1,
            realtime_priority: 0,
            chair: ChairParams::default(),
            serial: SerialConfig::default(),
        }
    }
}

/// A value in `[actuator]` that makes no sense.
#[derive(Debug, thiserror::Error)]
pub enum ConfigValueError {
    /// A key out of range.
    #[error("[actuator] {key} = {value}: {why}")]
    Range {
        /// The key.
        key: &'static str,
        /// Its value.
        value: f64,
        /// The valid range.
        why: &'static str,
    },
    /// The chair or the design is invalid.
    #[error("[actuator.chair]: {0}")]
    Model(#[from] ModelError),
}

impl ConfigValueError {
    /// The error inside the `[actuator]` section, for a caller that names the file and the
    /// section itself (`wheelchair_runtime::cli::load_checked`): `key = value: why`, or
    /// `chair: ...` for `[actuator.chair]`.
    pub fn in_section(&self) -> String {
        match self {
            ConfigValueError::Range { key, value, why } => format!("{key} = {value}: {why}"),
            ConfigValueError::Model(e) => format!("chair: {e}"),
        }
    }
}

impl ActuatorConfig {
    /// Checks every key (the loop's settings, then the backend) as `run`, `check-config` and
    /// `design` do; the error is phrased inside the section ([`ConfigValueError::in_section`]).
    pub fn validate(&self) -> Result<(), String> {
        self.loop_config().map_err(|e| e.in_section())?;
        self.backend
            .parse::<crate::Backend>()
            .map_err(|e| format!("backend: {e}"))?;
        Ok(())
    }

    /// Checks every key and builds the loop's settings.
    pub fn loop_config(&self) -> Result<LoopConfig, ConfigValueError> {
        let positive = [
            ("deadman_timeout_s", self.deadman_timeout_s),
            ("max_wheel_speed_rad_s", self.max_wheel_speed_rad_s),
            ("speed_window_s", self.speed_window_s),
            ("encoder_max_accel_rad_s2", self.encoder_max_accel_rad_s2),
            ("fault_time_s", self.fault_time_s),
            ("fault_min_accel_rad_s2", self.fault_min_accel_rad_s2),
            ("runaway_margin_rad_s", self.runaway_margin_rad_s),
            ("odometry_rate_hz", self.odometry_rate_hz),
            ("motor_state_rate_hz", self.motor_state_rate_hz),
            ("loaded_bandwidth_rad_s", self.loaded_bandwidth_rad_s),
            ("serial.baud", self.serial.baud as f64),
            ("serial.reply_timeout_s", self.serial.reply_timeout_s),
            ("serial.link_timeout_s", self.serial.link_timeout_s),
            (
                "serial.reconnect_initial_s",
                self.serial.reconnect_initial_s,
            ),
            ("serial.reconnect_max_s", self.serial.reconnect_max_s),
        ];
        for (key, value) in positive {
            if !(value.is_finite() && value > 0.0) {
                return Err(ConfigValueError::Range {
                    key,
                    value,
                    why: "must be finite and > 0",
                });
            }
        }
        let non_negative = [
            ("period_s", self.period_s),
            ("stop_ramp_s", self.stop_ramp_s),
            ("max_accel_rad_s2", self.max_accel_rad_s2),
            ("shutdown_brake_s", self.shutdown_brake_s),
            ("encoder_max_speed_rad_s", self.encoder_max_speed_rad_s),
            ("speed_hold_s", self.speed_hold_s),
            ("takeover_max_age_s", self.takeover_max_age_s),
            ("serial.write_timeout_s", self.serial.write_timeout_s),
        ];
        for (key, value) in non_negative {
            if !(value.is_finite() && value >= 0.0) {
                return Err(ConfigValueError::Range {
                    key,
                    value,
                    why: "must be finite and >= 0",
                });
            }
        }
        if self.realtime_priority > 99 {
            return Err(ConfigValueError::Range {
                key: "realtime_priority",
                value: self.realtime_priority as f64,
                why: "must be 0 (off) or 1..=99",
            });
        }
        if self.deadman_timeout_s > 0.2 {
            return Err(ConfigValueError::Range {
                key: "deadman_timeout_s",
                value: self.deadman_timeout_s,
                why: "must be <= 0.2 (DESIGN.md: the wheels stop when no valid command came for 200 ms)",
            });
        }
        // Upper bounds of the keys whose large values would switch the stop rule off: a ramp
        // or a hold longer than the deadman itself keeps the wheels driven after the commands
        // stopped.
        for (key, value, hi, why) in [
            (
                "stop_ramp_s",
                self.stop_ramp_s,
                0.1,
                "must be <= 0.1 (the wheels must be at rest within 300 ms of the deadman)",
            ),
            (
                "speed_hold_s",
                self.speed_hold_s,
                0.05,
                "must be <= 0.05 (voltages held on an unknown wheel speed)",
            ),
            (
                "fault_time_s",
                self.fault_time_s,
                0.3,
                "must be <= 0.3 (a frozen encoder must stop the chair within 0.5 s)",
            ),
            (
                "fault_min_accel_rad_s2",
                self.fault_min_accel_rad_s2,
                2.5,
                "must be <= 2.5 (what 12 V gives the loaded wheel: more flags every start)",
            ),
            (
                "runaway_margin_rad_s",
                self.runaway_margin_rad_s,
                3.0,
                "must be <= 3 (a wider margin lets a runaway wheel go unnoticed)",
            ),
        ] {
            if value > hi {
                return Err(ConfigValueError::Range { key, value, why });
            }
        }
        if self.period_s > 0.02 {
            return Err(ConfigValueError::Range {
                key: "period_s",
                value: self.period_s,
                why: "must be <= 0.02 (the wheel loop runs at >= 50 Hz)",
            });
        }
        self.chair.validate()?;
        let seed = pi::design(&self.chair.motor)?;
        let period_s = if self.period_s > 0.0 {
            self.period_s
        } else {
            seed.sample_period_s
        };
        let gains = match self.gains {
            GainSet::Seed => LoopGains {
                set: GainSet::Seed,
                kp: seed.kp,
                ti_s: seed.ti_s,
                period_s,
                voltage_limit: seed.voltage_limit,
            },
            GainSet::Loaded => loaded_gains(&self.chair, self.loaded_bandwidth_rad_s, period_s)?,
        };
        // A set-point the motors cannot reach keeps the PI saturated at the voltage limit: no
        // speed control at all, and no limit on the speed.
        let no_load = self
            .chair
            .no_load_wheel_speed_rad_s(pi::DesignSpec::SEED.voltage_limit);
        if self.max_wheel_speed_rad_s > no_load {
            return Err(ConfigValueError::Range {
                key: "max_wheel_speed_rad_s",
                value: self.max_wheel_speed_rad_s,
                why: "must not exceed the wheel's no-load speed at the voltage limit",
            });
        }
        let limit = pi::DesignSpec::SEED.voltage_limit;
        if !(self.stall_volts.is_finite()
            && self.stall_volts > 0.0
            && self.stall_volts <= 0.9 * limit)
        {
            return Err(ConfigValueError::Range {
                key: "stall_volts",
                value: self.stall_volts,
                why: "must be in (0, 0.9 x the voltage limit] (10.8 V at 12 V): higher never triggers",
            });
        }
        Ok(LoopConfig {
            chair: self.chair,
            gains,
            deadman: DeadmanConfig {
                timeout_s: self.deadman_timeout_s,
                ramp_s: self.stop_ramp_s,
                max_wheel_speed_rad_s: self.max_wheel_speed_rad_s,
                max_accel_rad_s2: self.max_accel_rad_s2,
            },
            speed_window_s: self.speed_window_s,
            max_plausible_speed_rad_s: if self.encoder_max_speed_rad_s > 0.0 {
                self.encoder_max_speed_rad_s
            } else {
                1.5 * self
                    .chair
                    .no_load_wheel_speed_rad_s(pi::DesignSpec::SEED.voltage_limit)
            },
            max_wheel_accel_rad_s2: self.encoder_max_accel_rad_s2,
            speed_hold_s: self.speed_hold_s,
            faults: FaultConfig {
                stall_volts: self.stall_volts,
                time_s: self.fault_time_s,
                min_accel_rad_s2: self.fault_min_accel_rad_s2,
                runaway_margin_rad_s: self.runaway_margin_rad_s,
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_fragment_parses_to_the_defaults() {
        // services/actuator/config.toml shows every key with its default.
        let text = include_str!("../config.toml");
        let table: toml::Table = text.parse().unwrap();
        let section = table["actuator"].clone();
        let cfg: ActuatorConfig = section.try_into().unwrap();
        assert_eq!(cfg, ActuatorConfig::default());
    }

    #[test]
    fn default_loop_runs_at_the_seed_period() {
        let lc = ActuatorConfig::default().loop_config().unwrap();
        // T = 1/(20 × 25.38 rad/s) = 1.970 ms (seed: "about 2 ms").
        assert!(
            (lc.gains.period_s - 0.00197).abs() < 1e-5,
            "{}",
            lc.gains.period_s
        );
    }

    #[test]
    fn plausible_speed_limit_comes_from_the_motor_model() {
        let lc = ActuatorConfig::default().loop_config().unwrap();
        // 12 V × Km/(bm·Rm + Km²) = 12 × 0.78/0.61664 = 15.18 rad/s no-load; × 1.5.
        let w = lc.max_plausible_speed_rad_s;
        assert!((w - 22.77).abs() < 0.01, "{w}");
        // Above the commandable 10 rad/s, below the 31-186 rad/s garbage of the recorded runs.
        assert!(w > lc.deadman.max_wheel_speed_rad_s && w < 31.0);
    }

    #[test]
    fn values_that_would_switch_the_stop_rule_off_are_refused() {
        for (cfg, key) in [
            (
                ActuatorConfig {
                    stop_ramp_s: 1000.0,
                    ..Default::default()
                },
                "stop_ramp_s",
            ),
            (
                ActuatorConfig {
                    speed_hold_s: 1e6,
                    ..Default::default()
                },
                "speed_hold_s",
            ),
            (
                ActuatorConfig {
                    max_wheel_speed_rad_s: 1e6,
                    ..Default::default()
                },
                "max_wheel_speed_rad_s",
            ),
        ] {
            match cfg.loop_config() {
                Err(ConfigValueError::Range { key: k, .. }) => assert_eq!(k, key),
                other => panic!("{key}: {other:?}"),
            }
        }
    }

    #[test]
    fn validate_phrases_the_error_inside_the_section() {
        assert_eq!(ActuatorConfig::default().validate(), Ok(()));
        let cfg = ActuatorConfig {
            deadman_timeout_s: -1.0,
            ..Default::default()
        };
        let e = cfg.validate().unwrap_err();
        assert!(e.starts_with("deadman_timeout_s = -1: "), "{e}");
        let mut cfg = ActuatorConfig::default();
        cfg.chair.wheel_radius_m = f64::NAN;
        let e = cfg.validate().unwrap_err();
        assert!(
            e.starts_with("chair: ") && e.contains("wheel_radius_m"),
            "{e}"
        );
        let cfg = ActuatorConfig {
            backend: "can".into(),
            ..Default::default()
        };
        let e = cfg.validate().unwrap_err();
        assert!(e.starts_with("backend: unknown backend"), "{e}");
    }

    #[test]
    fn bad_values_name_the_key() {
        let cfg = ActuatorConfig {
            deadman_timeout_s: -1.0,
            ..Default::default()
        };
        let e = cfg.loop_config().unwrap_err().to_string();
        assert!(e.contains("deadman_timeout_s"), "{e}");
        let cfg = ActuatorConfig {
            deadman_timeout_s: 0.25,
            ..Default::default()
        };
        let e = cfg.loop_config().unwrap_err().to_string();
        assert!(e.contains("deadman_timeout_s") && e.contains("0.2"), "{e}");
        let mut cfg = ActuatorConfig::default();
        cfg.chair.wheel_radius_m = f64::NAN;
        let e = cfg.loop_config().unwrap_err().to_string();
        assert!(e.contains("wheel_radius_m"), "{e}");
    }
}
