//! A small deterministic simulation for tests, benchmarks and tuning: a synthetic building, a
//! drive through it, laser scans ray cast in the building with noise, dropouts and max-range
//! readings, and wheel odometry that drifts like the motion model says.

use crate::motion::{perturb, MotionNoise, OdometryIncrement};
use crate::pose::{wrap_angle, Pose};
use bytemuck::Zeroable;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use shared_types::geometry::raycast;
use shared_types::map::GridMap;
use shared_types::{LaserScan, CELL_MAX, RANGE_INVALID, SCAN_CAPACITY};

/// Cell edge of the synthetic building, m.
pub const BUILDING_RESOLUTION: f64 = 0.05;

/// A 20 m x 12 m single-floor building: a corridor ring around a closed 12 m x 4 m core, with
/// cabinets, wall stubs and pillars placed irregularly so that no two places look alike. Free
/// inside, walls occupied, the core and the outside unknown.
pub fn building() -> GridMap {
    let res = BUILDING_RESOLUTION;
    let (w, h) = (420u32, 260u32);
    let mut m = GridMap::unknown(w, h, res, -0.5, -0.5);
    let fill = |x0: f64, y0: f64, x1: f64, y1: f64, v: u8, m: &mut GridMap| {
        let i0 = ((x0 + 0.5) / res).round() as i64;
        let i1 = ((x1 + 0.5) / res).round() as i64;
        let j0 = ((y0 + 0.5) / res).round() as i64;
        let j1 = ((y1 + 0.5) / res).round() as i64;
        for j in j0.max(0)..j1.min(h as i64) {
            for i in i0.max(0)..i1.min(w as i64) {
                let k = m.index(i as u32, j as u32);
                m.cells[k] = v;
            }
        }
    };
    let t = 0.1; // wall thickness
    fill(-t, -t, 20.0 + t, 12.0 + t, CELL_MAX, &mut m);
    fill(0.0, 0.0, 20.0, 12.0, 0, &mut m);
    // The core: walls around an unknown inside.
    fill(4.0, 4.0, 16.0, 8.0, CELL_MAX, &mut m);
    fill(4.0 + t, 4.0 + t, 16.0 - t, 8.0 - t, 255, &mut m);
    // Irregular furniture along the outer walls and the core (x0, y0, x1, y1).
    for b in [
        (2.5, 0.0, 3.5, 0.6),
        (8.0, 0.0, 8.3, 1.2),
        (12.5, 0.0, 14.0, 0.5),
        (19.4, 3.0, 20.0, 5.0),
        (17.0, 10.8, 17.3, 12.0),
        (9.0, 11.4, 11.0, 12.0),
        (0.0, 7.0, 0.5, 9.0),
        (5.4, 3.3, 5.7, 3.6),
        (11.0, 8.0, 11.6, 8.5),
        (16.0, 5.0, 16.4, 5.3),
        (3.3, 9.0, 3.6, 9.3),
        (14.5, 2.7, 14.8, 3.0),
        (0.0, 0.0, 0.8, 0.8),
        (19.0, 11.2, 20.0, 12.0),
        (6.0, 11.6, 7.0, 12.0),
        (0.0, 3.0, 0.3, 3.4),
    ] {
        fill(b.0, b.1, b.2, b.3, CELL_MAX, &mut m);
    }
    m
}

