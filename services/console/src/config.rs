//! The `[console]` configuration section, the rider's named places it offers, and the token
//! that opens the console to other machines.

use serde::Deserialize;
use shared_types::places::Places;
use std::path::Path;
use wheelchair_runtime::config::ConfigError;

/// The environment variable whose token overrides `[console] token`.
pub const TOKEN_ENV: &str = "WHEELCHAIR_CONSOLE_TOKEN";

/// The `[console]` section.
#[derive(Deserialize, Debug, Clone, PartialEq)]
#[serde(default, deny_unknown_fields)]
pub struct ConsoleConfig {
    /// Address the page is served on. Default "127.0.0.1:8080" (localhost only).
    pub listen: String,
    /// Snapshots pushed to the page per second. Default 5.
    pub push_hz: f64,
    /// Laser position ahead of the axle centre, m, to draw the scan. Default 0.0.
    pub laser_offset_x: f64,
    /// How long to wait for the planner's answer to a goal, s. Default 2.0.
    pub goal_reply_timeout_s: f64,
    /// Host names the console answers to besides `localhost` and IP addresses (the chair's
    /// name on the network the page is opened from). Default none.
    pub allowed_hosts: Vec<String>,
    /// Requests in flight at most, open event streams included (503 beyond). Default 32.
    pub max_connections: usize,
    /// The token requests from other machines must carry (`Authorization: Bearer`, or
    /// `?token=` in the page's address). Default "": a fresh one at each start, logged, when
    /// `listen` is not a loopback address; `WHEELCHAIR_CONSOLE_TOKEN` in the environment
    /// overrides. Requests from this machine need none.
    pub token: String,
    /// The named places file (YAML, see `shared_types::places`) whose places the page offers
    /// as large buttons, relative to the config file. Default "": no places, only the map.
    pub places: String,
    /// Seconds the highlight rests on each choice before it moves on by itself (one-switch
    /// scanning: the switch selects). Default 1.5; 0 turns automatic scanning off (two
    /// switches: one steps, one selects); otherwise 0.5 to 10.
    pub scan_interval_s: f64,
    /// The key that moves the highlight to the next choice: a `KeyboardEvent.code` (`Space`,
    /// `Tab`, `F1`, `KeyA`) or `KeyboardEvent.key` (`a`, `1`) value, as switch interfaces send
    /// them. Default "Space".
    pub step_key: String,
    /// The key that selects the highlighted choice, named like `step_key`. Default "Enter".
    pub select_key: String,
    /// Holding the mouse, a touch or a switch down this long is STOP, s. Default 1.0
    /// (0.3 to 5).
    pub long_press_s: f64,
    /// A place nearer a wall than this, or off free floor, in the map the console receives is
    /// not offered (its button is greyed with the reason and a goal to it refused), m. Keep it
    /// at the planner's `robot_radius_m`. Default 0.20 (0 to 2).
    pub robot_radius_m: f64,
}

/// Bounds of `scan_interval_s` when it is not 0, s: a choice shown for less than half a
/// second cannot be caught with a switch; more than 10 s per choice is no scan.
pub const SCAN_INTERVAL_RANGE_S: (f64, f64) = (0.5, 10.0);

/// Bounds of `long_press_s`, s: shorter would stop on a firm click; longer is no quick stop.
pub const LONG_PRESS_RANGE_S: (f64, f64) = (0.3, 5.0);

impl Default for ConsoleConfig {
    fn default() -> Self {
        Self {
            listen: "127.0.0.1:8080".into(),
            push_hz: 5.0,
            laser_offset_x: 0.0,
            goal_reply_timeout_s: 2.0,
            allowed_hosts: Vec::new(),
            max_connections: 32,
            token: String::new(),
            places: String::new(),
            scan_interval_s: 1.5,
            step_key: "Space".into(),
            select_key: "Enter".into(),
            long_press_s: 1.0,
            robot_radius_m: 0.20,
        }
    }
}

/// A key name the page can match: 1 to 24 ASCII letters or digits (`Space`, `Enter`, `F2`,
/// `KeyA`, `a`).
fn key_name_ok(name: &str) -> bool {
    (1..=24).contains(&name.len()) && name.bytes().all(|b| b.is_ascii_alphanumeric())
}

