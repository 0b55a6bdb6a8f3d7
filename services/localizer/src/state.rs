//! The last tracked pose kept in a small JSON file, so a restarted localizer continues where it
//! was instead of starting global localization again (besides the history-1 `pose` topic).

use crate::pose::Pose;
use std::path::Path;
use std::time::{SystemTime, UNIX_EPOCH};

/// What the state file holds.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SavedPose {
    pub x: f64,
    pub y: f64,
    pub theta: f64,
    /// Wall-clock time of the save, s since the Unix epoch (the monotonic clock does not survive
    /// a reboot).
    pub saved_unix_s: f64,
    /// The wheel odometry (x, y, theta in the odom frame) the pose was estimated with, and that
    /// reading's header sequence: a restarted localizer carries the pose forward by the
    /// odometry since then ([`SavedPose::carried_to`]), so the motion while it was down is not
    /// lost. Absent in files written before it existed.
    #[serde(default)]
    pub odom: Option<[f64; 3]>,
    #[serde(default)]
    pub odom_seq: u64,
}

/// Errors reading or writing the state file, naming it.
#[derive(Debug, thiserror::Error)]
pub enum StateError {
    #[error("{0}: {1}")]
    Io(String, std::io::Error),
    #[error("{0}: not a saved pose: {1}")]
    Parse(String, serde_json::Error),
    #[error("{0}")]
    Write(#[from] shared_types::map::MapError),
}

fn now_unix_s() -> f64 {
    SystemTime::now()
        .duration_since(UNIX_EPOCH)
        .map(|d| d.as_secs_f64())
        .unwrap_or(0.0)
}

impl SavedPose {
    /// A record of `pose`, stamped now.
    pub fn now(pose: Pose) -> Self {
        Self {
            x: pose.x,
            y: pose.y,
            theta: pose.theta,
            saved_unix_s: now_unix_s(),
            odom: None,
            odom_seq: 0,
        }
    }

    /// The same record with the odometry reading (`seq`, odom-frame x, y, theta) it goes with.
    pub fn with_odom(mut self, seq: u64, odom: [f64; 3]) -> Self {
        self.odom = Some(odom);
        self.odom_seq = seq;
        self
    }

    /// The saved pose moved by the odometry from the saved reading to `odom` (sequence `seq`):
    /// pose ⊕ (saved_odom⁻¹ ⊕ odom). When the odometry is another publisher's (its sequence
    /// restarted below the saved one: the actuator restarted, a new odom frame) or the record
    /// has none, the saved pose as it is.
    pub fn carried_to(&self, seq: u64, odom: [f64; 3]) -> Pose {
        match self.odom {
            Some(o) if seq >= self.odom_seq => {
                let (dx, dy) = (odom[0] - o[0], odom[1] - o[1]);
                let (c, s) = (o[2].cos(), o[2].sin());
                // The increment in the saved reading's frame, then applied at the saved pose.
                let (fx, fy) = (c * dx + s * dy, -s * dx + c * dy);
                let (pc, ps) = (self.theta.cos(), self.theta.sin());
                Pose::new(
                    self.x + pc * fx - ps * fy,
                    self.y + ps * fx + pc * fy,
                    self.theta + (odom[2] - o[2]),
                )
            }
            _ => self.pose(),
        }
    }

    /// The pose.
    pub fn pose(&self) -> Pose {
        Pose::new(self.x, self.y, self.theta)
    }

    /// Age of the record, s.
    pub fn age_s(&self) -> f64 {
        now_unix_s() - self.saved_unix_s
    }

