//! The mission judge of `wheelchair sim`: records what the pipeline and the simulated world
//! publish during a run (true and estimated poses, the planned path, wheel commands) and turns
//! it into the mission report and a picture. Pure: fed messages, no IPC.

use serde::Serialize;
use shared_types::map::GridMap;
use shared_types::msg::{Path, PoseEstimate, RunVerdict, TruthPose, WheelCommand};
use wheelchair::trace::percentile;

/// The mission report (`--report R.json`).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct MissionReport {
    /// The chair reached the goal (within the controller's tolerance) before the timeout.
    pub reached: bool,
    /// Distinct contacts of the footprint with a wall, judged by the world from the true pose.
    pub collisions: u32,
    /// Seconds from sending the goal to reaching it (or to the timeout).
    pub time_s: f64,
    /// Distance the chair really travelled, m.
    pub path_length_m: f64,
    /// RMS distance of the true position from the planned path, m.
    pub tracking_rmse_m: f64,
    /// RMS distance of the localizer's estimate from the true position at the estimate's time, m.
    pub localization_rmse_m: f64,
    /// Smallest footprint-to-wall distance over the run, m (world's judgement).
    pub min_clearance_m: f64,
    /// Scan-to-wheel-command latency: for each scan, from its measurement time to the first
    /// wheel command computed from the pose it produced; median and 99th percentile, µs.
    pub e2e_latency_p50_us: f64,
    pub e2e_latency_p99_us: f64,
    /// Service restarts the supervisor made during the run.
    pub restarts: u32,
    /// Legs asked for (`--laps`).
    pub laps: u32,
    /// Legs that ended at their goal (all of them when `reached`; fewer after a timeout).
    pub legs_reached: u32,
    /// CPU time per second of wall time of each of the six services while navigating, percent
    /// of one core (from `/proc/<pid>/stat`, restarts included).
    pub cpu_percent: std::collections::BTreeMap<String, f64>,
    /// The six together, percent of one core.
    pub cpu_percent_six_services: f64,
    /// Longest time between two `Health` messages of one process of each service while
    /// navigating, ms (from their send stamps; a restart starts a new process, not a gap).
    /// A loop that blocks shows here: the planner's must stay far below the 1 s hung timeout.
    pub longest_health_gap_ms: std::collections::BTreeMap<String, f64>,
    /// The planner's last answer for the goal (`ok`, `unreachable`, `goal_in_obstacle`, ...).
    pub path_status: String,
}

/// The longest gap between consecutive `Health` messages of each service's process.
#[derive(Default, Debug)]
pub struct HealthGaps {
    last: std::collections::BTreeMap<String, (u32, u64)>,
    longest_ns: std::collections::BTreeMap<String, u64>,
}

impl HealthGaps {
    /// One `Health` of `service` from process `pid`, sent at `sent_ns`.
    pub fn on_health(&mut self, service: &str, pid: u32, sent_ns: u64) {
        if let Some(&(p, t)) = self.last.get(service) {
            if p == pid && sent_ns > t {
                let gap = self.longest_ns.entry(service.to_string()).or_default();
                *gap = (*gap).max(sent_ns - t);
            }
        }
        self.last.insert(service.to_string(), (pid, sent_ns));
    }

    /// Forgets the previous messages, so that the next gaps counted start now (the gaps while
    /// waiting for the localizer to track are not the mission's).
    pub fn restart(&mut self) {
        self.last.clear();
        self.longest_ns.clear();
    }

    /// The longest gap of each service seen so far, ms.
    pub fn longest_ms(&self) -> std::collections::BTreeMap<String, f64> {
        self.longest_ns
            .iter()
            .map(|(k, &v)| (k.clone(), (v as f64 / 1e5).round() / 10.0))
            .collect()
    }
}

/// Everything recorded during one mission.
#[derive(Default)]
pub struct MissionLog {
    /// (time ns, x, y, theta) of the true pose.
    pub truth: Vec<(u64, f64, f64, f64)>,
    /// (stamp ns, x, y, theta) of the estimates.
    pub estimates: Vec<(u64, f64, f64, f64)>,
    /// The latest planned path that was ok.
    pub path: Vec<[f64; 2]>,
    /// Scan-to-command latencies, ns.
    pub e2e_ns: Vec<u64>,
    /// The scan stamp (monotonic ns) each of `e2e_ns` started from, so a latency can be laid
    /// beside other timelines (the pipeline benchmark's host probe).
    pub e2e_origin_ns: Vec<u64>,
    /// Distance of each true position (after the goal was sent) from the path in force then.
    pub tracking_errors: Vec<f64>,
    last_origin_seq: u64,
    /// When tracking started counting (goal sent), ns.
    pub goal_sent_ns: Option<u64>,
}

