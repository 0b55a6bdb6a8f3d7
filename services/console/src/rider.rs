//! The rider's side of the page: the named places it offers (`GET /places`), the switch
//! settings it scans with (`GET /switch`), and the trip the chair is on, which the page needs
//! to know because while the chair drives every key and every long press means STOP.
//!
//! A trip starts when the console sends a goal, is planned when the planner answers it with an
//! `ok` path (failed otherwise), and ends when the controller reports the goal reached. The
//! controller's goal-reached flag carries no goal id: it still reports the previous goal
//! reached until the new path reaches it, so an arrival only counts after the flag has been
//! seen clear once during this trip.

use crate::config::ConsoleConfig;
use shared_types::places::Places;

/// Two coordinates closer than this, m, are the same point (a place's goal sent back by the
/// page comes through JSON unchanged; this only absorbs a printing round-off).
pub const SAME_POINT_M: f64 = 1e-6;

/// The places as the page receives them: `[{"name", "x", "y", "theta"}]` in the file's order,
/// `theta` null where the place has no heading.
pub fn places_json(places: &Places) -> String {
    let list: Vec<serde_json::Value> = places
        .iter()
        .map(|p| serde_json::json!({"name": p.name, "x": p.x, "y": p.y, "theta": p.theta}))
        .collect();
    serde_json::Value::Array(list).to_string()
}

/// The name of the place at (x, y), if a goal there is one of the places.
pub fn place_at(places: &Places, x: f64, y: f64) -> Option<String> {
    places
        .iter()
        .find(|p| (p.x - x).abs() < SAME_POINT_M && (p.y - y).abs() < SAME_POINT_M)
        .map(|p| p.name.clone())
}

/// The switch settings the page scans with: `{"scan_interval_s", "step_key", "select_key",
/// "long_press_s"}` from a checked config.
pub fn switch_json(cfg: &ConsoleConfig) -> String {
    serde_json::json!({
        "scan_interval_s": cfg.scan_interval_s,
        "step_key": cfg.step_key,
        "select_key": cfg.select_key,
        "long_press_s": cfg.long_press_s,
    })
    .to_string()
}

/// Where the trip to the latest goal is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum TripPhase {
    /// No goal sent yet.
    #[default]
    Idle,
    /// Goal sent, the planner has not answered it yet (the chair may start any moment).
    Planning,
    /// The planner found a path; the chair is on its way.
    Driving,
    /// The controller reported the goal reached.
    Arrived,
    /// The planner answered something else than `ok`, or did not answer.
    Failed,
}

impl TripPhase {
    /// The name the page reads (`idle`, `planning`, `driving`, `arrived`, `failed`).
    pub fn name(self) -> &'static str {
        match self {
            Self::Idle => "idle",
            Self::Planning => "planning",
            Self::Driving => "driving",
            Self::Arrived => "arrived",
            Self::Failed => "failed",
        }
    }
}

/// The trip to the latest goal (see the module documentation).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Trip {
    phase: TripPhase,
    /// The controller's goal-reached flag has been seen clear during this trip.
    seen_clear: bool,
    /// The place the goal is, when it is one.
    place: Option<String>,
}

impl Trip {
    /// A goal was sent (to `place`, when it is one): a new trip begins.
    pub fn on_goal_sent(&mut self, place: Option<String>) {
        *self = Self {
            phase: TripPhase::Planning,
            seen_clear: false,
            place,
        };
    }

    /// The planner answered the trip's goal: `ok` starts the drive, anything else fails it.
    pub fn on_planned(&mut self, ok: bool) {
        if self.phase == TripPhase::Planning {
            self.phase = if ok {
                TripPhase::Driving
            } else {
                TripPhase::Failed
            };
        }
    }

    /// The planner did not answer the trip's goal in time.
    pub fn on_no_answer(&mut self) {
        if self.phase == TripPhase::Planning {
            self.phase = TripPhase::Failed;
        }
    }

    /// The controller's goal-reached flag, from its Health.
    pub fn on_goal_reached_flag(&mut self, reached: bool) {
        if !matches!(self.phase, TripPhase::Planning | TripPhase::Driving) {
            return;
        }
        if !reached {
            self.seen_clear = true;
        } else if self.seen_clear && self.phase == TripPhase::Driving {
            self.phase = TripPhase::Arrived;
        }
    }

