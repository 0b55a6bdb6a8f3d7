//! Named places: the rider's destinations by name (`kitchen`, `bathroom`) instead of
//! coordinates, read from a YAML file beside the map.
//!
//! Format: one key per place, its value `[x, y]` or `[x, y, theta]` in the map frame (metres,
//! radians counter-clockwise from the map's x axis), as a flow or a block list:
//!
//! ```yaml
//! # small house
//! kitchen: [2.1, -0.4, 1.57]
//! "living room": [-3.0, 1.2]
//! study:
//!   - 4.0
//!   - -2.5
//! ```
//!
//! The file's order is the order the rider's page offers them in. A place is only usable where
//! the chair fits: [`Places::check`] names each place that lies outside the map, in an occupied
//! or unknown cell, or nearer a wall than the robot radius, with its distance to the nearest wall.

use crate::map::GridMap;
use std::path::{Path, PathBuf};
use yaml_rust2::{Yaml, YamlLoader};

/// The longest place name, in bytes (a button label, a command-line word).
pub const NAME_MAX: usize = 40;

/// One named destination.
#[derive(Clone, Debug, PartialEq)]
pub struct Place {
    /// The name the rider sees and `wheelchair goal NAME` takes.
    pub name: String,
    /// Map frame, metres.
    pub x: f64,
    /// Map frame, metres.
    pub y: f64,
    /// Final heading, radians, when the place asks for one.
    pub theta: Option<f64>,
}

/// A problem with a places file; each names the file and the place or line.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum PlacesError {
    /// The file could not be read.
    #[error("places file {path}: {message}")]
    Io { path: PathBuf, message: String },
    /// The file is not valid YAML or a place is malformed.
    #[error("places file {path}: {message}")]
    Invalid { path: PathBuf, message: String },
    /// A name that is no place of the file.
    #[error("no place named {name:?} (known: {})", known.join(", "))]
    Unknown { name: String, known: Vec<String> },
}

/// The places of one file, in the file's order.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Places {
    places: Vec<Place>,
}

/// A place the chair cannot be sent to on this map, and why.
#[derive(Clone, Debug, PartialEq)]
pub struct PlaceProblem {
    /// The place's name.
    pub name: String,
    /// Distance from the place to the nearest occupied cell's edge, metres (`None` outside the
    /// map or with no wall within the search radius).
    pub wall_distance_m: Option<f64>,
    /// One line for the rider's carer: what is wrong and by how much.
    pub message: String,
}

impl Places {
    /// Reads and checks the file at `path`.
    pub fn load(path: &Path) -> Result<Self, PlacesError> {
        let text = std::fs::read_to_string(path).map_err(|e| PlacesError::Io {
            path: path.to_owned(),
            message: e.to_string(),
        })?;
        Self::parse(path, &text)
    }

    /// Parses the text of a places file; `path` names it in errors.
    pub fn parse(path: &Path, text: &str) -> Result<Self, PlacesError> {
        let bad = |message: String| PlacesError::Invalid {
            path: path.to_owned(),
            message,
        };
        let docs =
            YamlLoader::load_from_str(text).map_err(|e| bad(format!("not valid YAML: {e}")))?;
        let Some(doc) = docs.first() else {
            return Err(bad("no places in the file".into()));
        };
        let Yaml::Hash(entries) = doc else {
            return Err(bad(
                "expected one `name: [x, y]` or `name: [x, y, theta]` per line".into(),
            ));
        };
        let mut places = Vec::new();
        for (key, value) in entries {
            let name = match key {
                Yaml::String(s) => s.clone(),
                Yaml::Integer(i) => i.to_string(),
                other => return Err(bad(format!("place name {other:?} is not a string"))),
            };
            let name_ok = !name.trim().is_empty()
                && name.len() <= NAME_MAX
                && name.trim() == name
                && !name.chars().any(char::is_control);
            if !name_ok {
                return Err(bad(format!(
                    "place name {name:?}: must be 1 to {NAME_MAX} bytes, no control characters and no leading or trailing space"
                )));
            }
            let numbers: Option<Vec<f64>> = value
                .as_vec()
                .map(|items| items.iter().map(number).collect::<Option<Vec<f64>>>())
                .unwrap_or(None);
            let coords = match numbers {
                Some(v) if (v.len() == 2 || v.len() == 3) && v.iter().all(|c| c.is_finite()) => v,
                _ => {
                    return Err(bad(format!(
                        "place {name:?}: expected [x, y] or [x, y, theta] with finite numbers, got {value:?}"
                    )))
                }
            };
            places.push(Place {
                name,
                x: coords[0],
                y: coords[1],
                theta: coords.get(2).copied(),
            });
        }
        if places.is_empty() {
            return Err(bad("no places in the file".into()));
        }
        Ok(Self { places })
    }

