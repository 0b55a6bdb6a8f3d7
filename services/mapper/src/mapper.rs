//! The live mapper: matches scans to the localizer's poses by time stamp, fuses them into the
//! grid, and says when the grid should be published and saved. No IPC, no clock of its own:
//! every method takes the time it should act on, so tests drive it deterministically.

use crate::config::{MapperConfig, Mode};
use crate::grid::OccupancyMap;
use crate::insert::{wrap_angle, InsertStats, Pose2, ScanInserter};
use shared_types::{LaserScan, OccupancyGrid, PoseEstimate, PoseStatus};
use std::collections::VecDeque;

/// Poses kept for matching (10 Hz localizer: 3 s).
const POSE_HISTORY: usize = 32;
/// Scans kept while they wait for their pose (10 Hz laser: 0.8 s).
const PENDING_SCANS: usize = 8;

/// A pose with its data time.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct StampedPose {
    pub stamp_ns: u64,
    pub pose: Pose2,
}

/// Running totals, reported as Health counters by the binary.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct MapperCounters {
    /// Scans fused into the grid.
    pub scans_inserted: u64,
    /// Scans dropped: no pose close enough in time, a `lost` pose, or the wait queue full.
    pub scans_dropped: u64,
    /// Cells updated by the latest fused scan.
    pub cells_last_scan: u64,
}

/// Outcome of matching a scan to the pose history.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Match {
    Pose(Pose2),
    Wait,
    Drop,
}

/// The live mapper (see the module doc).
pub struct Mapper {
    mode: Mode,
    map: OccupancyMap,
    inserter: ScanInserter,
    laser_offset: Pose2,
    tolerance_ns: u64,
    wait_ns: u64,
    skip_lost: bool,
    poses: VecDeque<StampedPose>,
    pending: VecDeque<LaserScan>,
    counters: MapperCounters,
    save_interval_ns: u64,
    save_growth_fraction: f64,
    save_min_gap_ns: u64,
    last_save_ns: Option<u64>,
    saved_version: u64,
    known_at_save: usize,
}

impl Mapper {
    /// A mapper on `map` (blank, a prior, or a reloaded map) with the keys of `cfg`.
    pub fn new(cfg: &MapperConfig, map: OccupancyMap) -> Self {
        let margin = (cfg.growth_margin_m / map.view().resolution).round() as u32;
        let map = map.with_limits(cfg.max_width_cells, cfg.max_height_cells, margin);
        let saved_version = map.version();
        let known_at_save = map.known_cells();
        Self {
            mode: cfg.mode,
            map,
            inserter: ScanInserter::new(cfg.sensor_model()),
            laser_offset: cfg.laser_offset(),
            tolerance_ns: shared_types::time::s_to_ns(cfg.pose_tolerance_s),
            wait_ns: shared_types::time::s_to_ns(cfg.pose_wait_s),
            skip_lost: cfg.skip_lost_poses,
            poses: VecDeque::with_capacity(POSE_HISTORY),
            pending: VecDeque::with_capacity(PENDING_SCANS),
            counters: MapperCounters::default(),
            save_interval_ns: shared_types::time::s_to_ns(cfg.save_interval_s),
            save_growth_fraction: cfg.save_growth_fraction,
            save_min_gap_ns: shared_types::time::s_to_ns(cfg.save_min_gap_s),
            last_save_ns: None,
            saved_version,
            known_at_save,
        }
    }

    /// The grid.
    pub fn map(&self) -> &OccupancyMap {
        &self.map
    }

    /// The mode this mapper runs in.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// Running totals.
    pub fn counters(&self) -> MapperCounters {
        self.counters
    }

    /// A pose from the localizer. Poses arriving out of order are ignored; a `lost` pose, or
    /// one of global localization (the mean of a cloud spread over the map), is remembered as
    /// a gap (scans near it are dropped) when `skip_lost_poses` is set. Tracked poses and the
    /// dead-reckoned `initializing` poses of a blank start are fused.
    pub fn on_pose(&mut self, p: &PoseEstimate) -> bool {
        let stamp_ns = p.header.stamp_ns;
        if self.poses.back().is_some_and(|b| b.stamp_ns >= stamp_ns) {
            return false;
        }
        if self.skip_lost && matches!(p.status(), PoseStatus::Lost | PoseStatus::Global) {
            // Forget the history: no scan may be matched across a lost stretch.
            self.poses.clear();
            return false;
        }
        if self.poses.len() == POSE_HISTORY {
            self.poses.pop_front();
        }
        self.poses.push_back(StampedPose {
            stamp_ns,
            pose: Pose2::new(p.x, p.y, p.theta),
        });
        true
    }

