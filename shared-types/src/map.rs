//! Occupancy maps on the heap ([`GridMap`]) and the ROS `map_server` file format (PGM + YAML).
//!
//! Format facts: the YAML holds `image` (relative to the YAML file), `resolution`, `origin`
//! `[x, y, yaw]`, `negate`, `occupied_thresh`, `free_thresh` and an optional `mode` (`trinary`
//! by default, `scale`, `raw`). A pixel's occupancy is `p = (255 - pixel) / 255` (or
//! `pixel / 255` when negated); `p >= occupied_thresh` is occupied, `p <= free_thresh` free,
//! anything between unknown (trinary). Image row 0 is the top of the map (largest y), while
//! [`GridMap`] row 0 is the bottom, like [`OccupancyGrid`].

use crate::msg::{
    cell_from_probability, cell_probability, OccupancyGrid, CELL_MAX, CELL_UNKNOWN, GRID_CAPACITY,
    GRID_MAX_HEIGHT, GRID_MAX_WIDTH,
};
use std::path::{Path, PathBuf};

/// Errors reading or writing a map; each names the file and what was wrong with it.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}: key `{key}`: {reason}")]
    Key {
        path: PathBuf,
        key: String,
        reason: String,
    },
    #[error("{path}: not a map_server image: {reason}")]
    Image { path: PathBuf, reason: String },
    #[error("grid message refused: {0}")]
    BadMessage(String),
    /// A grid of 0 x 0 cells: a mapper that has fused nothing yet (a blank start). Not
    /// malformed, but no map to use either.
    #[error("the grid is empty (0 x 0 cells): no map yet")]
    Empty,
    #[error("map of {width} x {height} cells exceeds the message capacity of {max_w} x {max_h}")]
    TooLarge {
        width: u32,
        height: u32,
        max_w: u32,
        max_h: u32,
    },
}

/// Probability at or above which a cell counts as occupied (map_server default).
pub const OCCUPIED_THRESHOLD: f32 = 0.65;
/// Probability at or below which a cell counts as free (map_server default).
pub const FREE_THRESHOLD: f32 = 0.196;

/// An occupancy grid on the heap, laid out like [`OccupancyGrid`]: cell `(i, j)` at
/// `j * width + i`, row 0 at `origin_y`, values from [`cell_from_probability`] with
/// [`CELL_UNKNOWN`] for never-observed cells.
#[derive(Clone, Debug, PartialEq)]
pub struct GridMap {
    pub width: u32,
    pub height: u32,
    /// Cell edge, metres.
    pub resolution: f64,
    /// World coordinates of the corner of cell (0, 0).
    pub origin_x: f64,
    pub origin_y: f64,
    pub cells: Vec<u8>,
}

impl GridMap {
    /// A map of unknown cells.
    pub fn unknown(width: u32, height: u32, resolution: f64, origin_x: f64, origin_y: f64) -> Self {
        Self {
            width,
            height,
            resolution,
            origin_x,
            origin_y,
            cells: vec![CELL_UNKNOWN; width as usize * height as usize],
        }
    }

    /// Index of cell `(i, j)`.
    pub fn index(&self, i: u32, j: u32) -> usize {
        j as usize * self.width as usize + i as usize
    }

    /// The cell containing world point `(x, y)`, or `None` outside the map.
    pub fn cell_of(&self, x: f64, y: f64) -> Option<(u32, u32)> {
        let fi = ((x - self.origin_x) / self.resolution).floor();
        let fj = ((y - self.origin_y) / self.resolution).floor();
        (fi >= 0.0 && fj >= 0.0 && fi < self.width as f64 && fj < self.height as f64)
            .then_some((fi as u32, fj as u32))
    }

    /// World coordinates of the centre of cell `(i, j)`.
    pub fn center_of(&self, i: u32, j: u32) -> (f64, f64) {
        (
            self.origin_x + (i as f64 + 0.5) * self.resolution,
            self.origin_y + (j as f64 + 0.5) * self.resolution,
        )
    }

    /// Cell value at `(i, j)`.
    pub fn get(&self, i: u32, j: u32) -> u8 {
        self.cells[self.index(i, j)]
    }

    /// Whether cell value `v` counts as occupied.
    pub fn is_occupied_value(v: u8) -> bool {
        cell_probability(v).is_some_and(|p| p >= OCCUPIED_THRESHOLD)
    }

    /// Whether cell value `v` counts as free.
    pub fn is_free_value(v: u8) -> bool {
        cell_probability(v).is_some_and(|p| p <= FREE_THRESHOLD)
    }

