//! The `[launch]` section of the robot (or simulation) config: what the supervisor starts and
//! how it supervises it. The file's other sections belong to the services, which check them
//! themselves (`wheelchair-<svc> check-config`); here only their names are checked, so a
//! mistyped section (`[mappr]`) is an error rather than silently ignored.
//!
//! ```toml
//! [launch]
//! start_timeout_s = 10.0        # s, default 10: a started service must publish Health within it
//! hung_timeout_s = 1.0          # s, default 1: a running service silent this long is killed
//! grace_period_s = 2.0          # s, default 2: SIGTERM to SIGKILL when stopping a service
//! tick_ms = 50                  # ms, default 50: supervisor loop period
//! restart_delay_min_ms = 100    # ms, default 100: first restart delay (doubles each restart)
//! restart_delay_max_ms = 5000   # ms, default 5000: longest restart delay
//! restart_max = 5               # default 5: restarts inside the window before "failed"
//! restart_window_s = 60.0       # s, default 60: window over which restarts are counted
//!
//! [launch.sensor]
//! enabled = true                # default true (false for world)
//! backend = "urg"               # sensor: urg[:DEV] | sim | replay[:LOG]; actuator: serial[:DEV] | sim
//!                               # default: the service's own [sensor] backend
//! args = []                     # extra arguments after `run --config FILE [--backend B]`
//! restart = "always"            # always | on-failure | never
//! nice = 0                      # default 0: CPU niceness, -20..19 (negative needs CAP_SYS_NICE)
//! # restart_max, restart_window_s: per-service overrides of the [launch] values
//! # binary = "wheelchair-probe" # stand-in program; then `args` is its whole argument list
//! ```

use crate::restart::{RestartMode, RestartPolicy};
use crate::service::{Backend, Service};
use serde::Deserialize;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// A problem with the launch configuration or the command line: one line naming the file,
/// section, key or value. The command exits with status 2.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

/// Supervisor timing, from the `[launch]` table.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Timing {
    /// A started service must publish its first `Health` within this.
    pub start_timeout: Duration,
    /// A running service with no `Health` for this long is hung: SIGKILL and restart.
    pub hung_timeout: Duration,
    /// Time between SIGTERM and SIGKILL when stopping a service.
    pub grace: Duration,
    /// Supervisor loop period.
    pub tick: Duration,
}

/// How one service is launched.
#[derive(Clone, Debug, PartialEq)]
pub struct ServiceLaunch {
    pub service: Service,
    pub enabled: bool,
    /// `--backend` value: `[launch.<svc>] backend`, else the service's own `[<svc>] backend`,
    /// else none (no `--backend`: the service's built-in default).
    pub backend: Option<Backend>,
    /// Extra arguments (or, with `binary`, the whole argument list).
    pub args: Vec<String>,
    /// Stand-in program (name next to `wheelchair`, or a path relative to the config file).
    pub binary: Option<String>,
    pub policy: RestartPolicy,
    /// CPU niceness the service runs at (`[launch.<svc>] nice`, -20..19, default 0). The
    /// planner's solves and the mapper's grid copies are background work; at a higher nice
    /// value they wait while the sensor -> localizer -> controller -> actuator chain runs, so a
    /// solve never sits between a scan and the wheel command it causes.
    pub nice: i32,
}

impl ServiceLaunch {
    /// The program to run: `wheelchair-<svc>` (or the `binary` override) in `bin_dir`, or the
    /// override's path resolved against the config file's directory.
    pub fn program(&self, bin_dir: &Path, config_path: &Path) -> PathBuf {
        match &self.binary {
            Some(b) if b.contains('/') => wheelchair_runtime::config::resolve(Some(config_path), b),
            Some(b) => bin_dir.join(b),
            None => bin_dir.join(self.service.binary_name()),
        }
    }

    /// Whether the program follows the service contract (`run`, `check-config`).
    pub fn follows_contract(&self) -> bool {
        self.binary.is_none()
    }

    /// The arguments: `run --config FILE [--backend B] ARGS...`, or just `ARGS` for a stand-in.
    pub fn arguments(&self, config_path: &Path) -> Vec<String> {
        if !self.follows_contract() {
            return self.args.clone();
        }
        let mut a = vec![
            "run".to_string(),
            "--config".to_string(),
            config_path.display().to_string(),
        ];
        if let Some(b) = &self.backend {
            a.push("--backend".into());
            a.push(b.to_string());
        }
        a.extend(self.args.iter().cloned());
        a
    }
}