impl ConsoleConfig {
    /// The listening port (`listen` must be an `address:port`), or what is wrong with a key.
    pub fn validate(&self) -> Result<u16, String> {
        if !(self.robot_radius_m.is_finite() && (0.0..=2.0).contains(&self.robot_radius_m)) {
            return Err(format!(
                "robot_radius_m = {}: must be in [0, 2] m",
                self.robot_radius_m
            ));
        }
        if !(self.push_hz.is_finite() && self.push_hz > 0.0 && self.push_hz <= 100.0) {
            return Err(format!("push_hz = {}: must be in (0, 100]", self.push_hz));
        }
        if !(1..=1024).contains(&self.max_connections) {
            return Err(format!(
                "max_connections = {}: must be in 1..=1024",
                self.max_connections
            ));
        }
        let (lo, hi) = SCAN_INTERVAL_RANGE_S;
        let s = self.scan_interval_s;
        if !(s == 0.0 || (s.is_finite() && (lo..=hi).contains(&s))) {
            return Err(format!(
                "scan_interval_s = {s}: must be 0 (no automatic scan) or in [{lo}, {hi}]"
            ));
        }
        let (lo, hi) = LONG_PRESS_RANGE_S;
        let s = self.long_press_s;
        if !(s.is_finite() && (lo..=hi).contains(&s)) {
            return Err(format!("long_press_s = {s}: must be in [{lo}, {hi}]"));
        }
        for (key, name) in [
            ("step_key", &self.step_key),
            ("select_key", &self.select_key),
        ] {
            if !key_name_ok(name) {
                return Err(format!(
                    "{key} = {name:?}: must be a key name of 1 to 24 letters or digits \
                     (\"Space\", \"Enter\", \"F1\", \"KeyA\")"
                ));
            }
        }
        if self.step_key.eq_ignore_ascii_case(&self.select_key) {
            return Err(format!(
                "step_key and select_key are both {:?}: one key cannot step and select",
                self.step_key
            ));
        }
        let addr: std::net::SocketAddr = self
            .listen
            .parse()
            .map_err(|e| format!("listen = {:?}: not an address:port ({e})", self.listen))?;
        Ok(addr.port())
    }

    /// The places file's path: `places` relative to the directory of the config at
    /// `config_path`; `None` when `places` is empty.
    pub fn places_path(&self, config_path: Option<&Path>) -> Option<std::path::PathBuf> {
        (!self.places.is_empty())
            .then(|| wheelchair_runtime::config::resolve(config_path, &self.places))
    }

    /// The places the page offers, read from [`Self::places_path`] (none when `places` is
    /// empty), or what is wrong with the file, naming it.
    pub fn load_places(&self, config_path: Option<&Path>) -> Result<Places, String> {
        match self.places_path(config_path) {
            None => Ok(Places::default()),
            Some(path) => {
                Places::load(&path).map_err(|e| format!("places = {:?}: {e}", self.places))
            }
        }
    }

    /// This config listening on `listen` instead, when given (`run --listen`).
    pub fn listening_on(mut self, listen: Option<&str>) -> Self {
        if let Some(l) = listen {
            self.listen = l.to_string();
        }
        self
    }

