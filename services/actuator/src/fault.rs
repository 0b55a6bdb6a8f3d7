//! Stall and runaway detection: the two single failures of a wheel loop that its own feedback
//! hides.
//!
//! * **Stall**: a frozen encoder (the board still answers, the counter no longer moves) or a
//!   blocked wheel. The PI sees a wheel that does not turn and winds the voltage up to the
//!   limit, while the odometry says the chair stands; on a frozen encoder the chair in fact
//!   accelerates at full voltage. Rule: over a block of `fault_time_s` in which the voltage
//!   stayed at or above `stall_volts` with one sign, the wheel turned less in that direction
//!   than a wheel at the weakest plausible acceleration `fault_min_accel_rad_s2` would from
//!   rest (`½·a·T²`), unless it was braking: turning against the voltage and slowing by `a·T`
//!   or more. (A wheel that reads slower while driven forward at that voltage is not braking:
//!   a frozen counter shows exactly that.)
//! * **Runaway**: a board that drives the wheel whatever it is told, or an encoder read with the
//!   wrong sign. Rule: over a block of `fault_time_s` the measured speed stayed beyond the
//!   set-point by more than `runaway_margin_rad_s` (or a quarter of the set-point, if larger):
//!   faster in its direction, or turning the other way; and its magnitude did not fall by
//!   `a·T`: a wheel the loop brakes at the voltage
//!   limit slows by 2.5 rad/s² or more (the motor model at 12 V, plus the boards' brakes), so
//!   an ordinary stop never looks like one.
//!
//! A detected fault is latched: the loop applies 0 V (the boards' brake) until the actuator is
//! restarted (`wheelchair restart actuator`), and Health names the fault.

use std::fmt;

/// Settings of the monitor (from `[actuator]`: `stall_volts`, `fault_time_s`,
/// `fault_min_accel_rad_s2`, `runaway_margin_rad_s`).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct FaultConfig {
    /// Voltage magnitude at or above which a wheel must turn, V.
    pub stall_volts: f64,
    /// Length of a judged block, s.
    pub time_s: f64,
    /// Weakest acceleration a driven or braked wheel shows, rad/s².
    pub min_accel_rad_s2: f64,
    /// Smallest excess of the measured speed over the set-point that counts as a runaway, rad/s.
    pub runaway_margin_rad_s: f64,
}

impl Default for FaultConfig {
    /// Half the 12 V limit; 0.2 s; a tenth of the 2.5 rad/s² that 12 V gives the loaded wheel
    /// (the motor model); 1 rad/s (0.16 m/s at the rim).
    fn default() -> Self {
        Self {
            stall_volts: 6.0,
            time_s: 0.2,
            min_accel_rad_s2: 0.25,
            runaway_margin_rad_s: 1.0,
        }
    }
}

/// A latched wheel fault.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum WheelFault {
    /// The wheel did not turn under `volts` (a frozen encoder or a blocked wheel).
    Stall { wheel: usize, volts: f64 },
    /// The wheel turned at `speed` against a set-point of `setpoint` and did not come back.
    Runaway {
        wheel: usize,
        speed: f64,
        setpoint: f64,
    },
}

impl WheelFault {
    /// The wheel at fault (0 left, 1 right).
    pub fn wheel(&self) -> usize {
        match *self {
            Self::Stall { wheel, .. } | Self::Runaway { wheel, .. } => wheel,
        }
    }

    /// Health counter code: 1 stall, 2 runaway (0: none).
    pub fn code(&self) -> u64 {
        match self {
            Self::Stall { .. } => 1,
            Self::Runaway { .. } => 2,
        }
    }
}

impl fmt::Display for WheelFault {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let side = |w: usize| if w == 0 { "left" } else { "right" };
        match *self {
            Self::Stall { wheel, volts } => write!(
                f,
                "FAULT: {} wheel stalled ({volts:.1} V, no motion: frozen encoder or blocked \
                 wheel); restart the actuator to clear",
                side(wheel)
            ),
            Self::Runaway {
                wheel,
                speed,
                setpoint,
            } => write!(
                f,
                "FAULT: {} wheel runaway ({speed:.2} rad/s against {setpoint:.2}); restart the \
                 actuator to clear",
                side(wheel)
            ),
        }
    }
}

