//! `wheelchair-console`: serves the rider's console page and wires it to the topics.
//! The IPC loop runs on the main thread; the HTTP server runs on its own threads and talks to
//! the loop only through [`Hub`]: the loop posts snapshots and the map image, the HTTP side
//! posts the two things a page may ask for, a goal and a stop.

use clap::{Parser, Subcommand};
use serde::Deserialize;
use shared_types::map::{GridMap, MapError};
use shared_types::msg::{Goal, StopRequest};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::io::Read;
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;
use wheelchair_console::guard::{ConnectionLimit, Guard, Refusal, RequestHeaders};
use wheelchair_console::{check_goal, grid_png, parse_goal, parse_stop, ConsoleState};
use wheelchair_runtime::{config, Cycle, Flow, Runtime};

const PAGE: &str = include_str!("page.html");
const SERVICES: [&str; 7] = [
    "world",
    "sensor",
    "mapper",
    "localizer",
    "planner",
    "controller",
    "actuator",
];

#[derive(Parser)]
#[command(
    name = "wheelchair-console",
    about = "The rider's live map console (a web page on localhost)"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Serve the console.
    Run {
        /// Robot or simulation config (section [console]).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Address to listen on; overrides the config (default 127.0.0.1:8080, localhost only).
        #[arg(long)]
        listen: Option<String>,
    },
    /// Check the [console] section of a config file and exit (0 ok, 2 bad).
    CheckConfig {
        #[arg(long)]
        config: PathBuf,
    },
}