    /// The token requests from other machines need, when the console listens beyond loopback:
    /// `env_token` (the value of [`TOKEN_ENV`]) unless empty, else `[console] token`, else a
    /// fresh one, logged with the address to open. A token shorter than 16 characters or with
    /// other characters than letters and digits is a configuration error.
    pub fn token(&self, env_token: Option<String>) -> anyhow::Result<Option<String>> {
        let addr: std::net::SocketAddr = self.listen.parse()?;
        if addr.ip().is_loopback() {
            return Ok(None);
        }
        let token = match env_token {
            Some(t) if !t.is_empty() => t,
            _ if !self.token.is_empty() => self.token.clone(),
            _ => {
                let t = crate::guard::new_token().map_err(|e| {
                    anyhow::anyhow!("cannot draw a console token from /dev/urandom: {e}")
                })?;
                tracing::warn!(
                    "console open to the network on {}: open http://<this machine>:{}/?token={t} \
                     (requests from other machines need this token)",
                    self.listen,
                    addr.port()
                );
                t
            }
        };
        if token.len() < 16 || !token.bytes().all(|b| b.is_ascii_alphanumeric()) {
            return Err(ConfigError(
                "[console] token (or WHEELCHAIR_CONSOLE_TOKEN): at least 16 letters or digits"
                    .into(),
            )
            .into());
        }
        Ok(Some(token))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn open() -> ConsoleConfig {
        ConsoleConfig {
            listen: "0.0.0.0:8080".into(),
            ..Default::default()
        }
    }

    #[test]
    fn the_fragment_parses_to_the_defaults_but_the_laser_offset() {
        // services/console/config.toml shows every key; the laser offset is the prototype's.
        let text = include_str!("../config.toml");
        let cfg: ConsoleConfig =
            wheelchair_runtime::config::parse_section(text, "console").unwrap();
        let expected = ConsoleConfig {
            laser_offset_x: 0.145,
            ..Default::default()
        };
        assert_eq!(cfg, expected);
    }

    #[test]
    fn validate_returns_the_port_or_names_the_key() {
        assert_eq!(ConsoleConfig::default().validate(), Ok(8080));
        let bad = |c: ConsoleConfig| c.validate().unwrap_err();
        assert!(bad(ConsoleConfig {
            robot_radius_m: f64::NAN,
            ..Default::default()
        })
        .starts_with("robot_radius_m"));
        let e = bad(ConsoleConfig {
            push_hz: 0.0,
            ..Default::default()
        });
        assert!(e.starts_with("push_hz = 0: "), "{e}");
        let e = bad(ConsoleConfig {
            max_connections: 0,
            ..Default::default()
        });
        assert!(e.starts_with("max_connections = 0: "), "{e}");
        let e = bad(ConsoleConfig {
            listen: "localhost".into(),
            ..Default::default()
        });
        assert!(
            e.starts_with("listen = \"localhost\": not an address:port"),
            "{e}"
        );
    }

    #[test]
    fn listen_overrides_the_config_only_when_given() {
        let c = ConsoleConfig::default().listening_on(Some("127.0.0.1:9000"));
        assert_eq!(c.listen, "127.0.0.1:9000");
        let c = ConsoleConfig::default().listening_on(None);
        assert_eq!(c.listen, "127.0.0.1:8080");
    }

    #[test]
    fn loopback_needs_no_token() {
        let c = ConsoleConfig {
            token: "short".into(),
            ..Default::default()
        };
        assert_eq!(c.token(Some("x".into())).unwrap(), None);
    }

    #[test]
    fn the_environment_overrides_the_config_token() {
        let c = ConsoleConfig {
            token: "configtoken0123456789".into(),
            ..open()
        };
        let env = "environmenttoken0123".to_string();
        assert_eq!(c.token(Some(env.clone())).unwrap(), Some(env));
        assert_eq!(
            c.token(Some(String::new())).unwrap(),
            Some("configtoken0123456789".into())
        );
        assert_eq!(c.token(None).unwrap(), Some("configtoken0123456789".into()));
    }

    #[test]
    fn without_one_a_fresh_token_is_drawn() {
        let t = open().token(None).unwrap().unwrap();
        assert!(
            t.len() >= 16 && t.bytes().all(|b| b.is_ascii_alphanumeric()),
            "{t}"
        );
    }

    #[test]
    fn weak_tokens_are_a_config_error() {
        for t in ["short", "sixteen-chars-but-dashes"] {
            let e = open().token(Some(t.into())).unwrap_err();
            assert!(e.is::<ConfigError>(), "{t}: {e}");
            assert!(e.to_string().contains("at least 16 letters or digits"));
        }
    }

    #[test]
    fn scan_long_press_and_keys_are_bounded() {
        let bad = |c: ConsoleConfig| c.validate().unwrap_err();
        for s in [0.0, 0.5, 10.0] {
            let c = ConsoleConfig {
                scan_interval_s: s,
                ..Default::default()
            };
            assert!(c.validate().is_ok(), "{s}");
        }
        for s in [0.2, 11.0, -1.0, f64::NAN] {
            let e = bad(ConsoleConfig {
                scan_interval_s: s,
                ..Default::default()
            });
            assert!(e.starts_with(&format!("scan_interval_s = {s}: ")), "{e}");
        }
        let e = bad(ConsoleConfig {
            long_press_s: 0.1,
            ..Default::default()
        });
        assert!(
            e.starts_with("long_press_s = 0.1: must be in [0.3, 5]"),
            "{e}"
        );
        for k in ["", " ", "Shift+A", "a-very-long-key-name-of-no-keyboard"] {
            let e = bad(ConsoleConfig {
                select_key: k.into(),
                ..Default::default()
            });
            assert!(e.starts_with(&format!("select_key = {k:?}: ")), "{e}");
        }
        let e = bad(ConsoleConfig {
            step_key: "enter".into(),
            ..Default::default()
        });
        assert!(e.contains("one key cannot step and select"), "{e}");
        let ok = ConsoleConfig {
            step_key: "F1".into(),
            select_key: "2".into(),
            ..Default::default()
        };
        assert!(ok.validate().is_ok());
    }

    #[test]
    fn the_places_file_is_relative_to_the_config_and_read_at_load() {
        let dir = std::env::temp_dir().join(format!("console-places-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        std::fs::write(
            dir.join("home.places.yaml"),
            "kitchen: [1.0, 3.5]\nstudy: [2, 0]\n",
        )
        .unwrap();
        std::fs::write(dir.join("broken.places.yaml"), "kitchen: [1.0]\n").unwrap();
        let config = dir.join("robot.toml");
        let none = ConsoleConfig::default();
        assert_eq!(none.places_path(Some(&config)), None);
        assert!(none.load_places(Some(&config)).unwrap().is_empty());
        let c = ConsoleConfig {
            places: "home.places.yaml".into(),
            ..Default::default()
        };
        assert_eq!(
            c.places_path(Some(&config)),
            Some(dir.join("home.places.yaml"))
        );
        assert_eq!(
            c.load_places(Some(&config)).unwrap().names(),
            ["kitchen", "study"]
        );
        // A bad or missing file names the key and the file.
        for (name, why) in [
            ("broken.places.yaml", "expected [x, y]"),
            ("gone.yaml", "gone.yaml"),
        ] {
            let c = ConsoleConfig {
                places: name.into(),
                ..Default::default()
            };
            let e = c.load_places(Some(&config)).unwrap_err();
            assert!(
                e.starts_with(&format!(
                    "places = {name:?}: places file {}",
                    dir.join(name).display()
                )),
                "{e}"
            );
            assert!(e.contains(why), "{e}");
        }
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