/// One wheel's current block: when it began and the wheel's angle and speed then.
#[derive(Clone, Copy, Debug)]
struct Block {
    t0_ns: u64,
    angle0: f64,
    speed0: f64,
    sign: f64,
}

/// The monitor of both wheels (see the module documentation).
#[derive(Clone, Debug)]
pub struct FaultMonitor {
    cfg: FaultConfig,
    stall: [Option<Block>; 2],
    runaway: [Option<Block>; 2],
    fault: Option<WheelFault>,
}

impl FaultMonitor {
    /// A monitor with no fault.
    pub fn new(cfg: FaultConfig) -> Self {
        Self {
            cfg,
            stall: [None; 2],
            runaway: [None; 2],
            fault: None,
        }
    }

    /// The latched fault, if any.
    pub fn fault(&self) -> Option<WheelFault> {
        self.fault
    }

    /// Judges one loop period at `now_ns`: the voltages applied, the wheels' accumulated angles
    /// (rad) and measured speeds (rad/s), and the set-points (rad/s). Returns the fault once
    /// latched.
    pub fn step(
        &mut self,
        now_ns: u64,
        volts: [f64; 2],
        angle: [f64; 2],
        speed: [f64; 2],
        setpoint: [f64; 2],
    ) -> Option<WheelFault> {
        if self.fault.is_some() {
            return self.fault;
        }
        let c = self.cfg;
        let t_ns = (c.time_s * 1e9) as u64;
        let a_t = c.min_accel_rad_s2 * c.time_s;
        let creep = 0.5 * c.min_accel_rad_s2 * c.time_s * c.time_s;
        for k in 0..2 {
            // Stall: high voltage of one sign for the whole block.
            let sign = volts[k].signum();
            let driving = volts[k].abs() >= c.stall_volts;
            self.stall[k] = match self.stall[k] {
                Some(b) if driving && b.sign == sign => {
                    if now_ns.saturating_sub(b.t0_ns) >= t_ns {
                        let turned = sign * (angle[k] - b.angle0);
                        // Braking: the voltage against the motion, and the wheel slowing.
                        let braking =
                            sign * b.speed0 < 0.0 && b.speed0.abs() - speed[k].abs() >= a_t;
                        if turned < creep && !braking {
                            self.fault = Some(WheelFault::Stall {
                                wheel: k,
                                volts: volts[k],
                            });
                            return self.fault;
                        }
                        Some(block(now_ns, angle[k], speed[k], sign))
                    } else {
                        Some(b)
                    }
                }
                _ if driving => Some(block(now_ns, angle[k], speed[k], sign)),
                _ => None,
            };
            // Runaway: measured speed beyond the set-point on its far side (faster in its
            // direction, or turning the other way). A wheel reading slower than asked is the
            // stall rule's.
            let (w, sp) = (speed[k], setpoint[k]);
            let margin = c.runaway_margin_rad_s.max(0.25 * sp.abs());
            let beyond = w.abs() - sp.abs() > margin || (w * sp < 0.0 && w.abs() > margin);
            let side = w.signum();
            self.runaway[k] = match self.runaway[k] {
                Some(b) if beyond && b.sign == side => {
                    if now_ns.saturating_sub(b.t0_ns) >= t_ns {
                        // Came back towards the set-point by the weakest deceleration?
                        let back = b.speed0.abs() - w.abs() >= a_t;
                        if !back {
                            self.fault = Some(WheelFault::Runaway {
                                wheel: k,
                                speed: speed[k],
                                setpoint: setpoint[k],
                            });
                            return self.fault;
                        }
                        Some(block(now_ns, angle[k], speed[k], side))
                    } else {
                        Some(b)
                    }
                }
                _ if beyond => Some(block(now_ns, angle[k], speed[k], side)),
                _ => None,
            };
        }
        None
    }
}

