//! What the mapper service decides around the [`Mapper`]: the map it starts from, the saves of
//! the live map (periodic, on SIGUSR1, at shutdown), and what it reports in Health. `main.rs` only wires these to the topics and
//! the signals.

use crate::config::{MapperConfig, Mode};
use crate::grid::OccupancyMap;
use crate::mapper::Mapper;
use crate::persist;
use shared_types::map::GridMap;
use shared_types::msg::ServiceState;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use wheelchair_runtime::config::resolve;

/// Why the mapper cannot start.
#[derive(Debug, thiserror::Error)]
pub enum StartError {
    /// The prior (or navigation) map does not load or does not fit a grid message: bad input
    /// (exit code 2).
    #[error("prior_map {}: {reason}", path.display())]
    Prior {
        /// The map's YAML, resolved against the config file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// A saved map that does not load could not be moved aside (it is never overwritten).
    #[error("cannot move aside {}", path.display())]
    MoveAside {
        /// The saved map's YAML path.
        path: PathBuf,
        /// Why the rename failed.
        #[source]
        source: std::io::Error,
    },
}

/// The map to start from: mapping mode reloads the saved map at `save_path` (log-odds first,
/// else PGM + YAML), else the prior, else blank; navigation mode starts from the static map.
/// A saved map that does not load is moved aside to `*.lodds.bad`, never overwritten. Paths in
/// `cfg` are relative to the config file `config`.
pub fn initial_map(
    cfg: &MapperConfig,
    config: Option<&Path>,
    save_path: &Path,
) -> Result<OccupancyMap, StartError> {
    let clamp = cfg.clamp();
    let prior = |p: &str| -> Result<OccupancyMap, StartError> {
        let path = resolve(config, p);
        let map = GridMap::load_yaml(&path)
            .and_then(|m| m.check_capacity().map(|_| m))
            .map_err(|e| StartError::Prior {
                path: path.clone(),
                reason: e.to_string(),
            })?;
        Ok(OccupancyMap::from_prior(map, clamp.clone()))
    };
    if cfg.mode == Mode::Navigation {
        let p = cfg
            .prior_map
            .as_deref()
            .expect("validated: navigation has a prior map");
        let mut map = prior(p)?;
        map.explain_near_prior(cfg.prior_explains_m);
        return Ok(map);
    }
    match persist::load(save_path, &clamp) {
        Ok(Some(m)) => {
            tracing::info!(path = %save_path.display(), known = m.known_cells(), "reloaded saved map");
            return Ok(m);
        }
        Ok(None) => {}
        Err(e) => {
            // Never overwrite a map we could not read: move it aside, then fall back.
            let bad = persist::logodds_path(save_path).with_extension("lodds.bad");
            tracing::error!(
                "{e}; moving it to {} and starting from the PGM or prior",
                bad.display()
            );
            std::fs::rename(persist::logodds_path(save_path), &bad).map_err(|source| {
                StartError::MoveAside {
                    path: save_path.to_owned(),
                    source,
                }
            })?;
            if let Ok(Some(m)) = persist::load(save_path, &clamp) {
                return Ok(m);
            }
        }
    }
    match cfg.prior_map.as_deref() {
        Some(p) => prior(p),
        None => Ok(OccupancyMap::blank(cfg.resolution_m, clamp)),
    }
}

/// The saves of the live map (mapping mode only; navigation never writes its static map),
/// counted for Health.
#[derive(Debug)]
pub struct MapSaver {
    path: PathBuf,
    /// Saves completed.
    pub saves: u64,
    /// Saves failed.
    pub failures: u64,
}

impl MapSaver {
    /// Saves to `path` (the resolved `save_path`).
    pub fn new(path: PathBuf) -> Self {
        Self {
            path,
            saves: 0,
            failures: 0,
        }
    }