/// The `[console]` section.
#[derive(Deserialize, Debug, Clone)]
#[serde(default, deny_unknown_fields)]
struct ConsoleConfig {
    /// Address the page is served on. Default "127.0.0.1:8080" (localhost only).
    listen: String,
    /// Snapshots pushed to the page per second. Default 5.
    push_hz: f64,
    /// Laser position ahead of the axle centre, m, to draw the scan. Default 0.0.
    laser_offset_x: f64,
    /// How long to wait for the planner's answer to a goal, s. Default 2.0.
    goal_reply_timeout_s: f64,
    /// Host names the console answers to besides `localhost` and IP addresses (the chair's
    /// name on the network the page is opened from). Default none.
    allowed_hosts: Vec<String>,
    /// Requests in flight at most, open event streams included (503 beyond). Default 32.
    max_connections: usize,
    /// The token requests from other machines must carry (`Authorization: Bearer`, or
    /// `?token=` in the page's address). Default "": a fresh one at each start, logged, when
    /// `listen` is not a loopback address; `WHEELCHAIR_CONSOLE_TOKEN` in the environment
    /// overrides. Requests from this machine need none.
    token: String,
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

type Reply = mpsc::Sender<(u16, String)>;

enum Request {
    Goal(f64, f64, Reply),
    Stop(bool, Reply),
}

#[derive(Default)]
struct HubState {
    snapshot: String,
    seq: u64,
    map_png: Arc<Vec<u8>>,
    requests: Vec<Request>,
}

/// What the IPC loop and the HTTP threads share.
#[derive(Default)]
struct Hub {
    state: Mutex<HubState>,
    changed: Condvar,
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    wheelchair_runtime::exit_code("wheelchair-console", run(cli.cmd))
}

fn run(cmd: Cmd) -> anyhow::Result<()> {
    match cmd {
        Cmd::CheckConfig { config: path } => {
            let c: ConsoleConfig = config::load_section(Some(&path), "console")?;
            c.validate().map_err(|e| {
                config::ConfigError(format!("config {}: [console] {e}", path.display()))
            })?;
            Ok(())
        }
        Cmd::Run {
            config: path,
            listen,
        } => {
            let mut cfg: ConsoleConfig = config::load_section(path.as_deref(), "console")?;
            if let Some(l) = listen {
                cfg.listen = l;
            }
            cfg.validate().map_err(|e| {
                let file = path
                    .as_ref()
                    .map_or("built-in defaults".into(), |p| p.display().to_string());
                config::ConfigError(format!("config {file}: [console] {e}"))
            })?;
            serve(cfg)
        }
    }
}

impl ConsoleConfig {
    /// The listening port (`listen` must be an `address:port`), or what is wrong with a key.
    fn validate(&self) -> Result<u16, String> {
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
}

fn serve(cfg: ConsoleConfig) -> anyhow::Result<()> {
    let rt = Runtime::new("console")?;
    let server = tiny_http::Server::http(&cfg.listen).map_err(|e| {
        wheelchair_runtime::UsageError(format!("cannot listen on {}: {e}", cfg.listen))
    })?;
    tracing::info!("console at http://{}/", cfg.listen);
    let hub = Arc::new(Hub::default());
    let limit = ConnectionLimit::new(cfg.max_connections);
    {
        let hub = hub.clone();
        let mut guard = Guard::new(
            cfg.validate().map_err(anyhow::Error::msg)?,
            &cfg.allowed_hosts,
        );
        if let Some(token) = console_token(&cfg)? {
            guard = guard.with_token(&token);
        }
        let limit = limit.clone();
        std::thread::spawn(move || {
            for req in server.incoming_requests() {
                match limit.enter() {
                    Ok(slot) => {
                        let (hub, guard) = (hub.clone(), guard.clone());
                        std::thread::spawn(move || {
                            handle(req, &hub, &guard);
                            drop(slot);
                        });
                    }
                    Err(e) => refuse(req, &e),
                }
            }
        });
    }

    let grid = rt.subscriber(&topics::GRID)?;
    let pose = rt.subscriber(&topics::POSE)?;
    let scan = rt.subscriber(&topics::SCAN)?;
    let path = rt.subscriber(&topics::PATH)?;
    let health: Vec<_> = SERVICES
        .iter()
        .map(|s| rt.subscriber(&topics::health(s)))
        .collect::<Result<_, _>>()?;
    let latency: Vec<_> = SERVICES
        .iter()
        .map(|s| rt.subscriber(&topics::latency(s)))
        .collect::<Result<_, _>>()?;
    let goal_out = rt.publisher(&topics::GOAL)?;
    let stop_out = rt.publisher(&topics::STOP)?;

    let mut state = ConsoleState::default();
    let mut pending: Option<(u64, u64, Reply)> = None; // goal id, deadline, reply
    let push_every_ns = (1e9 / cfg.push_hz) as u64;
    let mut last_push = 0u64;
    let reply_timeout_ns = (cfg.goal_reply_timeout_s * 1e9) as u64;
    let mut requests_seen = 0u64;
    rt.run(
        Cycle::every(Duration::from_millis(50)).input(&path, None).input(&grid, None),
        |_| {
            let now = monotonic_ns();
            if let Some(g) = grid.latest()? {
                // A malformed grid is logged and never drawn (the last good one stays).
                match GridMap::from_msg(&g) {
                    Ok(map) => {
                        if state.on_grid(map, g.version) {
                            let png = Arc::new(grid_png(state.map.as_ref().expect("just set")));
                            hub.state.lock().expect("hub").map_png = png;
                        }
                    }
                    // A blank start: nothing to draw yet.
                    Err(MapError::Empty) => {}
                    Err(e) => tracing::warn!(version = g.version, "{e}"),
                }
            }
            while let Some(p) = pose.take()? {
                state.on_pose(&p);
            }
            if let Some(s) = scan.latest()? {
                state.on_scan(&s, cfg.laser_offset_x);
            }
            while let Some(p) = path.take()? {
                state.on_path(&p);
                if let Some((id, _, reply)) = &pending {
                    if p.goal_id == *id {
                        let status = p.status().name();
                        state.message = format!("planner: {status}");
                        let code = if status == "ok" { 200 } else { 422 };
                        let _ = reply.send((code, serde_json::json!({"status": status}).to_string()));
                        pending = None;
                    }
                }
            }
            for h in &health {
                while let Some(m) = h.take()? {
                    state.on_health(&m, now);
                }
            }
            for l in &latency {
                if let Some(m) = l.latest()? {
                    state.on_latency(&m);
                }
            }
            if let Some((_, deadline, reply)) = &pending {
                if now > *deadline {
                    let _ = reply.send((504, serde_json::json!({"status": "no_answer", "message": "the planner did not answer"}).to_string()));
                    state.message = "the planner did not answer".into();
                    pending = None;
                }
            }
            let requests = std::mem::take(&mut hub.state.lock().expect("hub").requests);
            for r in requests {
                requests_seen += 1;
                match r {
                    Request::Stop(stop, reply) => {
                        stop_out.send_copy(None, now, &StopRequest { stop: stop as u8, ..bytemuck::Zeroable::zeroed() })?;
                        state.stopped = stop;
                        state.message = if stop { "stopped by the rider".into() } else { "resumed".into() };
                        let _ = reply.send((200, serde_json::json!({"stopped": stop}).to_string()));
                    }
                    Request::Goal(x, y, reply) => match check_goal(state.map.as_ref(), x, y) {
                        Err(e) => {
                            state.message = format!("refused: {e}");
                            let _ = reply.send((422, serde_json::json!({"status": e.status(), "message": e.to_string()}).to_string()));
                        }
                        Ok(()) => {
                            let id = now;
                            goal_out.send_copy(None, now, &Goal { goal_id: id, x, y, ..bytemuck::Zeroable::zeroed() })?;
                            state.goal = Some((x, y));
                            state.message = format!("goal ({x:.2}, {y:.2}) sent");
                            if let Some((_, _, old)) = pending.take() {
                                let _ = old.send((409, serde_json::json!({"status": "superseded"}).to_string()));
                            }
                            pending = Some((id, now + reply_timeout_ns, reply));
                        }
                    },
                }
            }
            rt.set_counter(0, requests_seen);
            rt.set_counter(1, limit.open() as u64);
            if now - last_push >= push_every_ns {
                last_push = now;
                let snap = state.snapshot(now).to_string();
                let mut h = hub.state.lock().expect("hub");
                h.snapshot = snap;
                h.seq += 1;
                hub.changed.notify_all();
            }
            Ok(Flow::Continue)
        },
    )
}

fn json_response(code: u16, body: String) -> tiny_http::Response<std::io::Cursor<Vec<u8>>> {
    tiny_http::Response::from_string(body)
        .with_status_code(code)
        .with_header(header("Content-Type", "application/json"))
}

fn header(k: &str, v: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("static header")
}

/// The token requests from other machines need, when the console listens beyond loopback:
/// `WHEELCHAIR_CONSOLE_TOKEN`, else `[console] token`, else a fresh one, logged with the
/// address to open.
fn console_token(cfg: &ConsoleConfig) -> anyhow::Result<Option<String>> {
    let addr: std::net::SocketAddr = cfg.listen.parse()?;
    if addr.ip().is_loopback() {
        return Ok(None);
    }
    let token = match std::env::var("WHEELCHAIR_CONSOLE_TOKEN") {
        Ok(t) if !t.is_empty() => t,
        _ if !cfg.token.is_empty() => cfg.token.clone(),
        _ => {
            let t = wheelchair_console::guard::new_token().map_err(|e| {
                anyhow::anyhow!("cannot draw a console token from /dev/urandom: {e}")
            })?;
            tracing::warn!(
                "console open to the network on {}: open http://<this machine>:{}/?token={t} \
                 (requests from other machines need this token)",
                cfg.listen,
                addr.port()
            );
            t
        }
    };
    if token.len() < 16 || !token.bytes().all(|b| b.is_ascii_alphanumeric()) {
        return Err(config::ConfigError(
            "[console] token (or WHEELCHAIR_CONSOLE_TOKEN): at least 16 letters or digits".into(),
        )
        .into());
    }
    Ok(Some(token))
}

/// Answers a request the guard refused, and logs why.
fn refuse(req: tiny_http::Request, e: &Refusal) {
    tracing::warn!(url = req.url(), "http request refused: {e}");
    let body = serde_json::json!({"status": e.status(), "message": e.to_string()}).to_string();
    if let Err(e) = req.respond(json_response(e.code(), body)) {
        tracing::debug!("http: {e}");
    }
}

fn handle(mut req: tiny_http::Request, hub: &Hub, guard: &Guard) {
    use tiny_http::Method;
    let url = req.url().split('?').next().unwrap_or("").to_string();
    let method = req.method().clone();
    let value = |name: &'static str| {
        req.headers()
            .iter()
            .find(|h| h.field.equiv(name))
            .map(|h| h.value.as_str().to_string())
    };
    let (host, origin, content_type) = (value("Host"), value("Origin"), value("Content-Type"));
    let authorization = value("Authorization");
    let query = req.url().split_once('?').map(|(_, q)| q.to_string());
    let headers = RequestHeaders {
        host: host.as_deref(),
        origin: origin.as_deref(),
        content_type: content_type.as_deref(),
        authorization: authorization.as_deref(),
        query: query.as_deref(),
        local: req.remote_addr().is_some_and(|a| a.ip().is_loopback()),
    };
    if let Err(e) = guard.check(method == Method::Post, headers) {
        return refuse(req, &e);
    }
    let result = match (method, url.as_str()) {
        (Method::Get, "/") => req.respond(
            tiny_http::Response::from_string(PAGE)
                .with_header(header("Content-Type", "text/html; charset=utf-8")),
        ),
        (Method::Get, "/map.png") => {
            let png = hub.state.lock().expect("hub").map_png.clone();
            req.respond(
                tiny_http::Response::from_data(png.as_ref().clone())
                    .with_header(header("Content-Type", "image/png"))
                    .with_header(header("Cache-Control", "no-store")),
            )
        }
        (Method::Get, "/events") => stream_events(req, hub),
        (Method::Post, "/goal") | (Method::Post, "/stop") => {
            let mut body = String::new();
            let _ = req.as_reader().take(4096).read_to_string(&mut body);
            let (tx, rx) = mpsc::channel();
            let parsed = if url == "/goal" {
                parse_goal(&body).map(|(x, y)| Request::Goal(x, y, tx))
            } else {
                parse_stop(&body).map(|s| Request::Stop(s, tx))
            };
            match parsed {
                Err(e) => req.respond(json_response(
                    400,
                    serde_json::json!({"status": e.status(), "message": e.to_string()}).to_string(),
                )),
                Ok(r) => {
                    hub.state.lock().expect("hub").requests.push(r);
                    let (code, body) = rx
                        .recv_timeout(Duration::from_secs(5))
                        .unwrap_or((504, serde_json::json!({"status": "no_answer", "message": "the console loop did not answer"}).to_string()));
                    req.respond(json_response(code, body))
                }
            }
        }
        (_, "/" | "/map.png" | "/events" | "/goal" | "/stop") => req.respond(json_response(
            405,
            "{\"status\":\"method_not_allowed\"}".into(),
        )),
        _ => req.respond(json_response(404, "{\"status\":\"not_found\"}".into())),
    };
    if let Err(e) = result {
        tracing::debug!("http: {e}");
    }
}

/// Streams snapshots as server-sent events on the raw connection, one `data:` line per
/// snapshot, flushed at once (a buffered response would hold small snapshots back for seconds
/// and notice a closed page only when its buffer filled), with a comment line every 15 s of
/// silence so proxies and browsers keep the connection. Returns when the page has gone.
fn stream_events(req: tiny_http::Request, hub: &Hub) -> std::io::Result<()> {
    use std::io::Write;
    let mut w = req.into_writer();
    w.write_all(
        b"HTTP/1.1 200 OK\r\nContent-Type: text/event-stream\r\nCache-Control: no-store\r\n\
          Connection: close\r\n\r\n",
    )?;
    w.flush()?;
    let mut seq = 0u64;
    loop {
        let event = {
            let guard = hub.state.lock().expect("hub");
            let (guard, timeout) = hub
                .changed
                .wait_timeout_while(guard, Duration::from_secs(15), |s| s.seq == seq)
                .expect("hub");
            if timeout.timed_out() {
                b": keep-alive\n\n".to_vec()
            } else {
                seq = guard.seq;
                format!("data: {}\n\n", guard.snapshot).into_bytes()
            }
        };
        w.write_all(&event)?;
        w.flush()?;
    }
}