impl MissionLog {
    /// Records a true pose (the world publishes them at 100 Hz).
    pub fn on_truth(&mut self, t: &TruthPose) {
        self.truth.push((t.header.stamp_ns, t.x, t.y, t.theta));
        if self.goal_sent_ns.is_some_and(|g| t.header.stamp_ns >= g) && self.path.len() >= 2 {
            self.tracking_errors
                .push(distance_to_polyline(&self.path, t.x, t.y));
        }
    }

    /// Records an estimate.
    pub fn on_pose(&mut self, p: &PoseEstimate) {
        self.estimates.push((p.header.stamp_ns, p.x, p.y, p.theta));
    }

    /// Keeps the newest ok path.
    pub fn on_path(&mut self, p: &Path) {
        if p.status() == shared_types::PathStatus::Ok && p.count > 0 {
            self.path = p.points().to_vec();
        }
    }

    /// Records the scan-to-command latency of the first command that carries a new origin.
    pub fn on_wheel_command(&mut self, c: &WheelCommand) {
        let h = &c.header;
        if h.origin_seq != 0 && h.origin_seq != self.last_origin_seq && h.origin_stamp_ns != 0 {
            self.last_origin_seq = h.origin_seq;
            self.e2e_ns
                .push(h.sent_ns.saturating_sub(h.origin_stamp_ns));
            self.e2e_origin_ns.push(h.origin_stamp_ns);
        }
    }

    /// The latencies as CSV (`origin_stamp_ns,e2e_ns`, one chain a line), for `e2e.csv`.
    pub fn e2e_csv(&self) -> String {
        let mut s = String::from("origin_stamp_ns,e2e_ns\n");
        for (o, e) in self.e2e_origin_ns.iter().zip(&self.e2e_ns) {
            s.push_str(&format!("{o},{e}\n"));
        }
        s
    }

    /// The true trajectory as CSV (stamp ns, x, y, theta; map frame), for a post-mortem of
    /// where the chair went and where it stood.
    pub fn truth_csv(&self) -> String {
        let mut s = String::from("stamp_ns,x_m,y_m,theta_rad\n");
        for (t, x, y, th) in &self.truth {
            s.push_str(&format!("{t},{x:.4},{y:.4},{th:.4}\n"));
        }
        s
    }

    /// The last path in force as CSV (x, y; map frame).
    pub fn path_csv(&self) -> String {
        let mut s = String::from("x_m,y_m\n");
        for p in &self.path {
            s.push_str(&format!("{:.4},{:.4}\n", p[0], p[1]));
        }
        s
    }

    /// True position at time `t_ns`, interpolated between the two nearest samples.
    pub fn truth_at(&self, t_ns: u64) -> Option<(f64, f64)> {
        let k = self.truth.partition_point(|s| s.0 < t_ns);
        if k == 0 || k >= self.truth.len() {
            return None;
        }
        let (a, b) = (self.truth[k - 1], self.truth[k]);
        let span = (b.0 - a.0).max(1) as f64;
        let f = (t_ns - a.0) as f64 / span;
        Some((a.1 + f * (b.1 - a.1), a.2 + f * (b.2 - a.2)))
    }

    /// Distance travelled by the true pose, m.
    pub fn travelled_m(&self) -> f64 {
        self.truth
            .windows(2)
            .map(|w| ((w[1].1 - w[0].1).powi(2) + (w[1].2 - w[0].2).powi(2)).sqrt())
            .sum()
    }

    /// RMS of the estimate error against the interpolated truth.
    pub fn localization_rmse_m(&self) -> f64 {
        rms(self.estimates.iter().filter_map(|e| {
            self.truth_at(e.0)
                .map(|(x, y)| ((e.1 - x).powi(2) + (e.2 - y).powi(2)).sqrt())
        }))
    }

    /// RMS distance of the true position from the path in force at the time, over the samples
    /// after the goal was sent.
    pub fn tracking_rmse_m(&self) -> f64 {
        rms(self.tracking_errors.iter().copied())
    }

    /// Percentile `q` (0..1) of the scan-to-command latency, µs.
    pub fn e2e_percentile_us(&self, q: f64) -> f64 {
        percentile(&self.e2e_ns, q) / 1e3
    }

