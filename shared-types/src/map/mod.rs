//! Occupancy maps on the heap ([`GridMap`]) and the ROS `map_server` file format (YAML
//! metadata + image), as nav2's map_saver, slam_toolbox or a drawing program write it.
//!
//! Format facts: the YAML holds `image` (relative to the YAML file), `resolution`, `origin`
//! `[x, y, yaw]` (yaw 0 only), `negate`, `occupied_thresh`, `free_thresh` and an optional
//! `mode` (`trinary` by default, `scale`, `raw`); other keys are ignored. The image is a PGM
//! (`P5`, `P2`), PPM (`P6`, `P3`) or PNG (grey, grey + alpha, RGB, RGBA, palette; 8 or 16
//! bits), recognised by its content. A pixel's shade is the mean of its colour channels on
//! 0..=255 (in trinary mode a fully transparent pixel is unknown and alpha otherwise ignored,
//! where map_server would average it in and read an opaque unknown grey as free); its occupancy is
//! `p = (255 - shade) / 255` (or `shade / 255` when negated); `p >= occupied_thresh` is
//! occupied, `p <= free_thresh` free, anything between unknown (trinary) or a probability
//! (scale, where a pixel that is not fully opaque is unknown). In raw mode (alpha and `negate`
//! ignored) shade `v <= 100` is the occupancy `v / 100` and anything brighter unknown. Image
//! row 0 is the top of the map (largest y), while [`GridMap`] row 0 is the bottom, like
//! [`OccupancyGrid`].

mod image;
mod yaml;

use crate::msg::{
    cell_probability, OccupancyGrid, CELL_MAX, CELL_UNKNOWN, GRID_CAPACITY, GRID_MAX_HEIGHT,
    GRID_MAX_WIDTH,
};
use std::path::{Path, PathBuf};
use yaml::MapMeta;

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
    /// The YAML file is not YAML, or not a mapping of keys.
    #[error("{path}: not a map_server YAML file: {reason}")]
    Yaml { path: PathBuf, reason: String },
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
/// `j * width + i`, row 0 at `origin_y`, values from
/// [`cell_from_probability`](crate::msg::cell_from_probability) with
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

    /// A room of `width` x `height` cells with walls one cell thick on its border and free floor
    /// inside, origin (0, 0): the smallest building, for examples and tests of every service
    /// (a wall face lies one cell in from each edge).
    pub fn walled_room(width: u32, height: u32, resolution: f64) -> Self {
        let mut m = Self::unknown(width, height, resolution, 0.0, 0.0);
        for j in 0..height {
            for i in 0..width {
                let wall = i == 0 || j == 0 || i + 1 == width || j + 1 == height;
                let k = m.index(i, j);
                m.cells[k] = if wall { CELL_MAX } else { 0 };
            }
        }
        m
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

    /// Loads a map_server YAML file and the image it names (see the module doc for the
    /// formats and how pixels become cells). Errors name the file and, for the YAML, the key.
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
        let img = image::decode(&image_path, &bytes)?;
        let (w, h) = (img.width, img.height);
        let mut map = GridMap::unknown(w, h, meta.resolution, meta.origin[0], meta.origin[1]);
        for row in 0..h {
            let j = h - 1 - row; // image row 0 is the top
            for i in 0..w {
                let idx = map.index(i, j);
                map.cells[idx] = meta.cell_of_pixel(img.pixel(i, row));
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

#[cfg(test)]
mod tests;
