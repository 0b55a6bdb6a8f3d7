//! Offline map building from a log that carries poses (CARMEN corrected logs), and a PNG
//! rendering of a map for people to look at.

use crate::config::MapperConfig;
use crate::grid::OccupancyMap;
use crate::insert::Pose2;
use crate::mapper::Mapper;
use shared_types::carmen::{read_flaser, CarmenError, Flaser, DEFAULT_FOV_DEG};
use shared_types::map::GridMap;
use shared_types::CELL_UNKNOWN;
use std::path::{Path, PathBuf};

/// Errors of the offline tools; each names the file.
#[derive(Debug, thiserror::Error)]
pub enum BuildError {
    #[error(transparent)]
    Log(#[from] CarmenError),
    #[error("{path}: no FLASER lines")]
    Empty { path: PathBuf },
    #[error("{path}: {reason}")]
    Png { path: PathBuf, reason: String },
    #[error(transparent)]
    Map(#[from] shared_types::map::MapError),
}

/// The field of view of the logs' lasers (CARMEN does not store it).
const FOV: f64 = DEFAULT_FOV_DEG * std::f64::consts::PI / 180.0;

/// The laser pose of a record.
fn pose_of(r: &Flaser) -> Pose2 {
    Pose2::new(r.pose[0], r.pose[1], r.pose[2])
}

/// Fuses every record, in order, at its logged pose (the laser's pose: CARMEN logs store it, so
/// the mounting offset is taken as zero). Returns the mapper so callers can inspect the grid.
pub fn build_from_records(records: &[Flaser], cfg: &MapperConfig) -> Mapper {
    let cfg = MapperConfig {
        laser_x_m: 0.0,
        laser_y_m: 0.0,
        laser_yaw_rad: 0.0,
        ..cfg.clone()
    };
    let mut mapper = Mapper::new(&cfg, OccupancyMap::blank(cfg.resolution_m, cfg.clamp()));
    for r in records {
        mapper.insert_at(&r.to_scan(FOV), &pose_of(r));
    }
    mapper
}

/// Reads a CARMEN log and builds its map.
pub fn build_from_log(log: &Path, cfg: &MapperConfig) -> Result<(Mapper, Vec<Flaser>), BuildError> {
    let records = read_flaser(log)?;
    if records.is_empty() {
        return Err(BuildError::Empty {
            path: log.to_owned(),
        });
    }
    Ok((build_from_records(&records, cfg), records))
}

/// Writes an 8-bit grey PNG of `map`, top row = largest y: black occupied, white free, shades
/// of the occupancy probability between, unknown in a middle grey (205, map_saver's value).
pub fn write_png(map: &GridMap, path: &Path) -> Result<(), BuildError> {
    let bad = |reason: String| BuildError::Png {
        path: path.to_owned(),
        reason,
    };
    let mut pixels = Vec::with_capacity(map.cells.len());
    for row in 0..map.height {
        let j = map.height - 1 - row;
        for i in 0..map.width {
            let v = map.get(i, j);
            pixels.push(if v == CELL_UNKNOWN { 205 } else { 254 - v });
        }
    }
    let file = std::fs::File::create(path).map_err(|e| bad(e.to_string()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), map.width, map.height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut w = enc.write_header().map_err(|e| bad(e.to_string()))?;
    w.write_image_data(&pixels)
        .map_err(|e| bad(e.to_string()))?;
    w.finish().map_err(|e| bad(e.to_string()))?;
    Ok(())
}

/// Fraction of the records' hit endpoints (readings below the no-return code) that fall in a
/// cell `map` marks occupied: a measure of how consistent, thin and sharp the walls are.
pub fn endpoint_hit_fraction(map: &GridMap, records: &[Flaser]) -> (usize, usize) {
    let (mut on, mut total) = (0, 0);
    for r in records {
        let scan = r.to_scan(FOV);
        let p = pose_of(r);
        for i in 0..scan.ranges().len() {
            let Some(d) = scan.range_m(i) else { continue };
            let a = p.theta + scan.angle(i) as f64;
            let (x, y) = (p.x + d as f64 * a.cos(), p.y + d as f64 * a.sin());
            total += 1;
            if let Some((ci, cj)) = map.cell_of(x, y) {
                on += GridMap::is_occupied_value(map.get(ci, cj)) as usize;
            }
        }
    }
    (on, total)
}