/// A small flat (12 m x 8 m at 5 cm) with 1.2 m doorways, drawn like the default world of
/// `wheelchair sim` (`deploy/worlds/make_flat.py`): living room, a 1.5 m hall, bedroom,
/// bathroom, study, kitchen, furniture. Walls 0.1 m thick; everything else free.
pub fn flat() -> GridMap {
    let res = BUILDING_RESOLUTION;
    let (w, h) = (240u32, 160u32);
    let mut m = GridMap::unknown(w, h, res, 0.0, 0.0);
    m.cells.fill(0);
    let fill = |x0: f64, y0: f64, x1: f64, y1: f64, v: u8, m: &mut GridMap| {
        let (i0, i1) = ((x0 / res).round() as i64, (x1 / res).round() as i64);
        let (j0, j1) = ((y0 / res).round() as i64, (y1 / res).round() as i64);
        for j in j0.max(0)..j1.min(h as i64) {
            for i in i0.max(0)..i1.min(w as i64) {
                let k = m.index(i as u32, j as u32);
                m.cells[k] = v;
            }
        }
    };
    let t = 0.1;
    for b in [
        // Outer walls, the hall's walls, the room walls.
        (0.0, 0.0, 12.0, t),
        (0.0, 8.0 - t, 12.0, 8.0),
        (0.0, 0.0, t, 8.0),
        (12.0 - t, 0.0, 12.0, 8.0),
        (0.0, 3.1, 12.0, 3.1 + t),
        (0.0, 4.7, 12.0, 4.7 + t),
        (7.0, 0.0, 7.0 + t, 3.1),
        (6.0, 4.7, 6.0 + t, 8.0),
        (9.0, 4.7, 9.0 + t, 8.0),
    ] {
        fill(b.0, b.1, b.2, b.3, CELL_MAX, &mut m);
    }
    // Doorways (1.2 m).
    for b in [
        (2.4, 3.0, 3.6, 3.3),
        (8.9, 3.0, 10.1, 3.3),
        (1.9, 4.6, 3.1, 4.9),
        (6.9, 4.6, 8.1, 4.9),
        (10.2, 4.6, 11.4, 4.9),
    ] {
        fill(b.0, b.1, b.2, b.3, 0, &mut m);
    }
    // Furniture.
    for b in [
        (0.8, 0.8, 2.6, 1.6),
        (4.5, 1.2, 5.5, 2.2),
        (10.5, 0.2, 11.8, 2.0),
        (7.6, 2.0, 8.6, 2.6),
        (0.4, 6.2, 2.4, 7.7),
        (4.6, 7.2, 5.8, 7.8),
        (11.0, 6.8, 11.8, 7.8),
    ] {
        fill(b.0, b.1, b.2, b.3, CELL_MAX, &mut m);
    }
    m
}

/// The mission of `wheelchair sim` in [`flat`]: from the living room (1.5, 2.3) through its
/// doorway into the hall, along the hall and through the study's doorway (waypoints; the drive
/// ends at the study, about 12 m).
pub fn flat_mission() -> Vec<(f64, f64)> {
    vec![(1.5, 2.3), (3.0, 2.4), (3.0, 3.9), (10.8, 3.9), (10.8, 6.3)]
}

/// The corridor loop through [`building`], counter-clockwise, 48 m long.
pub fn building_loop() -> Vec<(f64, f64)> {
    vec![(2.0, 2.0), (18.0, 2.0), (18.0, 10.0), (2.0, 10.0)]
}

/// A unicycle that follows a closed waypoint loop at constant speed: a simple stand-in for the
/// chair driving through the building.
pub struct Drive {
    waypoints: Vec<(f64, f64)>,
    next: usize,
    /// The current true pose.
    pub pose: Pose,
    speed: f64,
    dt: f64,
}

impl Drive {
    /// Starts `along_m` metres along the loop from its first waypoint, heading to the next one.
    pub fn on_loop(waypoints: Vec<(f64, f64)>, along_m: f64, speed: f64, dt: f64) -> Self {
        let n = waypoints.len();
        let perimeter: f64 = (0..n)
            .map(|k| {
                let (a, b) = (waypoints[k], waypoints[(k + 1) % n]);
                (b.0 - a.0).hypot(b.1 - a.1)
            })
            .sum();
        let mut s = along_m.rem_euclid(perimeter);
        let mut k = 0;
        loop {
            let (a, b) = (waypoints[k], waypoints[(k + 1) % n]);
            let len = (b.0 - a.0).hypot(b.1 - a.1);
            if s <= len {
                let f = s / len;
                let pose = Pose::new(
                    a.0 + f * (b.0 - a.0),
                    a.1 + f * (b.1 - a.1),
                    (b.1 - a.1).atan2(b.0 - a.0),
                );
                return Self {
                    waypoints,
                    next: (k + 1) % n,
                    pose,
                    speed,
                    dt,
                };
            }
            s -= len;
            k = (k + 1) % n;
        }
    }

    /// Advances one time step and returns the new true pose.
    pub fn step(&mut self) -> Pose {
        let mut target = self.waypoints[self.next];
        if (target.0 - self.pose.x).hypot(target.1 - self.pose.y) < 0.6 {
            self.next = (self.next + 1) % self.waypoints.len();
            target = self.waypoints[self.next];
        }
        let want = (target.1 - self.pose.y).atan2(target.0 - self.pose.x);
        let err = wrap_angle(want - self.pose.theta);
        let omega = (2.0 * err).clamp(-0.8, 0.8);
        let theta = self.pose.theta + 0.5 * omega * self.dt;
        self.pose = Pose::new(
            self.pose.x + self.speed * self.dt * theta.cos(),
            self.pose.y + self.speed * self.dt * theta.sin(),
            wrap_angle(self.pose.theta + omega * self.dt),
        );
        self.pose
    }
}

