//! The service around [`Localizer`]: the static map or the `grid` topic's map (with the blank
//! start), the pose restore at start-up (state file, then the `pose` topic's history), the
//! queued-scan policy, the state file saves, the pose-status log and the Health report. No IPC
//! here: `main.rs` takes the messages from the topics, hands them to [`LocalizerService`] and
//! publishes what it answers.

use crate::config::{LocalizerConfig, SECTION};
use crate::localizer::{FieldBuilder, Localizer, LocalizerOutput};
use crate::measurement::{FieldError, MapField, ModelKind};
use crate::pose::Pose;
use crate::state::{topic_pose_restorable, SavedPose, StateError, StateSaver};
use shared_types::map::{GridMap, MapError};
use shared_types::msg::{ServiceState, HAND_POSE_STD_THETA_RANGE_RAD, HAND_POSE_STD_XY_RANGE_M};
use shared_types::time::monotonic_ns;
use shared_types::{LaserScan, OccupancyGrid, Odometry, PoseEstimate, PoseStatus};
use std::path::Path;
use std::time::Duration;
use wheelchair_runtime::cli::check_ok_line;
use wheelchair_runtime::config::resolve;
use wheelchair_runtime::UsageError;

/// While not tracking, the pose status is logged again after this long without a change, ns.
const STATUS_LOG_PERIOD_NS: u64 = 5_000_000_000;

/// Loads a map file; a bad file is a usage error naming it.
pub fn load_map(path: &Path) -> anyhow::Result<GridMap> {
    let map = GridMap::load_yaml(path).map_err(|e| UsageError(format!("[localizer] map: {e}")))?;
    Ok(map)
}

/// What `check-config` says about a valid config: the map, the model and the beams.
pub fn check_summary(cfg: &LocalizerConfig) -> String {
    format!(
        "map {}, {} model, {} beams",
        cfg.map.as_deref().unwrap_or("from the grid topic"),
        match cfg.model {
            ModelKind::LikelihoodField => "likelihood field",
            ModelKind::Beam => "beam",
        },
        cfg.beams
    )
}

/// `check-config`: loads and validates the config at `path` and the static map it names;
/// returns the line to print, or the one-line error (exit code 2).
pub fn check_config(path: &Path) -> anyhow::Result<String> {
    let cfg = LocalizerConfig::load(Some(path))?;
    if let Some(m) = &cfg.map {
        load_map(&resolve(Some(path), m))?;
    }
    Ok(check_ok_line(path, SECTION, &check_summary(&cfg)))
}

/// The position and heading spread (standard deviations) of a hand-given pose: finite
/// coordinates, spreads within [`HAND_POSE_STD_XY_RANGE_M`] and [`HAND_POSE_STD_THETA_RANGE_RAD`]
/// (a spread outside is refused, not clamped: the sender meant something else).
pub fn hand_pose_spread(p: &PoseEstimate) -> Result<(f64, f64), String> {
    if !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()) {
        return Err(format!(
            "pose ({}, {}, {}) is not finite",
            p.x, p.y, p.theta
        ));
    }
    let sxy = p.covariance[0].max(p.covariance[4]).sqrt();
    let st = p.covariance[8].sqrt();
    let ((xy_lo, xy_hi), (t_lo, t_hi)) = (HAND_POSE_STD_XY_RANGE_M, HAND_POSE_STD_THETA_RANGE_RAD);
    if !(sxy.is_finite() && (xy_lo..=xy_hi).contains(&sxy)) {
        return Err(format!(
            "position spread {sxy} m is outside {xy_lo}..{xy_hi} m"
        ));
    }
    if !(st.is_finite() && (t_lo..=t_hi).contains(&st)) {
        return Err(format!(
            "heading spread {st} rad is outside {t_lo}..{t_hi:.3} rad"
        ));
    }
    Ok((sxy, st))
}

/// The status as Health counter 4 carries it (0 initializing, 1 global, 2 tracking, 3 lost).
pub fn status_code(s: PoseStatus) -> u64 {
    s as u8 as u64
}

/// What the state file found at start-up means.
#[derive(Debug)]
pub enum FileRestore {
    /// Restore this record's pose.
    Restore(SavedPose),
    /// A record that must not be restored (too old, from the future, not finite): why.
    Unusable(String),
    /// The file cannot be read or parsed.
    Unreadable(StateError),
    /// No state file.
    Absent,
}

