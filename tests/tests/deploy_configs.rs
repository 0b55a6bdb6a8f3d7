//! The deploy configs agree on the laser's mounting: every service that turns ranges into
//! points (mapper, localizer, controller, console, and in simulation the simulated laser
//! itself) must place the laser at the same pose in the base frame. A mapper that put the
//! laser on the axle while it sat 0.145 m ahead painted each hit 0.145 m short of the wall it
//! came from; in the TurtleBot3 arena those phantom obstacles closed the passages between the
//! pillars.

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
