//! A blank start under the supervisor, as a new building begins: `wheelchair up` with the sensor
//! replaying the real URG-04LX drive `exp1.dat`, the mapper in mapping mode with no map, and the
//! localizer with no map and no initial pose. The two bootstrap each other (the localizer
//! carries the origin by odometry until the grid has walls, then localizes on the growing map);
//! no service may be restarted, the localizer must hand over from dead reckoning to tracking,
//! and a map must be saved at shutdown.

use shared_types::map::GridMap;
use shared_types::supervisor::{self as sv, SupervisedState, SupervisorStatus};
use shared_types::{topics, LaserScan, PoseStatus};
use std::collections::{HashMap, VecDeque};
use std::time::{Duration, Instant};
use wheelchair_tests::{data_dir, TestEnv};

/// Replay pace: the 74.6 s drive in about 25 s.
const SPEED: f64 = 3.0;
/// The laser sits 145 mm ahead of the axle centre (the data set's description).
const LASER_X_M: f64 = 0.145;
/// Final scans kept to compare with the saved map.
const FINAL_SCANS: usize = 50;

fn config(dir: &std::path::Path) -> String {
    let log = data_dir().join("exp1.dat");
    format!(
        "[launch]\nstart_timeout_s = 10.0\nhung_timeout_s = 1.0\n\
         [launch.world]\nenabled = false\n[launch.actuator]\nenabled = false\n\
         [launch.sensor]\nenabled = true\nrestart = \"on-failure\"\n\
         [launch.mapper]\nenabled = true\n[launch.localizer]\nenabled = true\n\
         [launch.planner]\nenabled = false\n[launch.controller]\nenabled = false\n\
         [launch.console]\nenabled = false\n\
         [sensor]\nbackend = \"replay\"\n[sensor.replay]\nlog = \"{}\"\nspeed = {SPEED}\n\
         [mapper]\nmode = \"mapping\"\nsave_path = \"{}\"\nlaser_x_m = {LASER_X_M}\n\
         [localizer]\nlaser_offset = [{LASER_X_M}, 0.0, 0.0]\n",
        log.display(),
        dir.join("map.yaml").display()
    )
}

fn row_state(s: &SupervisorStatus, name: &str) -> (SupervisedState, u32) {
    let r = s
        .rows()
        .iter()
        .find(|r| shared_types::msg::read_str(&r.service) == name)
        .unwrap_or_else(|| panic!("no status row for {name}"));
    (SupervisedState::from_u8(r.state), r.restarts)
}

/// Fraction of the scans' valid endpoints (laser at `pose * (LASER_X_M, 0, 0)`) that fall in an
/// occupied cell of `map`.
fn endpoint_agreement(map: &GridMap, scans: &[(LaserScan, [f64; 3])]) -> f64 {
    let (mut on, mut total) = (0usize, 0usize);
    for (s, [x, y, th]) in scans {
        let (lx, ly) = (x + LASER_X_M * th.cos(), y + LASER_X_M * th.sin());
        for i in 0..s.count as usize {
            let Some(d) = s.range_m(i) else { continue };
            let a = th + s.angle(i) as f64;
            let (ex, ey) = (lx + d as f64 * a.cos(), ly + d as f64 * a.sin());
            total += 1;
            if let Some((ci, cj)) = map.cell_of(ex, ey) {
                on += GridMap::is_occupied_value(map.get(ci, cj)) as usize;
            }
        }
    }
    on as f64 / total.max(1) as f64
}

