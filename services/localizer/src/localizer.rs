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

/// Consecutive updates in which the cloud around a pose given by hand must be converged and fit
/// the scans before it is tracked: 1 s of scans at 10 Hz while the chair stands (it does not
/// drive on a `global` pose), in which the scans pull the cloud from where the carer pressed to
/// where the chair is.
pub const HAND_CONFIRM_UPDATES: u32 = 10;

/// Filter updates after an initial or restored pose during which a cloud not yet converged
/// keeps the status tracking (its fit must still pass the lost test).
const SETTLING_UPDATES: u32 = 5;

/// Builds a [`MapField`] on a worker thread, so that a large grid (the mapper's, up to
/// 1200 x 1000 cells: two distance transforms, the likelihood tables and the free-cell index,
/// 60-90 ms on the loaded 2-core machine, more under heavier load) never stalls the service
/// loop and its Health. One build at a time; [`FieldBuilder::poll`] hands over the result.
#[derive(Default)]
pub struct FieldBuilder {
    job: Option<(u64, std::thread::JoinHandle<Result<MapField, FieldError>>)>,
}

impl FieldBuilder {
    /// Whether a build is running.
    pub fn busy(&self) -> bool {
        self.job.is_some()
    }

    /// Starts building the field of `map` (tagged `version`); `false` (and nothing started)
    /// while another build runs.
    pub fn start(
        &mut self,
        version: u64,
        map: GridMap,
        params: crate::measurement::MeasurementParams,
    ) -> bool {
        if self.job.is_some() {
            return false;
        }
        let h = std::thread::spawn(move || MapField::new(map, params));
        self.job = Some((version, h));
        true
    }

    /// The finished build, if any: `(version, field or error)`.
    pub fn poll(&mut self) -> Option<(u64, Result<MapField, FieldError>)> {
        if !self.job.as_ref()?.1.is_finished() {
            return None;
        }
        let (v, h) = self.job.take()?;
        Some((v, h.join().unwrap_or(Err(FieldError::BuildFailed))))
    }
}

/// One odometry reading in the interpolation buffer.
#[derive(Clone, Copy, Debug)]
struct OdomReading {
    stamp_ns: u64,
    pose: Pose,
    /// Body velocities (0 when unknown or implausible), for extrapolating past the newest.
    v: f64,
    omega: f64,
    plausible: bool,
}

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
    /// Odometry readings found implausible (too fast, a jump, not finite).
    pub odometry_implausible: u64,
    /// Scans handled without odometry motion because the odometry since the last update was
    /// implausible.
    pub scans_without_odometry_motion: u64,
    /// Scans skipped: no map yet, or no usable beam.
    pub scans_skipped: u64,
    /// Random particles injected in total (augmented MCL).
    pub injected: u64,
    /// Times the status went to lost.
    pub lost_events: u64,
}

/// Updates after which a lost localizer accepts a converged cluster that fits at least
/// `lost_fit_min` even though it fits worse than `lost_fit_ratio` of what the set fitted before
/// it got lost. The ratio keeps a compact cluster at a look-alike place from flipping back to
/// tracking after one update; but the fit varies from place to place (passers-by, doorways),
/// and a chair that got lost where its true pose fits worse than where it was tracked would
/// otherwise stand for ever on a correct estimate (seen in the fault-injection mission: lost at
/// fit 0.579 against 0.583 needed, the estimate within 3 cm). While lost the chair stands, and
/// a standing chair updates on every scan: 30 updates are 3 s of scans at 10 Hz, in which the
/// random particles injected while lost keep searching the map for a better place.
pub const LOST_RECOVER_UPDATES: u32 = 30;

