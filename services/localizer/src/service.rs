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
use shared_types::msg::ServiceState;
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
/// coordinates, position spread in [0.05, 5] m, heading spread in [0.02, pi] rad (a spread outside
/// is refused, not clamped: the sender meant something else).
pub fn hand_pose_spread(p: &PoseEstimate) -> Result<(f64, f64), String> {
    if !(p.x.is_finite() && p.y.is_finite() && p.theta.is_finite()) {
        return Err(format!(
            "pose ({}, {}, {}) is not finite",
            p.x, p.y, p.theta
        ));
    }
    let sxy = p.covariance[0].max(p.covariance[4]).sqrt();
    let st = p.covariance[8].sqrt();
    if !(sxy.is_finite() && (0.05..=5.0).contains(&sxy)) {
        return Err(format!("position spread {sxy} m is outside 0.05..5 m"));
    }
    if !(st.is_finite() && (0.02..=std::f64::consts::PI).contains(&st)) {
        return Err(format!("heading spread {st} rad is outside 0.02..pi rad"));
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
mod tests {
    use super::*;

    const S: u64 = 1_000_000_000;

    fn hand(x: f64, y: f64, theta: f64, sxy: f64, st: f64) -> PoseEstimate {
        let mut covariance = [0.0; 9];
        covariance[0] = sxy * sxy;
        covariance[4] = sxy * sxy;
        covariance[8] = st * st;
        PoseEstimate {
            x,
            y,
            theta,
            covariance,
            ..Default::default()
        }
    }

    #[test]
    fn a_hand_pose_needs_finite_numbers_and_a_sane_spread() {
        assert_eq!(
            hand_pose_spread(&hand(1.0, 2.0, 0.5, 0.3, 0.3)),
            Ok((0.3, 0.3))
        );
        for (p, expect) in [
            (hand(f64::NAN, 2.0, 0.5, 0.3, 0.3), "not finite"),
            (hand(1.0, 2.0, f64::INFINITY, 0.3, 0.3), "not finite"),
            (hand(1.0, 2.0, 0.5, 0.0, 0.3), "position spread"),
            (hand(1.0, 2.0, 0.5, 50.0, 0.3), "position spread"),
            (hand(1.0, 2.0, 0.5, 0.3, 0.0), "heading spread"),
            (hand(1.0, 2.0, 0.5, f64::NAN, 0.3), "position spread"),
        ] {
            let e = hand_pose_spread(&p).unwrap_err();
            assert!(e.contains(expect), "{e}");
        }
    }

    fn tb3() -> String {
        concat!(env!("CARGO_MANIFEST_DIR"), "/../../tests/data/tb3_map.yaml").into()
    }

    #[test]
    fn check_config_names_map_model_and_beams_and_refuses_a_bad_map() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("c.toml");
        std::fs::write(
            &cfg,
            format!("[localizer]\nmap = {:?}\nbeams = 30\n", tb3()),
        )
        .unwrap();
        assert_eq!(
            check_config(&cfg).unwrap(),
            format!(
                "{}: [localizer] ok (map {}, likelihood field model, 30 beams)",
                cfg.display(),
                tb3()
            )
        );
        std::fs::write(&cfg, "[localizer]\nmodel = \"beam\"\n").unwrap();
        assert!(check_config(&cfg)
            .unwrap()
            .ends_with("ok (map from the grid topic, beam model, 60 beams)"));
        std::fs::write(&cfg, "[localizer]\nmap = \"missing.yaml\"\n").unwrap();
        let e = check_config(&cfg).unwrap_err();
        assert!(e.is::<UsageError>(), "{e:#}");
        assert!(e.to_string().starts_with("[localizer] map:"), "{e:#}");
    }

    #[test]
    fn a_bad_value_names_file_section_and_key_once() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = dir.path().join("c.toml");
        std::fs::write(&cfg, "[localizer]\nkld_delta = 1.5\n").unwrap();
        let e = check_config(&cfg).unwrap_err().to_string();
        assert_eq!(
            e,
            format!(
                "config {}: [localizer] kld_delta: must be in (0, 1)",
                cfg.display()
            )
        );
    }

    #[test]
    fn status_codes_are_the_wire_values() {
        assert_eq!(status_code(PoseStatus::Initializing), 0);
        assert_eq!(status_code(PoseStatus::Global), 1);
        assert_eq!(status_code(PoseStatus::Tracking), 2);
        assert_eq!(status_code(PoseStatus::Lost), 3);
    }

    #[test]
    fn only_a_usable_state_record_is_restored() {
        let fresh = SavedPose::now(Pose::new(1.0, 2.0, 0.5));
        assert!(matches!(
            FileRestore::decide(Ok(Some(fresh)), 60.0),
            FileRestore::Restore(s) if s == fresh
        ));
        let old = SavedPose {
            saved_unix_s: fresh.saved_unix_s - 3600.0,
            ..fresh
        };
        assert!(matches!(
            FileRestore::decide(Ok(Some(old)), 60.0),
            FileRestore::Unusable(why) if why.contains("older")
        ));
        assert!(matches!(
            FileRestore::decide(Ok(None), 60.0),
            FileRestore::Absent
        ));
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pose.json");
        std::fs::write(&p, "{").unwrap();
        assert!(matches!(
            FileRestore::decide(SavedPose::load(&p), 60.0),
            FileRestore::Unreadable(_)
        ));
    }

    #[test]
    fn a_grid_is_rebuilt_first_while_blank_or_after_the_rebuild_period() {
        let due = |static_map, changed, busy, first, blank, since| {
            grid_rebuild_due(static_map, changed, busy, first, blank, since, 5.0)
        };
        assert!(due(false, true, false, true, false, 0), "the first grid");
        assert!(due(false, true, false, false, true, 0), "a blank start");
        assert!(due(false, true, false, false, false, 5 * S), "the period");
        assert!(!due(false, true, false, false, false, 4 * S), "too soon");
        assert!(!due(false, false, false, true, true, 9 * S), "unchanged");
        assert!(!due(true, true, false, true, true, 9 * S), "static map");
        assert!(!due(false, true, true, true, true, 9 * S), "a build runs");
    }

    #[test]
    fn status_is_logged_on_change_and_every_5_s_while_not_tracking() {
        use PoseStatus::*;
        assert!(status_log_due(None, Global, true, 0));
        assert!(status_log_due(Some(Global), Tracking, true, 0));
        assert!(
            !status_log_due(Some(Global), Tracking, false, 0),
            "no update"
        );
        assert!(!status_log_due(Some(Tracking), Tracking, true, 60 * S));
        assert!(!status_log_due(Some(Lost), Lost, true, 4 * S));
        assert!(status_log_due(Some(Lost), Lost, true, 5 * S));
    }

    #[test]
    fn only_a_tracked_pose_is_saved_once_per_period() {
        assert!(save_due(PoseStatus::Tracking, 2 * S, 2 * S));
        assert!(!save_due(PoseStatus::Tracking, S, 2 * S));
        assert!(!save_due(PoseStatus::Lost, 9 * S, 2 * S));
        assert!(!save_due(PoseStatus::Global, 9 * S, 2 * S));
    }

    #[test]
    fn only_the_newest_queued_message_is_kept() {
        let mut queue = vec![3, 2, 1];
        assert_eq!(newest(|| Ok(queue.pop())).unwrap(), (Some(3), 2));
        assert_eq!(newest(|| Ok(None::<u8>)).unwrap(), (None, 0));
        assert!(newest(|| Err::<Option<u8>, _>(anyhow::anyhow!("gone"))).is_err());
    }

    #[test]
    fn the_output_fills_every_pose_field() {
        let out = LocalizerOutput {
            pose: Pose::new(1.0, 2.0, 0.5),
            covariance: [0.1; 9],
            status: PoseStatus::Tracking,
            particles: 500,
            update: None,
        };
        let mut m: PoseEstimate = bytemuck::Zeroable::zeroed();
        m._pad = [7; 3];
        out.fill(&mut m);
        assert_eq!((m.x, m.y, m.theta), (1.0, 2.0, 0.5));
        assert_eq!((m.covariance, m.particles, m._pad), ([0.1; 9], 500, [0; 3]));
        assert_eq!(m.status(), PoseStatus::Tracking);
    }

    #[test]
    fn without_a_map_the_service_is_degraded_and_says_it_waits() {
        let mut svc = LocalizerService::start(&LocalizerConfig::default(), None, 0).unwrap();
        assert_eq!(svc.start_text(), "waiting for the grid");
        let r = svc.report(3);
        assert_eq!(r.state, ServiceState::Degraded);
        assert!(r.text.starts_with("waiting for a map"), "{}", r.text);
        assert_eq!(r.errors, 3);
        assert_eq!(r.counters[4], status_code(svc.localizer().status()));
        svc.input_silent(5);
        assert_eq!(svc.silent, [false, true]);
        svc.scans_arrived();
        svc.odometry_arrived();
        assert_eq!(svc.silent, [false, false]);
    }

    #[test]
    fn a_static_map_is_loaded_at_start_and_a_bad_one_is_a_usage_error() {
        let cfg = LocalizerConfig {
            map: Some(tb3()),
            ..LocalizerConfig::default()
        };
        let svc = LocalizerService::start(&cfg, None, 0).unwrap();
        assert_eq!(svc.start_text(), "static map");
        assert!(svc.localizer().field().is_some());
        let bad = LocalizerConfig {
            map: Some("/nonexistent/map.yaml".into()),
            ..cfg
        };
        let e = LocalizerService::start(&bad, None, 0).err().unwrap();
        assert!(e.is::<UsageError>(), "{e:#}");
    }

    #[test]
    fn a_hand_pose_on_the_map_restarts_converging_and_one_off_it_is_refused_and_counted() {
        let cfg = LocalizerConfig {
            map: Some(tb3()),
            ..LocalizerConfig::default()
        };
        let mut svc = LocalizerService::start(&cfg, None, 0).unwrap();
        let errors = svc.report(0).errors;
        let e = svc
            .on_hand_pose(&hand(500.0, 0.0, 0.0, 0.3, 0.3))
            .unwrap_err();
        assert!(e.contains("outside the map"), "{e}");
        assert!(svc
            .on_hand_pose(&hand(0.0, f64::NAN, 0.0, 0.3, 0.3))
            .is_err());
        assert_eq!(svc.report(0).errors, errors + 2);
        svc.on_hand_pose(&hand(-2.0, -0.5, 0.0, 0.3, 0.3)).unwrap();
        assert_eq!(svc.localizer().status(), PoseStatus::Global);
        assert_eq!(svc.report(0).errors, errors + 2);
    }

    #[test]
    fn the_topic_history_restores_only_until_the_first_scan() {
        let cfg = LocalizerConfig {
            map: Some(tb3()),
            ..LocalizerConfig::default()
        };
        let mut p: PoseEstimate = bytemuck::Zeroable::zeroed();
        p.header.sent_ns = 9 * S;
        p.status = PoseStatus::Tracking as u8;
        let mut svc = LocalizerService::start(&cfg, None, 10 * S).unwrap();
        let before = svc.localizer().status();
        svc.scans_arrived();
        svc.on_topic_pose(&p, 11 * S);
        assert_eq!(svc.localizer().status(), before, "restored after a scan");
        let mut svc = LocalizerService::start(&cfg, None, 10 * S).unwrap();
        svc.on_topic_pose(&p, 11 * S);
        assert_eq!(svc.localizer().status(), PoseStatus::Tracking);
    }

    #[test]
    fn a_saved_pose_is_restored_at_start_and_carried_by_the_first_odometry() {
        let dir = tempfile::tempdir().unwrap();
        let state = dir.path().join("pose.json");
        SavedPose::now(Pose::new(1.0, 0.0, 0.0))
            .with_odom(10, [5.0, 0.0, 0.0])
            .save(&state)
            .unwrap();
        let cfg = LocalizerConfig {
            map: Some(tb3()),
            state_file: Some(state.display().to_string()),
            ..LocalizerConfig::default()
        };
        let mut svc = LocalizerService::start(&cfg, None, 0).unwrap();
        assert_eq!(svc.localizer().status(), PoseStatus::Tracking);
        assert!(svc.pending_restore.is_some());
        svc.carry_restore();
        assert!(svc.pending_restore.is_some(), "no odometry yet");
        let mut o: Odometry = bytemuck::Zeroable::zeroed();
        o.header.seq = 12;
        o.x = 5.5;
        svc.on_odometry(&o);
        svc.carry_restore();
        assert!(svc.pending_restore.is_none());
        assert_eq!(svc.last_odom, Some((12, [5.5, 0.0, 0.0])));
    }
}
