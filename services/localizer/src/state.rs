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

#[cfg(test)]
mod tests {
    use super::*;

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