impl FileRestore {
    /// Decides on the result of [`SavedPose::load`]: only a record that is
    /// [`SavedPose::usable`] within `max_age_s` is restored.
    pub fn decide(loaded: Result<Option<SavedPose>, StateError>, max_age_s: f64) -> Self {
        match loaded {
            Ok(Some(s)) => match s.usable(max_age_s) {
                Ok(()) => Self::Restore(s),
                Err(why) => Self::Unusable(why),
            },
            Ok(None) => Self::Absent,
            Err(e) => Self::Unreadable(e),
        }
    }
}

/// Whether a changed grid (`changed`) is turned into a new likelihood field now: never with a
/// static map or while a build runs; else the first grid, any grid while mapping from a blank
/// start (a blank start takes the first grid with walls at once), or `rebuild_s` after the last
/// build.
pub fn grid_rebuild_due(
    static_map: bool,
    changed: bool,
    busy: bool,
    first: bool,
    blank: bool,
    since_rebuild_ns: u64,
    rebuild_s: f64,
) -> bool {
    let due = since_rebuild_ns as f64 >= rebuild_s * 1e9 || first || blank;
    !static_map && changed && due && !busy
}

/// Whether a scan's status is logged (with the numbers behind it): only after a filter update
/// (`updated`), on every change, and every 5 s while not tracking.
pub fn status_log_due(
    last: Option<PoseStatus>,
    status: PoseStatus,
    updated: bool,
    since_log_ns: u64,
) -> bool {
    let changed = last != Some(status);
    let due = status != PoseStatus::Tracking && since_log_ns >= STATUS_LOG_PERIOD_NS;
    updated && (changed || due)
}

/// Whether the pose is saved to the state file: only a tracked pose, at most once per
/// `period_ns`.
pub fn save_due(status: PoseStatus, since_save_ns: u64, period_ns: u64) -> bool {
    status == PoseStatus::Tracking && since_save_ns >= period_ns
}

/// Takes every queued message with `take` and keeps only the newest: returns it and how many
/// older ones were dropped. A scan backlog (an update that fell behind, a global update under
/// load) is not worked through: it would block the loop, and Health, for poses already stale.
pub fn newest<T>(
    mut take: impl FnMut() -> anyhow::Result<Option<T>>,
) -> anyhow::Result<(Option<T>, u64)> {
    let (mut newest, mut dropped) = (None, 0);
    while let Some(m) = take()? {
        if newest.replace(m).is_some() {
            dropped += 1;
        }
    }
    Ok((newest, dropped))
}

impl LocalizerOutput {
    /// Writes the estimate into a `pose` message (every field but the header).
    pub fn fill(&self, m: &mut PoseEstimate) {
        m.x = self.pose.x;
        m.y = self.pose.y;
        m.theta = self.pose.theta;
        m.covariance = self.covariance;
        m.status = self.status as u8;
        m._pad = [0; 3];
        m.particles = self.particles as u32;
    }
}

/// What the service reports in its Health message.
#[derive(Clone, Debug, PartialEq)]
pub struct Report {
    /// Counters 0..8 (see the crate documentation).
    pub counters: [u64; 8],
    /// `Health::errors`.
    pub errors: u64,
    pub state: ServiceState,
    pub text: String,
}

/// The localizer service's state between messages.
pub struct LocalizerService {
    loc: Localizer,
    static_map: bool,
    /// Spread of a restored cloud (xy std m, heading std rad).
    restore_std: (f64, f64),
    grid_rebuild_s: f64,
    input_timeout: Duration,
    start_ns: u64,
    restore_max_age_ns: u64,
    save_period_ns: u64,
    saver: Option<StateSaver>,
    /// A state file record with odometry: carried forward by the first odometry reading.
    pending_restore: Option<SavedPose>,
    /// The `pose` topic's history may still be restored (until the first scan).
    restoring: bool,
    /// Scans, odometry silent past their deadline.
    silent: [bool; 2],
    builder: FieldBuilder,
    last_grid_version: Option<u64>,
    last_rebuild_ns: u64,
    map_errors: u64,
    /// `initial_pose` messages refused ([`LocalizerService::on_hand_pose`]).
    hand_pose_errors: u64,
    scans_dropped: u64,
    last_save_ns: u64,
    /// The newest odometry reading: (sequence, x, y, theta) in the odom frame.
    last_odom: Option<(u64, [f64; 3])>,
    last_update_us: u64,
    last_status: Option<PoseStatus>,
    last_status_log_ns: u64,
}