/// A simulated laser: URG-04LX geometry by default.
#[derive(Clone, Copy, Debug)]
pub struct LaserSim {
    pub beams: usize,
    pub angle_min: f64,
    pub angle_increment: f64,
    pub range_min_m: f64,
    pub range_max_m: f64,
    /// Gaussian range noise, m.
    pub noise_m: f64,
    /// Range noise growing with the range: std `sqrt(noise_m^2 + (noise_fraction r)^2)`
    /// (the sensor's simulated URG-04LX uses 3 % of the reading).
    pub noise_fraction: f64,
    /// Probability that a beam reads invalid.
    pub dropout: f64,
    /// Laser pose in the base frame.
    pub mount: Pose,
}

impl Default for LaserSim {
    /// The URG-04LX: 682 beams of 360/1024 degrees from step 44 to 725 (centre 384), 5.6 m.
    fn default() -> Self {
        let inc = std::f64::consts::TAU / 1024.0;
        Self {
            beams: 682,
            angle_min: (44.0 - 384.0) * inc,
            angle_increment: inc,
            range_min_m: 0.02,
            range_max_m: 5.6,
            noise_m: 0.01,
            noise_fraction: 0.0,
            dropout: 0.02,
            mount: Pose::default(),
        }
    }
}

impl LaserSim {
    /// One scan of `world` from the base pose `pose`: ray cast, noise, dropouts; no return
    /// within range reads as `range_max`.
    pub fn scan<R: Rng + ?Sized>(
        &self,
        world: &GridMap,
        pose: &Pose,
        stamp_ns: u64,
        rng: &mut R,
    ) -> LaserScan {
        let mut s = LaserScan::zeroed();
        s.header.stamp_ns = stamp_ns;
        s.angle_min = self.angle_min as f32;
        s.angle_increment = self.angle_increment as f32;
        s.range_min_m = self.range_min_m as f32;
        s.range_max_m = self.range_max_m as f32;
        s.scan_time_s = 0.1;
        let n = self.beams.min(SCAN_CAPACITY);
        s.count = n as u32;
        let lp = pose.compose(self.mount);
        for i in 0..n {
            // The wire angles are f32; cast along the angle the receiver will compute.
            let a = s.angle(i) as f64;
            let r = raycast(
                world,
                lp.x,
                lp.y,
                lp.theta + a,
                self.range_max_m,
                GridMap::is_occupied_value,
            );
            s.ranges_mm[i] = if rng.random::<f64>() < self.dropout {
                RANGE_INVALID
            } else if r >= self.range_max_m {
                (self.range_max_m * 1000.0) as u16
            } else {
                let z: f64 = rng.sample(StandardNormal);
                let sd = self.noise_m.hypot(self.noise_fraction * r);
                ((r + sd * z).max(self.range_min_m) * 1000.0).round() as u16
            };
        }
        s
    }
}

/// Wheel odometry that drifts: each true increment is perturbed with the motion model's noise.
pub struct OdometrySim {
    noise: MotionNoise,
    last_true: Pose,
    /// The current odometry pose (`odom` frame).
    pub odom: Pose,
    rng: ChaCha8Rng,
}

impl OdometrySim {
    /// Odometry starting at the origin of the odom frame, at true pose `start`.
    pub fn new(start: Pose, noise: MotionNoise, seed: u64) -> Self {
        Self {
            noise,
            last_true: start,
            odom: Pose::default(),
            rng: ChaCha8Rng::seed_from_u64(seed),
        }
    }

    /// Reads odometry after the robot moved to true pose `truth`.
    pub fn step(&mut self, truth: &Pose) -> Pose {
        let u = OdometryIncrement::between(&self.last_true, truth);
        self.odom = perturb(&self.odom, &u, &self.noise, &mut self.rng);
        self.last_true = *truth;
        self.odom
    }

    /// Moves the true pose without telling the odometry (a kidnapping).
    pub fn teleport(&mut self, truth: &Pose) {
        self.last_true = *truth;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_loop_stays_clear_of_obstacles() {
        let world = building();
        let dist = shared_types::geometry::obstacle_distance_m(&world);
        let mut d = Drive::on_loop(building_loop(), 0.0, 0.5, 0.1);
        for _ in 0..1000 {
            let p = d.step();
            let (i, j) = world.cell_of(p.x, p.y).expect("inside the map");
            assert!(
                dist[world.index(i, j)] > 0.5,
                "drive passes within 0.5 m of an obstacle at {p:?}"
            );
        }
    }
}
