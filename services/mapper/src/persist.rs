//! Saving and reloading the map.
//!
//! A save writes three files, each atomically (temporary file, fsync, rename):
//! `<stem>.lodds` (the raw log-odds, so a reload keeps every cell's probability, not just the
//! trinary class), then `<stem>.<hash>.pgm` and `<stem>.yaml` (ROS `map_server` format,
//! through [`GridMap::save_yaml`]; the YAML, written last, names the image). The log-odds file
//! is self-contained (it carries its own geometry) and the YAML commits its pair, so a kill
//! between the writes leaves either the old or the new map, never a mix: reload prefers the
//! log-odds file and falls back to the PGM + YAML.
//!
//! Log-odds file layout (little-endian): magic `WCLODDS1` (8 bytes), width u32, height u32,
//! resolution f64, origin_x f64, origin_y f64, grid version u64, then `width * height` i16
//! cells (thousandths of log-odds, `i16::MIN` = unknown), row 0 at the bottom.

use crate::grid::OccupancyMap;
use crate::logodds::{Clamp, LogOdds};
use shared_types::map::{write_atomic, GridMap, MapError};
use shared_types::{GRID_MAX_HEIGHT, GRID_MAX_WIDTH};
use std::path::{Path, PathBuf};

const MAGIC: &[u8; 8] = b"WCLODDS1";
const HEADER: usize = 8 + 4 + 4 + 8 + 8 + 8 + 8;

/// Errors saving or loading a map; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum PersistError {
    #[error(transparent)]
    Map(#[from] MapError),
    #[error("{path}: not a mapper log-odds file: {reason}")]
    Format { path: PathBuf, reason: String },
}

/// The log-odds file beside a map's YAML: `<stem>.lodds`.
pub fn logodds_path(yaml: &Path) -> PathBuf {
    yaml.with_extension("lodds")
}

/// Saves `map` as `<stem>.lodds`, `<stem>.pgm` and `<stem>.yaml` (see the module doc).
pub fn save(map: &OccupancyMap, yaml: &Path) -> Result<(), PersistError> {
    if let Some(dir) = yaml.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).map_err(|source| MapError::Io {
            path: dir.to_owned(),
            source,
        })?;
    }
    let v = map.view();
    let mut bytes = Vec::with_capacity(HEADER + 2 * map.logodds().len());
    bytes.extend_from_slice(MAGIC);
    bytes.extend_from_slice(&v.width.to_le_bytes());
    bytes.extend_from_slice(&v.height.to_le_bytes());
    bytes.extend_from_slice(&v.resolution.to_le_bytes());
    bytes.extend_from_slice(&v.origin_x.to_le_bytes());
    bytes.extend_from_slice(&v.origin_y.to_le_bytes());
    bytes.extend_from_slice(&map.version().to_le_bytes());
    for q in map.logodds() {
        bytes.extend_from_slice(&q.to_le_bytes());
    }
    write_atomic(&logodds_path(yaml), &bytes)?;
    v.save_yaml(yaml)?;
    Ok(())
}

/// Loads a saved map: from `<stem>.lodds` when it exists, else from the PGM + YAML as a prior.
/// `Ok(None)` when neither exists.
pub fn load(yaml: &Path, clamp: &Clamp) -> Result<Option<OccupancyMap>, PersistError> {
    let lpath = logodds_path(yaml);
    match std::fs::read(&lpath) {
        Ok(bytes) => return load_logodds(&lpath, &bytes, clamp).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => {}
        Err(source) => {
            return Err(MapError::Io {
                path: lpath,
                source,
            }
            .into())
        }
    }
    if !yaml.exists() {
        return Ok(None);
    }
    let prior = GridMap::load_yaml(yaml)?;
    prior.check_capacity()?;
    Ok(Some(OccupancyMap::from_prior(prior, clamp.clone())))
}

fn load_logodds(path: &Path, bytes: &[u8], clamp: &Clamp) -> Result<OccupancyMap, PersistError> {
    let bad = |reason: String| PersistError::Format {
        path: path.to_owned(),
        reason,
    };
    if bytes.len() < HEADER || &bytes[..8] != MAGIC {
        return Err(bad("missing WCLODDS1 header".into()));
    }
    let u32_at = |o: usize| u32::from_le_bytes(bytes[o..o + 4].try_into().expect("4 bytes"));
    let f64_at = |o: usize| f64::from_le_bytes(bytes[o..o + 8].try_into().expect("8 bytes"));
    let (w, h) = (u32_at(8), u32_at(12));
    let (res, ox, oy) = (f64_at(16), f64_at(24), f64_at(32));
    let version = u64::from_le_bytes(bytes[40..48].try_into().expect("8 bytes"));
    if w > GRID_MAX_WIDTH || h > GRID_MAX_HEIGHT {
        return Err(bad(format!("{w} x {h} cells exceeds the message capacity")));
    }
    if !(res.is_finite() && res > 0.0 && ox.is_finite() && oy.is_finite()) {
        return Err(bad(format!(
            "bad geometry: resolution {res}, origin {ox}, {oy}"
        )));
    }
    let n = w as usize * h as usize;
    if bytes.len() != HEADER + 2 * n {
        return Err(bad(format!(
            "{} bytes, expected {} for {w} x {h} cells",
            bytes.len(),
            HEADER + 2 * n
        )));
    }
    let cells: Vec<LogOdds> = bytes[HEADER..]
        .chunks_exact(2)
        .map(|c| i16::from_le_bytes([c[0], c[1]]))
        .collect();
    let geometry = GridMap::unknown(w, h, res, ox, oy);
    Ok(OccupancyMap::from_logodds(
        geometry,
        cells,
        clamp.clone(),
        version,
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::logodds::quantize;

    #[test]
    fn save_then_load_keeps_probabilities_and_map_server_files() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = dir.path().join("sub/live.yaml");
        let clamp = Clamp::new(0.12, 0.97);
        let mut m = OccupancyMap::blank(0.05, clamp.clone());
        m.ensure_contains(-1.0, -1.0, 1.0, 1.0);
        for (k, q) in [(5usize, 500i16), (77, -300), (300, 2000)] {
            m.set_logodds(k, quantize(q as f32 / 1000.0));
        }
        save(&m, &yaml).unwrap();
        let back = load(&yaml, &clamp).unwrap().unwrap();
        assert_eq!(back.logodds(), m.logodds());
        assert_eq!(back.view(), m.view());
        assert_eq!(back.version(), m.version());
        // The PGM + YAML alone load as a trinary map_server map.
        let gm = GridMap::load_yaml(&yaml).unwrap();
        assert_eq!((gm.width, gm.height), (m.view().width, m.view().height));
        assert!(GridMap::is_occupied_value(gm.cells[300]));
        // Without the log-odds file the PGM is the fallback prior.
        std::fs::remove_file(logodds_path(&yaml)).unwrap();
        let prior = load(&yaml, &clamp).unwrap().unwrap();
        assert_eq!(prior.logodds()[300], clamp.max);
        assert!(load(&dir.path().join("none.yaml"), &clamp)
            .unwrap()
            .is_none());
    }

    #[test]
    fn truncated_logodds_file_is_refused_with_its_name() {
        let dir = tempfile::tempdir().unwrap();
        let yaml = dir.path().join("m.yaml");
        std::fs::write(logodds_path(&yaml), b"WCLODDS1short").unwrap();
        let e = load(&yaml, &Clamp::new(0.12, 0.97))
            .err()
            .unwrap()
            .to_string();
        assert!(e.contains("m.lodds"), "{e}");
    }
}