    /// World extent `(x_min, y_min, x_max, y_max)`.
    pub fn bounds(&self) -> (f64, f64, f64, f64) {
        (
            self.origin_x,
            self.origin_y,
            self.origin_x + self.width as f64 * self.resolution,
            self.origin_y + self.height as f64 * self.resolution,
        )
    }

    /// Loads a map_server YAML file and the image it names.
    pub fn load_yaml(path: impl AsRef<Path>) -> Result<Self, MapError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| MapError::Io {
            path: path.to_owned(),
            source,
        })?;
        let meta = MapMeta::parse(path, &text)?;
        let image_path = path
            .parent()
            .unwrap_or_else(|| Path::new("."))
            .join(&meta.image);
        let bytes = std::fs::read(&image_path).map_err(|source| MapError::Io {
            path: image_path.clone(),
            source,
        })?;
        let (w, h, pixels) = parse_pgm(&image_path, &bytes)?;
        let mut map = GridMap::unknown(w, h, meta.resolution, meta.origin[0], meta.origin[1]);
        for row in 0..h {
            let j = h - 1 - row; // image row 0 is the top
            for i in 0..w {
                let px = pixels[(row * w + i) as usize];
                let idx = map.index(i, j);
                map.cells[idx] = meta.cell_of_pixel(px);
            }
        }
        Ok(map)
    }

    /// Writes `<stem>.<hash>.pgm` and `<stem>.yaml` (trinary, map_saver's pixel values: free
    /// 254, occupied 0, unknown 205), each atomically (write to a temporary file, then rename),
    /// and the YAML last: it names its image, whose name carries a hash of the pixels, so a
    /// crash at any point leaves the old pair or the new pair, each whole (an old YAML never
    /// describes a new image of another size or origin). Older `<stem>.<hash>.pgm` images are
    /// removed after the YAML is written.
    pub fn save_yaml(&self, yaml_path: impl AsRef<Path>) -> Result<(), MapError> {
        let yaml_path = yaml_path.as_ref();
        let stem = yaml_path
            .file_stem()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let mut pgm = format!(
            "P5\n# wheelchair map\n{} {}\n255\n",
            self.width, self.height
        )
        .into_bytes();
        for row in 0..self.height {
            let j = self.height - 1 - row;
            for i in 0..self.width {
                let v = self.get(i, j);
                pgm.push(if GridMap::is_occupied_value(v) {
                    0
                } else if GridMap::is_free_value(v) {
                    254
                } else {
                    205
                });
            }
        }
        let image = format!("{stem}.{:08x}.pgm", image_hash(&pgm));
        let pgm_path = yaml_path.with_file_name(&image);
        write_atomic(&pgm_path, &pgm)?;
        let yaml = format!(
            "image: {image}\nresolution: {:.6}\norigin: [{:.6}, {:.6}, 0.000000]\nnegate: 0\noccupied_thresh: {OCCUPIED_THRESHOLD}\nfree_thresh: {FREE_THRESHOLD}\n",
            self.resolution, self.origin_x, self.origin_y
        );
        write_atomic(yaml_path, yaml.as_bytes())?;
        // The pair is committed: the images of older saves are not referred to any more.
        let dir = match yaml_path.parent() {
            Some(d) if !d.as_os_str().is_empty() => d.to_path_buf(),
            _ => std::path::PathBuf::from("."),
        };
        if let Ok(entries) = std::fs::read_dir(&dir) {
            for e in entries.flatten() {
                let name = e.file_name().to_string_lossy().into_owned();
                if name != image && is_saved_image(&name, &stem) {
                    let _ = std::fs::remove_file(e.path());
                }
            }
        }
        Ok(())
    }

    /// Copies this map into a message (in place, e.g. into a loaned sample).
    pub fn write_into(&self, msg: &mut OccupancyGrid) -> Result<(), MapError> {
        self.check_capacity()?;
        msg.width = self.width;
        msg.height = self.height;
        msg.resolution = self.resolution;
        msg.origin_x = self.origin_x;
        msg.origin_y = self.origin_y;
        msg.cells[..self.cells.len()].copy_from_slice(&self.cells);
        Ok(())
    }

    /// Fails when the map would not fit an [`OccupancyGrid`] message.
    pub fn check_capacity(&self) -> Result<(), MapError> {
        if self.width > GRID_MAX_WIDTH
            || self.height > GRID_MAX_HEIGHT
            || self.cells.len() > GRID_CAPACITY
        {
            return Err(MapError::TooLarge {
                width: self.width,
                height: self.height,
                max_w: GRID_MAX_WIDTH,
                max_h: GRID_MAX_HEIGHT,
            });
        }
        Ok(())
    }

    /// Copies a message's meaningful cells onto the heap, after checking that its geometry is
    /// one a map can have: a size within the message's capacity (a larger one would make every
    /// reader index past its cells), a finite positive resolution, a finite origin. A message
    /// from another process is input like any other; a bad one is refused, never used.
    pub fn from_msg(msg: &OccupancyGrid) -> Result<Self, MapError> {
        let bad = |why: String| Err(MapError::BadMessage(why));
        let (w, h) = (msg.width, msg.height);
        if w == 0 && h == 0 {
            return Err(MapError::Empty);
        }
        if w == 0 || h == 0 || w > GRID_MAX_WIDTH || h > GRID_MAX_HEIGHT {
            return bad(format!(
                "size {w} x {h} is outside 1..={GRID_MAX_WIDTH} x 1..={GRID_MAX_HEIGHT}"
            ));
        }
        if !(msg.resolution.is_finite() && msg.resolution > 0.0) {
            return bad(format!(
                "resolution {} is not a positive length",
                msg.resolution
            ));
        }
        if !(msg.origin_x.is_finite() && msg.origin_y.is_finite()) {
            return bad(format!(
                "origin ({}, {}) is not finite",
                msg.origin_x, msg.origin_y
            ));
        }
        Ok(Self {
            width: w,
            height: h,
            resolution: msg.resolution,
            origin_x: msg.origin_x,
            origin_y: msg.origin_y,
            cells: msg.cells().to_vec(),
        })
    }
}

