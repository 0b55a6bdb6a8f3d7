//! Speed zones and keepout zones drawn as maps, in nav2's costmap-filter mask format, because
//! that is what users already draw: a map_server YAML and image in the same frame as the
//! building's map (any resolution and origin).
//!
//! * **Keepout mask** (`mode: trinary`): an occupied cell is a place the chair never enters; the
//!   planner treats it as a wall (dilated by the robot radius like one), so paths go round it.
//! * **Speed mask** (`mode: scale`): the cell's value `m` (0..=100, the occupancy in percent, as
//!   nav2's map_server gives it) limits the speed to `base + multiplier * m`, in percent of the
//!   top speed or in m/s ([`SpeedUnit`]). As in nav2's speed filter, `m = 0` (white), unknown
//!   cells and everything outside the mask mean no limit. nav2's tutorial draws its zones with
//!   `base = 100, multiplier = -1` in percent (`m = 25` allows 75 %), this module's default.

use crate::map::{GridMap, MapError};
use crate::msg::cell_probability;
use std::path::Path;

/// Where a keepout mask forbids the chair.
#[derive(Clone, Debug)]
pub struct KeepoutMask {
    mask: GridMap,
}

impl KeepoutMask {
    /// Loads a keepout mask (map_server YAML and image).
    pub fn load(path: &Path) -> Result<Self, MapError> {
        Ok(Self::new(GridMap::load_yaml(path)?))
    }

    /// A mask from a map already loaded: its occupied cells are keepout.
    pub fn new(mask: GridMap) -> Self {
        Self { mask }
    }

    /// True when (x, y), map frame, lies in a keepout cell.
    pub fn contains(&self, x: f64, y: f64) -> bool {
        self.mask
            .cell_of(x, y)
            .is_some_and(|(i, j)| GridMap::is_occupied_value(self.mask.get(i, j)))
    }

    /// The indices of the cells of `grid` whose centre lies in a keepout cell.
    pub fn cells_in(&self, grid: &GridMap) -> Vec<usize> {
        let mut out = Vec::new();
        for j in 0..grid.height {
            for i in 0..grid.width {
                let (x, y) = grid.center_of(i, j);
                if self.contains(x, y) {
                    out.push(grid.index(i, j));
                }
            }
        }
        out
    }

    /// Marks the keepout cells of `grid` occupied.
    pub fn apply(&self, grid: &mut GridMap) {
        for k in self.cells_in(grid) {
            grid.cells[k] = crate::msg::CELL_MAX;
        }
    }
}

/// How a speed mask's `base + multiplier * m` reads.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum SpeedUnit {
    /// Percent of the top speed (nav2's `type: 1`).
    Percent,
    /// Metres per second (nav2's `type: 2`).
    MetresPerSecond,
}

impl std::str::FromStr for SpeedUnit {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "percent" => Ok(Self::Percent),
            "m_s" => Ok(Self::MetresPerSecond),
            other => Err(format!("{other:?} is not \"percent\" or \"m_s\"")),
        }
    }
}

/// Speed limits drawn as a map.
#[derive(Clone, Debug)]
pub struct SpeedMask {
    mask: GridMap,
    base: f64,
    multiplier: f64,
    unit: SpeedUnit,
}

impl SpeedMask {
    /// Loads a speed mask (map_server YAML and image, normally `mode: scale`) read as
    /// `base + multiplier * m` in `unit`. `base` and `multiplier` must be finite.
    pub fn load(
        path: &Path,
        base: f64,
        multiplier: f64,
        unit: SpeedUnit,
    ) -> Result<Self, MapError> {
        Ok(Self::new(GridMap::load_yaml(path)?, base, multiplier, unit))
    }

    /// A mask from a map already loaded.
    pub fn new(mask: GridMap, base: f64, multiplier: f64, unit: SpeedUnit) -> Self {
        Self {
            mask,
            base,
            multiplier,
            unit,
        }
    }

    /// The mask value `m` (0..=100) at (x, y); `None` outside the mask or on an unknown cell.
    pub fn value_at(&self, x: f64, y: f64) -> Option<u32> {
        let (i, j) = self.mask.cell_of(x, y)?;
        let p = cell_probability(self.mask.get(i, j))?;
        Some((p as f64 * 100.0).round() as u32)
    }

