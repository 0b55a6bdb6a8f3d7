//! The prototype's geometry and masses. The seed gives none, so these are chosen for a
//! rear-wheel-drive powered wheelchair of the seed's class (12 V gear motors, seat + rider); each
//! default is justified next to its field. All are overridable in the `[world.chair]` config.

use serde::{Deserialize, Serialize};

use crate::motor::MotorParams;
use crate::ModelError;

/// Geometry, masses and drive train of the chair (used by the dynamics, eq. 6.26-6.29).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ChairParams {
    /// Drive wheel radius r, m. Default 0.16: a 12.5-inch powered-chair drive tyre.
    pub wheel_radius_m: f64,
    /// Half the distance between the drive wheels' contact points, b, m. Default 0.26: a 0.52 m
    /// track, which with 50 mm tyres gives a 0.57 m wide base (narrow enough for 0.8 m doors).
    pub half_axle_width_m: f64,
    /// Distance d from the axle centre forward to the centre of mass, m. Default 0.12: rear-wheel
    /// drive with the seat and rider slightly ahead of the drive axle, casters in front.
    pub com_offset_m: f64,
    /// Total mass m (chair, batteries, rider), kg. Default 115: 45 kg chair with batteries + 70 kg
    /// rider.
    pub mass_kg: f64,
    /// Yaw inertia about the centre of mass, kg·m². Default 10: a 115 kg body about 0.9 × 0.6 m with
    /// the rider's mass concentrated near the seat (a uniform box would give 10.7).
    pub yaw_inertia_kgm2: f64,
    /// Spin inertia of one drive wheel about its axle, kg·m². Default 0.04: a 2.5 kg wheel with
    /// most mass in the tyre (≈ 0.6·m·r²).
    pub wheel_inertia_kgm2: f64,
    /// Reduction between the gear motor's output shaft and the wheel (motor shaft speed / wheel
    /// speed). Default 1: the seed's motor constants (Km = 0.78 V·s/rad, no-load 15.4 rad/s at 12 V)
    /// already describe a gear motor at its output, mounted directly on the wheel hub.
    pub gear_ratio: f64,
    /// Gear efficiency (wheel torque = efficiency·gear_ratio·Kt·i), 0..1. Default 1 (losses are in
    /// the motor's bm).
    pub gear_efficiency: f64,
    /// Encoder ticks per wheel revolution. Default 8192 (a 2048-line quadrature encoder): at the
    /// no-load 15.4 rad/s that is 40 ticks per 2 ms, well inside the ±127 an 8-bit counter can
    /// tell apart between reads, even if two reads are missed.
    pub encoder_ticks_per_rev: u32,
    /// Largest wheel speed the actuator may command, rad/s. Default 10: 1.6 m/s (5.8 km/h, the
    /// usual indoor powered-chair limit), leaving voltage headroom below the 15.2 rad/s no-load speed.
    pub max_wheel_speed_rad_s: f64,
    /// Holding torque of each wheel's electromagnetic parking brake, N·m. Powered chairs engage
    /// it whenever the motor board is not driving (power off, board watchdog), so a dead
    /// controller stops the chair instead of letting it coast. Default 15: with both wheels,
    /// 2·15/0.16 = 188 N, about 1.6 m/s² on 118 kg, a firm but not violent stop.
    pub brake_torque_nm: f64,
    /// The drive motors (both identical). Default: the seed's values (ch. 13.2).
    pub motor: MotorParams,
}

impl Default for ChairParams {
    fn default() -> Self {
        Self {
            wheel_radius_m: 0.16,
            half_axle_width_m: 0.26,
            com_offset_m: 0.12,
            mass_kg: 115.0,
            yaw_inertia_kgm2: 10.0,
            wheel_inertia_kgm2: 0.04,
            gear_ratio: 1.0,
            gear_efficiency: 1.0,
            encoder_ticks_per_rev: 8192,
            max_wheel_speed_rad_s: 10.0,
            brake_torque_nm: 15.0,
            motor: MotorParams::SEED,
        }
    }
}