/// FNV-1a of an image's bytes, folded to 32 bits: names a saved image after its pixels.
fn image_hash(bytes: &[u8]) -> u32 {
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for &b in bytes {
        h ^= b as u64;
        h = h.wrapping_mul(0x0000_0100_0000_01b3);
    }
    (h ^ (h >> 32)) as u32
}

/// Whether `name` is an image [`GridMap::save_yaml`] wrote for `stem`: `<stem>.<8 hex>.pgm`.
fn is_saved_image(name: &str, stem: &str) -> bool {
    name.strip_prefix(stem)
        .and_then(|r| r.strip_prefix('.'))
        .and_then(|r| r.strip_suffix(".pgm"))
        .is_some_and(|h| h.len() == 8 && h.bytes().all(|b| b.is_ascii_hexdigit()))
}

/// Writes `bytes` to `path` through a temporary file in the same directory and a rename.
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<(), MapError> {
    use std::io::Write;
    let io = |source| MapError::Io {
        path: path.to_owned(),
        source,
    };
    let tmp = path.with_extension(format!(
        "{}.tmp",
        path.extension().and_then(|e| e.to_str()).unwrap_or("")
    ));
    let mut f = std::fs::File::create(&tmp).map_err(io)?;
    f.write_all(bytes).map_err(io)?;
    f.sync_all().map_err(io)?;
    drop(f);
    std::fs::rename(&tmp, path).map_err(io)
}

#[derive(Debug, Clone, Copy, PartialEq)]
enum Mode {
    Trinary,
    Scale,
    Raw,
}

#[derive(Debug)]
struct MapMeta {
    image: String,
    resolution: f64,
    origin: [f64; 3],
    negate: bool,
    occupied_thresh: f32,
    free_thresh: f32,
    mode: Mode,
}

