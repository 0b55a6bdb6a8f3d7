//! The supervised services, their start order and their backends.

use std::fmt;

/// A service the supervisor knows how to launch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Service {
    /// The simulated chair and building (simulation only).
    World,
    Actuator,
    Sensor,
    Mapper,
    Localizer,
    Planner,
    Controller,
    /// The rider's console page (optional: it only reads topics and sends goals and stops).
    Console,
}

impl Service {
    /// Start order: each service's inputs come from services before it (the world first, as it
    /// stands in for the hardware; the controller last, so it starts on a complete pipeline).
    pub const START_ORDER: [Service; 8] = [
        Service::World,
        Service::Actuator,
        Service::Sensor,
        Service::Mapper,
        Service::Localizer,
        Service::Planner,
        Service::Controller,
        Service::Console,
    ];

    /// The six services of the robot's pipeline (no simulated world, no console), in start
    /// order: what a mission measures (CPU, Health gaps).
    pub const PIPELINE: [Service; 6] = [
        Service::Actuator,
        Service::Sensor,
        Service::Mapper,
        Service::Localizer,
        Service::Planner,
        Service::Controller,
    ];

    /// Stop order: the controller first (no new wheel commands), then the actuator (wheels at
    /// zero while its motor boards are still there), then the rest in reverse start order.
    pub const STOP_ORDER: [Service; 8] = [
        Service::Controller,
        Service::Actuator,
        Service::Console,
        Service::Planner,
        Service::Localizer,
        Service::Mapper,
        Service::Sensor,
        Service::World,
    ];

    /// The name used in configs, topics (`health/<name>`) and binaries (`wheelchair-<name>`).
    pub fn name(self) -> &'static str {
        match self {
            Service::World => "world",
            Service::Actuator => "actuator",
            Service::Sensor => "sensor",
            Service::Mapper => "mapper",
            Service::Localizer => "localizer",
            Service::Planner => "planner",
            Service::Controller => "controller",
            Service::Console => "console",
        }
    }

    /// Looks a service up by name.
    pub fn from_name(name: &str) -> Option<Service> {
        Self::START_ORDER.into_iter().find(|s| s.name() == name)
    }

    /// Comma-separated list of all names, for error messages.
    pub fn all_names() -> String {
        Self::START_ORDER.map(|s| s.name()).join(", ")
    }

    /// The binary that implements the service.
    pub fn binary_name(self) -> String {
        format!("wheelchair-{}", self.name())
    }

    /// Backends the service accepts on `--backend` (empty: it has none).
    pub fn backends(self) -> &'static [BackendKind] {
        match self {
            Service::Sensor => &[
                BackendKind {
                    name: "urg",
                    arg: ArgRule::Optional,
                },
                BackendKind {
                    name: "sim",
                    arg: ArgRule::None,
                },
                BackendKind {
                    name: "replay",
                    arg: ArgRule::Path,
                },
            ],
            Service::Actuator => &[
                BackendKind {
                    name: "serial",
                    arg: ArgRule::Optional,
                },
                BackendKind {
                    name: "sim",
                    arg: ArgRule::None,
                },
            ],
            _ => &[],
        }
    }

    /// Whether the service runs by default when its `[launch.<name>]` table does not say: the
    /// six pipeline services do; the world (simulation only) and the console do not.
    pub fn enabled_by_default(self) -> bool {
        !matches!(self, Service::World | Service::Console)
    }
}

impl fmt::Display for Service {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Whether a backend takes an argument after the colon.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ArgRule {
    /// `sim`: no argument.
    None,
    /// `urg[:DEVICE]`, `serial[:DEVICE]`: optional (the service's config has the default).
    Optional,
    /// `replay[:LOG]`: optional too (the service's section may name the log), but a file:
    /// resolved against the directory it was given relative to.
    Path,
}

/// One backend a service accepts.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BackendKind {
    pub name: &'static str,
    pub arg: ArgRule,
}

/// A backend spec `NAME[:ARG]`, passed to the service as `--backend NAME[:ARG]`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Backend {
    pub name: String,
    pub arg: Option<String>,
}

impl fmt::Display for Backend {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match &self.arg {
            Some(a) => write!(f, "{}:{}", self.name, a),
            None => f.write_str(&self.name),
        }
    }
}