    /// The places in the file's order.
    pub fn iter(&self) -> impl Iterator<Item = &Place> {
        self.places.iter()
    }

    /// How many places there are.
    pub fn len(&self) -> usize {
        self.places.len()
    }

    /// True when there are none (a parsed file always has at least one).
    pub fn is_empty(&self) -> bool {
        self.places.is_empty()
    }

    /// The names, in the file's order.
    pub fn names(&self) -> Vec<String> {
        self.places.iter().map(|p| p.name.clone()).collect()
    }

    /// The place called `name` (exact match), or an error listing the known names.
    pub fn get(&self, name: &str) -> Result<&Place, PlacesError> {
        self.places
            .iter()
            .find(|p| p.name == name)
            .ok_or_else(|| PlacesError::Unknown {
                name: name.to_string(),
                known: self.names(),
            })
    }

    /// The places the chair cannot be sent to on `map`: outside it, in a cell that is not free,
    /// or with a wall nearer than `robot_radius_m` (the planner's dilation: the chair's centre
    /// cannot get there). Empty when every place is usable.
    pub fn check(&self, map: &GridMap, robot_radius_m: f64) -> Vec<PlaceProblem> {
        let mut problems = Vec::new();
        for p in &self.places {
            let at = format!("place {:?} at ({:.2}, {:.2})", p.name, p.x, p.y);
            let Some((i, j)) = map.cell_of(p.x, p.y) else {
                let (x0, y0, x1, y1) = map.bounds();
                problems.push(PlaceProblem {
                    name: p.name.clone(),
                    wall_distance_m: None,
                    message: format!(
                        "{at} is outside the map ({x0:.2}..{x1:.2}, {y0:.2}..{y1:.2})"
                    ),
                });
                continue;
            };
            let wall = nearest_wall(map, p.x, p.y, robot_radius_m.max(map.resolution) * 4.0);
            let v = map.get(i, j);
            let message = if GridMap::is_occupied_value(v) {
                Some(format!("{at} is in an occupied cell"))
            } else if !GridMap::is_free_value(v) {
                Some(format!("{at} is in an unknown cell"))
            } else {
                match wall {
                    Some(d) if d < robot_radius_m => Some(format!(
                        "{at} is {d:.2} m from the nearest wall; the chair needs {robot_radius_m:.2} m"
                    )),
                    _ => None,
                }
            };
            if let Some(message) = message {
                problems.push(PlaceProblem {
                    name: p.name.clone(),
                    wall_distance_m: wall,
                    message,
                });
            }
        }
        problems
    }
}

/// A YAML number (`1`, `-0.4`, `1e-3`) as f64.
fn number(y: &Yaml) -> Option<f64> {
    match y {
        Yaml::Real(_) => y.as_f64(),
        Yaml::Integer(i) => Some(*i as f64),
        _ => None,
    }
}