/// The numbers behind the latest status decision ([`Localizer::last_decision`]), so a log can
/// say why the localizer is lost or not yet tracking.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct Decision {
    /// Share of the weight in the dominant cluster (converged needs `converged_weight`).
    pub cluster_weight: f64,
    /// Position std of the dominant cluster, m (converged needs at most `converged_std_m`).
    pub position_std_m: f64,
    /// Heading std of the dominant cluster, rad (at most `converged_std_rad`).
    pub heading_std_rad: f64,
    /// Whether the cluster counted as converged.
    pub converged: bool,
    /// The fit the lost test compared: the short-term average while tracking, else the fine
    /// fit of the estimate (NaN when it was not computed).
    pub fit: f64,
    /// What that fit had to reach.
    pub fit_needed: f64,
    /// Consecutive lost updates with a converged cluster fitting at least `lost_fit_min`.
    pub recover_streak: u32,
}

/// Map, particle filter and the scheduling around them.
pub struct Localizer {
    cfg: LocalizerConfig,
    mount: Pose,
    field: Option<MapField>,
    filter: ParticleFilter,
    status: PoseStatus,
    pending_pose: Option<(Pose, f64, f64)>,
    odom: VecDeque<OdomReading>,
    last_update_odom: Option<Pose>,
    /// Odometry pose of the previous scan handled.
    prev_scan_odom: Option<Pose>,
    /// Scan stamp of the last filter update (0 before the first).
    last_update_stamp: u64,
    /// Long-term fine fit when tracking was last lost (0 before): a recovered pose must fit
    /// comparably.
    tracked_w_slow: f64,
    /// Updates left in which a cloud around a given pose may still be wider than converged.
    settling_updates: u32,
    /// The pending pose was given by hand ([`Localizer::set_pose_converging`]): it starts as
    /// `global` and is only tracked once the scans confirm it.
    pending_unconfirmed: bool,
    /// Confirming updates still needed by a hand-given pose ([`HAND_CONFIRM_UPDATES`]); 0 when
    /// none is being confirmed.
    confirm_left: u32,
    /// Consecutive updates while lost with a converged cluster fitting at least
    /// `lost_fit_min` (see [`LOST_RECOVER_UPDATES`]).
    recover_streak: u32,
    first_update_due: bool,
    /// The scan being handled came `update_max_interval_s` or more after the last update.
    update_overdue: bool,
    /// The grid received so far is blank (no free or no occupied cell: a mapper that has
    /// fused nothing yet). See [`Localizer::set_blank_map`].
    blank: bool,
    estimate: Estimate,
    beams: ScanBeams,
    prepared: PreparedScan,
    counters: Counters,
    last_stats: UpdateStats,
    decision: Decision,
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
            prev_scan_odom: None,
            last_update_stamp: 0,
            tracked_w_slow: 0.0,
            settling_updates: 0,
            pending_unconfirmed: false,
            confirm_left: 0,
            recover_streak: 0,
            first_update_due: true,
            blank: false,
            update_overdue: false,
            estimate: Estimate::default(),
            beams: ScanBeams::default(),
            prepared: PreparedScan::default(),
            counters: Counters::default(),
            last_stats: UpdateStats::default(),
            decision: Decision::default(),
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
        let field = MapField::new(map, self.cfg.measurement_params())?;
        self.set_field(field);
        Ok(())
    }

    /// Installs a field built elsewhere (by a [`FieldBuilder`] off the service loop), like
    /// [`Localizer::set_map`].
    pub fn set_field(&mut self, mut field: MapField) {
        if let Some(r) = self.field.as_ref().map(|f| f.table_range_max()) {
            field.ensure_range(r);
        }
        self.field = Some(field);
        if self.filter.is_empty() {
            self.initialize();
            if std::mem::take(&mut self.blank) {
                // The carried pose belongs to the odometry of the last scan: the first update
                // applies the motion since then.
                self.last_update_odom = self.prev_scan_odom;
            }
        }
    }

    /// The grid on the topic is blank ([`FieldError::is_blank`]): a blank start, where the
    /// mapper builds the first map from the poses this localizer publishes. Until a grid with
    /// walls arrives, each scan publishes the initial pose (the configured or restored one,
    /// else the origin, which then defines the map frame) carried by the odometry, with status
    /// [`PoseStatus::Initializing`] (the controller does not drive on it); the first real
    /// grid starts tracking around that carried pose. Ignored once a map is installed: a map
    /// that was seen is not given up for a blank one.
    pub fn set_blank_map(&mut self) {
        if self.field.is_some() {
            return;
        }
        self.blank = true;
        if self.pending_pose.is_none() {
            let (sxy, st) = (self.cfg.initial_std[0], self.cfg.initial_std[1]);
            self.pending_pose = Some((Pose::default(), sxy, st));
        }
    }

    /// Whether the localizer is publishing dead-reckoned poses on a blank grid
    /// ([`Localizer::set_blank_map`]).
    pub fn mapping_from_blank(&self) -> bool {
        self.blank && self.field.is_none()
    }

    /// The measurement parameters a field for this localizer must be built with.
    pub fn measurement_params(&self) -> crate::measurement::MeasurementParams {
        self.cfg.measurement_params()
    }

    /// The current map field, if any.
    pub fn field(&self) -> Option<&MapField> {
        self.field.as_ref()
    }

    /// Starts tracking around `pose` (an initial or restored pose) with the given spread. Applied
    /// at once when a map is present, else when it arrives.
    pub fn set_pose(&mut self, pose: Pose, std_xy: f64, std_theta: f64) {
        self.pending_pose = Some((pose, std_xy, std_theta));
        self.pending_unconfirmed = false;
        if self.field.is_some() {
            self.initialize();
        }
    }

    /// "I am here": restarts the filter around a pose given by hand (the carer's console,
    /// `wheelchair pose`) with the given spread, whatever the status was (lost included). The
    /// status is [`PoseStatus::Global`] (converging: the controller does not drive, the mapper
    /// does not fuse) until the cloud is compact and the scans fit it as a converged cloud must
    /// ([`LocalizerConfig::converged_std_m`], `lost_fit_min`); a hand-given pose is a hint, not
    /// a fact.
    pub fn set_pose_converging(&mut self, pose: Pose, std_xy: f64, std_theta: f64) {
        self.pending_pose = Some((pose, std_xy, std_theta));
        self.pending_unconfirmed = true;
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
                if std::mem::take(&mut self.pending_unconfirmed) {
                    self.status = PoseStatus::Global;
                    self.settling_updates = 0;
                    self.recover_streak = 0;
                    self.confirm_left = HAND_CONFIRM_UPDATES;
                } else {
                    self.status = PoseStatus::Tracking;
                    self.settling_updates = SETTLING_UPDATES;
                    self.confirm_left = 0;
                }
                self.estimate = Estimate {
                    pose,
                    covariance: [sxy * sxy, 0.0, 0.0, 0.0, sxy * sxy, 0.0, 0.0, 0.0, st * st],
                    cluster_weight: 1.0,
                    clusters: 1,
                };
            }
            None => {
                self.confirm_left = 0;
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

    /// The numbers behind the latest status decision.
    pub fn last_decision(&self) -> Decision {
        self.decision
    }

    /// The filter (for inspection by tests and benchmarks).
    pub fn filter(&self) -> &ParticleFilter {
        &self.filter
    }

    /// Records an odometry reading (`odom` frame) taken at `stamp_ns`, without velocities
    /// (only the jump from the previous reading is checked for plausibility).
    pub fn on_odometry(&mut self, stamp_ns: u64, pose: Pose) {
        self.on_odometry_reading(stamp_ns, pose, None);
    }

    /// Records a wire odometry message: pose and body velocities.
    pub fn on_odometry_msg(&mut self, o: &shared_types::Odometry) {
        self.on_odometry_reading(
            o.header.stamp_ns,
            Pose::new(o.x, o.y, o.theta),
            Some((o.v, o.omega)),
        );
    }

    /// Records an odometry reading with optional body velocities `(v m/s, omega rad/s)`.
    ///
    /// A reading is *implausible* when a coordinate is not finite, a velocity exceeds
    /// `odom_max_speed_m_s` / `odom_max_rate_rad_s`, or the pose jumped farther than those
    /// speeds allow since the previous reading. Scans whose odometry increment spans an
    /// implausible reading do not use it (see [`Localizer::on_scan`]).
    pub fn on_odometry_reading(&mut self, stamp_ns: u64, pose: Pose, vel: Option<(f64, f64)>) {
        self.counters.odometry += 1;
        if let Some(last) = self.odom.back() {
            if stamp_ns < last.stamp_ns {
                // Out of order (a restarted producer): start over.
                self.odom.clear();
            }
        }
        let (vmax, wmax) = (self.cfg.odom_max_speed_m_s, self.cfg.odom_max_rate_rad_s);
        let finite = pose.x.is_finite() && pose.y.is_finite() && pose.theta.is_finite();
        let vel_ok = vel.is_none_or(|(v, w)| v.abs() <= vmax && w.abs() <= wmax);
        let jump_ok = self.odom.back().is_none_or(|last| {
            let dt = (stamp_ns - last.stamp_ns) as f64 * 1e-9;
            // 2 cm and 0.05 rad of slack for quantization and a late stamp.
            last.pose.distance(pose) <= vmax * dt + 0.02
                && wrap_angle(pose.theta - last.pose.theta).abs() <= wmax * dt + 0.05
        });
        let plausible = finite && vel_ok && jump_ok;
        if !plausible {
            self.counters.odometry_implausible += 1;
        }
        if self.odom.len() == ODOM_BUFFER {
            self.odom.pop_front();
        }
        let (v, w) = vel.unwrap_or((0.0, 0.0));
        self.odom.push_back(OdomReading {
            stamp_ns,
            pose: if finite {
                pose
            } else {
                self.odom.back().map_or(Pose::default(), |l| l.pose)
            },
            v: if plausible && v.is_finite() { v } else { 0.0 },
            omega: if plausible && w.is_finite() { w } else { 0.0 },
            plausible,
        });
    }

    /// The odometry pose at `stamp_ns`, interpolated between the readings around it; before
    /// the oldest reading the oldest pose; after the newest, extrapolated with its velocities
    /// for at most `odom_extrapolate_s` (the laser's stamp is often a few ms newer than the
    /// last 50 Hz odometry reading). `None` before the first reading.
    pub fn odometry_at(&self, stamp_ns: u64) -> Option<Pose> {
        let (last, first) = (self.odom.back()?, self.odom.front()?);
        if stamp_ns >= last.stamp_ns {
            let dt = ((stamp_ns - last.stamp_ns) as f64 * 1e-9).min(self.cfg.odom_extrapolate_s);
            let p = last.pose;
            let heading = p.theta + 0.5 * last.omega * dt;
            return Some(Pose::new(
                p.x + last.v * dt * heading.cos(),
                p.y + last.v * dt * heading.sin(),
                wrap_angle(p.theta + last.omega * dt),
            ));
        }
        if stamp_ns <= first.stamp_ns {
            return Some(first.pose);
        }
        let k = self.odom.partition_point(|r| r.stamp_ns <= stamp_ns);
        let (r0, r1) = (&self.odom[k - 1], &self.odom[k]);
        let (a, b) = (r0.pose, r1.pose);
        let f = (stamp_ns - r0.stamp_ns) as f64 / (r1.stamp_ns - r0.stamp_ns).max(1) as f64;
        Some(Pose::new(
            a.x + f * (b.x - a.x),
            a.y + f * (b.y - a.y),
            wrap_angle(a.theta + f * wrap_angle(b.theta - a.theta)),
        ))
    }

    /// Whether an implausible odometry reading lies in `(from_ns, to_ns]`, or the newest reading
    /// before `to_ns` is implausible (a frozen odometry keeps reporting it).
    fn odometry_troubled(&self, from_ns: u64, to_ns: u64) -> bool {
        let mut newest_ok = true;
        for r in &self.odom {
            if r.stamp_ns > to_ns {
                break;
            }
            if r.stamp_ns > from_ns && !r.plausible {
                return true;
            }
            newest_ok = r.plausible;
        }
        !newest_ok
    }

    /// Handles a wire scan: odometry is interpolated (or briefly extrapolated) at the scan's
    /// stamp. When the odometry since the last filter update was implausible (the wheel
    /// odometry froze or jumped), the scan runs a filter update without it: zero motion with
    /// `odom_fallback_std` of noise per second since the last update, so that the scans alone
    /// carry the pose until the odometry is sane again.
    pub fn on_scan(&mut self, scan: &shared_types::LaserScan) -> Option<LocalizerOutput> {
        let stamp = scan.header.stamp_ns;
        let odom = match self.odometry_at(stamp) {
            Some(p) => p,
            None => {
                self.counters.scans_without_odometry += 1;
                Pose::default()
            }
        };
        // 50 ms of margin: the reading just before the last update's stamp entered its
        // interpolated pose.
        let since = self.last_update_stamp.saturating_sub(50_000_000);
        let troubled = !self.odom.is_empty() && self.odometry_troubled(since, stamp);
        let dt = if self.last_update_stamp == 0 || stamp <= self.last_update_stamp {
            0.1
        } else {
            ((stamp - self.last_update_stamp) as f64 * 1e-9).clamp(0.01, 1.0)
        };
        let max_ns = (self.cfg.update_max_interval_s * 1e9) as u64;
        self.update_overdue =
            self.last_update_stamp != 0 && stamp > self.last_update_stamp.saturating_add(max_ns);
        let mut beams = std::mem::take(&mut self.beams);
        beams.fill_from(scan);
        let out = self.handle(&beams, odom, troubled.then_some(dt));
        if out.as_ref().is_some_and(|o| o.update.is_some()) {
            self.last_update_stamp = stamp;
        }
        self.beams = beams;
        out
    }

    /// Handles a scan taken at odometry pose `odom`: runs a filter update when the robot moved
    /// at least `update_min_d_m` or `update_min_a_rad` since the last one (and on the first scan
    /// after an initialization), else propagates the last estimate with the odometry increment.
    /// `None` while there is no map.
    pub fn on_beams(&mut self, beams: &ScanBeams, odom: Pose) -> Option<LocalizerOutput> {
        self.handle(beams, odom, None)
    }

    /// [`Localizer::on_beams`]; with `fallback_dt = Some(dt)` the odometry is not trusted: the
    /// scan runs an update with zero motion and noise for `dt` seconds of unknown motion.
    fn handle(
        &mut self,
        beams: &ScanBeams,
        odom: Pose,
        fallback_dt: Option<f64>,
    ) -> Option<LocalizerOutput> {
        self.counters.scans += 1;
        let Some(field) = self.field.as_mut() else {
            return self.dead_reckon(odom);
        };
        let moved = match self.last_update_odom {
            None => true,
            Some(l) => {
                l.distance(odom) >= self.cfg.update_min_d_m
                    || wrap_angle(odom.theta - l.theta).abs() >= self.cfg.update_min_a_rad
            }
        };
        let mut update = None;
        // While not tracking, a chair standing still updates on every scan: it must still
        // converge (and leave Lost), or it would never be allowed to move. A moving chair
        // keeps the travel thresholds (updating on every scan of a slow drive would spend the
        // same evidence many times and keep the particle count up).
        // Standing: no motion since the previous scan. (Not "since the last update": a chair
        // that braked to a stop 1 cm past its last update, below `update_min_d_m`, would then
        // neither stand nor move, and a lost localizer would never update again; seen in the
        // fault-injection mission.)
        let standing = self.prev_scan_odom.is_some_and(|l| {
            l.distance(odom) < 1e-3 && wrap_angle(odom.theta - l.theta).abs() < 1e-3
        });
        self.prev_scan_odom = Some(odom);
        // The same for a cloud around a given pose that is still settling.
        let converging =
            (self.status != PoseStatus::Tracking || self.settling_updates > 0) && standing;
        if fallback_dt.is_some() {
            self.counters.scans_without_odometry_motion += 1;
        }
        // Overdue: the odometry says the chair stands, but the scans are still checked
        // against the pose every `update_max_interval_s`.
        let overdue = std::mem::take(&mut self.update_overdue);
        if moved || self.first_update_due || converging || overdue || fallback_dt.is_some() {
            field.ensure_range(beams.range_max_m);
            self.prepared.prepare(beams, &self.mount, field.params());
            if self.prepared.is_empty() {
                self.counters.scans_skipped += 1;
            } else {
                let zero = OdometryIncrement {
                    rot1: 0.0,
                    trans: 0.0,
                    rot2: 0.0,
                };
                let (u, sd) = match (fallback_dt, self.last_update_odom) {
                    (Some(dt), _) => {
                        // Unknown motion: a diffusion as large as the chair's plausible motion
                        // in dt (rotation split over rot1 and rot2).
                        let [sv, sw] = self.cfg.odom_fallback_std;
                        let r = sw * dt * std::f64::consts::FRAC_1_SQRT_2;
                        (zero, (r, sv * dt, r))
                    }
                    (None, Some(l)) => {
                        let u = OdometryIncrement::between(&l, &odom);
                        (u, self.filter.params().noise.std_devs(&u))
                    }
                    (None, None) => (zero, (0.0, 0.0, 0.0)),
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
                // While tracking, random particles do not count towards KLD's k: a tracked set
                // whose fit dips (a long hall where the laser's noise grows with range) would
                // otherwise grow to M_max for its few random particles.
                let averages = self.filter.fit_averages();
                let mut stats = self.filter.update_with(
                    &u,
                    sd,
                    &self.prepared,
                    field,
                    gamma,
                    inject,
                    self.cfg.max_injection,
                    !tracking,
                );
                let blind = fallback_dt.is_some() && tracking;
                if blind {
                    // Without odometry the set is diffused on purpose and fits worse on average
                    // than a tracked one: that is no sign of being lost, and must not enter the
                    // averages the lost test compares with.
                    self.filter.restore_averages(averages);
                    (stats.w_fast, stats.w_slow) = (averages.w_fast, averages.w_slow);
                }
                self.estimate = self.filter.estimate();
                self.last_update_odom = Some(odom);
                self.first_update_due = false;
                self.counters.updates += 1;
                self.counters.injected += stats.injected as u64;
                self.last_stats = stats;
                self.decide_status(&stats, blind);
                update = Some(stats);
            }
        }
        let pose = match self.last_update_odom {
            Some(l) => self.estimate.pose.compose(l.between(odom)),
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

    /// A scan with no map: on a blank grid the pending pose carried by the odometry since the
    /// previous scan ([`Localizer::set_blank_map`]); `None` (skipped) while no grid came yet.
    fn dead_reckon(&mut self, odom: Pose) -> Option<LocalizerOutput> {
        let prev = self.prev_scan_odom.replace(odom);
        let (Some((pose, sxy, st)), true) = (self.pending_pose, self.blank) else {
            self.counters.scans_skipped += 1;
            return None;
        };
        let carried = prev.map_or(pose, |l| pose.compose(l.between(odom)));
        self.pending_pose = Some((carried, sxy, st));
        Some(LocalizerOutput {
            pose: carried,
            covariance: [sxy * sxy, 0.0, 0.0, 0.0, sxy * sxy, 0.0, 0.0, 0.0, st * st],
            status: PoseStatus::Initializing,
            particles: 0,
            update: None,
        })
    }

    /// Status after an update: tracking when the dominant cluster is compact, holds most of the
    /// weight and the scan fits; global while converging from no pose; lost when a tracked pose
    /// stops fitting (kidnapping, or the map is wrong) until it converges again.
    fn decide_status(&mut self, s: &UpdateStats, blind: bool) {
        let e = &self.estimate;
        let c = &self.cfg;
        let converged = e.cluster_weight >= c.converged_weight
            && e.position_std() <= c.converged_std_m
            && e.heading_std() <= c.converged_std_rad;
        // The fit is comparable with lost_fit_min only on the fine likelihood: the averages
        // while tracking; otherwise the fine fit of the estimate itself, which must also reach
        // lost_fit_ratio of the long-term fit the set had before it got lost (else a compact
        // cluster at a look-alike place would flip back to tracking after one update).
        let (fit, fit_needed) = match self.status {
            // Odometry implausible: only a set that fell apart is lost.
            PoseStatus::Tracking if blind => (f64::NAN, f64::NAN),
            PoseStatus::Tracking => (s.w_fast, (c.lost_fit_ratio * s.w_slow).max(c.lost_fit_min)),
            _ if !converged => (f64::NAN, f64::NAN),
            _ => {
                let field = self.field.as_ref().expect("an update ran on a map");
                let coarse = std::mem::replace(&mut self.prepared.coarse, false);
                let n = self.prepared.len().max(1) as f64;
                let fit = (self.prepared.log_score(field, &e.pose) / n).exp();
                self.prepared.coarse = coarse;
                (
                    fit,
                    (c.lost_fit_ratio * self.tracked_w_slow).max(c.lost_fit_min),
                )
            }
        };
        let lost = self.status == PoseStatus::Lost;
        if lost && converged && fit >= c.lost_fit_min {
            self.recover_streak += 1;
        } else {
            self.recover_streak = 0;
        }
        let fit_ok = match self.status {
            PoseStatus::Tracking if blind => true,
            _ if fit.is_nan() => false,
            _ if lost && self.recover_streak >= LOST_RECOVER_UPDATES => true,
            _ => fit >= fit_needed,
        };
        self.decision = Decision {
            cluster_weight: e.cluster_weight,
            position_std_m: e.position_std(),
            heading_std_rad: e.heading_std(),
            converged,
            fit,
            fit_needed,
            recover_streak: self.recover_streak,
        };
        let was_global = matches!(self.status, PoseStatus::Global | PoseStatus::Initializing);
        let settling = self.settling_updates > 0;
        self.settling_updates = self.settling_updates.saturating_sub(1);
        if settling {
            // The fit of a cloud still settling is no reference for the lost test: the
            // averages start once it has settled.
            self.filter.reset_averages();
        }
        let confirming = self.confirm_left > 0;
        if confirming {
            // A hand-given pose: tracked after HAND_CONFIRM_UPDATES good updates in a row.
            self.confirm_left = if converged && fit_ok {
                self.confirm_left - 1
            } else {
                HAND_CONFIRM_UPDATES
            };
        }
        let next = if confirming && self.confirm_left > 0 {
            PoseStatus::Global
        } else if converged && fit_ok {
            PoseStatus::Tracking
        } else if settling && self.status == PoseStatus::Tracking {
            // A cloud around a given pose starts wider than the converged bounds (and its mean
            // fit is low): it is not lost while its first updates shrink it.
            PoseStatus::Tracking
        } else if was_global {
            PoseStatus::Global
        } else {
            PoseStatus::Lost
        };
        if next == PoseStatus::Lost && self.status != PoseStatus::Lost {
            self.counters.lost_events += 1;
            self.tracked_w_slow = s.w_slow;
        }
        if (next == PoseStatus::Tracking) != (self.status == PoseStatus::Tracking) {
            // The likelihood changes between fine and coarse: the fit averages restart.
            self.filter.reset_averages();
        }
        self.status = next;
    }
}

#[cfg(test)]
mod tests;