    /// The report, given the world's verdict and the outcome.
    pub fn report(
        &self,
        verdict: &RunVerdict,
        reached: bool,
        time_s: f64,
        restarts: u32,
    ) -> MissionReport {
        MissionReport {
            reached,
            collisions: verdict.collisions,
            time_s,
            path_length_m: self.travelled_m(),
            tracking_rmse_m: self.tracking_rmse_m(),
            localization_rmse_m: self.localization_rmse_m(),
            min_clearance_m: verdict.min_clearance_m,
            e2e_latency_p50_us: self.e2e_percentile_us(0.5),
            e2e_latency_p99_us: self.e2e_percentile_us(0.99),
            restarts,
            laps: 1,
            legs_reached: 0,
            cpu_percent: Default::default(),
            cpu_percent_six_services: f64::NAN,
            longest_health_gap_ms: Default::default(),
            path_status: String::new(),
        }
    }
}

fn rms(values: impl Iterator<Item = f64>) -> f64 {
    let (mut sum, mut n) = (0.0, 0usize);
    for v in values {
        sum += v * v;
        n += 1;
    }
    if n == 0 {
        f64::NAN
    } else {
        (sum / n as f64).sqrt()
    }
}

/// Distance from `(x, y)` to the nearest point of the polyline `pts`.
pub fn distance_to_polyline(pts: &[[f64; 2]], x: f64, y: f64) -> f64 {
    pts.windows(2)
        .map(|w| {
            let (ax, ay, bx, by) = (w[0][0], w[0][1], w[1][0], w[1][1]);
            let (dx, dy) = (bx - ax, by - ay);
            let len2 = dx * dx + dy * dy;
            let t = if len2 > 0.0 {
                (((x - ax) * dx + (y - ay) * dy) / len2).clamp(0.0, 1.0)
            } else {
                0.0
            };
            ((ax + t * dx - x).powi(2) + (ay + t * dy - y).powi(2)).sqrt()
        })
        .fold(f64::INFINITY, f64::min)
}

