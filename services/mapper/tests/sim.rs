//! In-process checks of the mapper against geometry: scans simulated by ray casting
//! ([`shared_types::geometry::raycast`]) in synthetic worlds.

use shared_types::geometry::raycast;
use shared_types::map::GridMap;
use shared_types::{LaserScan, CELL_MAX};
use wheelchair_mapper::{Mapper, MapperConfig, Mode, OccupancyMap, Pose2};

/// URG-04LX geometry: 682 beams over 239.77 degrees, 0.02..5.6 m.
fn urg_scan(world: &GridMap, laser: &Pose2) -> LaserScan {
    let mut s: LaserScan = bytemuck::Zeroable::zeroed();
    s.count = 682;
    s.angle_increment = (360.0f32 / 1024.0).to_radians();
    s.angle_min = -(s.angle_increment * 341.0);
    s.range_min_m = 0.02;
    s.range_max_m = 5.6;
    for i in 0..682 {
        let a = laser.theta + s.angle(i) as f64;
        let r = raycast(world, laser.x, laser.y, a, 5.6, GridMap::is_occupied_value);
        // Rounded up: a hit on a cell face lies inside the wall cell, as in the world.
        s.ranges_mm[i] = (r * 1000.0).ceil() as u16;
    }
    s
}

/// A room of `w x h` cells at 0.05 m, walls one cell thick on the border, interior free.
fn room(w: u32, h: u32) -> GridMap {
    GridMap::walled_room(w, h, 0.05)
}

#[test]
fn one_scan_in_a_room_marks_free_and_occupied_cells_where_the_geometry_says() {
    // Room 4 m x 3 m (80 x 60 cells); the wall faces are at x = 0.05, 3.95 and y = 0.05, 2.95.
    let world = room(80, 60);
    let cfg = MapperConfig::default();
    let mut mapper = Mapper::new(&cfg, OccupancyMap::blank(0.05, cfg.clamp()));
    // Facing +x: the URG's 240-degree field of view sees every wall but a wedge behind.
    let laser = Pose2::new(1.52, 1.47, 0.0);
    let scan = urg_scan(&world, &laser);
    let stats = mapper.insert_at(&scan, &laser);
    assert_eq!(stats.hits, 682, "every beam hits a wall within 5.6 m");
    let map = mapper.map().view().clone();

    // The cell containing each beam's endpoint, computed from the geometry alone (wall faces),
    // is marked occupied (one hit: p = p_hit = 0.7 >= 0.65).
    let mut endpoint_cells = std::collections::HashSet::new();
    for i in 0..682 {
        let a = scan.angle(i) as f64;
        let (c, s) = (a.cos(), a.sin());
        let tx = if c > 0.0 {
            (3.95 - 1.52) / c
        } else if c < 0.0 {
            (0.05 - 1.52) / c
        } else {
            f64::INFINITY
        };
        let ty = if s > 0.0 {
            (2.95 - 1.47) / s
        } else if s < 0.0 {
            (0.05 - 1.47) / s
        } else {
            f64::INFINITY
        };
        let t = tx.min(ty);
        // Sampled a hair past the face, inside the wall cell (the sensor rounds to 1 mm).
        let (x, y) = (1.52 + (t + 0.0015) * c, 1.47 + (t + 0.0015) * s);
        let (ci, cj) = map.cell_of(x, y).expect("endpoint inside the grid");
        endpoint_cells.insert((ci, cj));
        let v = map.get(ci, cj);
        assert!(
            GridMap::is_occupied_value(v),
            "beam {i}: endpoint cell ({ci},{cj}) = {v} is not occupied"
        );
    }

    let mut counts = (0, 0, 0); // free, occupied, unknown among checked cells
    for j in 0..map.height {
        for i in 0..map.width {
            let (x, y) = map.center_of(i, j);
            let v = map.get(i, j);
            let p = shared_types::cell_probability(v);
            let inside = x > 0.05 && x < 3.95 && y > 0.05 && y < 2.95;
            if !inside {
                // Nothing beyond the hit: past the wall faces only the wall cells holding hits
                // change, and they become occupied, never free.
                if let Some(p) = p {
                    let (wi, wj) = world.cell_of(x, y).expect("same geometry");
                    assert!(
                        GridMap::is_occupied_value(world.get(wi, wj))
                            && endpoint_cells.contains(&(i, j)),
                        "cell ({i},{j}) beyond the wall faces was changed to {v}"
                    );
                    assert!(p > 0.5, "wall cell ({i},{j}) marked free: {v}");
                } else {
                    counts.2 += 1;
                }
                continue;
            }
            let (dx, dy) = (x - laser.x, y - laser.y);
            let bearing = dy.atan2(dx);
            let range = dx.hypot(dy);
            // The distance from the laser to the wall along this cell's bearing.
            let (c, s) = (bearing.cos(), bearing.sin());
            let tx = if c > 0.0 {
                (3.95 - 1.52) / c
            } else {
                (0.05 - 1.52) / c
            };
            let ty = if s > 0.0 {
                (2.95 - 1.47) / s
            } else {
                (0.05 - 1.47) / s
            };
            let wall = tx.min(ty);
            // Lobe before the hit: 2 sigma, sigma = max(3% of the range, half a cell); plus the
            // half-diagonal of a cell for cells the beam only clips.
            let lobe = 2.0 * (0.03 * wall).max(0.025) + 0.036;
            let (amin, amax) = (scan.angle(0) as f64, scan.angle(681) as f64);
            let in_fov = bearing > amin + 0.01 && bearing < amax - 0.01;
            if in_fov && range > 0.04 && range < wall - lobe {
                assert!(
                    GridMap::is_free_value(v) || p.is_some_and(|p| p < 0.5),
                    "cell ({i},{j}) at {range:.2} m (wall at {wall:.2}) is not free: {v}"
                );
                counts.0 += 1;
            } else if range > 0.1 && {
                // Beyond the outermost beams by more than the cell's own angular half-width.
                let half = 0.0354 / range + 0.005;
                bearing < amin - half || bearing > amax + half
            } {
                assert_eq!(p, None, "cell ({i},{j}) at ({x:.3},{y:.3}) bearing {bearing:.3} behind the laser was changed");
                counts.2 += 1;
            }
            if p.is_some_and(|p| p > 0.5) {
                // Occupied evidence only in the lobe next to a wall face.
                assert!(
                    range >= wall - lobe,
                    "cell ({i},{j}) at {range:.2} m is occupied but the wall is at {wall:.2} m"
                );
                counts.1 += 1;
            }
        }
    }
    // No cell was updated twice: from blank, one scan leaves free cells at exactly one p_miss
    // update (0.35 -> 89; two would give 0.22 -> 57), hits at one p_hit (0.7 -> 178) and lobe
    // cells between the prior and one hit.
    let miss = shared_types::cell_from_probability(0.35);
    let hit = shared_types::cell_from_probability(0.7);
    for (k, &v) in map.cells.iter().enumerate() {
        assert!(
            v == shared_types::CELL_UNKNOWN || v == miss || (127..=hit).contains(&v),
            "cell {k} = {v}: not a single update"
        );
    }
    // The checks covered most of the room (4524 interior cells, 240-degree view).
    assert!(counts.0 > 2500, "free cells checked: {}", counts.0);
    assert!(counts.2 > 100, "unknown cells checked: {}", counts.2);
}