    /// Where the trip is.
    pub fn phase(&self) -> TripPhase {
        self.phase
    }

    /// The place the trip goes to, when its goal is one.
    pub fn place(&self) -> Option<&str> {
        self.place.as_deref()
    }

    /// The chair drives (or is about to) unless the rider has stopped it: the page then takes
    /// every key and every long press as STOP.
    pub fn driving(&self, stopped: bool) -> bool {
        !stopped && matches!(self.phase, TripPhase::Planning | TripPhase::Driving)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn places() -> Places {
        Places::parse(
            Path::new("p.yaml"),
            "kitchen: [1.0, 3.5, 1.57]\n\"living room\": [2.4, -4.0]\n",
        )
        .unwrap()
    }

    #[test]
    fn places_are_listed_in_file_order_with_a_null_heading_where_none_is_given() {
        let v: serde_json::Value = serde_json::from_str(&places_json(&places())).unwrap();
        assert_eq!(
            v,
            serde_json::json!([
                {"name": "kitchen", "x": 1.0, "y": 3.5, "theta": 1.57},
                {"name": "living room", "x": 2.4, "y": -4.0, "theta": null},
            ])
        );
        assert_eq!(places_json(&Places::default()), "[]");
    }

    #[test]
    fn a_goal_on_a_place_is_named_and_any_other_is_not() {
        let p = places();
        assert_eq!(place_at(&p, 2.4, -4.0).as_deref(), Some("living room"));
        assert_eq!(
            place_at(&p, 2.4000000001, -4.0).as_deref(),
            Some("living room")
        );
        assert_eq!(place_at(&p, 2.41, -4.0), None);
        assert_eq!(place_at(&Places::default(), 1.0, 3.5), None);
    }

    #[test]
    fn the_switch_settings_come_from_the_config() {
        let v: serde_json::Value =
            serde_json::from_str(&switch_json(&ConsoleConfig::default())).unwrap();
        assert_eq!(
            v,
            serde_json::json!({"scan_interval_s": 1.5, "step_key": "Space",
                "select_key": "Enter", "long_press_s": 1.0})
        );
    }

    #[test]
    fn a_trip_drives_from_the_goal_until_the_controller_reports_it_reached() {
        let mut t = Trip::default();
        assert!(!t.driving(false), "no goal: nothing drives");
        t.on_goal_sent(Some("kitchen".into()));
        assert_eq!(t.phase(), TripPhase::Planning);
        assert!(t.driving(false), "the chair may start before the answer");
        assert_eq!(t.place(), Some("kitchen"));
        // The flag still reports the previous goal reached: no arrival yet.
        t.on_goal_reached_flag(true);
        t.on_planned(true);
        t.on_goal_reached_flag(true);
        assert_eq!(t.phase(), TripPhase::Driving);
        t.on_goal_reached_flag(false);
        assert!(t.driving(false));
        assert!(!t.driving(true), "stopped by the rider: not driving");
        t.on_goal_reached_flag(true);
        assert_eq!(t.phase(), TripPhase::Arrived);
        assert!(!t.driving(false));
        // A later answer changes nothing.
        t.on_planned(false);
        assert_eq!(t.phase(), TripPhase::Arrived);
    }

    #[test]
    fn a_refused_or_unanswered_goal_ends_the_trip() {
        let mut t = Trip::default();
        t.on_goal_sent(None);
        t.on_goal_reached_flag(false);
        t.on_planned(false);
        assert_eq!(t.phase(), TripPhase::Failed);
        assert!(!t.driving(false));
        t.on_goal_reached_flag(true);
        assert_eq!(t.phase(), TripPhase::Failed);
        t.on_goal_sent(None);
        t.on_no_answer();
        assert_eq!(t.phase(), TripPhase::Failed);
        assert_eq!(t.place(), None);
    }

    #[test]
    fn a_new_goal_starts_a_new_trip() {
        let mut t = Trip::default();
        t.on_goal_sent(Some("kitchen".into()));
        t.on_planned(true);
        t.on_goal_reached_flag(false);
        t.on_goal_sent(Some("study".into()));
        // The clear flag of the old trip does not count for the new one.
        t.on_planned(true);
        t.on_goal_reached_flag(true);
        assert_eq!(t.phase(), TripPhase::Driving);
        assert_eq!(t.place(), Some("study"));
    }
}