/// The parsed `[launch]` section.
#[derive(Clone, Debug, PartialEq)]
pub struct LaunchConfig {
    /// The config file (absolute), passed to every service as `--config`.
    pub path: PathBuf,
    pub timing: Timing,
    /// Every known service, in start order (disabled ones included).
    pub services: Vec<ServiceLaunch>,
}

#[derive(Deserialize)]
#[serde(default, deny_unknown_fields)]
struct Globals {
    start_timeout_s: f64,
    hung_timeout_s: f64,
    grace_period_s: f64,
    tick_ms: u64,
    restart_delay_min_ms: u64,
    restart_delay_max_ms: u64,
    restart_max: u32,
    restart_window_s: f64,
}

impl Default for Globals {
    fn default() -> Self {
        Self {
            start_timeout_s: 10.0,
            hung_timeout_s: 1.0,
            grace_period_s: 2.0,
            tick_ms: 50,
            restart_delay_min_ms: 100,
            restart_delay_max_ms: 5000,
            restart_max: 5,
            restart_window_s: 60.0,
        }
    }
}

#[derive(Deserialize, Default)]
#[serde(default, deny_unknown_fields)]
struct ServiceTable {
    enabled: Option<bool>,
    backend: Option<String>,
    args: Vec<String>,
    binary: Option<String>,
    restart: Option<RestartMode>,
    restart_max: Option<u32>,
    restart_window_s: Option<f64>,
    nice: Option<i32>,
}

const GLOBAL_KEYS: [&str; 8] = [
    "start_timeout_s",
    "hung_timeout_s",
    "grace_period_s",
    "tick_ms",
    "restart_delay_min_ms",
    "restart_delay_max_ms",
    "restart_max",
    "restart_window_s",
];

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn seconds(key: &str, v: f64, min: f64) -> Result<Duration, String> {
    if !v.is_finite() || v < min || v > 3600.0 {
        return Err(format!("{key} = {v}: must be between {min} and 3600 s"));
    }
    Ok(Duration::from_secs_f64(v))
}

/// Reads and checks the launch section of the config file at `path`.
pub fn load(path: &Path) -> Result<LaunchConfig, ConfigError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError(format!("config {}: {e}", path.display())))?;
    let abs = std::fs::canonicalize(path).unwrap_or_else(|_| path.to_owned());
    parse(&text, &abs).map_err(|e| ConfigError(format!("config {}: {e}", path.display())))
}