impl ChairParams {
    /// Checks every field is finite and in range; names the first bad one.
    pub fn validate(&self) -> Result<(), ModelError> {
        let pos = [
            ("wheel_radius_m", self.wheel_radius_m),
            ("half_axle_width_m", self.half_axle_width_m),
            ("mass_kg", self.mass_kg),
            ("yaw_inertia_kgm2", self.yaw_inertia_kgm2),
            ("gear_ratio", self.gear_ratio),
            ("gear_efficiency", self.gear_efficiency),
            ("max_wheel_speed_rad_s", self.max_wheel_speed_rad_s),
        ];
        for (name, value) in pos {
            if !(value.is_finite() && value > 0.0) {
                return Err(ModelError::InvalidParameter {
                    name,
                    value,
                    why: "must be finite and > 0",
                });
            }
        }
        if !(self.wheel_inertia_kgm2.is_finite() && self.wheel_inertia_kgm2 >= 0.0) {
            return Err(ModelError::InvalidParameter {
                name: "wheel_inertia_kgm2",
                value: self.wheel_inertia_kgm2,
                why: "must be finite and >= 0",
            });
        }
        if !(self.brake_torque_nm.is_finite() && self.brake_torque_nm >= 0.0) {
            return Err(ModelError::InvalidParameter {
                name: "brake_torque_nm",
                value: self.brake_torque_nm,
                why: "must be finite and >= 0",
            });
        }
        if !self.com_offset_m.is_finite() {
            return Err(ModelError::InvalidParameter {
                name: "com_offset_m",
                value: self.com_offset_m,
                why: "must be finite",
            });
        }
        if self.gear_efficiency > 1.0 {
            return Err(ModelError::InvalidParameter {
                name: "gear_efficiency",
                value: self.gear_efficiency,
                why: "must be <= 1",
            });
        }
        if self.encoder_ticks_per_rev == 0 {
            return Err(ModelError::InvalidParameter {
                name: "encoder_ticks_per_rev",
                value: 0.0,
                why: "must be > 0",
            });
        }
        self.motor.validate()
    }

    /// Yaw inertia about the axle centre, `Ic + m·d²`, kg·m² (the (3,3) entry of M(q), eq. 6.26).
    pub fn yaw_inertia_about_axle(&self) -> f64 {
        self.yaw_inertia_kgm2 + self.mass_kg * self.com_offset_m * self.com_offset_m
    }

    /// Inertia one wheel's motor shaft feels in straight driving, kg·m² at the gear motor output:
    /// the wheel, and half the chair's mass at the tyre (`m·r²/2`), reflected through the gear.
    pub fn wheel_load_inertia(&self) -> f64 {
        let r = self.wheel_radius_m;
        (self.wheel_inertia_kgm2 + 0.5 * self.mass_kg * r * r) / (self.gear_ratio * self.gear_ratio)
    }

    /// Steady no-load wheel speed at `volts` on the armature, rad/s: the motor's DC gain
    /// `Km/(bm·Rm + Km²)` (eq. 8.5-8.7 at s = 0) times `volts`, through the gear (15.2 rad/s at
    /// 12 V with the seed's motor and gear 1). Nothing but an external push (a slope, a collision)
    /// turns a wheel faster, so it bounds what an encoder can plausibly report.
    pub fn no_load_wheel_speed_rad_s(&self, volts: f64) -> f64 {
        volts.abs() * self.motor.dc_gain() / self.gear_ratio
    }

    /// The motor with the chair's straight-driving load added to Jm: the plant the wheel-speed
    /// loop really controls on the ground (use it to design a loaded loop with [`crate::pi::design`]).
    pub fn loaded_motor_params(&self) -> MotorParams {
        self.motor.with_load_inertia(self.wheel_load_inertia())
    }
}

/// Wheel slip: a seeded random discrepancy between wheel rotation and ground travel.
///
/// Each wheel's slip `s` follows a first-order Gauss-Markov process (mean `mean`, stationary std
/// `std`, correlation time `correlation_time_s`); the wheel turns `(1 + s)` times as far as its
/// contact point travels, so odometry drifts like on a real floor. Zero std and mean = no slip.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SlipParams {
    /// Mean slip fraction (positive: wheel over-turns). Default 0.
    pub mean: f64,
    /// Stationary standard deviation of the slip fraction. Default 0.
    pub std: f64,
    /// Correlation time of the slip process, s. Default 2.
    pub correlation_time_s: f64,
}

impl Default for SlipParams {
    fn default() -> Self {
        Self {
            mean: 0.0,
            std: 0.0,
            correlation_time_s: 2.0,
        }
    }
}

impl SlipParams {
    /// Checks the fields: finite, |mean| < 0.5, std >= 0, correlation time > 0.
    pub fn validate(&self) -> Result<(), ModelError> {
        if !(self.mean.is_finite() && self.mean.abs() < 0.5) {
            return Err(ModelError::InvalidParameter {
                name: "slip.mean",
                value: self.mean,
                why: "must be in (-0.5, 0.5)",
            });
        }
        if !(self.std.is_finite() && (0.0..0.5).contains(&self.std)) {
            return Err(ModelError::InvalidParameter {
                name: "slip.std",
                value: self.std,
                why: "must be in [0, 0.5)",
            });
        }
        if !(self.correlation_time_s.is_finite() && self.correlation_time_s > 0.0) {
            return Err(ModelError::InvalidParameter {
                name: "slip.correlation_time_s",
                value: self.correlation_time_s,
                why: "must be > 0",
            });
        }
        Ok(())
    }
}
