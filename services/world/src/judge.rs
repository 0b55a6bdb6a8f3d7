//! Judging a run from the true pose: clearance, collisions, distance, trajectory.
//!
//! The world map's distance field ([`shared_types::geometry::obstacle_distance_m`], computed once
//! at load) gives the centre-to-centre distance from every cell to the nearest occupied cell. The
//! footprint is a disc of radius `R` around the axle centre; an occupied cell is treated as a disc
//! of radius `res/2` around its centre. So `clearance = D(p) − res/2 − R`, with `D(p)` bilinearly
//! interpolated between cell centres, and the footprint touches an occupied cell when
//! `clearance ≤ 0`. Treating square cells as discs errs by at most `res·(√2 − 1)/2` (1 cm at
//! 5 cm cells). A pose outside the map counts as touching (the map edge is a wall).

use shared_types::geometry::obstacle_distance_m;
use shared_types::map::GridMap;

/// One recorded true pose.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrajectorySample {
    /// Simulated time, s.
    pub t_s: f64,
    /// Axle-centre x, m.
    pub x: f64,
    /// Axle-centre y, m.
    pub y: f64,
    /// Heading, rad.
    pub theta: f64,
    /// Forward speed, m/s.
    pub v: f64,
    /// Yaw rate, rad/s.
    pub omega: f64,
}

/// The distance field of the world map and its geometry.
#[derive(Debug, Clone)]
struct Field {
    width: u32,
    height: u32,
    resolution: f64,
    origin_x: f64,
    origin_y: f64,
    dist: Vec<f32>,
}

impl Field {
    /// Bilinear interpolation of the distance field at `(x, y)`; `None` outside the map.
    fn distance_at(&self, x: f64, y: f64) -> Option<f64> {
        let fx = (x - self.origin_x) / self.resolution - 0.5;
        let fy = (y - self.origin_y) / self.resolution - 0.5;
        let (w, h) = (self.width as f64, self.height as f64);
        if !(fx >= -0.5 && fy >= -0.5 && fx < w - 0.5 && fy < h - 0.5) {
            return None;
        }
        let i0 = fx.floor().clamp(0.0, w - 1.0);
        let j0 = fy.floor().clamp(0.0, h - 1.0);
        let i1 = (i0 + 1.0).min(w - 1.0);
        let j1 = (j0 + 1.0).min(h - 1.0);
        let (ax, ay) = ((fx - i0).clamp(0.0, 1.0), (fy - j0).clamp(0.0, 1.0));
        let d = |i: f64, j: f64| self.dist[j as usize * self.width as usize + i as usize] as f64;
        let (d00, d10, d01, d11) = (d(i0, j0), d(i1, j0), d(i0, j1), d(i1, j1));
        if !(d00.is_finite() && d10.is_finite() && d01.is_finite() && d11.is_finite()) {
            // No occupied cell anywhere (all infinite) or at the far edge of one: nearest sample.
            let (i, j) = (
                (fx + 0.5).floor().clamp(0.0, w - 1.0),
                (fy + 0.5).floor().clamp(0.0, h - 1.0),
            );
            return Some(d(i, j));
        }
        let top = d00 * (1.0 - ax) + d10 * ax;
        let bottom = d01 * (1.0 - ax) + d11 * ax;
        Some(top * (1.0 - ay) + bottom * ay)
    }
}

/// Clearance, collision count, distance travelled and the recorded trajectory of one run.
#[derive(Debug, Clone)]
pub struct Judge {
    field: Option<Field>,
    footprint_radius_m: f64,
    min_clearance_m: f64,
    collisions: u32,
    in_collision: bool,
    distance_m: f64,
    last_xy: Option<(f64, f64)>,
    trajectory: Vec<TrajectorySample>,
}

impl Judge {
    /// A judge for `map` (None: an empty world) and a disc footprint of `footprint_radius_m`.
    pub fn new(map: Option<&GridMap>, footprint_radius_m: f64) -> Self {
        let field = map.map(|m| Field {
            width: m.width,
            height: m.height,
            resolution: m.resolution,
            origin_x: m.origin_x,
            origin_y: m.origin_y,
            dist: obstacle_distance_m(m),
        });
        Self {
            field,
            footprint_radius_m,
            min_clearance_m: f64::INFINITY,
            collisions: 0,
            in_collision: false,
            distance_m: 0.0,
            last_xy: None,
            trajectory: Vec::new(),
        }
    }

    /// Clearance of the footprint at `(x, y)`, m (negative: overlapping an occupied cell;
    /// `-∞` outside the map; `+∞` with no occupied cell in the map).
    pub fn clearance_at(&self, x: f64, y: f64) -> f64 {
        match &self.field {
            None => f64::INFINITY,
            Some(f) => match f.distance_at(x, y) {
                None => f64::NEG_INFINITY,
                Some(d) => d - 0.5 * f.resolution - self.footprint_radius_m,
            },
        }
    }

