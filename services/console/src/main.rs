//! `wheelchair-console`: serves the rider's console page and wires it to the topics. Thin
//! wiring; the config, the HTTP side, the hub between them and the loop live in the library
//! (see its crate doc).

use clap::{Parser, Subcommand};
use shared_types::places::Places;
use std::path::Path;
use std::process::ExitCode;
use wheelchair_console::config::ConsoleConfig;
use wheelchair_console::service::serve;
use wheelchair_runtime::cli::{check_ok_line, load_checked, ServiceCmd};

const SECTION: &str = "console";

#[derive(Parser)]
#[command(
    name = "wheelchair-console",
    about = "The rider's live map console (a web page on localhost)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
    /// For `run`: address to listen on; overrides the config (default 127.0.0.1:8080,
    /// localhost only).
    #[arg(long, global = true)]
    listen: Option<String>,
}

#[derive(Subcommand)]
enum Cmd {
    #[command(flatten)]
    Service(ServiceCmd),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    wheelchair_runtime::exit_code("wheelchair-console", run(cli))
}

fn run(cli: Cli) -> anyhow::Result<()> {
    match cli.cmd {
        Cmd::Service(ServiceCmd::CheckConfig { config }) => {
            let (cfg, places) = load(Some(&config), None)?;
            let summary = match places.len() {
                0 => format!("listen {}", cfg.listen),
                n => format!("listen {}, {n} places", cfg.listen),
            };
            println!("{}", check_ok_line(&config, SECTION, &summary));
            Ok(())
        }
        Cmd::Service(ServiceCmd::Run { config }) => {
            let (cfg, places) = load(config.as_deref(), cli.listen.as_deref())?;
            serve(cfg, places)
        }
    }
}

/// The `[console]` section of `path` (defaults without one) listening on `listen` when given,
/// every key checked, and the places its `places` file names (read once, here).
fn load(path: Option<&Path>, listen: Option<&str>) -> anyhow::Result<(ConsoleConfig, Places)> {
    let mut places = Places::default();
    let cfg = load_checked(path, SECTION, |c: &ConsoleConfig| {
        c.clone().listening_on(listen).validate()?;
        places = c.load_places(path)?;
        Ok::<(), String>(())
    })?;
    Ok((cfg.listening_on(listen), places))
}
