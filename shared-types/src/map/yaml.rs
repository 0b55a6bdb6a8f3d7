//! The map_server YAML metadata: which image, its geometry, and how a pixel becomes a cell.
//!
//! The file is read as YAML (comments, quoted or plain strings, flow `[x, y, yaw]` or block
//! lists, integer or float numbers), as nav2's map_saver, slam_toolbox and hand editing write
//! it. Keys the loader does not use are ignored, as map_server ignores them.

use super::image::Pixel;
use super::{MapError, FREE_THRESHOLD, OCCUPIED_THRESHOLD};
use crate::msg::{cell_from_probability, CELL_MAX, CELL_UNKNOWN};
use std::path::Path;
use yaml_rust2::{Yaml, YamlLoader};

/// How pixels map to cells (map_server's `mode`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum Mode {
    /// Occupied, free or unknown by the thresholds.
    Trinary,
    /// Like trinary, with the band between the thresholds kept as a probability.
    Scale,
    /// Pixel value `v` in 0..=100 is the occupancy percentage; anything brighter is unknown.
    Raw,
}

/// What a map YAML says.
#[derive(Debug)]
pub(crate) struct MapMeta {
    /// The image file, relative to the YAML's directory unless absolute.
    pub image: String,
    pub resolution: f64,
    pub origin: [f64; 3],
    pub negate: bool,
    pub occupied_thresh: f32,
    pub free_thresh: f32,
    pub mode: Mode,
}

/// The text of a scalar (string, integer or float), as yaml-cpp's `as<std::string>` gives it.
fn scalar_text(v: &Yaml) -> Option<String> {
    match v {
        Yaml::String(s) | Yaml::Real(s) => Some(s.clone()),
        Yaml::Integer(i) => Some(i.to_string()),
        Yaml::Boolean(b) => Some(b.to_string()),
        _ => None,
    }
}

/// A number from an integer, a float, or a quoted numeral (yaml-cpp converts any scalar).
fn number(v: &Yaml) -> Option<f64> {
    match v {
        Yaml::Integer(i) => Some(*i as f64),
        Yaml::Real(_) => v.as_f64(),
        Yaml::String(s) => s.trim().parse::<f64>().ok(),
        _ => None,
    }
}

/// A short description of a value for an error message.
fn describe(v: &Yaml) -> String {
    match v {
        Yaml::Array(_) => "a list".into(),
        Yaml::Hash(_) => "a mapping".into(),
        Yaml::Null => "empty".into(),
        other => scalar_text(other).map_or_else(|| format!("{other:?}"), |s| format!("{s:?}")),
    }
}