#[test]
fn a_blank_start_on_the_real_drive_maps_the_building_with_no_restart() {
    let mut env = TestEnv::new("blank");
    let path = env.dir.path().join("blank.toml");
    std::fs::write(&path, config(env.dir.path())).unwrap();
    env.spawn(
        "sup",
        "wheelchair",
        &["up", "--config", path.to_str().unwrap()],
    );
    let rt = env.runtime("test");
    let status = rt.subscriber(&sv::STATUS).unwrap();
    let poses = rt.subscriber(&topics::POSE).unwrap();
    let scans = rt.subscriber(&topics::SCAN).unwrap();
    let mut pose_at: HashMap<u64, ([f64; 3], PoseStatus)> = HashMap::new();
    let mut recent: VecDeque<LaserScan> = VecDeque::new();
    let mut statuses: Vec<PoseStatus> = Vec::new();
    let mut latest: Option<SupervisorStatus> = None;
    // The drive lasts 74.6 s / SPEED; bounded at three times that plus start-up.
    let bound = Duration::from_secs_f64(3.0 * 74.6 / SPEED + 20.0);
    let deadline = Instant::now() + bound;
    loop {
        while let Some(p) = poses.take().unwrap() {
            let st = p.status();
            if statuses.last() != Some(&st) {
                statuses.push(st);
            }
            pose_at.insert(p.header().stamp_ns, ([p.x, p.y, p.theta], st));
        }
        while let Some(s) = scans.take().unwrap() {
            if recent.len() == FINAL_SCANS {
                recent.pop_front();
            }
            recent.push_back(*s);
        }
        if let Some(s) = status.latest().unwrap() {
            latest = Some(*s);
        }
        if let Some(s) = &latest {
            for name in ["sensor", "mapper", "localizer"] {
                let (_, restarts) = row_state(s, name);
                assert_eq!(
                    restarts,
                    0,
                    "{name} was restarted; supervisor stderr:\n{}",
                    env.stderr("sup")
                );
            }
            if row_state(s, "sensor").0 == SupervisedState::Exited {
                break;
            }
        }
        assert!(
            Instant::now() < deadline,
            "the replay did not finish within {bound:?}; the first pose statuses {:?}; \
             supervisor stderr:\n{}",
            &statuses[..statuses.len().min(4)],
            env.stderr("sup")
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    // The poses of the last scans still in flight.
    std::thread::sleep(Duration::from_millis(300));
    while let Some(p) = poses.take().unwrap() {
        pose_at.insert(p.header().stamp_ns, ([p.x, p.y, p.theta], p.status()));
    }
    // This test's node goes before the supervisor's shutdown removes the namespace.
    drop((scans, poses, status, rt));
    // Ordered shutdown: the mapper saves on SIGTERM.
    env.signal("sup", libc::SIGTERM);
    let exit = env.wait_exit("sup", Duration::from_secs(20));
    assert!(exit.success(), "supervisor exit {exit:?}");

    // Dead-reckoned first, then tracking on the map it bootstrapped.
    let first = &statuses[..statuses.len().min(4)];
    assert_eq!(
        statuses.first(),
        Some(&PoseStatus::Initializing),
        "{first:?}"
    );
    assert!(statuses.contains(&PoseStatus::Tracking), "{first:?}");
    let map = GridMap::load_yaml(env.dir.path().join("map.yaml")).expect("the saved map");
    let count = |f: fn(u8) -> bool| map.cells.iter().filter(|&&v| f(v)).count();
    let (free, walls) = (
        count(GridMap::is_free_value),
        count(GridMap::is_occupied_value),
    );
    let known = map
        .cells
        .iter()
        .filter(|&&v| v != shared_types::CELL_UNKNOWN)
        .count();
    // The drive is through a lab room: the map must hold at least a small room's worth, 10 m^2
    // of free floor (4000 cells of 5 cm) and 20 m of wall (400 cells); a bootstrap that fused
    // nothing, or only the first scans, holds far less.
    assert!(
        free >= 4000 && walls >= 400,
        "the saved map has {free} free and {walls} occupied cells"
    );
    let tracked: Vec<(LaserScan, [f64; 3])> = recent
        .iter()
        .filter_map(|s| match pose_at.get(&s.header.stamp_ns) {
            Some(&(p, PoseStatus::Tracking | PoseStatus::Initializing)) => Some((*s, p)),
            _ => None,
        })
        .collect();
    // How sharp the walls are at the final poses (scan matching, which would make them sharp,
    // is not part of this start): reported, not bounded.
    eprintln!(
        "blank start: map {} x {} cells, {known} known; endpoint agreement {:.3} over the {} \
         final scans with a pose; {} status changes, the first {:?}",
        map.width,
        map.height,
        endpoint_agreement(&map, &tracked),
        tracked.len(),
        statuses.len(),
        &statuses[..statuses.len().min(4)]
    );
}