    /// The speed limit at (x, y) for a chair whose top speed is `top_m_s`, m/s, within
    /// [0, top]; `None` where the mask sets none (value 0, unknown, outside).
    pub fn limit_at(&self, x: f64, y: f64, top_m_s: f64) -> Option<f64> {
        let m = self.value_at(x, y).filter(|&m| m > 0)? as f64;
        let raw = self.base + self.multiplier * m;
        let limit = match self.unit {
            SpeedUnit::Percent => top_m_s * raw / 100.0,
            SpeedUnit::MetresPerSecond => raw,
        };
        Some(limit.clamp(0.0, top_m_s))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::msg::cell_from_probability;

    /// A 1 m x 1 m mask at 0.1 m: the left half value `left`, the right half `right` (in
    /// percent), offset to (10, 20).
    fn mask(left: u8, right: u8) -> GridMap {
        let mut m = GridMap::unknown(10, 10, 0.1, 10.0, 20.0);
        for j in 0..10 {
            for i in 0..10 {
                let k = m.index(i, j);
                let v = if i < 5 { left } else { right };
                m.cells[k] = cell_from_probability(v as f32 / 100.0);
            }
        }
        m
    }

    #[test]
    fn the_speed_limit_is_base_plus_multiplier_times_the_value_with_zero_as_no_limit() {
        let s = SpeedMask::new(mask(25, 0), 100.0, -1.0, SpeedUnit::Percent);
        assert_eq!(s.value_at(10.2, 20.5), Some(25));
        let l = s.limit_at(10.2, 20.5, 0.8).unwrap();
        assert!((l - 0.6).abs() < 1e-9, "{l}");
        assert_eq!(s.limit_at(10.7, 20.5, 0.8), None, "value 0: no limit");
        assert_eq!(
            s.limit_at(0.0, 0.0, 0.8),
            None,
            "outside the mask: no limit"
        );
        let a = SpeedMask::new(mask(50, 0), 0.0, 0.01, SpeedUnit::MetresPerSecond);
        assert!((a.limit_at(10.2, 20.5, 0.8).unwrap() - 0.5).abs() < 1e-9);
        // Never above the top speed nor below zero.
        let big = SpeedMask::new(mask(50, 0), 0.0, 1.0, SpeedUnit::MetresPerSecond);
        assert_eq!(big.limit_at(10.2, 20.5, 0.8), Some(0.8));
        let neg = SpeedMask::new(mask(50, 0), 0.0, -1.0, SpeedUnit::Percent);
        assert_eq!(neg.limit_at(10.2, 20.5, 0.8), Some(0.0));
        assert_eq!("percent".parse(), Ok(SpeedUnit::Percent));
        assert!("kmh".parse::<SpeedUnit>().is_err());
    }

    #[test]
    fn keepout_cells_of_another_grid_are_found_through_the_map_frame() {
        let mut keep = GridMap::unknown(10, 10, 0.1, 10.0, 20.0);
        keep.cells.iter_mut().for_each(|c| *c = 0);
        let k = keep.index(2, 3);
        keep.cells[k] = crate::msg::CELL_MAX;
        let keepout = KeepoutMask::new(keep);
        assert!(keepout.contains(10.25, 20.35));
        assert!(!keepout.contains(10.55, 20.35));
        // A grid at 0.05 m from (10, 20): four of its cells lie in the keepout cell.
        let mut grid = GridMap::unknown(20, 20, 0.05, 10.0, 20.0);
        grid.cells.iter_mut().for_each(|c| *c = 0);
        let cells = keepout.cells_in(&grid);
        assert_eq!(cells.len(), 4, "{cells:?}");
        keepout.apply(&mut grid);
        assert!(GridMap::is_occupied_value(grid.get(4, 6)));
        assert!(!GridMap::is_occupied_value(grid.get(6, 6)));
    }

    #[test]
    fn the_depot_masks_load_and_read_as_drawn() {
        let dir = Path::new(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data/maps"));
        let s = SpeedMask::load(
            &dir.join("depot_speed.yaml"),
            100.0,
            -1.0,
            SpeedUnit::Percent,
        )
        .unwrap();
        let k = KeepoutMask::load(&dir.join("depot_keepout.yaml")).unwrap();
        let mut values = std::collections::BTreeSet::new();
        for j in 0..s.mask.height {
            for i in 0..s.mask.width {
                let (x, y) = s.mask.center_of(i, j);
                if let Some(v) = s.value_at(x, y) {
                    values.insert(v);
                }
            }
        }
        // White (no limit), the two zones (25 and 50), the border's 20 and black (100).
        for v in [0, 20, 25, 50, 100] {
            assert!(values.contains(&v), "{values:?}");
        }
        assert!(!k.cells_in(&k.mask).is_empty());
    }
}
