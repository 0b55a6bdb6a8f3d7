//! Exit codes for service binaries: 0 success, 2 usage or configuration error, 1 anything else.
//! The error goes to stderr as one line naming what was wrong.

use crate::config::ConfigError;
use std::process::ExitCode;

/// Marks an error as bad input from the user (exit code 2), like a config error.
#[derive(Debug, thiserror::Error)]
#[error("{0}")]
pub struct UsageError(pub String);

/// Maps a `main` result to the process exit code, printing the error chain on one line.
pub fn exit_code(program: &str, result: anyhow::Result<()>) -> ExitCode {
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("{program}: error: {e:#}");
            let usage = e
                .chain()
                .any(|c| c.is::<ConfigError>() || c.is::<UsageError>());
            ExitCode::from(if usage { 2 } else { 1 })
        }
    }
}
