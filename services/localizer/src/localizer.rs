//! The localizer as the service runs it: map, filter, update scheduling, odometry propagation
//! between updates, status, and pose restore. No IPC here; `main.rs` feeds it messages.

use crate::config::LocalizerConfig;
use crate::filter::{Estimate, ParticleFilter, UpdateStats};
use crate::measurement::{FieldError, MapField, PreparedScan, ScanBeams};
use crate::motion::OdometryIncrement;
use crate::pose::{wrap_angle, Pose};
use shared_types::map::GridMap;
use shared_types::PoseStatus;
use std::collections::VecDeque;

/// Odometry readings kept for interpolating the odometry pose at a scan's stamp (about 1.3 s at
/// 50 Hz).
const ODOM_BUFFER: usize = 64;

/// The localizer's answer to one scan.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct LocalizerOutput {
    /// Pose of the base in the map frame at the scan's time.
    pub pose: Pose,
    /// Row-major covariance of (x, y, theta).
    pub covariance: [f64; 9],
    pub status: PoseStatus,
    /// Particles in the filter.
    pub particles: usize,
    /// Filter statistics when this scan ran a filter update; `None` when the pose was only
    /// propagated with odometry.
    pub update: Option<UpdateStats>,
}

/// Event counters for the service's Health message (see the crate documentation).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counters {
    /// Scans received.
    pub scans: u64,
    /// Filter updates run.
    pub updates: u64,
    /// Odometry messages received.
    pub odometry: u64,
    /// Scans handled before any odometry arrived (motion assumed zero).
    pub scans_without_odometry: u64,
    /// Scans skipped: no map yet, or no usable beam.
    pub scans_skipped: u64,
    /// Random particles injected in total (augmented MCL).
    pub injected: u64,
    /// Times the status went to lost.
    pub lost_events: u64,
}

/// Map, particle filter and the scheduling around them.
pub struct Localizer {
    cfg: LocalizerConfig,
    mount: Pose,
    field: Option<MapField>,
    filter: ParticleFilter,
    status: PoseStatus,
    pending_pose: Option<(Pose, f64, f64)>,
    odom: VecDeque<(u64, Pose)>,
    last_update_odom: Option<Pose>,
    first_update_due: bool,
    estimate: Estimate,
    beams: ScanBeams,
    prepared: PreparedScan,
    counters: Counters,
    last_stats: UpdateStats,
}

impl Localizer {
    /// A localizer with no map yet. The config is assumed validated
    /// ([`LocalizerConfig::validate`]); a configured `initial_pose` is used once a map arrives.
    pub fn new(cfg: &LocalizerConfig) -> Self {
        let o = cfg.laser_offset;
        let mut l = Self {
            cfg: cfg.clone(),
            mount: Pose::new(o[0], o[1], o[2]),
            field: None,
            filter: ParticleFilter::new(cfg.filter_params(), cfg.seed),
            status: PoseStatus::Initializing,
            pending_pose: None,
            odom: VecDeque::with_capacity(ODOM_BUFFER),
            last_update_odom: None,
            first_update_due: true,
            estimate: Estimate::default(),
            beams: ScanBeams::default(),
            prepared: PreparedScan::default(),
            counters: Counters::default(),
            last_stats: UpdateStats::default(),
        };
        if let Some(p) = cfg.initial_pose {
            l.set_pose(
                Pose::new(p[0], p[1], p[2]),
                cfg.initial_std[0],
                cfg.initial_std[1],
            );
        }
        l
    }

    /// Installs a map (static file or the mapper's grid). The particles are kept (they live in
    /// the map frame); the first map starts tracking around a pending pose, or global
    /// localization when there is none.
    pub fn set_map(&mut self, map: GridMap) -> Result<(), FieldError> {
        let range = self.field.as_ref().map(|f| f.table_range_max());
        let mut field = MapField::new(map, self.cfg.measurement_params())?;
        if let Some(r) = range {
            field.ensure_range(r);
        }
        self.field = Some(field);
        if self.filter.is_empty() {
            self.initialize();
        }
        Ok(())
    }