fn block(t0_ns: u64, angle0: f64, speed0: f64, sign: f64) -> Block {
    Block {
        t0_ns,
        angle0,
        speed0,
        sign,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    /// Steps the monitor every 2 ms for `seconds` with one wheel state per step.
    fn feed(
        m: &mut FaultMonitor,
        t: &mut u64,
        seconds: f64,
        mut state: impl FnMut(f64) -> ([f64; 2], [f64; 2], [f64; 2], [f64; 2]),
    ) -> Option<(WheelFault, f64)> {
        let n = (seconds / 0.002).round() as usize;
        for _ in 0..n {
            *t += 2 * MS;
            let s = *t as f64 * 1e-9;
            let (v, a, w, sp) = state(s);
            if let Some(f) = m.step(*t, v, a, w, sp) {
                return Some((f, s));
            }
        }
        None
    }

    #[test]
    fn a_frozen_encoder_under_full_voltage_is_a_stall_within_two_blocks() {
        let mut m = FaultMonitor::new(FaultConfig::default());
        let mut t = 0;
        // Driving at 3 rad/s on 4 V: fine.
        let ok = feed(&mut m, &mut t, 1.0, |s| {
            ([4.0, 4.0], [3.0 * s, 3.0 * s], [3.0; 2], [3.0; 2])
        });
        assert_eq!(ok, None);
        // The left counter freezes: the loop winds up to 12 V on a wheel that reads still.
        let frozen_at = t as f64 * 1e-9;
        let angle = 3.0 * frozen_at;
        let got = feed(&mut m, &mut t, 1.0, |s| {
            ([12.0, 4.0], [angle, 3.0 * s], [0.0, 3.0], [3.0; 2])
        });
        let (f, at) = got.expect("a stall");
        assert!(matches!(f, WheelFault::Stall { wheel: 0, .. }), "{f:?}");
        assert!(
            at - frozen_at <= 0.41,
            "{:.3} s after the freeze",
            at - frozen_at
        );
        // Latched.
        assert_eq!(
            m.step(t + MS, [0.0; 2], [0.0; 2], [0.0; 2], [0.0; 2]),
            Some(f)
        );
        assert!(f.to_string().contains("left wheel stalled"), "{f}");
    }

    #[test]
    fn a_start_from_rest_at_full_voltage_and_a_hard_stop_are_no_fault() {
        let mut m = FaultMonitor::new(FaultConfig::default());
        let mut t = 0;
        // From rest at 12 V the loaded wheel accelerates at 2.5 rad/s² (the motor model): a
        // tenth of that is the bound, so the start passes with margin.
        let start = feed(&mut m, &mut t, 1.0, |s| {
            let w = 2.5 * s;
            ([12.0; 2], [1.25 * s * s; 2], [w; 2], [5.0; 2])
        });
        assert_eq!(start, None);
        // A stop from 4 rad/s: the set-point is 0 at once, -12 V brakes at 2.5 rad/s².
        let t0 = t as f64 * 1e-9;
        let a0 = 1.25 * t0 * t0;
        let stop = feed(&mut m, &mut t, 1.5, |s| {
            let d = s - t0;
            let w = (4.0 - 2.5 * d).max(0.0);
            let turned = if w > 0.0 { 4.0 * d - 1.25 * d * d } else { 3.2 };
            (
                [if w > 0.0 { -12.0 } else { 0.0 }; 2],
                [a0 + turned; 2],
                [w; 2],
                [0.0; 2],
            )
        });
        assert_eq!(stop, None);
    }

    #[test]
    fn a_wheel_that_keeps_its_speed_against_a_zero_set_point_is_a_runaway() {
        let mut m = FaultMonitor::new(FaultConfig::default());
        let mut t = 0;
        // The right board ignores the braking voltage it is told (4 V, under the stall
        // threshold): the wheel keeps 5 rad/s against a zero set-point.
        let got = feed(&mut m, &mut t, 1.0, |s| {
            ([0.0, -4.0], [0.0, 5.0 * s], [0.0, 5.0], [0.0, 0.0])
        });
        let (f, at) = got.expect("a runaway");
        assert!(matches!(f, WheelFault::Runaway { wheel: 1, .. }), "{f:?}");
        assert!(at <= 0.41, "{at:.3} s");
        // A wheel read with the wrong sign: the loop drives forward, the wheel reads backward
        // ever faster.
        let mut m = FaultMonitor::new(FaultConfig::default());
        let mut t = 0;
        let got = feed(&mut m, &mut t, 1.0, |s| {
            (
                [4.0, 12.0],
                [2.0 * s, -1.25 * s * s],
                [2.0, -2.5 * s],
                [2.0, 2.0],
            )
        });
        let (f, _) = got.expect("a reversed encoder");
        assert_eq!(f.wheel(), 1, "{f:?}");
    }
}