    /// Where the map is saved.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Saves `mapper`'s map now (`now_ns`) if it is mapping, logging `why` (periodic,
    /// requested, shutdown); a failure is counted and logged, and mapping goes on.
    pub fn save(&mut self, mapper: &mut Mapper, why: &str, now_ns: u64) {
        if mapper.mode() != Mode::Mapping {
            return;
        }
        match persist::save(mapper.map(), &self.path) {
            Ok(()) => {
                mapper.mark_saved(now_ns);
                self.saves += 1;
                tracing::info!(path = %self.path.display(), why, version = mapper.map().version(), "map saved");
            }
            Err(e) => {
                self.failures += 1;
                tracing::error!("map save ({why}) failed: {e}");
            }
        }
    }
}

/// Set by SIGUSR1: save the map now.
static SAVE_REQUESTED: AtomicBool = AtomicBool::new(false);

extern "C" fn on_sigusr1(_: libc::c_int) {
    SAVE_REQUESTED.store(true, Ordering::SeqCst);
}

/// Installs the SIGUSR1 handler that asks for a save ([`take_save_request`]). Call it from
/// inside the service loop: iceoryx2 claims every non-fatal signal (SIGUSR1 included) the first
/// time its WaitSet waits, so ours must come after that. The signal interrupts the WaitSet, the
/// loop returns, the map is saved and the loop re-entered.
pub fn install_save_signal() {
    // SAFETY: the handler only stores to an atomic, which is async-signal-safe.
    unsafe {
        libc::signal(
            libc::SIGUSR1,
            on_sigusr1 as extern "C" fn(libc::c_int) as libc::sighandler_t,
        );
    }
}

/// True once after each SIGUSR1 since the last call.
pub fn take_save_request() -> bool {
    SAVE_REQUESTED.swap(false, Ordering::SeqCst)
}

/// Health counters: 0 scans fused, 1 scans dropped, 2 cells updated by the last fused scan,
/// 3 grid version, 4 known cells, 5 saves completed, 6 saves failed, 7 times the grid grew or
/// shifted.
pub fn health_counters(mapper: &Mapper, saver: &MapSaver) -> [u64; 8] {
    let c = mapper.counters();
    let m = mapper.map();
    [
        c.scans_inserted,
        c.scans_dropped,
        c.cells_last_scan,
        m.version(),
        m.known_cells() as u64,
        saver.saves,
        saver.failures,
        m.growths(),
    ]
}

/// The service state: `Degraded` while an input (scan, pose) is silent or since any save
/// failed, else `Running`.
pub fn service_state(silent_inputs: [bool; 2], saver: &MapSaver) -> ServiceState {
    if silent_inputs.iter().any(|&s| s) || saver.failures > 0 {
        ServiceState::Degraded
    } else {
        ServiceState::Running
    }
}

/// The text Health starts with: the mode and how much of the map is known.
pub fn start_text(mode: Mode, map: &OccupancyMap) -> String {
    format!("{mode:?}, {} known cells", map.known_cells())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn mapping(dir: &Path) -> MapperConfig {
        MapperConfig {
            save_path: dir.join("m.yaml").display().to_string(),
            ..Default::default()
        }
    }

    #[test]
    fn mapping_starts_blank_saves_and_reloads_what_it_saved() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = mapping(dir.path());
        let path = PathBuf::from(&cfg.save_path);
        let map = initial_map(&cfg, None, &path).unwrap();
        assert_eq!(map.known_cells(), 0);
        assert_eq!(start_text(cfg.mode, &map), "Mapping, 0 known cells");
        let mut mapper = Mapper::new(&cfg, map);
        let mut saver = MapSaver::new(path.clone());
        saver.save(&mut mapper, "requested", 5);
        assert_eq!((saver.saves, saver.failures), (1, 0));
        assert_eq!(service_state([false; 2], &saver), ServiceState::Running);
        assert_eq!(service_state([false, true], &saver), ServiceState::Degraded);
        assert_eq!(service_state([true, false], &saver), ServiceState::Degraded);
        let again = initial_map(&cfg, None, &path).unwrap();
        assert_eq!(again.known_cells(), mapper.map().known_cells());
        let h = health_counters(&mapper, &saver);
        assert_eq!((h[5], h[6]), (1, 0));
        assert_eq!(h[3], mapper.map().version());
    }

    #[test]
    fn a_failed_save_is_counted_and_degrades() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = mapping(dir.path());
        let mut mapper = Mapper::new(&cfg, OccupancyMap::blank(cfg.resolution_m, cfg.clamp()));
        // Its directory is a file: the save fails.
        let file = dir.path().join("file");
        std::fs::write(&file, b"").unwrap();
        let mut saver = MapSaver::new(file.join("m.yaml"));
        saver.save(&mut mapper, "periodic", 5);
        assert_eq!((saver.saves, saver.failures), (0, 1));
        assert_eq!(service_state([false; 2], &saver), ServiceState::Degraded);
        assert_eq!(health_counters(&mapper, &saver)[6], 1);
    }

    #[test]
    fn an_unreadable_saved_map_is_moved_aside_never_overwritten() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = mapping(dir.path());
        let path = PathBuf::from(&cfg.save_path);
        std::fs::write(persist::logodds_path(&path), b"not a log-odds map").unwrap();
        let map = initial_map(&cfg, None, &path).unwrap();
        assert_eq!(map.known_cells(), 0);
        let bad = persist::logodds_path(&path).with_extension("lodds.bad");
        assert_eq!(std::fs::read(bad).unwrap(), b"not a log-odds map");
    }

    #[test]
    fn a_missing_prior_map_is_a_start_error_naming_it() {
        let cfg = MapperConfig {
            mode: Mode::Navigation,
            prior_map: Some("missing.yaml".into()),
            ..Default::default()
        };
        let cfg_file = Path::new("/nonexistent/robot.toml");
        let e = initial_map(&cfg, Some(cfg_file), Path::new("/nonexistent/m.yaml")).unwrap_err();
        assert!(matches!(e, StartError::Prior { .. }), "{e}");
        assert!(
            e.to_string()
                .starts_with("prior_map /nonexistent/missing.yaml: "),
            "{e}"
        );
    }

    #[test]
    fn sigusr1_asks_for_one_save() {
        install_save_signal();
        assert!(!take_save_request());
        // SAFETY: raising a signal whose handler only stores to an atomic.
        assert_eq!(unsafe { libc::raise(libc::SIGUSR1) }, 0);
        assert!(take_save_request());
        assert!(!take_save_request());
    }

    #[test]
    fn navigation_never_saves() {
        let dir = tempfile::tempdir().unwrap();
        let cfg = MapperConfig {
            mode: Mode::Navigation,
            ..mapping(dir.path())
        };
        let mut mapper = Mapper::new(&cfg, OccupancyMap::blank(cfg.resolution_m, cfg.clamp()));
        let mut saver = MapSaver::new(PathBuf::from(&cfg.save_path));
        saver.save(&mut mapper, "shutdown", 5);
        assert_eq!((saver.saves, saver.failures), (0, 0));
        assert!(!saver.path().exists());
    }
}
