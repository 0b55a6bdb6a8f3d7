//! The command line every service shares: `run [--config F]` and `check-config --config F`, and
//! the config loading both of them use (parse the service's section, then validate it), so that
//! a bad value gives the same one-line error, naming the file and the key, whichever command
//! reads it.
//!
//! A service's `Cli` flattens [`ServiceCmd`] into its own subcommand enum and adds its offline
//! tools beside it:
//!
//! ```
//! use clap::{Parser, Subcommand};
//! use wheelchair_runtime::cli::ServiceCmd;
//!
//! #[derive(Parser)]
//! struct Cli {
//!     #[command(subcommand)]
//!     cmd: Cmd,
//! }
//!
//! #[derive(Subcommand)]
//! enum Cmd {
//!     #[command(flatten)]
//!     Service(ServiceCmd),
//!     /// An offline tool of this service.
//!     Design,
//! }
//!
//! let cli = Cli::parse_from(["svc", "check-config", "--config", "robot.toml"]);
//! assert!(matches!(cli.cmd, Cmd::Service(ServiceCmd::CheckConfig { .. })));
//! ```

use crate::config::{load_section, ConfigError};
use serde::de::DeserializeOwned;
use std::fmt::Display;
use std::path::{Path, PathBuf};

/// The two subcommands of every service binary.
#[derive(Debug, Clone, PartialEq, Eq, clap::Subcommand)]
pub enum ServiceCmd {
    /// Run the service on the pipeline's topics (inputs and outputs: see the command's about).
    Run {
        /// Config file with the service's section (default: built-in defaults).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Check a config file: exit 0 with one line, or 2 with one line naming the file and key.
    CheckConfig {
        /// Config file to check.
        #[arg(long)]
        config: PathBuf,
    },
}

/// How a config is named in errors: its path, or `<defaults>` when none was given.
pub fn config_name(path: Option<&Path>) -> String {
    path.map_or("<defaults>".to_string(), |p| p.display().to_string())
}

/// Reads section `section` of the config at `path` (defaults without a file) and checks it with
/// `validate`; a failure of either is a [`ConfigError`] (exit code 2) that names the file, the
/// section and what `validate` said.
pub fn load_checked<T, E>(
    path: Option<&Path>,
    section: &str,
    validate: impl FnOnce(&T) -> Result<(), E>,
) -> Result<T, ConfigError>
where
    T: DeserializeOwned + Default,
    E: Display,
{
    let cfg: T = load_section(path, section)?;
    validate(&cfg)
        .map_err(|e| ConfigError(format!("config {}: [{section}] {e}", config_name(path))))?;
    Ok(cfg)
}

/// The line `check-config` prints on success: `<file>: [<section>] ok (<summary>)`.
pub fn check_ok_line(path: &Path, section: &str, summary: &str) -> String {
    if summary.is_empty() {
        format!("{}: [{section}] ok", path.display())
    } else {
        format!("{}: [{section}] ok ({summary})", path.display())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::{Parser, Subcommand};
    use std::io::Write;

    #[derive(Parser)]
    struct Cli {
        #[command(subcommand)]
        cmd: Cmd,
    }

    #[derive(Subcommand)]
    enum Cmd {
        #[command(flatten)]
        Service(ServiceCmd),
        Extra,
    }

    #[derive(Debug, Default, serde::Deserialize)]
    #[serde(default, deny_unknown_fields)]
    struct Section {
        rate_hz: f64,
    }

    #[test]
    fn flattened_commands_parse_beside_the_service_own() {
        let c = Cli::try_parse_from(["svc", "run"]).unwrap();
        assert!(matches!(
            c.cmd,
            Cmd::Service(ServiceCmd::Run { config: None })
        ));
        let c = Cli::try_parse_from(["svc", "run", "--config", "a.toml"]).unwrap();
        assert!(
            matches!(c.cmd, Cmd::Service(ServiceCmd::Run { config: Some(ref p) }) if p == Path::new("a.toml"))
        );
        assert!(matches!(
            Cli::try_parse_from(["svc", "extra"]).unwrap().cmd,
            Cmd::Extra
        ));
        // check-config without --config is a usage error, not a check of the defaults.
        assert!(Cli::try_parse_from(["svc", "check-config"]).is_err());
    }

    #[test]
    fn a_value_the_validator_refuses_names_file_and_section() {
        let mut f = tempfile::NamedTempFile::new().unwrap();
        writeln!(f, "[svc]\nrate_hz = -1.0").unwrap();
        let err = load_checked::<Section, String>(Some(f.path()), "svc", |s| {
            if s.rate_hz > 0.0 {
                Ok(())
            } else {
                Err(format!("rate_hz = {}: must be > 0", s.rate_hz))
            }
        })
        .unwrap_err()
        .to_string();
        assert!(err.contains(&f.path().display().to_string()), "{err}");
        assert!(err.contains("[svc] rate_hz = -1: must be > 0"), "{err}");
    }

    #[test]
    fn defaults_are_validated_too_and_named_as_defaults() {
        let err = load_checked::<Section, &str>(None, "svc", |_| Err("rate_hz = 0: must be > 0"))
            .unwrap_err()
            .to_string();
        assert_eq!(err, "config <defaults>: [svc] rate_hz = 0: must be > 0");
        let ok = load_checked::<Section, &str>(None, "svc", |_| Ok(())).unwrap();
        assert_eq!(ok.rate_hz, 0.0);
    }

    #[test]
    fn check_line_has_file_section_and_summary() {
        assert_eq!(
            check_ok_line(Path::new("r.toml"), "svc", "10 Hz"),
            "r.toml: [svc] ok (10 Hz)"
        );
        assert_eq!(
            check_ok_line(Path::new("r.toml"), "svc", ""),
            "r.toml: [svc] ok"
        );
    }
}