impl LocalizerService {
    /// The service for `cfg` (read from `config`, against which its paths resolve), started
    /// at `start_ns`: loads the static map (a bad one is a usage error), starts the state file
    /// writer and restores the pose from the state file if it holds a usable record.
    pub fn start(
        cfg: &LocalizerConfig,
        config: Option<&Path>,
        start_ns: u64,
    ) -> anyhow::Result<Self> {
        let mut loc = Localizer::new(cfg);
        if let Some(p) = &cfg.map {
            let path = resolve(config, p);
            let map = load_map(&path)?;
            loc.set_map(map)
                .map_err(|e| UsageError(format!("[localizer] map {}: {e}", path.display())))?;
            tracing::info!(map = %path.display(), "static map loaded");
        }
        let state_path = cfg.state_file.as_deref().map(|p| resolve(config, p));
        let mut svc = Self {
            loc,
            static_map: cfg.map.is_some(),
            restore_std: (cfg.initial_std[0], cfg.initial_std[1]),
            grid_rebuild_s: cfg.grid_rebuild_s,
            input_timeout: Duration::from_secs_f64(cfg.input_timeout_s.max(0.05)),
            start_ns,
            restore_max_age_ns: (cfg.restore_max_age_s * 1e9) as u64,
            save_period_ns: (cfg.state_save_period_s * 1e9) as u64,
            saver: state_path.clone().map(StateSaver::spawn),
            pending_restore: None,
            restoring: true,
            silent: [false; 2],
            builder: FieldBuilder::default(),
            last_grid_version: None,
            last_rebuild_ns: 0,
            map_errors: 0,
            hand_pose_errors: 0,
            scans_dropped: 0,
            last_save_ns: 0,
            last_odom: None,
            last_update_us: 0,
            last_status: None,
            last_status_log_ns: 0,
        };
        // Restore, first from the state file (the topic's history, if any, is newer and wins
        // later). A record with odometry waits for the first odometry reading and is carried
        // forward by it.
        if let Some(p) = &state_path {
            match FileRestore::decide(SavedPose::load(p), cfg.restore_max_age_s) {
                FileRestore::Restore(s) => {
                    tracing::info!(
                        x = s.x,
                        y = s.y,
                        theta = s.theta,
                        "pose restored from the state file"
                    );
                    svc.set_pose(s.pose());
                    if s.odom.is_some() {
                        svc.pending_restore = Some(s);
                    }
                }
                FileRestore::Unusable(why) => {
                    tracing::info!("state file {}: {why}; not restoring", p.display());
                }
                FileRestore::Unreadable(e) => tracing::warn!("{e}; not restoring"),
                FileRestore::Absent => {}
            }
        }
        Ok(svc)
    }

    /// The localizer.
    pub fn localizer(&self) -> &Localizer {
        &self.loc
    }

    /// Deadline of the scan and odometry inputs.
    pub fn input_timeout(&self) -> Duration {
        self.input_timeout
    }