#[test]
fn a_passer_by_appears_then_is_cleared_within_10_scans_in_navigation_mode() {
    // Static map: a 6 m x 5 m room. The passer-by: a 0.4 m x 0.4 m block 2 m ahead.
    let static_map = room(120, 100);
    let dir = tempfile::tempdir().unwrap();
    let yaml = dir.path().join("static.yaml");
    static_map.save_yaml(&yaml).unwrap();
    let cfg = MapperConfig {
        mode: Mode::Navigation,
        prior_map: Some(yaml.to_string_lossy().into_owned()),
        ..Default::default()
    };
    let prior = GridMap::load_yaml(&yaml).unwrap();
    let mut mapper = Mapper::new(&cfg, OccupancyMap::from_prior(prior, cfg.clamp()));
    let laser = Pose2::new(1.0, 2.5, 0.0);
    let mut world = static_map.clone();
    for j in 0..8 {
        for i in 0..8 {
            let (ci, cj) = world
                .cell_of(3.025 + i as f64 * 0.05, 2.325 + j as f64 * 0.05)
                .unwrap();
            let k = world.index(ci, cj);
            world.cells[k] = CELL_MAX;
        }
    }
    // The face the laser sees: the block's first column, looked up by world position (the
    // mapper's grid may grow and shift).
    let face = |m: &Mapper| -> Vec<u8> {
        (0..8)
            .map(|j| {
                let v = m.map().view();
                let (i, j) = v.cell_of(3.025, 2.325 + j as f64 * 0.05).unwrap();
                v.get(i, j)
            })
            .collect()
    };
    let occupied = |m: &Mapper| {
        face(m)
            .iter()
            .filter(|&&v| GridMap::is_occupied_value(v))
            .count()
    };
    // Before: the face is free (the static map's interior).
    assert!(face(&mapper).iter().all(|&v| GridMap::is_free_value(v)));
    // The person stands there for 30 scans (3 s): the face becomes occupied and saturates.
    let mut appeared_after = None;
    for k in 0..30 {
        mapper.insert_at(&urg_scan(&world, &laser), &laser);
        if appeared_after.is_none() && occupied(&mapper) == 8 {
            appeared_after = Some(k + 1);
        }
    }
    let appeared_after = appeared_after.expect("the passer-by never appeared");
    // From the free clamp (0.12) to occupied (0.65) with p_hit 0.7: ceil((0.619+1.992)/0.847) = 4.
    assert!(appeared_after <= 4, "appeared after {appeared_after} scans");
    // The person leaves: every cell of the face is free again within 10 scans.
    let mut cleared_after = None;
    for k in 0..10 {
        mapper.insert_at(&urg_scan(&static_map, &laser), &laser);
        if face(&mapper).iter().all(|&v| GridMap::is_free_value(v)) {
            cleared_after = Some(k + 1);
            break;
        }
    }
    let cleared_after = cleared_after.expect("the passer-by was not cleared within 10 scans");
    eprintln!("passer-by: occupied after {appeared_after} scans, free again after {cleared_after}");
    // Upper clamp 0.97 to free (0.196) with p_miss 0.35: ceil((3.476+1.411)/0.619) = 8.
    assert!(cleared_after <= 8, "cleared after {cleared_after} scans");
    // The static walls survive: the wall cells the laser hits stay occupied.
    let (wi, wj) = mapper.map().view().cell_of(5.97, 2.5).unwrap();
    assert!(GridMap::is_occupied_value(mapper.map().view().get(wi, wj)));
}

