//! Configuration: one TOML file per robot (or simulation), one section per service.
//!
//! A service's section deserializes into its own serde struct, declared with
//! `#[serde(default, deny_unknown_fields)]`, so every key has a documented default and an unknown
//! (mistyped) key is an error naming the file and the key rather than being silently ignored.

use serde::de::DeserializeOwned;
use std::path::{Path, PathBuf};

/// A configuration problem: the message names the file, section and key.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct ConfigError(pub String);

/// Reads section `section` of the TOML file at `path` into `T`. No file, or no such section,
/// gives `T::default()`. A dotted section (`sensor.sim`) selects a nested table.
pub fn load_section<T: DeserializeOwned + Default>(
    path: Option<&Path>,
    section: &str,
) -> Result<T, ConfigError> {
    let Some(path) = path else {
        return Ok(T::default());
    };
    let text = std::fs::read_to_string(path)
        .map_err(|e| ConfigError(format!("config {}: {e}", path.display())))?;
    parse_section(&text, section)
        .map_err(|e| ConfigError(format!("config {}: {}", path.display(), e.0)))
}

/// [`load_section`] on text already read (for tests and the supervisor).
pub fn parse_section<T: DeserializeOwned + Default>(
    text: &str,
    section: &str,
) -> Result<T, ConfigError> {
    let root: toml::Table = text.parse().map_err(|e: toml::de::Error| {
        ConfigError(format!("not valid TOML: {}", one_line(&e.to_string())))
    })?;
    let mut value = toml::Value::Table(root);
    for part in section.split('.') {
        match value.get(part) {
            Some(v) => value = v.clone(),
            None => return Ok(T::default()),
        }
    }
    T::deserialize(value)
        .map_err(|e| ConfigError(format!("section [{section}]: {}", one_line(&e.to_string()))))
}

/// Resolves `p` relative to the directory of the config file (absolute paths stay as they are;
/// with no config file, relative to the working directory).
pub fn resolve(config_path: Option<&Path>, p: impl AsRef<Path>) -> PathBuf {
    let p = p.as_ref();
    if p.is_absolute() {
        return p.to_owned();
    }
    match config_path.and_then(|c| c.parent()) {
        Some(dir) if !dir.as_os_str().is_empty() => dir.join(p),
        _ => p.to_owned(),
    }
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize, PartialEq)]
    #[serde(default, deny_unknown_fields)]
    struct Demo {
        /// Rate, Hz.
        rate_hz: f64,
        name: String,
    }
    impl Default for Demo {
        fn default() -> Self {
            Self {
                rate_hz: 2.0,
                name: "x".into(),
            }
        }
    }

    #[test]
    fn missing_section_and_missing_keys_take_defaults() {
        let d: Demo = parse_section("[other]\na = 1\n", "demo").unwrap();
        assert_eq!(d, Demo::default());
        let d: Demo = parse_section("[demo]\nrate_hz = 5.0\n", "demo").unwrap();
        assert_eq!(d.rate_hz, 5.0);
        assert_eq!(d.name, "x");
        let d: Demo = parse_section("[sensor.demo]\nname = \"y\"\n", "sensor.demo").unwrap();
        assert_eq!(d.name, "y");
    }

    #[test]
    fn unknown_keys_and_bad_values_name_the_key() {
        let e = parse_section::<Demo>("[demo]\nrate_hx = 5.0\n", "demo")
            .unwrap_err()
            .0;
        assert!(e.contains("rate_hx") && e.contains("[demo]"), "{e}");
        let e = parse_section::<Demo>("[demo]\nrate_hz = \"fast\"\n", "demo")
            .unwrap_err()
            .0;
        assert!(e.contains("rate_hz") || e.contains("invalid type"), "{e}");
        let e = parse_section::<Demo>("[demo\n", "demo").unwrap_err().0;
        assert!(e.contains("TOML"), "{e}");
    }

    #[test]
    fn file_errors_name_the_file() {
        let e = load_section::<Demo>(Some(Path::new("/nonexistent/robot.toml")), "demo")
            .unwrap_err()
            .0;
        assert!(e.contains("/nonexistent/robot.toml"), "{e}");
        let d: Demo = load_section(None, "demo").unwrap();
        assert_eq!(d, Demo::default());
    }

    #[test]
    fn relative_paths_resolve_against_the_config_directory() {
        assert_eq!(
            resolve(Some(Path::new("/etc/wc/robot.toml")), "map.yaml"),
            PathBuf::from("/etc/wc/map.yaml")
        );
        assert_eq!(
            resolve(Some(Path::new("/etc/wc/robot.toml")), "/m.yaml"),
            PathBuf::from("/m.yaml")
        );
        assert_eq!(resolve(None, "m.yaml"), PathBuf::from("m.yaml"));
    }
}
