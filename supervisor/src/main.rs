//! `wheelchair`: start and supervise the pipeline (`up`), read its status, restart or swap a
//! service, send a goal. Thin wiring around the `wheelchair` library; see its crate docs.

mod client;
mod mission;
mod sim;
mod up;

use clap::{Parser, Subcommand};
use std::path::PathBuf;
use std::process::ExitCode;

#[derive(Parser)]
#[command(
    name = "wheelchair",
    about = "Supervisor and command line of the wheelchair navigation pipeline",
    long_about = "Supervisor and command line of the wheelchair navigation pipeline.\n\n\
        Every command works in the namespace named by WHEELCHAIR_NS (default `wheelchair`).\n\
        Exit status: 0 success, 2 bad input or config (one line on stderr), 1 anything else."
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Run the whole mission in simulation: the world and the six services under the
    /// supervisor, wait until the localizer tracks, send the goal, show progress, and end
    /// when the goal is reached or at the timeout. Prints the mission report (JSON).
    ///
    /// With no options it uses the embedded default world (a small flat) with its start and
    /// goal. Exit 0 when the goal was reached without a collision.
    Sim(sim::SimArgs),
    /// Start every service of the config's [launch] section and supervise them until SIGTERM.
    ///
    /// Checks the whole config first (the [launch] section here, every service's section with
    /// `wheelchair-<svc> check-config`), then starts the binaries found next to this one in
    /// dependency order (world, actuator, sensor, mapper, localizer, planner, controller,
    /// console),
    /// each once the previous one publishes Health. Restarts a service that exits or hangs
    /// (no Health for 1 s) with a doubling delay and a cap; on SIGTERM/SIGINT stops the
    /// controller, then the actuator, then the rest. Under systemd (NOTIFY_SOCKET) it sends
    /// READY=1, WATCHDOG=1 while the pipeline is healthy, STATUS= and STOPPING=1.
    Up {
        /// The robot or simulation config (TOML with a [launch] section).
        #[arg(long, value_name = "FILE")]
        config: PathBuf,
        /// Use another backend for one service, e.g. `sensor=sim` or `sensor=replay:run.log`
        /// (repeatable; relative paths are relative to the working directory).
        #[arg(long, value_name = "SERVICE=BACKEND[:ARG]")]
        replace: Vec<String>,
    },
    /// Print one row per service: pid, backend, state, restarts, uptime, cycle rate, age of
    /// its last output. Exit 1 when no supervisor is running.
    Status {
        /// Print JSON (for scripts and tests) instead of a table.
        #[arg(long)]
        json: bool,
        /// How long to wait for the supervisor's status, seconds.
        #[arg(long, default_value_t = 2.0, value_name = "S")]
        timeout_s: f64,
    },
    /// Restart one service, optionally with another backend (the others keep running).
    ///
    /// Waits until the supervisor has restarted it and it is healthy again.
    Restart {
        /// world, actuator, sensor, mapper, localizer, planner, controller or console.
        service: String,
        /// New backend: sensor urg[:DEV] | sim | replay:LOG; actuator serial[:DEV] | sim.
        #[arg(long, value_name = "NAME[:ARG]")]
        backend: Option<String>,
        /// How long to wait for the service to be healthy again, seconds.
        #[arg(long, default_value_t = 10.0, value_name = "S")]
        timeout_s: f64,
    },
    /// Trace latency for a while: per service its cycle rate, and per hop the transport
    /// p50/p99 of each input, the processing p50/p99 and the end-to-end age p99 of each output
    /// (from the services' Health and LatencyReport messages).
    ///
    /// `--chrome OUT.json` also writes a Chrome trace (open it in Perfetto) with one track
    /// per service and a slice per pipeline message from its sensor time to its send time.
    Trace {
        /// How long to listen, seconds.
        #[arg(long, default_value_t = 5.0, value_name = "N")]
        seconds: f64,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
        /// Write a Chrome trace file here.
        #[arg(long, value_name = "OUT.json")]
        chrome: Option<PathBuf>,
    },
    /// Send the chair to a named place or to (X, Y) in the map frame, metres, optionally ending
    /// at heading THETA (radians), and print the planner's answer.
    ///
    /// `wheelchair goal kitchen` looks the name up in the places file (`--places FILE`, else
    /// $WHEELCHAIR_PLACES); an unknown name is refused with the list of places (exit 2). NaN,
    /// infinities and malformed numbers are refused (exit 2). Exit 1 when no planner answers
    /// within the wait or the planner finds no path.
    Goal {
        /// A place's name, or X in the map frame, metres.
        #[arg(allow_hyphen_values = true, value_name = "PLACE | X")]
        x: String,
        /// Y in the map frame, metres (none with a place's name).
        #[arg(allow_hyphen_values = true)]
        y: Option<String>,
        /// Final heading, radians (counter-clockwise from the map's x axis).
        #[arg(allow_hyphen_values = true)]
        theta: Option<String>,
        /// The places file (YAML: `name: [x, y]` or `name: [x, y, theta]`); default
        /// $WHEELCHAIR_PLACES.
        #[arg(long, value_name = "FILE")]
        places: Option<PathBuf>,
        /// How long to wait for the planner's answer, seconds (a whole-building solve on the
        /// chair's board takes a few).
        #[arg(long, default_value_t = 15.0, value_name = "S")]
        wait_s: f64,
    },
    /// "I am here": tell the localizer where the chair is, at (X, Y) in the map frame, metres,
    /// heading THETA, radians. The localizer restarts around it and reports `global`
    /// (converging; the chair does not drive) until the scans confirm it, then `tracking`.
    ///
    /// Waits for the localizer to take it and says when it tracks. Exit 2 on malformed numbers,
    /// 1 when no localizer takes the pose within the wait.
    Pose {
        /// X in the map frame, metres.
        #[arg(allow_hyphen_values = true)]
        x: String,
        /// Y in the map frame, metres.
        #[arg(allow_hyphen_values = true)]
        y: String,
        /// Heading, radians (counter-clockwise from the map's x axis).
        #[arg(allow_hyphen_values = true)]
        theta: String,
        /// How far off the position may be, metres (one standard deviation).
        #[arg(long, default_value_t = wheelchair::hand_pose::DEFAULT_STD_XY_M, value_name = "M")]
        std_xy: f64,
        /// How far off the heading may be, radians (one standard deviation).
        #[arg(long, default_value_t = wheelchair::hand_pose::DEFAULT_STD_THETA_RAD, value_name = "RAD")]
        std_theta: f64,
        /// How long to wait for the localizer to take the pose and confirm it, seconds.
        #[arg(long, default_value_t = 10.0, value_name = "S")]
        wait_s: f64,
    },
    /// List the named places (`--places FILE`, else $WHEELCHAIR_PLACES), one per line: name,
    /// position and heading. Exit 2 when there is no places file or it is malformed.
    Places {
        /// The places file; default $WHEELCHAIR_PLACES.
        #[arg(long, value_name = "FILE")]
        places: Option<PathBuf>,
    },
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.cmd {
        Cmd::Sim(args) => match sim::run(args) {
            Ok(code) => return code,
            Err(e) => Err(e),
        },
        Cmd::Up { config, replace } => up::up(&config, &replace),
        Cmd::Status { json, timeout_s } => client::status(json, timeout_s),
        Cmd::Restart {
            service,
            backend,
            timeout_s,
        } => client::restart(&service, backend.as_deref(), timeout_s),
        Cmd::Trace {
            seconds,
            json,
            chrome,
        } => client::trace(seconds, json, chrome.as_deref()),
        Cmd::Goal {
            x,
            y,
            theta,
            places,
            wait_s,
        } => {
            let target: Vec<String> = [Some(x), y, theta].into_iter().flatten().collect();
            client::goal(&target, places.as_deref(), wait_s)
        }
        Cmd::Places { places } => client::places(places.as_deref()),
        Cmd::Pose {
            x,
            y,
            theta,
            std_xy,
            std_theta,
            wait_s,
        } => client::pose(&x, &y, &theta, std_xy, std_theta, wait_s),
    };
    wheelchair_runtime::exit_code("wheelchair", result)
}