#[test]
fn scans_are_fused_at_the_pose_matching_their_time_stamp() {
    let world = room(80, 60);
    let cfg = MapperConfig::default();
    let mut mapper = Mapper::new(&cfg, OccupancyMap::blank(0.05, cfg.clamp()));
    let truth = Pose2::new(1.5, 1.5, 0.3);
    let mut scan = urg_scan(&world, &truth);
    scan.header.stamp_ns = 1_050_000_000;
    // Poses at 1.0 s and 1.1 s bracket the scan at 1.05 s; their mean is the true pose.
    let mut p: shared_types::PoseEstimate = bytemuck::Zeroable::zeroed();
    p.status = shared_types::PoseStatus::Tracking as u8;
    for (t, dx) in [(1_000_000_000u64, -0.1), (1_100_000_000u64, 0.1)] {
        p.header.stamp_ns = t;
        p.x = truth.x + dx;
        p.y = truth.y;
        p.theta = truth.theta;
        mapper.on_pose(&p);
    }
    assert_eq!(mapper.on_scan(&scan, 1_060_000_000), 1);
    // The wall hit straight ahead must be where the truth says: at x = 3.95 face.
    let a = 0.3f64;
    let t = (3.95 - 1.5) / a.cos();
    let (x, y) = (1.5 + (t + 0.002) * a.cos(), 1.5 + (t + 0.002) * a.sin());
    let v = mapper.map().view();
    let (i, j) = v.cell_of(x, y).unwrap();
    assert!(
        GridMap::is_occupied_value(v.get(i, j)),
        "interpolated pose used"
    );
    // A scan with no pose near it waits, then is dropped.
    scan.header.stamp_ns = 5_000_000_000;
    assert_eq!(mapper.on_scan(&scan, 5_000_000_000), 0);
    assert_eq!(mapper.process_pending(6_000_000_000), 0);
    assert_eq!(mapper.counters().scans_dropped, 1);
    assert_eq!(mapper.counters().scans_inserted, 1);
}

#[test]
fn the_laser_mounting_offset_is_applied() {
    // The laser sits 0.30 m ahead of the axle, turned 90 degrees left.
    let world = room(80, 60);
    let cfg = MapperConfig {
        laser_x_m: 0.30,
        laser_yaw_rad: std::f64::consts::FRAC_PI_2,
        ..Default::default()
    };
    let mut mapper = Mapper::new(&cfg, OccupancyMap::blank(0.05, cfg.clamp()));
    let robot = Pose2::new(1.5, 1.5, 0.0);
    let laser = Pose2::new(1.8, 1.5, std::f64::consts::FRAC_PI_2);
    let scan = urg_scan(&world, &laser);
    mapper.insert_at(&scan, &robot);
    let v = mapper.map().view();
    // Beam 341 points along the laser's x axis: +y in the map, hitting the y = 2.95 face at
    // x = 1.8 (the laser's x, not the axle's 1.5).
    let (i, j) = v.cell_of(1.8, 2.951).unwrap();
    assert!(GridMap::is_occupied_value(v.get(i, j)));
    let (i, j) = v.cell_of(1.8, 1.6).unwrap();
    // One pass of free evidence: p = p_miss = 0.35 (cell value 89), below the 0.5 prior.
    assert_eq!(v.get(i, j), shared_types::cell_from_probability(0.35));
    // Directly behind the laser (-y of it) is its blind wedge: still unknown.
    let (i, j) = v.cell_of(1.8, 0.3).unwrap();
    assert_eq!(v.get(i, j), shared_types::CELL_UNKNOWN, "behind the laser");
}