    /// The current map field, if any.
    pub fn field(&self) -> Option<&MapField> {
        self.field.as_ref()
    }

    /// Starts tracking around `pose` (an initial or restored pose) with the given spread. Applied
    /// at once when a map is present, else when it arrives.
    pub fn set_pose(&mut self, pose: Pose, std_xy: f64, std_theta: f64) {
        self.pending_pose = Some((pose, std_xy, std_theta));
        if self.field.is_some() {
            self.initialize();
        }
    }

    /// Forgets the pose and starts global localization (uniform over free space).
    pub fn start_global(&mut self) {
        self.pending_pose = None;
        if self.field.is_some() {
            self.initialize();
        }
    }

    fn initialize(&mut self) {
        let Some(field) = &self.field else { return };
        match self.pending_pose.take() {
            Some((pose, sxy, st)) => {
                self.filter
                    .init_gaussian(pose, sxy, st, self.cfg.pose_particles);
                self.status = PoseStatus::Tracking;
                self.estimate = Estimate {
                    pose,
                    covariance: [sxy * sxy, 0.0, 0.0, 0.0, sxy * sxy, 0.0, 0.0, 0.0, st * st],
                    cluster_weight: 1.0,
                    clusters: 1,
                };
            }
            None => {
                self.filter.init_uniform(field);
                self.status = PoseStatus::Global;
                self.estimate = self.filter.estimate();
            }
        }
        self.first_update_due = true;
        self.last_update_odom = None;
    }

    /// The current status.
    pub fn status(&self) -> PoseStatus {
        self.status
    }

    /// Counters since start.
    pub fn counters(&self) -> Counters {
        self.counters
    }

    /// Statistics of the latest filter update.
    pub fn last_update(&self) -> UpdateStats {
        self.last_stats
    }

    /// The filter (for inspection by tests and benchmarks).
    pub fn filter(&self) -> &ParticleFilter {
        &self.filter
    }

    /// Records an odometry reading (`odom` frame) taken at `stamp_ns`.
    pub fn on_odometry(&mut self, stamp_ns: u64, pose: Pose) {
        self.counters.odometry += 1;
        if let Some(&(last, _)) = self.odom.back() {
            if stamp_ns < last {
                // Out of order (a restarted producer): start over.
                self.odom.clear();
            }
        }
        if self.odom.len() == ODOM_BUFFER {
            self.odom.pop_front();
        }
        self.odom.push_back((stamp_ns, pose));
    }

    /// The odometry pose at `stamp_ns`, interpolated between the readings around it (clamped to
    /// the oldest and newest); `None` before the first reading.
    pub fn odometry_at(&self, stamp_ns: u64) -> Option<Pose> {
        let (&(t_last, p_last), &(t_first, p_first)) = (self.odom.back()?, self.odom.front()?);
        if stamp_ns >= t_last {
            return Some(p_last);
        }
        if stamp_ns <= t_first {
            return Some(p_first);
        }
        let k = self.odom.partition_point(|&(t, _)| t <= stamp_ns);
        let (t0, a) = self.odom[k - 1];
        let (t1, b) = self.odom[k];
        let f = (stamp_ns - t0) as f64 / (t1 - t0).max(1) as f64;
        Some(Pose::new(
            a.x + f * (b.x - a.x),
            a.y + f * (b.y - a.y),
            wrap_angle(a.theta + f * wrap_angle(b.theta - a.theta)),
        ))
    }

    /// Handles a wire scan: odometry is interpolated at the scan's stamp.
    pub fn on_scan(&mut self, scan: &shared_types::LaserScan) -> Option<LocalizerOutput> {
        let odom = match self.odometry_at(scan.header.stamp_ns) {
            Some(p) => p,
            None => {
                self.counters.scans_without_odometry += 1;
                Pose::default()
            }
        };
        let mut beams = std::mem::take(&mut self.beams);
        beams.fill_from(scan);
        let out = self.on_beams(&beams, odom);
        self.beams = beams;
        out
    }

