//! The service loop's decisions, in the library so that they are unit-tested: which grid
//! messages become maps for the worker, how an outcome is written into a `Path` sample, and
//! the Health state. The loop itself (subscribe, hand over to the worker, publish) is the
//! binary's wiring.

use crate::planner::PlanOutcome;
use shared_types::map::{GridMap, MapError};
use shared_types::msg::{PathStatus, ServiceState};
use shared_types::Path as PathMsg;

/// Turns grid messages into maps for the worker. A grid whose version was seen last is skipped
/// without reading its cells (the mapper republishes unchanged grids); a 0 x 0 grid is a
/// mapper's blank start, no map yet and no error (goals are refused as `no_map` meanwhile); a
/// malformed grid is logged and counted into Health's errors, and the map in use stays.
#[derive(Debug, Default)]
pub struct GridIntake {
    version: Option<u64>,
    bad: u64,
}

impl GridIntake {
    /// The map of the grid with `version`, read by `decode` unless that version was the last
    /// one seen (whatever came of it then).
    pub fn accept(
        &mut self,
        version: u64,
        decode: impl FnOnce() -> Result<GridMap, MapError>,
    ) -> Option<GridMap> {
        if self.version == Some(version) {
            return None;
        }
        self.version = Some(version);
        match decode() {
            Ok(map) => Some(map),
            Err(MapError::Empty) => None,
            Err(e) => {
                self.bad += 1;
                tracing::warn!(version, "{e}");
                None
            }
        }
    }

    /// Malformed grids refused so far.
    pub fn bad_grids(&self) -> u64 {
        self.bad
    }
}

/// Writes an outcome for goal `goal_id` into a loaned `Path` sample: the status, the goal
/// planned to, and the waypoints only when a path was found (as many as the sample holds).
pub fn fill_path(msg: &mut PathMsg, out: &PlanOutcome, goal_id: u64) {
    let n = if out.status == PathStatus::Ok {
        out.points.len().min(msg.points.len())
    } else {
        0
    };
    msg.status = out.status as u8;
    msg._pad = [0; 3];
    msg.count = n as u32;
    msg.goal_id = goal_id;
    msg.goal_x = out.goal[0];
    msg.goal_y = out.goal[1];
    msg.points[..n].copy_from_slice(&out.points[..n]);
}

/// The Health state: running once the worker has a map to plan on, degraded before (every
/// goal is answered `no_map` then).
pub fn service_state(has_map: bool) -> ServiceState {
    if has_map {
        ServiceState::Running
    } else {
        ServiceState::Degraded
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synthetic::corridor;
    use shared_types::msg::{Header, PATH_CAPACITY};

    fn path_msg() -> Box<PathMsg> {
        Box::new(PathMsg {
            header: Header::default(),
            status: 99,
            _pad: [7; 3],
            count: 99,
            goal_id: 0,
            goal_x: 0.0,
            goal_y: 0.0,
            points: [[-1.0; 2]; PATH_CAPACITY],
        })
    }

    #[test]
    fn a_seen_version_is_skipped_unread_and_a_blank_grid_is_no_error() {
        let mut intake = GridIntake::default();
        assert!(intake.accept(1, || Ok(corridor(10, 4))).is_some());
        assert!(intake
            .accept(1, || panic!("an unchanged grid is not read again"))
            .is_none());
        assert!(intake.accept(2, || Err(MapError::Empty)).is_none());
        assert_eq!(intake.bad_grids(), 0);
        assert!(intake.accept(3, || Ok(corridor(10, 4))).is_some());
    }

    #[test]
    fn a_malformed_grid_is_counted_once_and_gives_no_map() {
        let mut intake = GridIntake::default();
        let bad = || Err(MapError::BadMessage("size 0 x 5".into()));
        assert!(intake.accept(4, bad).is_none());
        // The same version again is not decoded nor counted again.
        assert!(intake.accept(4, bad).is_none());
        assert_eq!(intake.bad_grids(), 1);
        assert!(intake.accept(5, bad).is_none());
        assert_eq!(intake.bad_grids(), 2);
    }

    #[test]
    fn a_path_carries_its_waypoints_and_a_status_only_outcome_none() {
        let mut msg = path_msg();
        let ok = PlanOutcome {
            points: vec![[0.0, 0.0], [0.5, 0.25], [1.0, 0.5]],
            ..PlanOutcome::status_only(PathStatus::Ok, [1.0, 0.5])
        };
        fill_path(&mut msg, &ok, 42);
        assert_eq!(msg.status(), PathStatus::Ok);
        assert_eq!(msg.points(), &ok.points[..]);
        assert_eq!((msg.goal_id, msg.goal_x, msg.goal_y), (42, 1.0, 0.5));
        assert_eq!(msg._pad, [0; 3]);

        let stale = PlanOutcome {
            points: vec![[9.0, 9.0]],
            ..PlanOutcome::status_only(PathStatus::Unreachable, [3.0, 4.0])
        };
        fill_path(&mut msg, &stale, 43);
        assert_eq!(msg.status(), PathStatus::Unreachable);
        assert!(msg.points().is_empty());
        assert_eq!((msg.goal_id, msg.goal_x, msg.goal_y), (43, 3.0, 4.0));
    }

    #[test]
    fn a_path_longer_than_the_sample_is_cut_to_its_capacity() {
        let mut msg = path_msg();
        let long = PlanOutcome {
            points: (0..PATH_CAPACITY + 10).map(|i| [i as f64, 0.0]).collect(),
            ..PlanOutcome::status_only(PathStatus::Ok, [0.0, 0.0])
        };
        fill_path(&mut msg, &long, 1);
        assert_eq!(msg.count as usize, PATH_CAPACITY);
        assert_eq!(
            msg.points()[PATH_CAPACITY - 1],
            [(PATH_CAPACITY - 1) as f64, 0.0]
        );
    }

    #[test]
    fn degraded_until_there_is_a_map() {
        assert_eq!(service_state(false), ServiceState::Degraded);
        assert_eq!(service_state(true), ServiceState::Running);
    }
}