/// [`load`] on text already read; `path` is the file it came from (relative paths inside it
/// resolve against its directory). Errors do not repeat the file name.
pub fn parse(text: &str, path: &Path) -> Result<LaunchConfig, String> {
    let root: toml::Table = text
        .parse()
        .map_err(|e: toml::de::Error| format!("not valid TOML: {}", one_line(&e.to_string())))?;
    for (key, value) in &root {
        if key == "launch" || Service::from_name(key).is_some() {
            if !value.is_table() {
                return Err(format!("{key} must be a section [{key}]"));
            }
        } else if value.is_table() {
            return Err(format!(
                "unknown section [{key}] (known: launch, {})",
                Service::all_names()
            ));
        } else {
            return Err(format!("unknown key {key} outside any section"));
        }
    }
    let launch = match root.get("launch") {
        Some(toml::Value::Table(t)) => t.clone(),
        _ => return Err("no [launch] section".into()),
    };
    let mut globals_table = toml::Table::new();
    let mut service_tables = Vec::new();
    for (key, value) in launch {
        if let Some(service) = Service::from_name(&key) {
            let toml::Value::Table(t) = value else {
                return Err(format!("[launch] {key} must be a table [launch.{key}]"));
            };
            service_tables.push((service, t));
        } else if GLOBAL_KEYS.contains(&key.as_str()) {
            globals_table.insert(key, value);
        } else if value.is_table() {
            return Err(format!(
                "[launch.{key}]: unknown service {key} (known: {})",
                Service::all_names()
            ));
        } else {
            return Err(format!(
                "[launch]: unknown key {key} (known: {}, and one table per service)",
                GLOBAL_KEYS.join(", ")
            ));
        }
    }
    let g = Globals::deserialize(toml::Value::Table(globals_table))
        .map_err(|e| format!("[launch]: {}", one_line(&e.to_string())))?;
    let timing = Timing {
        start_timeout: seconds("start_timeout_s", g.start_timeout_s, 0.2)
            .map_err(|e| format!("[launch]: {e}"))?,
        hung_timeout: seconds("hung_timeout_s", g.hung_timeout_s, 0.3)
            .map_err(|e| format!("[launch]: {e}"))?,
        grace: seconds("grace_period_s", g.grace_period_s, 0.0)
            .map_err(|e| format!("[launch]: {e}"))?,
        tick: {
            if !(5..=1000).contains(&g.tick_ms) {
                return Err(format!(
                    "[launch]: tick_ms = {}: must be 5 to 1000 ms",
                    g.tick_ms
                ));
            }
            Duration::from_millis(g.tick_ms)
        },
    };
    if g.restart_delay_min_ms == 0 || g.restart_delay_min_ms > g.restart_delay_max_ms {
        return Err(format!(
            "[launch]: restart_delay_min_ms = {} must be at least 1 and at most restart_delay_max_ms = {}",
            g.restart_delay_min_ms, g.restart_delay_max_ms
        ));
    }
    let base = RestartPolicy {
        mode: RestartMode::Always,
        delay_min: Duration::from_millis(g.restart_delay_min_ms),
        delay_max: Duration::from_millis(g.restart_delay_max_ms),
        max_restarts: g.restart_max,
        window: seconds("restart_window_s", g.restart_window_s, 0.1)
            .map_err(|e| format!("[launch]: {e}"))?,
    };
    let resolve = |p: &str| {
        wheelchair_runtime::config::resolve(Some(path), p)
            .display()
            .to_string()
    };
    let mut services = Vec::new();
    for service in Service::START_ORDER {
        let table = service_tables
            .iter()
            .find(|(s, _)| *s == service)
            .map(|(_, t)| t.clone());
        let t = match table {
            Some(t) => ServiceTable::deserialize(toml::Value::Table(t))
                .map_err(|e| format!("[launch.{service}]: {}", one_line(&e.to_string())))?,
            None => ServiceTable::default(),
        };
        // [launch.<svc>] backend, else the service's own [<svc>] backend (so the status table
        // shows what runs), else none: the service's built-in default.
        let own = root
            .get(service.name())
            .and_then(|t| t.get("backend"))
            .map(|v| {
                v.as_str()
                    .map(str::to_string)
                    .ok_or_else(|| format!("[{service}] backend must be a string"))
            })
            .transpose()?;
        let backend = match (&t.backend, own) {
            (Some(spec), _) => Some(
                Backend::parse(service, spec, resolve)
                    .map_err(|e| format!("[launch.{service}] backend: {e}"))?,
            ),
            (None, Some(spec)) => Some(
                Backend::parse(service, &spec, resolve)
                    .map_err(|e| format!("[{service}] backend: {e}"))?,
            ),
            (None, None) => None,
        };
        if t.binary.as_deref() == Some("") {
            return Err(format!("[launch.{service}] binary: empty"));
        }
        let mut policy = base;
        policy.mode = t.restart.unwrap_or(RestartMode::Always);
        if let Some(m) = t.restart_max {
            policy.max_restarts = m;
        }
        if let Some(w) = t.restart_window_s {
            policy.window = seconds("restart_window_s", w, 0.1)
                .map_err(|e| format!("[launch.{service}]: {e}"))?;
        }
        let nice = t.nice.unwrap_or(0);
        if !(-20..=19).contains(&nice) {
            return Err(format!(
                "[launch.{service}] nice = {nice}: must be -20 (most CPU) to 19 (least)"
            ));
        }
        services.push(ServiceLaunch {
            service,
            enabled: t.enabled.unwrap_or(service.enabled_by_default()),
            backend,
            args: t.args,
            binary: t.binary,
            policy,
            nice,
        });
    }
    if !services.iter().any(|s| s.enabled) {
        return Err("[launch]: no service is enabled".into());
    }
    Ok(LaunchConfig {
        path: path.to_owned(),
        timing,
        services,
    })
}

impl LaunchConfig {
    /// The launch entry of `service`.
    pub fn service(&self, service: Service) -> &ServiceLaunch {
        self.services
            .iter()
            .find(|s| s.service == service)
            .expect("every service has an entry")
    }