    /// A scan from the sensor at time `now_ns`: queued until a pose for its stamp is known, then
    /// fused. Returns the number of scans fused by this call (queued ones included).
    pub fn on_scan(&mut self, scan: &LaserScan, now_ns: u64) -> usize {
        if self.pending.len() == PENDING_SCANS {
            self.pending.pop_front();
            self.counters.scans_dropped += 1;
        }
        self.pending.push_back(*scan);
        self.process_pending(now_ns)
    }

    /// Fuses every queued scan whose pose is now known (call after new poses, or on a tick).
    pub fn process_pending(&mut self, now_ns: u64) -> usize {
        let mut fused = 0;
        while let Some(scan) = self.pending.front() {
            match self.match_pose(scan.header.stamp_ns, now_ns) {
                Match::Wait => break,
                Match::Drop => {
                    self.pending.pop_front();
                    self.counters.scans_dropped += 1;
                }
                Match::Pose(pose) => {
                    let scan = self.pending.pop_front().expect("front exists");
                    self.insert_at(&scan, &pose);
                    fused += 1;
                }
            }
        }
        fused
    }

    /// The robot's pose at `t` from the history: interpolated between the poses bracketing it,
    /// else the nearest within the tolerance once the scan has waited long enough.
    fn match_pose(&self, t: u64, now_ns: u64) -> Match {
        let after = self.poses.iter().position(|p| p.stamp_ns >= t);
        match after {
            Some(0) => {
                let b = self.poses[0];
                if b.stamp_ns - t <= self.tolerance_ns {
                    Match::Pose(b.pose)
                } else {
                    // Older than every pose we hold: nothing older will come.
                    Match::Drop
                }
            }
            Some(k) => {
                let (a, b) = (self.poses[k - 1], self.poses[k]);
                let span = (b.stamp_ns - a.stamp_ns) as f64;
                let f = (t - a.stamp_ns) as f64 / span;
                if b.stamp_ns - a.stamp_ns > 4 * self.tolerance_ns.max(1) {
                    // A gap in the poses: only use an end that is close.
                    if t - a.stamp_ns <= self.tolerance_ns {
                        return Match::Pose(a.pose);
                    }
                    if b.stamp_ns - t <= self.tolerance_ns {
                        return Match::Pose(b.pose);
                    }
                    return Match::Drop;
                }
                Match::Pose(Pose2::new(
                    a.pose.x + f * (b.pose.x - a.pose.x),
                    a.pose.y + f * (b.pose.y - a.pose.y),
                    wrap_angle(a.pose.theta + f * wrap_angle(b.pose.theta - a.pose.theta)),
                ))
            }
            None => {
                if now_ns.saturating_sub(t) < self.wait_ns {
                    return Match::Wait;
                }
                match self.poses.back() {
                    Some(a) if t - a.stamp_ns <= self.tolerance_ns => Match::Pose(a.pose),
                    _ => Match::Drop,
                }
            }
        }
    }

    /// Fuses `scan` taken with the robot (base frame) at `robot` in the map frame: applies the
    /// laser's mounting offset, grows the grid if the scan reaches its edge, inserts.
    pub fn insert_at(&mut self, scan: &LaserScan, robot: &Pose2) -> InsertStats {
        let laser = robot.compose(self.laser_offset);
        let (x0, y0, x1, y1) = self.inserter.reach(scan, &laser);
        let res = self.map.view().resolution;
        self.map
            .ensure_contains(x0 - res, y0 - res, x1 + res, y1 + res);
        let stats = self.inserter.insert(&mut self.map, scan, &laser);
        self.counters.scans_inserted += 1;
        self.counters.cells_last_scan = stats.cells_updated as u64;
        stats
    }