    /// Judges the chair at `(x, y)`: updates minimum clearance, distance travelled, and counts a
    /// new collision each time the footprint goes from clear to touching. Call at every physics
    /// substep so no contact is missed.
    pub fn on_pose(&mut self, x: f64, y: f64) {
        let c = self.clearance_at(x, y);
        self.min_clearance_m = self.min_clearance_m.min(c);
        let touching = c <= 0.0;
        if touching && !self.in_collision {
            self.collisions += 1;
        }
        self.in_collision = touching;
        if let Some((px, py)) = self.last_xy {
            self.distance_m += ((x - px).powi(2) + (y - py).powi(2)).sqrt();
        }
        self.last_xy = Some((x, y));
    }

    /// Appends a trajectory sample (the world records at its TruthPose rate).
    pub fn record(&mut self, s: TrajectorySample) {
        self.trajectory.push(s);
    }

    /// Smallest clearance so far, m (+∞ before the first pose or in an empty world).
    pub fn min_clearance_m(&self) -> f64 {
        self.min_clearance_m
    }
    /// Number of distinct contacts so far.
    pub fn collisions(&self) -> u32 {
        self.collisions
    }
    /// Whether the footprint touches an occupied cell now.
    pub fn in_collision(&self) -> bool {
        self.in_collision
    }
    /// Path length of the axle centre so far, m.
    pub fn distance_m(&self) -> f64 {
        self.distance_m
    }
    /// The recorded trajectory.
    pub fn trajectory(&self) -> &[TrajectorySample] {
        &self.trajectory
    }

    /// The trajectory as CSV with a header line `t_s,x,y,theta,v,omega`.
    pub fn trajectory_csv(&self) -> String {
        let mut s = String::from("t_s,x,y,theta,v,omega\n");
        for p in &self.trajectory {
            s.push_str(&format!(
                "{:.4},{:.5},{:.5},{:.5},{:.5},{:.5}\n",
                p.t_s, p.x, p.y, p.theta, p.v, p.omega
            ));
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A 4 m x 4 m room of 5 cm cells, walls one cell thick on the border, origin (0, 0).
    fn room() -> GridMap {
        GridMap::walled_room(80, 80, 0.05)
    }

    #[test]
    fn clearance_in_a_room_is_distance_to_the_wall_minus_radius() {
        let m = room();
        let j = Judge::new(Some(&m), 0.30);
        // The left wall's cell centres are at x = 0.025; its inner face at x = 0.05.
        // At x = 1.0 (y mid-room) the face is 0.95 m away: clearance 0.95 - 0.30 = 0.65 m.
        let c = j.clearance_at(1.0, 2.0);
        assert!((c - 0.65).abs() < 1e-6, "clearance {c}");
        // Between cell centres the interpolation stays within 1 mm of the true face distance.
        let c = j.clearance_at(1.013, 2.0);
        assert!((c - (1.013 - 0.05 - 0.30)).abs() < 1e-3, "clearance {c}");
    }

    #[test]
    fn approaching_a_wall_counts_one_collision_per_contact() {
        let m = room();
        let mut j = Judge::new(Some(&m), 0.30);
        // Drive from x = 2 to x = 0.2 (touching at x < 0.35) and back, twice.
        for pass in 0..2 {
            for k in 0..=180 {
                j.on_pose(2.0 - k as f64 * 0.01, 2.0);
            }
            assert!(j.in_collision(), "pass {pass}");
            for k in 0..=180 {
                j.on_pose(0.2 + k as f64 * 0.01, 2.0);
            }
            assert!(!j.in_collision());
        }
        assert_eq!(j.collisions(), 2);
        // Deepest point x = 0.2: clearance 0.2 - 0.05 - 0.30 = -0.15 m.
        assert!(
            (j.min_clearance_m() + 0.15).abs() < 1e-6,
            "{}",
            j.min_clearance_m()
        );
        assert!(
            (j.distance_m() - 4.0 * 1.8).abs() < 1e-9,
            "distance {}",
            j.distance_m()
        );
    }

    #[test]
    fn recorded_tb3_map_walls_collide_and_outside_is_a_wall() {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/tb3_map.yaml");
        let m = GridMap::load_yaml(path).unwrap();
        let j = Judge::new(Some(&m), 0.20);
        // The centre of an occupied cell of the recorded map collides.
        let (i, jj) = (0..m.height)
            .flat_map(|j| (0..m.width).map(move |i| (i, j)))
            .find(|&(i, j)| GridMap::is_occupied_value(m.get(i, j)))
            .unwrap();
        let (x, y) = m.center_of(i, jj);
        assert!(j.clearance_at(x, y) < 0.0);
        assert!(
            j.clearance_at(1e6, 0.0) == f64::NEG_INFINITY,
            "outside the map is a wall"
        );
    }

    #[test]
    fn empty_world_never_collides() {
        let mut j = Judge::new(None, 0.3);
        j.on_pose(0.0, 0.0);
        j.on_pose(3.0, 4.0);
        assert_eq!(j.collisions(), 0);
        assert_eq!(j.min_clearance_m(), f64::INFINITY);
        assert_eq!(j.distance_m(), 5.0);
        j.record(TrajectorySample {
            t_s: 0.5,
            x: 3.0,
            y: 4.0,
            theta: 0.0,
            v: 0.0,
            omega: 0.0,
        });
        assert_eq!(j.trajectory_csv().lines().count(), 2);
    }
}