/// An RGB picture of the run: the world (free white, walls black, unknown grey), the mapper's
/// occupied cells in blue where they differ from the world, the planned path in green, the
/// true trajectory in red and the estimated one in blue.
pub fn draw(
    world: &GridMap,
    grid: Option<&GridMap>,
    log: &MissionLog,
    scale: u32,
) -> (u32, u32, Vec<u8>) {
    let (w, h) = (world.width * scale, world.height * scale);
    let mut img = vec![0u8; (w * h * 3) as usize];
    for j in 0..world.height {
        for i in 0..world.width {
            let v = world.get(i, j);
            let mut c = if GridMap::is_occupied_value(v) {
                [0, 0, 0]
            } else if GridMap::is_free_value(v) {
                [255, 255, 255]
            } else {
                [170, 170, 170]
            };
            if let Some(g) = grid {
                let (x, y) = world.center_of(i, j);
                if let Some((gi, gj)) = g.cell_of(x, y) {
                    let gv = g.get(gi, gj);
                    if GridMap::is_occupied_value(gv) && !GridMap::is_occupied_value(v) {
                        c = [90, 120, 255];
                    }
                }
            }
            for dy in 0..scale {
                for dx in 0..scale {
                    let px = i * scale + dx;
                    let py = (world.height - 1 - j) * scale + dy;
                    let k = ((py * w + px) * 3) as usize;
                    img[k..k + 3].copy_from_slice(&c);
                }
            }
        }
    }
    let mut plot = |x: f64, y: f64, c: [u8; 3], r: i64| {
        let px = ((x - world.origin_x) / world.resolution * scale as f64) as i64;
        let py = h as i64 - 1 - ((y - world.origin_y) / world.resolution * scale as f64) as i64;
        for dy in -r..=r {
            for dx in -r..=r {
                let (qx, qy) = (px + dx, py + dy);
                if qx >= 0 && qy >= 0 && qx < w as i64 && qy < h as i64 {
                    let k = ((qy as u32 * w + qx as u32) * 3) as usize;
                    img[k..k + 3].copy_from_slice(&c);
                }
            }
        }
    };
    let line = |pts: &mut dyn Iterator<Item = (f64, f64)>,
                c: [u8; 3],
                r: i64,
                plot: &mut dyn FnMut(f64, f64, [u8; 3], i64)| {
        let mut prev: Option<(f64, f64)> = None;
        for (x, y) in pts {
            if let Some((px, py)) = prev {
                let n = (((x - px).hypot(y - py)) / (world.resolution / scale as f64 * 0.5))
                    .ceil()
                    .max(1.0) as usize;
                for s in 0..=n {
                    let f = s as f64 / n as f64;
                    plot(px + f * (x - px), py + f * (y - py), c, r);
                }
            }
            prev = Some((x, y));
        }
    };
    line(
        &mut log.path.iter().map(|p| (p[0], p[1])),
        [0, 170, 0],
        1,
        &mut plot,
    );
    line(
        &mut log.truth.iter().map(|t| (t.1, t.2)),
        [220, 0, 0],
        0,
        &mut plot,
    );
    line(
        &mut log.estimates.iter().map(|e| (e.1, e.2)),
        [0, 0, 230],
        0,
        &mut plot,
    );
    (w, h, img)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::msg::Header;

    fn truth(t_ms: u64, x: f64, y: f64) -> TruthPose {
        TruthPose {
            header: Header {
                stamp_ns: t_ms * 1_000_000,
                ..Default::default()
            },
            x,
            y,
            ..Default::default()
        }
    }

    #[test]
    fn health_gaps_are_per_process_and_restart_with_the_mission() {
        const MS: u64 = 1_000_000;
        let mut g = HealthGaps::default();
        for t in [0, 100, 200, 650, 750] {
            g.on_health("planner", 7, t * MS);
        }
        // A restart: the new process's first Health is not a gap of 1 s.
        g.on_health("planner", 8, 1750 * MS);
        g.on_health("planner", 8, 1850 * MS);
        g.on_health("sensor", 9, 0);
        g.on_health("sensor", 9, 100 * MS);
        let m = g.longest_ms();
        assert_eq!(m["planner"], 450.0);
        assert_eq!(m["sensor"], 100.0);
        g.restart();
        g.on_health("planner", 8, 3000 * MS);
        assert!(
            g.longest_ms().is_empty(),
            "the first message after a restart is no gap"
        );
    }

    #[test]
    fn straight_run_along_a_straight_path_has_zero_tracking_error_and_its_length() {
        let mut log = MissionLog {
            goal_sent_ns: Some(0),
            path: vec![[0.0, 0.0], [2.0, 0.0]],
            ..Default::default()
        };
        for k in 0..=50 {
            log.on_truth(&truth(k * 10, k as f64 * 0.01, 0.0));
        }
        assert!(log.tracking_rmse_m() < 1e-12);
        // A replanned path offset by 0.1 m: the samples after it count 0.1 m each.
        log.path = vec![[0.0, 0.1], [2.0, 0.1]];
        for k in 51..=100 {
            log.on_truth(&truth(k * 10, k as f64 * 0.01, 0.0));
        }
        assert!((log.travelled_m() - 1.0).abs() < 1e-9);
        let expected = (50.0 * 0.01f64 / 101.0).sqrt();
        assert!(
            (log.tracking_rmse_m() - expected).abs() < 1e-9,
            "{}",
            log.tracking_rmse_m()
        );
    }

    #[test]
    fn localization_error_is_measured_against_interpolated_truth() {
        let mut log = MissionLog::default();
        log.on_truth(&truth(0, 0.0, 0.0));
        log.on_truth(&truth(100, 1.0, 0.0));
        // Estimate at 50 ms claims (0.5, 0.03): truth there is (0.5, 0): error 3 cm.
        log.estimates.push((50_000_000, 0.5, 0.03, 0.0));
        assert!((log.localization_rmse_m() - 0.03).abs() < 1e-9);
    }

    #[test]
    fn e2e_counts_only_the_first_command_per_scan() {
        let mut log = MissionLog::default();
        let cmd = |origin_seq: u64, origin_ms: u64, sent_ms: u64| WheelCommand {
            header: Header {
                origin_seq,
                origin_stamp_ns: origin_ms * 1_000_000,
                sent_ns: sent_ms * 1_000_000,
                ..Default::default()
            },
            ..Default::default()
        };
        log.on_wheel_command(&cmd(1, 100, 103));
        log.on_wheel_command(&cmd(1, 100, 120)); // a later tick reusing the same pose: not counted
        log.on_wheel_command(&cmd(2, 200, 205));
        assert_eq!(log.e2e_ns, vec![3_000_000, 5_000_000]);
        assert_eq!(log.e2e_origin_ns, vec![100_000_000, 200_000_000]);
        assert_eq!(
            log.e2e_csv(),
            "origin_stamp_ns,e2e_ns\n100000000,3000000\n200000000,5000000\n"
        );
        assert_eq!(log.e2e_percentile_us(0.5), 3000.0);
        assert_eq!(log.e2e_percentile_us(0.99), 5000.0);
    }

    #[test]
    fn polyline_distance_handles_segments_and_ends() {
        let p = [[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]];
        assert!((distance_to_polyline(&p, 0.5, 0.2) - 0.2).abs() < 1e-12);
        assert!((distance_to_polyline(&p, 1.3, 0.5) - 0.3).abs() < 1e-12);
        assert!((distance_to_polyline(&p, -1.0, 0.0) - 1.0).abs() < 1e-12);
    }
}