    /// Handles a scan taken at odometry pose `odom`: runs a filter update when the robot moved
    /// at least `update_min_d_m` or `update_min_a_rad` since the last one (and on the first scan
    /// after an initialization), else propagates the last estimate with the odometry increment.
    /// `None` while there is no map.
    pub fn on_beams(&mut self, beams: &ScanBeams, odom: Pose) -> Option<LocalizerOutput> {
        self.counters.scans += 1;
        let Some(field) = self.field.as_mut() else {
            self.counters.scans_skipped += 1;
            return None;
        };
        let moved = match self.last_update_odom {
            None => true,
            Some(l) => {
                l.distance(&odom) >= self.cfg.update_min_d_m
                    || wrap_angle(odom.theta - l.theta).abs() >= self.cfg.update_min_a_rad
            }
        };
        let mut update = None;
        // While not tracking, a chair standing still updates on every scan: it must still
        // converge (and leave Lost), or it would never be allowed to move. A moving chair
        // keeps the travel thresholds (updating on every scan of a slow drive would spend the
        // same evidence many times and keep the particle count up).
        let standing = self.last_update_odom.is_some_and(|l| {
            l.distance(&odom) < 1e-3 && wrap_angle(odom.theta - l.theta).abs() < 1e-3
        });
        let converging = self.status != PoseStatus::Tracking && standing;
        if moved || self.first_update_due || converging {
            field.ensure_range(beams.range_max_m);
            self.prepared.prepare(beams, &self.mount, field.params());
            if self.prepared.is_empty() {
                self.counters.scans_skipped += 1;
            } else {
                let u = match self.last_update_odom {
                    Some(l) => OdometryIncrement::between(&l, &odom),
                    None => OdometryIncrement {
                        rot1: 0.0,
                        trans: 0.0,
                        rot2: 0.0,
                    },
                };
                let tracking = self.status == PoseStatus::Tracking;
                self.prepared.coarse = !tracking;
                let gamma = if tracking {
                    self.cfg.weight_exponent
                } else {
                    self.cfg.global_weight_exponent
                };
                let inject = if self.status == PoseStatus::Lost {
                    self.cfg.lost_injection
                } else {
                    0.0
                };
                let stats = self.filter.update(&u, &self.prepared, field, gamma, inject);
                self.estimate = self.filter.estimate();
                self.last_update_odom = Some(odom);
                self.first_update_due = false;
                self.counters.updates += 1;
                self.counters.injected += stats.injected as u64;
                self.last_stats = stats;
                self.decide_status(&stats);
                update = Some(stats);
            }
        }
        let pose = match self.last_update_odom {
            Some(l) => self.estimate.pose.compose(&l.between(&odom)),
            None => self.estimate.pose,
        };
        Some(LocalizerOutput {
            pose,
            covariance: self.estimate.covariance,
            status: self.status,
            particles: self.filter.len(),
            update,
        })
    }

    /// Status after an update: tracking when the dominant cluster is compact, holds most of the
    /// weight and the scan fits; global while converging from no pose; lost when a tracked pose
    /// stops fitting (kidnapping, or the map is wrong) until it converges again.
    fn decide_status(&mut self, s: &UpdateStats) {
        let e = &self.estimate;
        let c = &self.cfg;
        let converged = e.cluster_weight >= c.converged_weight
            && e.position_std() <= c.converged_std_m
            && e.heading_std() <= c.converged_std_rad;
        // The fit is comparable with lost_fit_min only on the fine likelihood (tracking).
        let fit_ok = if self.status == PoseStatus::Tracking {
            s.w_fast >= c.lost_fit_ratio * s.w_slow && s.w_fast >= c.lost_fit_min
        } else {
            true
        };
        let was_global = matches!(self.status, PoseStatus::Global | PoseStatus::Initializing);
        let next = if converged && fit_ok {
            PoseStatus::Tracking
        } else if was_global {
            PoseStatus::Global
        } else {
            PoseStatus::Lost
        };
        if next == PoseStatus::Lost && self.status != PoseStatus::Lost {
            self.counters.lost_events += 1;
        }
        if (next == PoseStatus::Tracking) != (self.status == PoseStatus::Tracking) {
            // The likelihood changes between fine and coarse: the fit averages restart.
            self.filter.reset_averages();
        }
        self.status = next;
    }
}