    /// Applies `--replace SERVICE=BACKEND[:ARG]` (relative paths resolved with `resolve`).
    pub fn replace(
        &mut self,
        spec: &str,
        resolve: impl Fn(&str) -> String,
    ) -> Result<(), ConfigError> {
        let Some((name, backend)) = spec.split_once('=') else {
            return Err(ConfigError(format!(
                "--replace {spec}: expected SERVICE=BACKEND[:ARG], e.g. sensor=sim"
            )));
        };
        let service = Service::from_name(name).ok_or_else(|| {
            ConfigError(format!(
                "--replace {spec}: unknown service {name} (known: {})",
                Service::all_names()
            ))
        })?;
        let backend = Backend::parse(service, backend, resolve)
            .map_err(|e| ConfigError(format!("--replace {spec}: {e}")))?;
        let entry = self
            .services
            .iter_mut()
            .find(|s| s.service == service)
            .expect("every service has an entry");
        if !entry.enabled {
            return Err(ConfigError(format!(
                "--replace {spec}: service {name} is not enabled in {}",
                self.path.display()
            )));
        }
        entry.backend = Some(backend);
        Ok(())
    }

    /// The enabled services, in start order.
    pub fn enabled(&self) -> impl Iterator<Item = &ServiceLaunch> {
        self.services.iter().filter(|s| s.enabled)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(text: &str) -> Result<LaunchConfig, String> {
        parse(text, Path::new("/etc/wheelchair/robot.toml"))
    }

    #[test]
    fn defaults_launch_the_six_services_with_their_own_backends() {
        let c = cfg("[launch]\n[sensor]\nbackend = \"urg\"\n").unwrap();
        let enabled: Vec<_> = c.enabled().map(|s| s.service.name()).collect();
        assert_eq!(
            enabled,
            [
                "actuator",
                "sensor",
                "mapper",
                "localizer",
                "planner",
                "controller"
            ]
        );
        assert_eq!(c.timing.hung_timeout, Duration::from_secs(1));
        assert_eq!(c.timing.tick, Duration::from_millis(50));
        let sensor = c.service(Service::Sensor);
        assert_eq!(sensor.backend.as_ref().unwrap().to_string(), "urg");
        assert_eq!(
            sensor.arguments(&c.path),
            [
                "run",
                "--config",
                "/etc/wheelchair/robot.toml",
                "--backend",
                "urg"
            ]
        );
        assert_eq!(
            c.service(Service::Mapper).arguments(&c.path),
            ["run", "--config", "/etc/wheelchair/robot.toml"]
        );
        assert_eq!(
            c.service(Service::Mapper)
                .program(Path::new("/usr/local/bin"), &c.path),
            PathBuf::from("/usr/local/bin/wheelchair-mapper")
        );
        assert_eq!(
            c.service(Service::Actuator).policy,
            RestartPolicy::default()
        );
        // No backend anywhere: no --backend, the service's built-in default.
        assert_eq!(c.service(Service::Actuator).backend, None);
        let e = cfg("[launch]\n[actuator]\nbackend = \"can\"\n").unwrap_err();
        assert!(e.contains("[actuator] backend") && e.contains("can"), "{e}");
    }

    #[test]
    fn service_tables_set_backend_args_policy_and_stand_ins() {
        let c = cfg(r#"
            [launch]
            restart_max = 3
            restart_window_s = 10.0
            [launch.world]
            enabled = true
            [launch.sensor]
            backend = "replay:logs/run.log"
            args = ["--rate", "2"]
            [launch.planner]
            binary = "wheelchair-probe"
            args = ["idle", "--name", "planner"]
            restart = "never"
            [launch.controller]
            binary = "stand-ins/ctl"
            restart_max = 1
            [mapper]
            resolution_m = 0.05
        "#)
        .unwrap();
        assert!(c.service(Service::World).enabled);
        let s = c.service(Service::Sensor);
        assert_eq!(
            s.arguments(&c.path)[3..],
            [
                "--backend",
                "replay:/etc/wheelchair/logs/run.log",
                "--rate",
                "2"
            ]
        );
        let p = c.service(Service::Planner);
        assert!(!p.follows_contract());
        assert_eq!(p.arguments(&c.path), ["idle", "--name", "planner"]);
        assert_eq!(p.policy.mode, RestartMode::Never);
        assert_eq!(p.policy.max_restarts, 3);
        let ctl = c.service(Service::Controller);
        assert_eq!(ctl.policy.max_restarts, 1);
        assert_eq!(ctl.policy.window, Duration::from_secs(10));
        assert_eq!(
            ctl.program(Path::new("/bin"), &c.path),
            PathBuf::from("/etc/wheelchair/stand-ins/ctl")
        );
    }

    #[test]
    fn bad_input_names_what_is_wrong() {
        let e = cfg("[launch]\nhung_timeout = 1.0\n").unwrap_err();
        assert!(e.contains("unknown key hung_timeout"), "{e}");
        let e = cfg("[launch.mappr]\nenabled = true\n").unwrap_err();
        assert!(e.contains("unknown service mappr"), "{e}");
        let e = cfg("[launch]\n[launch.sensor]\nbackend = \"lidar\"\n").unwrap_err();
        assert!(
            e.contains("[launch.sensor] backend") && e.contains("lidar"),
            "{e}"
        );
        let e = cfg("[launch]\n[launch.sensor]\nenabeld = true\n").unwrap_err();
        assert!(
            e.contains("[launch.sensor]") && e.contains("enabeld"),
            "{e}"
        );
        let e = cfg("[launch]\n[mappr]\nx = 1\n").unwrap_err();
        assert!(e.contains("unknown section [mappr]"), "{e}");
        let e = cfg("[launch]\nhung_timeout_s = -1.0\n").unwrap_err();
        assert!(e.contains("hung_timeout_s"), "{e}");
        let e = cfg("[launch]\n[launch.sensor]\nrestart = \"sometimes\"\n").unwrap_err();
        assert!(
            e.contains("[launch.sensor]") && e.contains("sometimes"),
            "{e}"
        );
        let e = cfg("[sensor]\nx = 1\n").unwrap_err();
        assert!(e.contains("no [launch] section"), "{e}");
        let e = cfg("[launch\n").unwrap_err();
        assert!(e.contains("TOML"), "{e}");
        let e = load(Path::new("/nonexistent/robot.toml")).unwrap_err().0;
        assert!(e.starts_with("config /nonexistent/robot.toml:"), "{e}");
        assert!(!e.contains('\n'));
    }

    #[test]
    fn the_deploy_configs_launch_the_right_backends() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/config");
        let sim = load(&dir.join("sim.toml")).unwrap();
        let robot = load(&dir.join("robot.toml")).unwrap();
        let backend = |c: &LaunchConfig, s| c.service(s).backend.as_ref().map(|b| b.to_string());
        assert!(sim.service(Service::World).enabled);
        assert!(!robot.service(Service::World).enabled);
        assert_eq!(backend(&sim, Service::Sensor).as_deref(), Some("sim"));
        assert_eq!(backend(&sim, Service::Actuator).as_deref(), Some("sim"));
        assert_eq!(backend(&robot, Service::Sensor).as_deref(), Some("urg"));
        assert_eq!(
            backend(&robot, Service::Actuator).as_deref(),
            Some("serial")
        );
        for c in [&sim, &robot] {
            assert!(
                c.services.iter().all(|s| s.follows_contract()),
                "no stand-ins"
            );
            assert_eq!(c.timing.hung_timeout, Duration::from_secs(1));
            for s in Service::PIPELINE {
                assert!(c.service(s).enabled, "{s}");
            }
        }
    }

    #[test]
    fn niceness_is_per_service_and_bounded() {
        let c = cfg("[launch.planner]\nnice = 5\n").unwrap();
        assert_eq!(c.service(Service::Planner).nice, 5);
        assert_eq!(c.service(Service::Controller).nice, 0);
        let e = cfg("[launch.planner]\nnice = 20\n").unwrap_err();
        assert!(e.contains("[launch.planner] nice = 20"), "{e}");
        assert!(cfg("[launch.mapper]\nnice = -21\n").is_err());
    }

    #[test]
    fn replace_swaps_one_backend_and_refuses_unknowns() {
        let mut c = cfg("[launch]\n").unwrap();
        c.replace("sensor=replay:run.log", |p| format!("/home/me/{p}"))
            .unwrap();
        assert_eq!(
            c.service(Service::Sensor)
                .backend
                .as_ref()
                .unwrap()
                .to_string(),
            "replay:/home/me/run.log"
        );
        assert_eq!(c.service(Service::Actuator).backend, None);
        let e = c.replace("sensr=sim", str::to_string).unwrap_err().0;
        assert!(e.contains("unknown service sensr"), "{e}");
        let e = c.replace("sensor=lidar", str::to_string).unwrap_err().0;
        assert!(e.contains("no backend \"lidar\""), "{e}");
        let e = c.replace("sensor", str::to_string).unwrap_err().0;
        assert!(e.contains("SERVICE=BACKEND"), "{e}");
        let e = c.replace("world=sim", str::to_string).unwrap_err().0;
        assert!(e.contains("world has no backends"), "{e}");
    }
}
