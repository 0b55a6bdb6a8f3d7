//! The deploy configs agree on the laser's mounting: every service that turns ranges into
//! points (mapper, localizer, controller, console, and in simulation the simulated laser
//! itself) must place the laser at the same pose in the base frame. A mapper that put the
//! laser on the axle while it sat 0.145 m ahead painted each hit 0.145 m short of the wall it
//! came from; in the TurtleBot3 arena those phantom obstacles closed the passages between the
//! pillars.
//!
//! They also keep the stop budget of docs/DESIGN.md: with the wheel side down (the controller or
//! the actuator), the chair's fastest wheel must be at rest within 300 ms, which bounds the top
//! wheel speed the controller may command. Recomputed here from the physics the configs state.

use std::path::Path;

fn load(name: &str) -> toml::Table {
    let path = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../deploy/config")
        .join(name);
    let text = std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    text.parse()
        .unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

fn number(cfg: &toml::Table, path: &[&str]) -> f64 {
    let mut v = cfg
        .get(path[0])
        .unwrap_or_else(|| panic!("no [{}]", path[0]));
    for k in &path[1..] {
        v = v
            .get(*k)
            .unwrap_or_else(|| panic!("no {} in the config", path.join(".")));
    }
    v.as_float()
        .unwrap_or_else(|| panic!("{} is not a number: {v}", path.join(".")))
}

/// (x ahead, y left, yaw) of the laser as each service is configured.
fn mounts(cfg: &toml::Table, sim: bool) -> Vec<(&'static str, [f64; 3])> {
    let offset = cfg["localizer"]["laser_offset"]
        .as_array()
        .expect("localizer.laser_offset is an array");
    assert_eq!(offset.len(), 3, "localizer.laser_offset is [x, y, yaw]");
    let o = |i: usize| offset[i].as_float().expect("laser_offset numbers");
    let mut m = vec![
        (
            "mapper",
            [
                number(cfg, &["mapper", "laser_x_m"]),
                number(cfg, &["mapper", "laser_y_m"]),
                number(cfg, &["mapper", "laser_yaw_rad"]),
            ],
        ),
        ("localizer", [o(0), o(1), o(2)]),
        (
            "controller",
            [
                number(cfg, &["controller", "laser_x_m"]),
                number(cfg, &["controller", "laser_y_m"]),
                number(cfg, &["controller", "laser_yaw_rad"]),
            ],
        ),
    ];
    if sim {
        m.push((
            "sensor.sim",
            [
                number(cfg, &["sensor", "sim", "mount_x_m"]),
                number(cfg, &["sensor", "sim", "mount_y_m"]),
                number(cfg, &["sensor", "sim", "mount_yaw_rad"]),
            ],
        ));
    }
    m
}

fn assert_one_mounting(name: &str, sim: bool) {
    let cfg = load(name);
    let m = mounts(&cfg, sim);
    let (first, reference) = m[0];
    for (svc, pose) in &m {
        for k in 0..3 {
            assert!(
                (pose[k] - reference[k]).abs() < 1e-9,
                "{name}: [{svc}] places the laser at {pose:?}, [{first}] at {reference:?}"
            );
        }
    }
    let console = number(&cfg, &["console", "laser_offset_x"]);
    assert!(
        (console - reference[0]).abs() < 1e-9,
        "{name}: [console] laser_offset_x {console} but [{first}] {}",
        reference[0]
    );
    // The prototype's URG-04LX sits 0.145 m ahead of the axle (the fact the configs encode).
    assert!(
        (reference[0] - 0.145).abs() < 1e-9,
        "{name}: laser {} m ahead, the prototype's is 0.145 m",
        reference[0]
    );
}

#[test]
fn robot_config_places_the_laser_once() {
    assert_one_mounting("robot.toml", false);
}

#[test]
fn sim_config_places_the_laser_where_the_simulated_laser_is() {
    assert_one_mounting("sim.toml", true);
}

/// The boards' own command watchdog, s (the real boards' fixed 100 ms, `wheelchair_actuator::
/// protocol::BOARD_WATCHDOG_S`; the simulated boards take theirs from `[world]`).
const BOARD_WATCHDOG_S: f64 = 0.1;
/// The motor supply, V (the seed's 12 V gear motors; the boards clamp to it).
const SUPPLY_V: f64 = 12.0;
/// The stop budget of DESIGN.md, s, and what of it is left for the host (scheduling, sampling).
const STOP_BUDGET_S: f64 = 0.3;
const HOST_MARGIN_S: f64 = 0.03;

/// Time from the wheel side going down to the fastest wheel at rest, s, for (actuator down,
/// controller down), from the chair's physics in `cfg`.
///
/// One wheel carries J = J_m N² + J_w + m r² / 2 (half the chair, straight-line braking). The
/// parking brake alone gives τ_b / J; with the actuator alive its deadman also drives −U, whose
/// torque N K_m U / R_m only grows with speed (back EMF adds to it): the decelerations used are
/// lower bounds, so the stop times are upper bounds.
/// Actuator down: the boards' watchdog after the last drive (at most one actuator period
/// earlier). Controller down: the actuator's deadman after the last command (at most one
/// controller period earlier).
fn stop_times(cfg: &toml::Table, watchdog_s: f64) -> (f64, f64) {
    let c = |k: &str| number(cfg, &["actuator", "chair", k]);
    let m = |k: &str| number(cfg, &["actuator", "chair", "motor", k]);
    let n = c("gear_ratio");
    let j = m("jm") * n * n
        + c("wheel_inertia_kgm2")
        + c("mass_kg") * c("wheel_radius_m").powi(2) / 2.0;
    let brake = c("brake_torque_nm") / j;
    let motor = n * m("km") * SUPPLY_V / m("rm") / j;
    let w_max = number(cfg, &["controller", "max_wheel_speed_rad_s"]);
    let period = match number(cfg, &["actuator", "period_s"]) {
        p if p > 0.0 => p,
        _ => 0.002, // the seed's rule gives 1.97 ms
    };
    let actuator_down = watchdog_s + period + w_max / brake;
    let controller_down = number(cfg, &["actuator", "deadman_timeout_s"])
        + 1.0 / number(cfg, &["controller", "rate_hz"])
        + w_max / (brake + motor);
    (actuator_down, controller_down)
}

fn assert_stop_budget(name: &str) {
    let cfg = load(name);
    let watchdog = match cfg.get("world") {
        Some(_) => number(&cfg, &["world", "board_watchdog_ms"]) * 1e-3,
        None => BOARD_WATCHDOG_S,
    };
    let (a, c) = stop_times(&cfg, watchdog);
    let limit = STOP_BUDGET_S - HOST_MARGIN_S;
    assert!(
        a <= limit && c <= limit,
        "{name}: at controller.max_wheel_speed_rad_s the fastest wheel is at rest {a:.3} s after \
         the actuator dies and {c:.3} s after the controller dies; the budget is {STOP_BUDGET_S} s \
         with {HOST_MARGIN_S} s left for the host"
    );
    // The profile's top speed fits under the wheel limit (else the wheel clamp, not the profile,
    // would set the speed on straights and the tracking would lag).
    let v = number(&cfg, &["controller", "max_speed_m_s"]);
    let w = number(&cfg, &["controller", "max_wheel_speed_rad_s"]);
    let r = number(&cfg, &["actuator", "chair", "wheel_radius_m"]);
    assert!(
        v <= w * r + 1e-9,
        "{name}: controller.max_speed_m_s {v} is above the wheel limit {w} rad/s x {r} m"
    );
}

#[test]
fn robot_config_stops_within_the_budget() {
    assert_stop_budget("robot.toml");
}

#[test]
fn sim_config_stops_within_the_budget() {
    assert_stop_budget("sim.toml");
}

#[test]
fn the_previous_top_speed_breaks_the_budget() {
    // The check can fail: at the library default (4.5 rad/s, 0.72 m/s) the boards' watchdog
    // stop takes 0.1 + 0.46 s.
    let mut cfg = load("sim.toml");
    cfg["controller"]["max_wheel_speed_rad_s"] = toml::Value::Float(4.5);
    let (a, c) = stop_times(&cfg, 0.1);
    assert!(a > 0.5 && c > 0.4, "{a} {c}");
}