/// Why a backend spec was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum BackendError {
    #[error("service {service} has no backends (got {spec:?})")]
    NoBackends { service: Service, spec: String },
    #[error("service {service} has no backend {name:?} (known: {known})")]
    Unknown {
        service: Service,
        name: String,
        known: String,
    },
    #[error("backend {name} of service {service} takes no argument (got {spec:?})")]
    UnexpectedArg {
        service: Service,
        name: String,
        spec: String,
    },
}

impl Backend {
    /// Parses and checks `spec` for `service`. A relative path argument (`replay:run.log`) is
    /// resolved with `resolve` (against the config file's directory, or the caller's working
    /// directory for the command line).
    pub fn parse(
        service: Service,
        spec: &str,
        resolve: impl Fn(&str) -> String,
    ) -> Result<Backend, BackendError> {
        let kinds = service.backends();
        if kinds.is_empty() {
            return Err(BackendError::NoBackends {
                service,
                spec: spec.to_string(),
            });
        }
        let (name, arg) = match spec.split_once(':') {
            Some((n, a)) => (n, Some(a)),
            None => (spec, None),
        };
        let Some(kind) = kinds.iter().find(|k| k.name == name) else {
            return Err(BackendError::Unknown {
                service,
                name: name.to_string(),
                known: kinds.iter().map(|k| k.name).collect::<Vec<_>>().join(", "),
            });
        };
        let arg = arg.filter(|a| !a.is_empty());
        let arg = match (kind.arg, arg) {
            (ArgRule::None, Some(_)) => {
                return Err(BackendError::UnexpectedArg {
                    service,
                    name: name.to_string(),
                    spec: spec.to_string(),
                })
            }
            (ArgRule::Path, Some(a)) => Some(resolve(a)),
            (_, a) => a.map(str::to_string),
        };
        Ok(Backend {
            name: name.to_string(),
            arg,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn keep(s: &str) -> String {
        s.to_string()
    }

    #[test]
    fn orders_cover_every_service_once_and_stop_starts_with_controller_then_actuator() {
        let mut a = Service::START_ORDER.to_vec();
        let mut b = Service::STOP_ORDER.to_vec();
        a.sort();
        b.sort();
        assert_eq!(a, b);
        assert_eq!(Service::STOP_ORDER[0], Service::Controller);
        assert_eq!(Service::STOP_ORDER[1], Service::Actuator);
        // The rest stops in reverse start order.
        let rest_start: Vec<_> = Service::START_ORDER
            .iter()
            .filter(|s| !matches!(s, Service::Controller | Service::Actuator))
            .rev()
            .copied()
            .collect();
        assert_eq!(&Service::STOP_ORDER[2..], &rest_start[..]);
        for s in Service::START_ORDER {
            assert_eq!(Service::from_name(s.name()), Some(s));
        }
        assert_eq!(Service::from_name("mappr"), None);
    }

    #[test]
    fn backend_specs_are_checked_per_service() {
        let b = Backend::parse(Service::Sensor, "sim", keep).unwrap();
        assert_eq!(b.to_string(), "sim");
        let b = Backend::parse(Service::Sensor, "replay:run.log", |p| format!("/cfg/{p}")).unwrap();
        assert_eq!(b.to_string(), "replay:/cfg/run.log");
        let b = Backend::parse(Service::Actuator, "serial:/dev/wheelchair-motors", keep).unwrap();
        assert_eq!(b.arg.as_deref(), Some("/dev/wheelchair-motors"));
        assert!(matches!(
            Backend::parse(Service::Sensor, "lidar", keep),
            Err(BackendError::Unknown { .. })
        ));
        // The log may come from the sensor's own section.
        assert_eq!(
            Backend::parse(Service::Sensor, "replay", keep).unwrap().arg,
            None
        );
        assert!(matches!(
            Backend::parse(Service::Actuator, "sim:x", keep),
            Err(BackendError::UnexpectedArg { .. })
        ));
        let e = Backend::parse(Service::Mapper, "sim", keep).unwrap_err();
        assert_eq!(
            e.to_string(),
            "service mapper has no backends (got \"sim\")"
        );
        let e = Backend::parse(Service::Sensor, "lidar", keep).unwrap_err();
        assert!(e.to_string().contains("lidar") && e.to_string().contains("replay"));
    }
}