    /// Whether the record may be restored: a finite pose, saved at most `max_age_s` ago and not
    /// in the future (beyond 5 s of clock slack: a clock set back, or a file from another
    /// machine, says nothing about where the chair is now). `Err` says why not.
    pub fn usable(&self, max_age_s: f64) -> Result<(), String> {
        if !(self.x.is_finite() && self.y.is_finite() && self.theta.is_finite()) {
            return Err("the saved pose is not finite".into());
        }
        let age = self.age_s();
        if !age.is_finite() || age < -5.0 {
            return Err(format!("saved {:.0} s in the future", -age));
        }
        if age > max_age_s {
            return Err(format!(
                "saved {age:.0} s ago, older than restore_max_age_s = {max_age_s}"
            ));
        }
        Ok(())
    }

    /// Writes the file atomically (temporary file and rename).
    pub fn save(&self, path: &Path) -> Result<(), StateError> {
        let text = serde_json::to_string(self)
            .map_err(|e| StateError::Parse(path.display().to_string(), e))?;
        shared_types::map::write_atomic(path, text.as_bytes())?;
        Ok(())
    }

    /// Reads the file; `Ok(None)` when it does not exist.
    pub fn load(path: &Path) -> Result<Option<Self>, StateError> {
        let name = path.display().to_string();
        match std::fs::read_to_string(path) {
            Ok(t) => serde_json::from_str(&t)
                .map(Some)
                .map_err(|e| StateError::Parse(name, e)),
            Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
            Err(e) => Err(StateError::Io(name, e)),
        }
    }
}

/// Whether a pose found on the `pose` topic at start-up (`now_ns`) is this localizer's to
/// restore: sent before this process started (`start_ns`: the history of the localizer it
/// replaces, not a live one's output), at most `max_age_ns` old, finite, and tracked (a pose
/// that was lost never comes back as tracking through a restart).
pub fn topic_pose_restorable(
    p: &shared_types::PoseEstimate,
    start_ns: u64,
    now_ns: u64,
    max_age_ns: u64,
) -> bool {
    let sent = p.header.sent_ns;
    sent < start_ns
        && now_ns.saturating_sub(sent) <= max_age_ns
        && p.status() == shared_types::PoseStatus::Tracking
        && p.x.is_finite()
        && p.y.is_finite()
        && p.theta.is_finite()
}

/// Writes the state file on its own thread. The write is atomic and synced (a crash never
/// leaves a torn file), and a sync can take tens of milliseconds on a busy disk: done in the
/// loop it held up the next scan (80 ms stalls measured by `wheelchair trace`). A record
/// offered while the previous one is still being written is dropped; the next comes one save
/// period later.
pub struct StateSaver {
    tx: std::sync::mpsc::SyncSender<SavedPose>,
    errors: std::sync::Arc<std::sync::atomic::AtomicU64>,
}

impl StateSaver {
    /// Starts the writer thread for the file at `path`.
    pub fn spawn(path: std::path::PathBuf) -> Self {
        let (tx, rx) = std::sync::mpsc::sync_channel::<SavedPose>(1);
        let errors = std::sync::Arc::new(std::sync::atomic::AtomicU64::new(0));
        let counted = errors.clone();
        std::thread::Builder::new()
            .name("state-save".into())
            .spawn(move || {
                for rec in rx {
                    if let Err(e) = rec.save(&path) {
                        counted.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                        tracing::warn!("{e}");
                    }
                }
            })
            .expect("cannot start the state file thread");
        Self { tx, errors }
    }

    /// Queues `rec` unless a write is in progress.
    pub fn offer(&self, rec: SavedPose) {
        let _ = self.tx.try_send(rec);
    }

