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

/// The options of the `build` subcommand (`wheelchair-mapper build --help`).
#[derive(Clone, Debug, PartialEq, Eq, clap::Args)]
pub struct BuildArgs {
    /// The CARMEN log (e.g. a *-corrected.log.gz).
    #[arg(long)]
    pub log: PathBuf,
    /// Output YAML path; the PGM is written beside it.
    #[arg(long)]
    pub out: PathBuf,
    /// Also write a grey PNG of the map (black occupied, white free, grey unknown).
    #[arg(long)]
    pub png: Option<PathBuf>,
    /// Config file with a `[mapper]` section for the sensor model (default: built-in).
    #[arg(
        long,
        help = "Config file with a [mapper] section for the sensor model (default: built-in)"
    )]
    pub config: Option<PathBuf>,
}

impl BuildArgs {
    /// Builds the map of `log` with the sensor model of `cfg`, writes it (PGM + YAML, and the
    /// PNG if asked for) and returns the line to print ([`build_summary`]).
    pub fn run(&self, cfg: &MapperConfig) -> Result<String, BuildError> {
        let (mapper, records) = build_from_log(&self.log, cfg)?;
        let map = mapper.map().view();
        map.save_yaml(&self.out)?;
        if let Some(png) = &self.png {
            write_png(map, png)?;
        }
        Ok(build_summary(&self.out, map, &records))
    }
}

impl BuildError {
    /// True for errors of the input log (exit code 2), false for failures to write the map.
    pub fn is_bad_input(&self) -> bool {
        matches!(self, Self::Log(_) | Self::Empty { .. })
    }
}

/// The line `build` prints for the map written to `out`: scans, size, occupied cells, and how
/// many of the records' beam endpoints land on occupied cells ([`endpoint_hit_fraction`]).
pub fn build_summary(out: &Path, map: &GridMap, records: &[Flaser]) -> String {
    let (on, total) = endpoint_hit_fraction(map, records);
    let occupied = map
        .cells
        .iter()
        .filter(|&&v| GridMap::is_occupied_value(v))
        .count();
    format!(
        "{}: {} scans, {} x {} cells at {} m, {} occupied; {on} of {total} beam endpoints on occupied cells ({:.1}%)",
        out.display(),
        records.len(),
        map.width,
        map.height,
        map.resolution,
        occupied,
        100.0 * on as f64 / total.max(1) as f64
    )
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

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::CELL_MAX;

    #[test]
    fn a_log_that_is_missing_or_empty_is_bad_input_and_nothing_is_written() {
        let dir = tempfile::tempdir().unwrap();
        let empty = dir.path().join("empty.log");
        std::fs::write(&empty, "# no FLASER lines\n").unwrap();
        for log in [dir.path().join("missing.log"), empty] {
            let args = BuildArgs {
                log,
                out: dir.path().join("m.yaml"),
                png: None,
                config: None,
            };
            let e = args.run(&MapperConfig::default()).unwrap_err();
            assert!(e.is_bad_input(), "{e}");
            assert!(!args.out.exists());
        }
        let png = BuildError::Png {
            path: "m.png".into(),
            reason: "disk full".into(),
        };
        assert!(!png.is_bad_input());
    }

    #[test]
    fn the_summary_counts_scans_cells_and_endpoints_on_walls() {
        // A wall of occupied cells at x in [1.0, 1.1) m, y in [-1, 1) m; one scan of 181 beams
        // over 180 degrees from the origin, every beam 1.05 m long: the beams near straight
        // ahead end in the wall, the others in unknown cells.
        let mut map = GridMap::unknown(21, 20, 0.1, -1.0, -1.0);
        for j in 0..20 {
            map.cells[j * 21 + 20] = CELL_MAX;
        }
        let record = Flaser {
            ranges_m: vec![1.05; 181],
            pose: [0.0, 0.0, 0.0],
            odom: [0.0; 3],
            timestamp_s: 0.0,
        };
        let (on, total) = endpoint_hit_fraction(&map, std::slice::from_ref(&record));
        assert!(on > 0 && on < total, "{on} of {total}");
        let s = build_summary(Path::new("m.yaml"), &map, &[record]);
        assert_eq!(
            s,
            format!(
                "m.yaml: 1 scans, 21 x 20 cells at 0.1 m, 20 occupied; {on} of {total} beam \
                 endpoints on occupied cells ({:.1}%)",
                100.0 * on as f64 / total as f64
            )
        );
        let empty = build_summary(
            Path::new("m.yaml"),
            &GridMap::unknown(2, 2, 0.5, 0.0, 0.0),
            &[],
        );
        assert_eq!(
            empty,
            "m.yaml: 0 scans, 2 x 2 cells at 0.5 m, 0 occupied; 0 of 0 beam endpoints on \
             occupied cells (0.0%)"
        );
    }
}