impl MapMeta {
    /// Parses the flat `key: value` YAML map_server writes (values: numbers, strings, and
    /// `[a, b, c]` lists). Unknown keys are ignored, as map_server does.
    fn parse(path: &Path, text: &str) -> Result<Self, MapError> {
        let key_err = |key: &str, reason: String| MapError::Key {
            path: path.to_owned(),
            key: key.to_string(),
            reason,
        };
        let mut kv = std::collections::HashMap::new();
        for line in text.lines() {
            let line = line.split('#').next().unwrap_or("").trim();
            if line.is_empty() {
                continue;
            }
            if let Some((k, v)) = line.split_once(':') {
                kv.insert(k.trim().to_string(), v.trim().trim_matches('"').to_string());
            }
        }
        let get = |key: &str| kv.get(key).ok_or_else(|| key_err(key, "missing".into()));
        let num = |key: &str| -> Result<f64, MapError> {
            let v = get(key)?;
            v.parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| key_err(key, format!("{v:?} is not a finite number")))
        };
        let image = get("image")?.clone();
        let resolution = num("resolution")?;
        if resolution <= 0.0 {
            return Err(key_err("resolution", format!("{resolution} must be > 0")));
        }
        let origin_text = get("origin")?;
        let parts: Vec<f64> = origin_text
            .trim_start_matches('[')
            .trim_end_matches(']')
            .split(',')
            .map(|s| s.trim().parse::<f64>())
            .collect::<Result<_, _>>()
            .map_err(|_| key_err("origin", format!("{origin_text:?} is not [x, y, yaw]")))?;
        if parts.len() != 3 || parts.iter().any(|x| !x.is_finite()) {
            return Err(key_err(
                "origin",
                format!("{origin_text:?} is not [x, y, yaw]"),
            ));
        }
        if parts[2].abs() > 1e-9 {
            return Err(key_err(
                "origin",
                format!("yaw {} is not supported (only 0)", parts[2]),
            ));
        }
        let negate = match kv.get("negate").map(|s| s.as_str()) {
            None | Some("0") | Some("false") => false,
            Some("1") | Some("true") => true,
            Some(v) => return Err(key_err("negate", format!("{v:?} is not 0 or 1"))),
        };
        let occupied_thresh = if kv.contains_key("occupied_thresh") {
            num("occupied_thresh")? as f32
        } else {
            OCCUPIED_THRESHOLD
        };
        let free_thresh = if kv.contains_key("free_thresh") {
            num("free_thresh")? as f32
        } else {
            FREE_THRESHOLD
        };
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
        let mode = match kv.get("mode").map(|s| s.as_str()) {
            None | Some("trinary") => Mode::Trinary,
            Some("scale") => Mode::Scale,
            Some("raw") => Mode::Raw,
            Some(v) => {
                return Err(key_err(
                    "mode",
                    format!("{v:?} is not trinary, scale or raw"),
                ))
            }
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

    fn cell_of_pixel(&self, px: u8) -> u8 {
        if self.mode == Mode::Raw {
            return if px <= 100 {
                cell_from_probability(px as f32 / 100.0)
            } else {
                CELL_UNKNOWN
            };
        }
        let p = if self.negate {
            px as f32 / 255.0
        } else {
            (255 - px) as f32 / 255.0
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

/// Parses a binary (P5) or ASCII (P2) PGM with a maximum value of 255 or less.
fn parse_pgm(path: &Path, bytes: &[u8]) -> Result<(u32, u32, Vec<u8>), MapError> {
    let bad = |reason: &str| MapError::Image {
        path: path.to_owned(),
        reason: reason.to_string(),
    };
    let mut pos = 0usize;
    let mut tokens = Vec::new();
    // Magic, width, height, maxval: whitespace-separated, `#` comments to end of line.
    while tokens.len() < 4 {
        while pos < bytes.len() && bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if pos < bytes.len() && bytes[pos] == b'#' {
            while pos < bytes.len() && bytes[pos] != b'\n' {
                pos += 1;
            }
            continue;
        }
        let start = pos;
        while pos < bytes.len() && !bytes[pos].is_ascii_whitespace() {
            pos += 1;
        }
        if start == pos {
            return Err(bad("truncated header"));
        }
        tokens.push(String::from_utf8_lossy(&bytes[start..pos]).into_owned());
    }
    let magic = tokens[0].as_str();
    let num = |s: &str, what: &str| {
        s.parse::<u32>()
            .map_err(|_| bad(&format!("{what} {s:?} is not a number")))
    };
    let (w, h, maxval) = (
        num(&tokens[1], "width")?,
        num(&tokens[2], "height")?,
        num(&tokens[3], "maxval")?,
    );
    if w == 0 || h == 0 || maxval == 0 || maxval > 255 {
        return Err(bad("width, height and maxval must be in 1..=255 range"));
    }
    if w > 65536 || h > 65536 {
        return Err(bad("image larger than 65536 pixels on a side"));
    }
    let n = w as usize * h as usize;
    // A pixel above maxval is a broken file, not a bright pixel: clamping it to white would
    // turn a wall drawn that way into free floor.
    let scale = |v: u32| -> Result<u8, String> {
        if v > maxval {
            Err(format!("pixel value {v} above maxval {maxval}"))
        } else {
            Ok(((v * 255) / maxval) as u8)
        }
    };
    let pixels = match magic {
        "P5" => {
            pos += 1; // the single whitespace after maxval
            let data = bytes
                .get(pos..pos + n)
                .ok_or_else(|| bad("pixel data shorter than width x height"))?;
            data.iter()
                .map(|&v| scale(v as u32))
                .collect::<Result<_, _>>()
                .map_err(|e| bad(&e))?
        }
        "P2" => {
            let text = String::from_utf8_lossy(&bytes[pos..]);
            let vals: Vec<u8> = text
                .split_ascii_whitespace()
                .take(n)
                .map(|t| {
                    t.parse::<u32>()
                        .map_err(|_| format!("non-numeric pixel {t:?}"))
                        .and_then(scale)
                })
                .collect::<Result<_, _>>()
                .map_err(|e| bad(&e))?;
            if vals.len() != n {
                return Err(bad("pixel data shorter than width x height"));
            }
            vals
        }
        _ => return Err(bad(&format!("magic {magic:?} is not P5 or P2"))),
    };
    Ok((w, h, pixels))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn data(name: &str) -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../tests/data")
            .join(name)
    }

    #[test]
    fn tb3_map_loads_with_its_documented_geometry() {
        let m = GridMap::load_yaml(data("tb3_map.yaml")).unwrap();
        assert_eq!((m.width, m.height), (384, 384));
        assert_eq!(m.resolution, 0.05);
        assert_eq!((m.origin_x, m.origin_y), (-10.0, -10.0));
        let occ = m
            .cells
            .iter()
            .filter(|&&v| GridMap::is_occupied_value(v))
            .count();
        let free = m
            .cells
            .iter()
            .filter(|&&v| GridMap::is_free_value(v))
            .count();
        let unknown = m.cells.iter().filter(|&&v| v == CELL_UNKNOWN).count();
        assert_eq!(occ + free + unknown, 384 * 384);
        // A house: some walls, a good deal of floor, and unknown space around it.
        assert!(
            occ > 500 && free > 5_000 && unknown > 100_000,
            "{occ} {free} {unknown}"
        );
    }

    #[test]
    fn save_then_load_keeps_every_cell_class_and_the_geometry() {
        let m = GridMap::load_yaml(data("tb3_map.yaml")).unwrap();
        let dir = std::env::temp_dir().join(format!("wc-map-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("copy.yaml");
        m.save_yaml(&out).unwrap();
        let back = GridMap::load_yaml(&out).unwrap();
        assert_eq!(back, m);
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn image_row_zero_is_the_top_of_the_map() {
        let dir = std::env::temp_dir().join(format!("wc-map-flip-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        // 2 x 2: top-left black (occupied), everything else white (free).
        std::fs::write(dir.join("m.pgm"), b"P5\n2 2\n255\n\x00\xfe\xfe\xfe").unwrap();
        std::fs::write(
            dir.join("m.yaml"),
            "image: m.pgm\nresolution: 1.0\norigin: [0, 0, 0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
        )
        .unwrap();
        let m = GridMap::load_yaml(dir.join("m.yaml")).unwrap();
        assert!(
            GridMap::is_occupied_value(m.get(0, 1)),
            "top-left is (0, height-1)"
        );
        assert!(GridMap::is_free_value(m.get(0, 0)));
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn bad_yaml_names_the_file_and_key() {
        let dir = std::env::temp_dir().join(format!("wc-map-bad-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("bad.yaml");
        std::fs::write(&p, "image: x.pgm\nresolution: abc\norigin: [0, 0, 0]\n").unwrap();
        let e = GridMap::load_yaml(&p).unwrap_err().to_string();
        assert!(e.contains("bad.yaml") && e.contains("resolution"), "{e}");
        std::fs::write(&p, "image: x.pgm\nresolution: 0.05\norigin: [0, 0, 0]\n").unwrap();
        let e = GridMap::load_yaml(&p).unwrap_err().to_string();
        assert!(e.contains("x.pgm"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
        let e = GridMap::load_yaml("/nonexistent/map.yaml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("/nonexistent/map.yaml"), "{e}");
    }

    #[test]
    fn garbage_images_are_errors_not_panics() {
        let p = Path::new("x.pgm");
        for bytes in [
            &b""[..],
            b"P5",
            b"P5\n2 2\n255\n\x00",
            b"P6\n1 1\n255\n\x00",
            b"P5\n-1 2\n255\n",
        ] {
            assert!(parse_pgm(p, bytes).is_err());
        }
    }

    #[test]
    fn a_pixel_above_maxval_and_thresholds_outside_0_1_are_refused() {
        let p = Path::new("x.pgm");
        // A wall drawn as 300 in a maxval-255 file would read as white (free) if clamped.
        let e = parse_pgm(p, b"P2\n2 1\n255\n0 300\n").unwrap_err();
        assert!(
            e.to_string().contains("pixel value 300 above maxval 255"),
            "{e}"
        );
        let e = parse_pgm(p, b"P5\n1 1\n100\n\xc8").unwrap_err();
        assert!(e.to_string().contains("above maxval 100"), "{e}");
        assert!(parse_pgm(p, b"P2\n2 1\n255\n0 255\n").is_ok());
        let y = Path::new("m.yaml");
        let head = "image: m.pgm\nresolution: 0.05\norigin: [0, 0, 0]\nnegate: 0\n";
        for (tail, key) in [
            (
                "occupied_thresh: 2.0\nfree_thresh: 0.196\n",
                "occupied_thresh",
            ),
            ("occupied_thresh: 0.65\nfree_thresh: -0.1\n", "free_thresh"),
            ("occupied_thresh: 0.3\nfree_thresh: 0.5\n", "free_thresh"),
        ] {
            let e = MapMeta::parse(y, &format!("{head}{tail}"))
                .unwrap_err()
                .to_string();
            assert!(e.contains(key), "{tail}: {e}");
        }
        // nav2's speed masks use the whole range.
        assert!(MapMeta::parse(
            y,
            &format!("{head}occupied_thresh: 1.0\nfree_thresh: 0.0\n")
        )
        .is_ok());
    }

    #[test]
    fn a_save_commits_the_image_and_yaml_pair_with_the_yaml_and_removes_older_images() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = dir.path().join("live.yaml");
        let images = || {
            let mut v: Vec<String> = std::fs::read_dir(dir.path())
                .unwrap()
                .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
                .filter(|n| n.ends_with(".pgm"))
                .collect();
            v.sort();
            v
        };
        let mut a = GridMap::unknown(4, 3, 0.05, 1.0, 2.0);
        a.cells[0] = 0;
        a.save_yaml(&yaml).unwrap();
        let first = images();
        assert_eq!(first.len(), 1, "{first:?}");
        assert!(is_saved_image(&first[0], "live"), "{first:?}");
        // The map grew (another size and origin): a new image, the YAML names it, the old
        // image is gone.
        let b = GridMap::unknown(6, 5, 0.05, 0.5, 1.5);
        b.save_yaml(&yaml).unwrap();
        let second = images();
        assert_eq!(second.len(), 1, "{second:?}");
        assert_ne!(second, first);
        assert_eq!(GridMap::load_yaml(&yaml).unwrap(), b);
        // A crash after the image and before the YAML: the old pair still loads whole.
        std::fs::write(dir.path().join("live.0badcafe.pgm"), b"P5\n1 1\n255\n\x00").unwrap();
        assert_eq!(GridMap::load_yaml(&yaml).unwrap(), b);
        // A file of the user's that is not one of ours stays.
        std::fs::write(dir.path().join("live.pgm"), b"mine").unwrap();
        a.save_yaml(&yaml).unwrap();
        assert!(dir.path().join("live.pgm").exists());
        assert!(!dir.path().join("live.0badcafe.pgm").exists());
        assert_eq!(GridMap::load_yaml(&yaml).unwrap(), a);
    }

    #[test]
    fn message_round_trip() {
        let m = GridMap::load_yaml(data("tb3_map.yaml")).unwrap();
        let mut msg: Box<OccupancyGrid> = bytemuck::zeroed_box();
        m.write_into(&mut msg).unwrap();
        assert_eq!(GridMap::from_msg(&msg).unwrap(), m);
        // A message claiming more cells than it holds, or a broken geometry, is refused.
        for (w, h, res) in [
            (4096, 4096, 0.05),
            (0, 10, 0.05),
            (10, 10, f64::NAN),
            (10, 10, -1.0),
        ] {
            msg.width = w;
            msg.height = h;
            msg.resolution = res;
            let e = GridMap::from_msg(&msg).expect_err("refused");
            assert!(
                matches!(e, MapError::BadMessage(_)),
                "{w} x {h} at {res}: {e}"
            );
        }
        // A 0 x 0 grid is a blank start, told apart from a malformed one.
        (msg.width, msg.height, msg.resolution) = (0, 0, 0.05);
        assert!(matches!(GridMap::from_msg(&msg), Err(MapError::Empty)));
        let big = GridMap::unknown(4096, 10, 0.05, 0.0, 0.0);
        assert!(big.write_into(&mut msg).is_err());
    }
}