impl MapMeta {
    /// Parses a map YAML. `path` names the file in errors: a syntax error is
    /// [`MapError::Yaml`], a missing or ill-typed key [`MapError::Key`].
    pub fn parse(path: &Path, text: &str) -> Result<Self, MapError> {
        let key_err = |key: &str, reason: String| MapError::Key {
            path: path.to_owned(),
            key: key.to_string(),
            reason,
        };
        let yaml_err = |reason: String| MapError::Yaml {
            path: path.to_owned(),
            reason,
        };
        let docs = YamlLoader::load_from_str(text.trim_start_matches('\u{feff}'))
            .map_err(|e| yaml_err(e.to_string()))?;
        let doc = match docs.into_iter().next() {
            Some(Yaml::Hash(h)) => h,
            Some(other) => {
                return Err(yaml_err(format!(
                    "the document is {}, not a mapping of keys",
                    describe(&other)
                )))
            }
            None => return Err(yaml_err("the file holds no YAML document".into())),
        };
        let opt = |key: &str| {
            doc.get(&Yaml::String(key.to_string()))
                .filter(|v| !matches!(v, Yaml::Null))
        };
        let get = |key: &str| opt(key).ok_or_else(|| key_err(key, "missing".into()));
        let num = |key: &str, v: &Yaml| -> Result<f64, MapError> {
            number(v)
                .filter(|x| x.is_finite())
                .ok_or_else(|| key_err(key, format!("{} is not a finite number", describe(v))))
        };
        let image_v = get("image")?;
        let image = match image_v {
            Yaml::Array(_) | Yaml::Hash(_) => None,
            v => scalar_text(v),
        }
        .filter(|s| !s.trim().is_empty())
        .ok_or_else(|| key_err("image", format!("{} is not a file name", describe(image_v))))?;
        let resolution = num("resolution", get("resolution")?)?;
        if resolution <= 0.0 {
            return Err(key_err("resolution", format!("{resolution} must be > 0")));
        }
        let origin_v = get("origin")?;
        let not_origin = || {
            key_err(
                "origin",
                format!("{} is not [x, y, yaw]", describe(origin_v)),
            )
        };
        let parts: Vec<f64> = match origin_v {
            Yaml::Array(items) => items
                .iter()
                .map(|v| number(v).filter(|x| x.is_finite()))
                .collect::<Option<_>>()
                .ok_or_else(not_origin)?,
            _ => return Err(not_origin()),
        };
        if parts.len() != 3 {
            return Err(key_err(
                "origin",
                format!("{} values are not [x, y, yaw]", parts.len()),
            ));
        }
        if parts[2].abs() > 1e-9 {
            return Err(key_err(
                "origin",
                format!("yaw {} is not supported (only 0)", parts[2]),
            ));
        }
        let negate = match opt("negate") {
            None => false,
            Some(Yaml::Boolean(b)) => *b,
            Some(Yaml::Integer(0)) => false,
            Some(Yaml::Integer(1)) => true,
            Some(v) => match scalar_text(v).as_deref().map(str::trim) {
                Some("0") | Some("false") => false,
                Some("1") | Some("true") => true,
                _ => return Err(key_err("negate", format!("{} is not 0 or 1", describe(v)))),
            },
        };
        let thresh = |key: &str, default: f32| -> Result<f32, MapError> {
            opt(key).map_or(Ok(default), |v| num(key, v).map(|x| x as f32))
        };
        let occupied_thresh = thresh("occupied_thresh", OCCUPIED_THRESHOLD)?;
        let free_thresh = thresh("free_thresh", FREE_THRESHOLD)?;
        // Thresholds outside [0, 1] (or crossed) classify every wall as free or every cell as
        // a wall: `occupied_thresh: 2.0` would let a planner drive through the building.
        for (key, v) in [
            ("occupied_thresh", occupied_thresh),
            ("free_thresh", free_thresh),
        ] {
            if !(0.0..=1.0).contains(&v) {
                return Err(key_err(key, format!("{v} is outside [0, 1]")));
            }
        }
        if free_thresh >= occupied_thresh {
            return Err(key_err(
                "free_thresh",
                format!("{free_thresh} is not below occupied_thresh {occupied_thresh}"),
            ));
        }
        let mode = match opt("mode") {
            None => Mode::Trinary,
            Some(v) => match scalar_text(v).as_deref().map(str::trim) {
                Some("trinary") => Mode::Trinary,
                Some("scale") => Mode::Scale,
                Some("raw") => Mode::Raw,
                _ => {
                    return Err(key_err(
                        "mode",
                        format!("{} is not trinary, scale or raw", describe(v)),
                    ))
                }
            },
        };
        Ok(Self {
            image,
            resolution,
            origin: [parts[0], parts[1], parts[2]],
            negate,
            occupied_thresh,
            free_thresh,
            mode,
        })
    }

    /// The cell value of a pixel, the way map_server reads it.
    ///
    /// The pixel's shade is the mean of its red, green and blue values. In trinary mode a fully
    /// transparent pixel (nothing drawn there) is unknown and alpha is otherwise ignored. This
    /// departs from map_server, which averages opacity in with the colour so that an opaque
    /// unknown grey (205) reads as 217.5, free floor: a chair must never plan through space
    /// nobody has seen because the image had an alpha channel. In scale mode a pixel that is
    /// not fully opaque is unknown; raw mode ignores alpha and `negate`.
    pub fn cell_of_pixel(&self, px: Pixel) -> u8 {
        let shade = match (self.mode, px.alpha) {
            (Mode::Trinary, Some(a)) if a <= 0.0 => return CELL_UNKNOWN,
            (Mode::Scale, Some(a)) if a < 255.0 => return CELL_UNKNOWN,
            _ => px.rgb_sum / 3.0,
        };
        if self.mode == Mode::Raw {
            let v = shade.round();
            return if v <= 100.0 {
                cell_from_probability(v / 100.0)
            } else {
                CELL_UNKNOWN
            };
        }
        let p = if self.negate {
            shade / 255.0
        } else {
            (255.0 - shade) / 255.0
        };
        if p >= self.occupied_thresh {
            CELL_MAX
        } else if p <= self.free_thresh {
            0
        } else if self.mode == Mode::Scale {
            cell_from_probability(p)
        } else {
            CELL_UNKNOWN
        }
    }
}