    /// Failed writes so far.
    pub fn errors(&self) -> u64 {
        self.errors.load(std::sync::atomic::Ordering::Relaxed)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_restored_pose_is_carried_forward_by_the_odometry_since_the_save() {
        // Saved at map (2, 1) facing +y, when odometry read (10, 0) facing +x. Since then the
        // odometry moved 1 m straight ahead and turned 90 degrees left.
        let half_pi = std::f64::consts::FRAC_PI_2;
        let s = SavedPose::now(Pose::new(2.0, 1.0, half_pi)).with_odom(50, [10.0, 0.0, 0.0]);
        let p = s.carried_to(80, [11.0, 0.0, half_pi]);
        assert!(
            (p.x - 2.0).abs() < 1e-12 && (p.y - 2.0).abs() < 1e-12,
            "{p:?}"
        );
        assert!((p.theta - std::f64::consts::PI).abs() < 1e-12, "{p:?}");
        // A new odometry publisher (sequence restarted): the saved pose as it was.
        let q = s.carried_to(3, [0.1, 0.0, 0.0]);
        assert_eq!((q.x, q.y, q.theta), (2.0, 1.0, half_pi));
        // A file without odometry still loads (older format).
        let old: SavedPose =
            serde_json::from_str(r#"{"x":1.0,"y":2.0,"theta":0.5,"saved_unix_s":3.0}"#).unwrap();
        assert_eq!(old.odom, None);
    }

    #[test]
    fn a_record_from_the_future_too_old_or_not_finite_is_not_restored() {
        let mut s = SavedPose::now(Pose::new(1.0, 2.0, 0.5));
        assert_eq!(s.usable(60.0), Ok(()));
        s.saved_unix_s += 3600.0;
        assert!(s.usable(60.0).unwrap_err().contains("future"));
        s.saved_unix_s -= 2.0 * 3600.0;
        assert!(s.usable(60.0).unwrap_err().contains("older"));
        let nan = SavedPose {
            x: f64::NAN,
            ..SavedPose::now(Pose::default())
        };
        assert!(nan.usable(60.0).unwrap_err().contains("finite"));
    }

    #[test]
    fn only_a_tracked_finite_recent_pose_of_the_previous_localizer_is_restored() {
        let s = 1_000_000_000u64;
        let mut p: shared_types::PoseEstimate = bytemuck::Zeroable::zeroed();
        p.header.sent_ns = 9 * s;
        p.status = shared_types::PoseStatus::Tracking as u8;
        let (start, now, max) = (10 * s, 11 * s, 5 * s);
        assert!(topic_pose_restorable(&p, start, now, max));
        let lost = shared_types::PoseEstimate {
            status: shared_types::PoseStatus::Lost as u8,
            ..p
        };
        assert!(!topic_pose_restorable(&lost, start, now, max), "lost");
        let nan = shared_types::PoseEstimate { x: f64::NAN, ..p };
        assert!(!topic_pose_restorable(&nan, start, now, max), "not finite");
        assert!(
            !topic_pose_restorable(&p, 8 * s, now, max),
            "a live localizer's"
        );
        assert!(!topic_pose_restorable(&p, start, 20 * s, max), "too old");
    }

    #[test]
    fn the_saver_writes_offered_records_off_the_caller_s_thread() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("pose.json");
        let saver = StateSaver::spawn(path.clone());
        saver.offer(SavedPose::now(Pose::new(1.0, 2.0, 0.5)));
        let t0 = std::time::Instant::now();
        while !path.exists() {
            assert!(
                t0.elapsed() < std::time::Duration::from_secs(5),
                "not written in 5 s"
            );
            std::thread::sleep(std::time::Duration::from_millis(5));
        }
        assert_eq!(
            SavedPose::load(&path).unwrap().unwrap().pose(),
            Pose::new(1.0, 2.0, 0.5)
        );
        assert_eq!(saver.errors(), 0);
    }

    #[test]
    fn round_trips_through_the_file() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("pose.json");
        assert_eq!(SavedPose::load(&p).unwrap(), None);
        let s = SavedPose::now(Pose::new(1.5, -2.0, 0.25));
        s.save(&p).unwrap();
        let r = SavedPose::load(&p).unwrap().unwrap();
        assert_eq!(r.pose(), s.pose());
        assert!(r.age_s() < 60.0);
        std::fs::write(&p, "{").unwrap();
        assert!(SavedPose::load(&p)
            .unwrap_err()
            .to_string()
            .contains("pose.json"));
    }
}