    /// Writes the grid in place into `msg` (e.g. a loaned sample): geometry, cells, version.
    pub fn write_grid(&self, msg: &mut OccupancyGrid) {
        let v = self.map.view();
        msg.width = v.width;
        msg.height = v.height;
        msg.resolution = v.resolution;
        msg.origin_x = v.origin_x;
        msg.origin_y = v.origin_y;
        msg.version = self.map.version();
        msg.cells[..v.cells.len()].copy_from_slice(&v.cells);
    }

    /// Whether a save is due at `now_ns` (mapping mode, the grid changed since the last save):
    /// `save_interval_s` passed since it (the first interval counts from the first call), or the
    /// observed area grew by `save_growth_fraction` and `save_min_gap_s` passed.
    pub fn save_due(&mut self, now_ns: u64) -> bool {
        if self.mode != Mode::Mapping || self.map.version() == self.saved_version {
            return false;
        }
        let since = now_ns.saturating_sub(*self.last_save_ns.get_or_insert(now_ns));
        let grown = self.map.known_cells().saturating_sub(self.known_at_save) as f64;
        let growth_due = self.save_growth_fraction > 0.0
            && grown > self.save_growth_fraction * self.known_at_save as f64
            && since >= self.save_min_gap_ns;
        since >= self.save_interval_ns || growth_due
    }

    /// Whether the grid changed since the last save.
    pub fn unsaved(&self) -> bool {
        self.map.version() != self.saved_version
    }

    /// Records a successful save at `now_ns` of the grid as it is now.
    pub fn mark_saved(&mut self, now_ns: u64) {
        self.last_save_ns = Some(now_ns);
        self.saved_version = self.map.version();
        self.known_at_save = self.map.known_cells();
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logodds::quantize;

    #[test]
    fn lost_and_searching_poses_are_never_fused_at_but_a_blank_starts_dead_reckoning_is() {
        let cfg = MapperConfig::default();
        let mut m = Mapper::new(&cfg, OccupancyMap::blank(0.05, cfg.clamp()));
        let pose = |stamp_ns: u64, status: PoseStatus| {
            let mut p: PoseEstimate = bytemuck::Zeroable::zeroed();
            p.header.stamp_ns = stamp_ns;
            p.status = status as u8;
            p
        };
        for (k, status) in [PoseStatus::Lost, PoseStatus::Global]
            .into_iter()
            .enumerate()
        {
            assert!(!m.on_pose(&pose(k as u64 + 1, status)), "{status:?}");
        }
        assert!(m.poses.is_empty());
        assert!(m.on_pose(&pose(10, PoseStatus::Initializing)));
        assert!(m.on_pose(&pose(20, PoseStatus::Tracking)));
        assert_eq!(m.poses.len(), 2);
    }

    #[test]
    fn saves_fall_due_by_period_or_by_growth() {
        let cfg = MapperConfig::default(); // 10 s period, 2% growth, 0.5 s gap
        let mut m = Mapper::new(&cfg, OccupancyMap::blank(0.05, cfg.clamp()));
        m.map.ensure_contains(0.0, 0.0, 10.0, 10.0);
        let s = 1_000_000_000u64;
        assert!(!m.save_due(0), "nothing changed yet");
        for k in 0..1000 {
            m.map.set_logodds(k, quantize(-1.0));
        }
        m.mark_saved(0);
        // 1% more known cells: only the period makes it due.
        for k in 1000..1010 {
            m.map.set_logodds(k, quantize(-1.0));
        }
        assert!(!m.save_due(5 * s));
        assert!(m.save_due(10 * s), "period elapsed");
        m.mark_saved(10 * s);
        // 3% more known cells: due once the 0.5 s gap has passed.
        for k in 1010..1050 {
            m.map.set_logodds(k, quantize(-1.0));
        }
        assert!(!m.save_due(10 * s + s / 4));
        assert!(m.save_due(10 * s + s / 2 + 1));
        // Navigation mode never saves.
        let nav = MapperConfig {
            mode: Mode::Navigation,
            prior_map: Some("x.yaml".into()),
            ..Default::default()
        };
        let mut n = Mapper::new(&nav, OccupancyMap::blank(0.05, nav.clamp()));
        n.map.ensure_contains(0.0, 0.0, 1.0, 1.0);
        n.map.set_logodds(0, quantize(1.0));
        assert!(!n.save_due(100 * s));
    }
}