/// Distance from (x, y) to the nearest edge of an occupied cell within `radius_m`, metres.
fn nearest_wall(map: &GridMap, x: f64, y: f64, radius_m: f64) -> Option<f64> {
    let r = map.resolution;
    let reach = (radius_m / r).ceil() as i64 + 1;
    let (ci, cj) = map.cell_of(x, y)?;
    let mut best: Option<f64> = None;
    for dj in -reach..=reach {
        for di in -reach..=reach {
            let (i, j) = (ci as i64 + di, cj as i64 + dj);
            if i < 0 || j < 0 || i >= map.width as i64 || j >= map.height as i64 {
                continue;
            }
            if !GridMap::is_occupied_value(map.get(i as u32, j as u32)) {
                continue;
            }
            let (cx, cy) = map.center_of(i as u32, j as u32);
            // Distance to the cell's square, not its centre.
            let dx = ((x - cx).abs() - r / 2.0).max(0.0);
            let dy = ((y - cy).abs() - r / 2.0).max(0.0);
            let d = dx.hypot(dy);
            if d <= radius_m && best.is_none_or(|b| d < b) {
                best = Some(d);
            }
        }
    }
    best
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::{cell_from_probability, CELL_MAX};

    fn parse(text: &str) -> Result<Places, PlacesError> {
        Places::parse(Path::new("p.yaml"), text)
    }

    #[test]
    fn flow_and_block_lists_comments_and_quoted_names_parse_in_file_order() {
        let p = parse(
            "# the flat\nkitchen: [2.1, -0.4, 1.57]\n\"living room\": [-3, 1.2]\nstudy:\n  - 4.0\n  - -2.5\n",
        )
        .unwrap();
        assert_eq!(p.names(), ["kitchen", "living room", "study"]);
        let k = p.get("kitchen").unwrap();
        assert_eq!((k.x, k.y, k.theta), (2.1, -0.4, Some(1.57)));
        let l = p.get("living room").unwrap();
        assert_eq!((l.x, l.y, l.theta), (-3.0, 1.2, None));
        assert_eq!(p.get("study").unwrap().y, -2.5);
    }

    #[test]
    fn an_unknown_name_lists_the_known_ones() {
        let p = parse("kitchen: [1, 2]\nbath: [3, 4]\n").unwrap();
        let e = p.get("nowhere").unwrap_err();
        assert_eq!(
            e.to_string(),
            "no place named \"nowhere\" (known: kitchen, bath)"
        );
    }

    #[test]
    fn malformed_places_are_refused_with_the_file_and_the_place() {
        for (text, expect) in [
            ("kitchen: [1]\n", "place \"kitchen\": expected [x, y]"),
            ("kitchen: [1, 2, 3, 4]\n", "place \"kitchen\": expected"),
            ("kitchen: [1, .nan]\n", "place \"kitchen\": expected"),
            ("kitchen: [a, 2]\n", "place \"kitchen\": expected"),
            ("kitchen: 3\n", "place \"kitchen\": expected"),
            ("kitchen: [1, 2\n", "not valid YAML"),
            ("- [1, 2]\n", "expected one `name: [x, y]`"),
            ("", "no places"),
            ("\" k\": [1, 2]\n", "no leading or trailing space"),
        ] {
            let e = parse(text).unwrap_err().to_string();
            assert!(e.starts_with("places file p.yaml: "), "{text:?}: {e}");
            assert!(e.contains(expect), "{text:?}: {e}");
        }
        let e = Places::load(Path::new("/nonexistent/places.yaml")).unwrap_err();
        assert!(matches!(e, PlacesError::Io { .. }), "{e}");
    }

    /// A 2 m x 2 m free room at 0.05 m with a one-cell wall along x = 0..0.05.
    fn room() -> GridMap {
        let mut m = GridMap::unknown(40, 40, 0.05, 0.0, 0.0);
        for j in 0..40 {
            for i in 0..40 {
                let idx = m.index(i, j);
                m.cells[idx] = if i == 0 {
                    CELL_MAX
                } else {
                    cell_from_probability(0.0)
                };
            }
        }
        m
    }

    #[test]
    fn the_check_names_places_too_near_a_wall_with_the_distance() {
        let p =
            parse("far: [1.0, 1.0]\nnear: [0.15, 1.0]\nout: [5, 5]\nwall: [0.02, 1.0]\n").unwrap();
        let problems = p.check(&room(), 0.30);
        let names: Vec<&str> = problems.iter().map(|q| q.name.as_str()).collect();
        assert_eq!(names, ["near", "out", "wall"]);
        // The wall's edge is at x = 0.05: 0.10 m from (0.15, 1.0).
        let near = &problems[0];
        assert!(
            (near.wall_distance_m.unwrap() - 0.10).abs() < 1e-9,
            "{near:?}"
        );
        assert!(
            near.message
                .contains("0.10 m from the nearest wall; the chair needs 0.30 m"),
            "{}",
            near.message
        );
        assert!(problems[1].message.contains("outside the map"));
        assert!(problems[2].message.contains("occupied cell"));
        assert!(p.check(&room(), 0.05).iter().all(|q| q.name != "near"));
    }

    #[test]
    fn a_place_in_unknown_space_is_refused() {
        let mut m = room();
        let idx = m.index(20, 20);
        m.cells[idx] = crate::msg::CELL_UNKNOWN;
        let p = parse("fog: [1.025, 1.025]\n").unwrap();
        let problems = p.check(&m, 0.2);
        assert_eq!(problems.len(), 1);
        assert!(problems[0].message.contains("unknown cell"), "{problems:?}");
    }
}
