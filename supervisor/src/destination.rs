//! Where `wheelchair goal` and `wheelchair sim --goal` send the chair: coordinates (`X Y
//! [THETA]`, or `X,Y` for `sim`) or the name of a place in the places file
//! ([`shared_types::places`]).
//!
//! The places file is `--places FILE`, else the file named by `WHEELCHAIR_PLACES` (the robot's
//! shell profile sets it to the file the robot config names), so that `wheelchair goal kitchen`
//! works on the chair without options.

use crate::report::{parse_coordinate, GoalError};
use shared_types::places::{Place, Places};
use std::path::{Path, PathBuf};

/// The environment variable naming the places file when `--places` is not given.
pub const PLACES_ENV: &str = "WHEELCHAIR_PLACES";

/// A destination in the map frame.
#[derive(Clone, Debug, PartialEq)]
pub struct Destination {
    /// Metres.
    pub x: f64,
    /// Metres.
    pub y: f64,
    /// Final heading, radians, when asked for.
    pub theta: Option<f64>,
    /// The place's name when it was given by name.
    pub place: Option<String>,
}

impl From<&Place> for Destination {
    fn from(p: &Place) -> Self {
        Self {
            x: p.x,
            y: p.y,
            theta: p.theta,
            place: Some(p.name.clone()),
        }
    }
}

/// The places file: `flag`, else `env` (the value of [`PLACES_ENV`]); `None` when neither is
/// set (or the variable is empty).
pub fn places_file(flag: Option<&Path>, env: Option<String>) -> Option<PathBuf> {
    flag.map(Path::to_owned)
        .or_else(|| env.filter(|v| !v.trim().is_empty()).map(PathBuf::from))
}

/// Loads the places file, or says how to name one.
pub fn load_places(file: Option<&Path>) -> Result<Places, GoalError> {
    let file = file.ok_or_else(|| {
        GoalError(format!(
            "no places file: give --places FILE or set {PLACES_ENV}"
        ))
    })?;
    Places::load(file).map_err(|e| GoalError(e.to_string()))
}

/// The destination of `wheelchair goal ARGS...`: one word is a place's name (looked up in the
/// places file, loaded only then), two or three are `X Y [THETA]`.
pub fn goal_destination(
    args: &[String],
    places_file: Option<&Path>,
) -> Result<Destination, GoalError> {
    match args {
        [name] => {
            let places = load_places(places_file)?;
            let place = places.get(name).map_err(|e| GoalError(e.to_string()))?;
            Ok(place.into())
        }
        [x, y, rest @ ..] if rest.len() <= 1 => Ok(Destination {
            x: parse_coordinate("goal X", "metres", x)?,
            y: parse_coordinate("goal Y", "metres", y)?,
            theta: rest
                .first()
                .map(|t| parse_coordinate("goal THETA", "radians", t))
                .transpose()?,
            place: None,
        }),
        _ => Err(GoalError(format!(
            "goal: expected a place name or X Y [THETA], got {} arguments",
            args.len()
        ))),
    }
}

/// The lines `wheelchair places` prints: one per place, `name  x  y  [theta]`, aligned.
pub fn place_lines(places: &Places) -> Vec<String> {
    let width = places.iter().map(|p| p.name.len()).max().unwrap_or(0);
    places
        .iter()
        .map(|p| {
            let theta = p
                .theta
                .map(|t| format!("  heading {t:.2} rad"))
                .unwrap_or_default();
            format!("{:<width$}  ({:.2}, {:.2}){theta}", p.name, p.x, p.y)
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::io::Write;

    fn places_file_with(text: &str) -> tempfile::NamedTempFile {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        f.write_all(text.as_bytes()).unwrap();
        f
    }

    fn words(s: &[&str]) -> Vec<String> {
        s.iter().map(|w| w.to_string()).collect()
    }

    #[test]
    fn the_flag_wins_over_the_environment_and_an_empty_variable_is_unset() {
        let flag = Path::new("a.yaml");
        assert_eq!(
            places_file(Some(flag), Some("b.yaml".into())),
            Some(flag.to_owned())
        );
        assert_eq!(
            places_file(None, Some("b.yaml".into())),
            Some(PathBuf::from("b.yaml"))
        );
        assert_eq!(places_file(None, Some(" ".into())), None);
        assert_eq!(places_file(None, None), None);
    }

    #[test]
    fn a_name_is_looked_up_and_coordinates_need_no_places_file() {
        let f = places_file_with("kitchen: [2.1, -0.4, 1.57]\nbath: [1, 1]\n");
        let d = goal_destination(&words(&["kitchen"]), Some(f.path())).unwrap();
        assert_eq!((d.x, d.y, d.theta), (2.1, -0.4, Some(1.57)));
        assert_eq!(d.place.as_deref(), Some("kitchen"));
        let d = goal_destination(&words(&["1.5", "-2"]), None).unwrap();
        assert_eq!((d.x, d.y, d.theta, d.place), (1.5, -2.0, None, None));
        let d = goal_destination(&words(&["1.5", "-2", "0.5"]), None).unwrap();
        assert_eq!(d.theta, Some(0.5));
    }

    #[test]
    fn an_unknown_name_lists_the_places_and_no_file_says_how_to_give_one() {
        let f = places_file_with("kitchen: [2.1, -0.4]\nbath: [1, 1]\n");
        let e = goal_destination(&words(&["nowhere"]), Some(f.path())).unwrap_err();
        assert_eq!(e.0, "no place named \"nowhere\" (known: kitchen, bath)");
        let e = goal_destination(&words(&["kitchen"]), None).unwrap_err();
        assert!(
            e.0.contains("give --places FILE or set WHEELCHAIR_PLACES"),
            "{}",
            e.0
        );
        let e = goal_destination(&words(&["1", "nan"]), None).unwrap_err();
        assert!(e.0.contains("not finite"), "{}", e.0);
        let e = goal_destination(&words(&["1", "2", "3", "4"]), None).unwrap_err();
        assert!(e.0.contains("4 arguments"), "{}", e.0);
    }

    #[test]
    fn the_list_is_aligned_in_file_order() {
        let f = places_file_with("kitchen: [2.1, -0.4, 1.57]\nbath: [1, 1]\n");
        let places = load_places(Some(f.path())).unwrap();
        assert_eq!(
            place_lines(&places),
            [
                "kitchen  (2.10, -0.40)  heading 1.57 rad",
                "bath     (1.00, 1.00)"
            ]
        );
    }
}
