//! The `[console]` configuration section, and the token that opens the console to other
//! machines.

use serde::Deserialize;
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
}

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
        }
    }
}

impl ConsoleConfig {
    /// The listening port (`listen` must be an `address:port`), or what is wrong with a key.
    pub fn validate(&self) -> Result<u16, String> {
        if !(self.push_hz.is_finite() && self.push_hz > 0.0 && self.push_hz <= 100.0) {
            return Err(format!("push_hz = {}: must be in (0, 100]", self.push_hz));
        }
        if !(1..=1024).contains(&self.max_connections) {
            return Err(format!(
                "max_connections = {}: must be in 1..=1024",
                self.max_connections
            ));
        }
        let addr: std::net::SocketAddr = self
            .listen
            .parse()
            .map_err(|e| format!("listen = {:?}: not an address:port ({e})", self.listen))?;
        Ok(addr.port())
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
}