    /// The Health text before the loop runs.
    pub fn start_text(&self) -> &'static str {
        if self.static_map {
            "static map"
        } else {
            "waiting for the grid"
        }
    }

    fn set_pose(&mut self, pose: Pose) {
        let (sxy, st) = self.restore_std;
        self.loc.set_pose(pose, sxy, st);
    }

    /// Installs a likelihood field the worker thread finished, if any: a blank grid is a blank
    /// start, a failed build is logged and counted.
    pub fn poll_field(&mut self) {
        if let Some((version, built)) = self.builder.poll() {
            self.field_built(version, built);
        }
    }

    fn field_built(&mut self, version: u64, built: Result<MapField, FieldError>) {
        match built {
            Ok(field) => {
                self.loc.set_field(field);
                tracing::info!(version, "map from the grid topic");
            }
            Err(e) if e.is_blank() => {
                if !self.loc.mapping_from_blank() {
                    tracing::info!(
                        version,
                        "grid version {version}: {e}: a blank start; the pose is the initial \
                         pose carried by the odometry until the map has walls"
                    );
                }
                self.loc.set_blank_map();
            }
            Err(e) => {
                self.map_errors += 1;
                tracing::warn!("grid version {version}: {e}");
            }
        }
    }

    /// Scans arrived: the scan input is live, and the `pose` topic's history is no longer
    /// restored (the first scan's pose is this localizer's own).
    pub fn scans_arrived(&mut self) {
        self.silent[0] = false;
        self.restoring = false;
    }

    /// Odometry arrived: the odometry input is live.
    pub fn odometry_arrived(&mut self) {
        self.silent[1] = false;
    }

    /// Input `k` (0 scans, 1 odometry; any higher is counted as odometry) stayed silent past
    /// its deadline.
    pub fn input_silent(&mut self, k: usize) {
        self.silent[k.min(1)] = true;
    }

    /// One odometry reading.
    pub fn on_odometry(&mut self, o: &Odometry) {
        self.last_odom = Some((o.header.seq, [o.x, o.y, o.theta]));
        self.loc.on_odometry_msg(o);
    }

    /// Carries a pose restored from the state file forward by the odometry since its save,
    /// once an odometry reading is there (called before each scan).
    pub fn carry_restore(&mut self) {
        if let (Some(saved), Some((seq, o))) = (self.pending_restore, self.last_odom) {
            let p = saved.carried_to(seq, o);
            tracing::info!(
                x = p.x,
                y = p.y,
                theta = p.theta,
                "restored pose carried forward by the odometry since the save"
            );
            self.set_pose(p);
            self.pending_restore = None;
        }
    }

    /// One scan (the newest queued, after `dropped` older ones) at `now_ns`: the localizer's
    /// answer to publish, if any. Logs the status when [`status_log_due`], times the filter
    /// update and offers a tracked pose to the state file when [`save_due`].
    pub fn on_scan(&mut self, s: &LaserScan, dropped: u64, now_ns: u64) -> Option<LocalizerOutput> {
        self.scans_dropped += dropped;
        let t0 = monotonic_ns();
        let out = self.loc.on_scan(s)?;
        if status_log_due(
            self.last_status,
            out.status,
            out.update.is_some(),
            now_ns.saturating_sub(self.last_status_log_ns),
        ) {
            self.log_status(&out);
            self.last_status = Some(out.status);
            self.last_status_log_ns = now_ns;
        }
        if out.update.is_some() {
            self.last_update_us = (monotonic_ns() - t0) / 1000;
        }
        if let Some(saver) = &self.saver {
            if save_due(
                out.status,
                now_ns.saturating_sub(self.last_save_ns),
                self.save_period_ns,
            ) {
                self.last_save_ns = now_ns;
                let mut rec = SavedPose::now(out.pose);
                if let Some((seq, o)) = self.last_odom {
                    rec = rec.with_odom(seq, o);
                }
                saver.offer(rec);
            }
        }
        Some(out)
    }

    /// Why the status is what it is.
    fn log_status(&self, out: &LocalizerOutput) {
        let d = self.loc.last_decision();
        tracing::info!(
            status = out.status.name(),
            x = out.pose.x,
            y = out.pose.y,
            theta = out.pose.theta,
            particles = out.particles,
            cluster_weight = d.cluster_weight,
            position_std_m = d.position_std_m,
            heading_std_rad = d.heading_std_rad,
            converged = d.converged,
            fit = d.fit,
            fit_needed = d.fit_needed,
            recover_streak = d.recover_streak,
            "pose status"
        );
    }

    /// The newest grid at `now_ns`: without a static map, a changed grid starts a field build
    /// on the worker thread when [`grid_rebuild_due`] (installed by [`Self::poll_field`]); an
    /// empty grid is a blank start; a malformed grid is logged and never used.
    pub fn on_grid(&mut self, g: &OccupancyGrid, now_ns: u64) {
        if !grid_rebuild_due(
            self.static_map,
            self.last_grid_version != Some(g.version),
            self.builder.busy(),
            self.last_grid_version.is_none(),
            self.loc.mapping_from_blank(),
            now_ns.saturating_sub(self.last_rebuild_ns),
            self.grid_rebuild_s,
        ) {
            return;
        }
        self.last_grid_version = Some(g.version);
        self.last_rebuild_ns = now_ns;
        match GridMap::from_msg(g) {
            Ok(map) => {
                self.builder
                    .start(g.version, map, self.loc.measurement_params());
            }
            Err(MapError::Empty) => {
                if !self.loc.mapping_from_blank() {
                    tracing::info!(
                        version = g.version,
                        "the grid is empty: a blank start; the pose is the initial pose carried \
                         by the odometry until the map has walls"
                    );
                }
                self.loc.set_blank_map();
            }
            Err(e) => tracing::warn!(version = g.version, "{e}"),
        }
    }

    /// A pose from the `pose` topic's history at `now_ns`: restored while restoring and
    /// [`topic_pose_restorable`] (the previous localizer's tracked pose).
    pub fn on_topic_pose(&mut self, p: &PoseEstimate, now_ns: u64) {
        if self.restoring
            && topic_pose_restorable(p, self.start_ns, now_ns, self.restore_max_age_ns)
        {
            tracing::info!(
                x = p.x,
                y = p.y,
                theta = p.theta,
                "pose restored from the pose topic"
            );
            self.set_pose(Pose::new(p.x, p.y, p.theta));
        }
    }

    /// "I am here" from the `initial_pose` topic: restarts the filter around it, converging
    /// ([`Localizer::set_pose_converging`]). A pose that is not finite, has no usable spread, or
    /// lies off the map is refused with a log line and counted in `Health::errors`; it is never
    /// used.
    pub fn on_hand_pose(&mut self, p: &PoseEstimate) -> Result<(), String> {
        let result = hand_pose_spread(p).and_then(|spread| {
            if let Some(field) = self.loc.field() {
                let (x0, y0, x1, y1) = field.map.bounds();
                if !(x0..x1).contains(&p.x) || !(y0..y1).contains(&p.y) {
                    return Err(format!(
                        "({:.2}, {:.2}) is outside the map ({x0:.2}..{x1:.2}, {y0:.2}..{y1:.2})",
                        p.x, p.y
                    ));
                }
            }
            Ok(spread)
        });
        match result {
            Ok((sxy, st)) => {
                tracing::info!(
                    x = p.x,
                    y = p.y,
                    theta = p.theta,
                    std_xy = sxy,
                    std_theta = st,
                    "pose given by hand: converging around it"
                );
                self.restoring = false;
                self.loc
                    .set_pose_converging(Pose::new(p.x, p.y, p.theta), sxy, st);
                Ok(())
            }
            Err(e) => {
                tracing::warn!("pose given by hand refused: {e}");
                self.hand_pose_errors += 1;
                Err(e)
            }
        }
    }

    /// The `pose` topic's history has been read: nothing later is restored from it.
    pub fn end_topic_restore(&mut self) {
        self.restoring = false;
    }

    /// The Health report; `input_errors` are the scan and odometry subscribers' errors.
    pub fn report(&self, input_errors: u64) -> Report {
        let loc = &self.loc;
        let c = loc.counters();
        let errors = c.scans_skipped
            + c.scans_without_odometry
            + c.odometry_implausible
            + self.map_errors
            + self.hand_pose_errors
            + self.saver.as_ref().map_or(0, StateSaver::errors)
            + input_errors;
        // Waiting for a map is degraded, not starting: the loop runs and answers, it has no
        // pose to give yet (Starting would read as a start that never finishes, and the
        // supervisor kills a service that stays in it).
        let degraded = self.silent.iter().any(|&s| s) || loc.status() != PoseStatus::Tracking;
        let status = if loc.mapping_from_blank() {
            "mapping from a blank grid (pose from odometry)"
        } else if loc.field().is_none() {
            "waiting for a map"
        } else {
            loc.status().name()
        };
        Report {
            counters: [
                c.scans,
                c.updates,
                loc.filter().len() as u64,
                c.odometry,
                status_code(loc.status()),
                c.injected,
                self.last_update_us,
                c.lost_events,
            ],
            errors,
            state: if degraded {
                ServiceState::Degraded
            } else {
                ServiceState::Running
            },
            text: format!(
                "{} {} particles fit {:.2} dropped {} no-odom {}",
                status,
                loc.filter().len(),
                loc.last_update().w_fast,
                self.scans_dropped,
                c.scans_without_odometry_motion
            ),
        }
    }
}

#[cfg(test)]
mod tests;
