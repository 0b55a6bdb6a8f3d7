//! The HTTP side: the page, the map image, the event stream of snapshots, the rider's places
//! and switch settings, and the two posts
//! (`/goal`, `/stop`) handed to the loop through the [`Hub`]. Every request passes the
//! [`Guard`] first and holds a place of the [`ConnectionLimit`] while it is served.

use crate::guard::{ConnectionLimit, Guard, Refusal, RequestHeaders};
use crate::hub::{Hub, Reply, Request};
use crate::{parse_goal, parse_pose, parse_stop, GoalRefusal};
use std::io::Read;
use std::sync::{mpsc, Arc};
use std::time::Duration;
use tiny_http::Method;

/// The console page.
pub const PAGE: &str = include_str!("page.html");

/// How long a post waits for the loop's answer before it is answered 504.
pub const LOOP_REPLY_TIMEOUT: Duration = Duration::from_secs(5);

/// A comment line is sent on an event stream after this long without a snapshot, so proxies
/// and browsers keep the connection.
pub const KEEP_ALIVE: Duration = Duration::from_secs(15);

/// What a request asks for, by method and path (query string removed).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Route {
    /// `GET /`: the page.
    Page,
    /// `GET /map.png`: the map image.
    Map,
    /// `GET /events`: the stream of snapshots.
    Events,
    /// `GET /places`: the named places, `[{"name", "x", "y", "theta"}]`.
    Places,
    /// `GET /switch`: the switch settings the page scans with.
    Switch,
    /// `POST /goal`.
    Goal,
    /// `POST /stop`.
    Stop,
    /// `POST /pose`: "I am here".
    Pose,
    /// A known path with another method: 405.
    MethodNotAllowed,
    /// Anything else: 404.
    NotFound,
}

/// The route of `method` on `path`.
pub fn route(method: &Method, path: &str) -> Route {
    match (method, path) {
        (Method::Get, "/") => Route::Page,
        (Method::Get, "/map.png") => Route::Map,
        (Method::Get, "/events") => Route::Events,
        (Method::Get, "/places") => Route::Places,
        (Method::Get, "/switch") => Route::Switch,
        (Method::Post, "/goal") => Route::Goal,
        (Method::Post, "/stop") => Route::Stop,
        (Method::Post, "/pose") => Route::Pose,
        (_, "/" | "/map.png" | "/events" | "/places" | "/switch" | "/goal" | "/stop" | "/pose") => {
            Route::MethodNotAllowed
        }
        _ => Route::NotFound,
    }
}

/// The request for the loop that the post `body` on `route` (`Goal`, `Stop` or `Pose`) makes,
/// answered on `reply`, or why it is malformed.
pub fn post_request(route: Route, body: &str, reply: Reply) -> Result<Request, GoalRefusal> {
    match route {
        Route::Goal => parse_goal(body).map(|(x, y)| Request::Goal(x, y, reply)),
        Route::Pose => parse_pose(body).map(|(x, y, t)| Request::Pose(x, y, t, reply)),
        _ => parse_stop(body).map(|s| Request::Stop(s, reply)),
    }
}

/// The JSON body `{"status", "message"}` of a refusal.
pub fn refusal_body(status: &str, message: &str) -> String {
    serde_json::json!({"status": status, "message": message}).to_string()
}

/// Serves `server`'s requests on threads of their own until the server closes: one per
/// request while `limit` has a place, 503 beyond.
pub fn spawn_server(
    server: tiny_http::Server,
    hub: Arc<Hub>,
    guard: Guard,
    limit: ConnectionLimit,
) {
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

fn json_response(code: u16, body: String) -> tiny_http::Response<std::io::Cursor<Vec<u8>>> {
    tiny_http::Response::from_string(body)
        .with_status_code(code)
        .with_header(header("Content-Type", "application/json"))
}

fn header(k: &str, v: &str) -> tiny_http::Header {
    tiny_http::Header::from_bytes(k.as_bytes(), v.as_bytes()).expect("static header")
}

/// Answers a request the guard refused, and logs why.
fn refuse(req: tiny_http::Request, e: &Refusal) {
    tracing::warn!(url = req.url(), "http request refused: {e}");
    let body = refusal_body(e.status(), &e.to_string());
    if let Err(e) = req.respond(json_response(e.code(), body)) {
        tracing::debug!("http: {e}");
    }
}

/// Serves one request.
pub fn handle(mut req: tiny_http::Request, hub: &Hub, guard: &Guard) {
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
    let result = match route(&method, &url) {
        Route::Page => req.respond(
            tiny_http::Response::from_string(PAGE)
                .with_header(header("Content-Type", "text/html; charset=utf-8")),
        ),
        Route::Map => {
            let png = hub.map_png();
            req.respond(
                tiny_http::Response::from_data(png.as_ref().clone())
                    .with_header(header("Content-Type", "image/png"))
                    .with_header(header("Cache-Control", "no-store")),
            )
        }
        Route::Events => stream_events(req, hub),
        Route::Places => req.respond(json_response(200, hub.rider().places_json.clone())),
        Route::Switch => req.respond(json_response(200, hub.rider().switch_json.clone())),
        r @ (Route::Goal | Route::Stop | Route::Pose) => {
            let mut body = String::new();
            let _ = req.as_reader().take(4096).read_to_string(&mut body);
            let (tx, rx) = mpsc::channel();
            match post_request(r, &body, tx) {
                Err(e) => req.respond(json_response(400, refusal_body(e.status(), &e.to_string()))),
                Ok(r) => {
                    hub.post(r);
                    let (code, body) = rx.recv_timeout(LOOP_REPLY_TIMEOUT).unwrap_or((
                        504,
                        refusal_body("no_answer", "the console loop did not answer"),
                    ));
                    req.respond(json_response(code, body))
                }
            }
        }
        Route::MethodNotAllowed => req.respond(json_response(
            405,
            "{\"status\":\"method_not_allowed\"}".into(),
        )),
        Route::NotFound => req.respond(json_response(404, "{\"status\":\"not_found\"}".into())),
    };
    if let Err(e) = result {
        tracing::debug!("http: {e}");
    }
}

/// Streams snapshots as server-sent events on the raw connection, one `data:` line per
/// snapshot, flushed at once (a buffered response would hold small snapshots back for seconds
/// and notice a closed page only when its buffer filled), with a comment line every
/// [`KEEP_ALIVE`] of silence. Returns when the page has gone.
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
        let event = match hub.next_snapshot(seq, KEEP_ALIVE) {
            None => b": keep-alive\n\n".to_vec(),
            Some((n, snapshot)) => {
                seq = n;
                format!("data: {snapshot}\n\n").into_bytes()
            }
        };
        w.write_all(&event)?;
        w.flush()?;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::hub::RiderSetup;
    use std::io::Write;
    use std::net::TcpStream;

    #[test]
    fn routes_by_method_and_path() {
        assert_eq!(route(&Method::Get, "/"), Route::Page);
        assert_eq!(route(&Method::Get, "/map.png"), Route::Map);
        assert_eq!(route(&Method::Get, "/events"), Route::Events);
        assert_eq!(route(&Method::Get, "/places"), Route::Places);
        assert_eq!(route(&Method::Get, "/switch"), Route::Switch);
        assert_eq!(route(&Method::Post, "/places"), Route::MethodNotAllowed);
        assert_eq!(route(&Method::Post, "/goal"), Route::Goal);
        assert_eq!(route(&Method::Post, "/stop"), Route::Stop);
        assert_eq!(route(&Method::Post, "/pose"), Route::Pose);
        assert_eq!(route(&Method::Get, "/pose"), Route::MethodNotAllowed);
        assert_eq!(route(&Method::Get, "/goal"), Route::MethodNotAllowed);
        assert_eq!(route(&Method::Post, "/"), Route::MethodNotAllowed);
        assert_eq!(route(&Method::Delete, "/stop"), Route::MethodNotAllowed);
        assert_eq!(route(&Method::Get, "/index.html"), Route::NotFound);
        assert_eq!(route(&Method::Post, "/goal/"), Route::NotFound);
    }

    #[test]
    fn posts_become_requests_or_are_malformed() {
        let (tx, _rx) = mpsc::channel();
        let r = post_request(Route::Goal, r#"{"x": 1.5, "y": -2}"#, tx.clone()).unwrap();
        assert!(matches!(r, Request::Goal(x, y, _) if (x, y) == (1.5, -2.0)));
        let r = post_request(Route::Stop, r#"{"stop": false}"#, tx.clone()).unwrap();
        assert!(matches!(r, Request::Stop(false, _)));
        let e = post_request(Route::Stop, r#"{"x": 1, "y": 2}"#, tx).unwrap_err();
        assert_eq!(e.status(), "malformed");
    }

    /// A console HTTP side on a free port whose loop answers every request with `answer`.
    fn server(answer: (u16, &'static str)) -> u16 {
        server_with(answer, RiderSetup::default())
    }

    /// [`server`] offering `rider` to the page.
    fn server_with(answer: (u16, &'static str), rider: RiderSetup) -> u16 {
        let server = tiny_http::Server::http("127.0.0.1:0").unwrap();
        let port = server.server_addr().to_ip().unwrap().port();
        let hub = Arc::new(Hub::new(rider));
        spawn_server(
            server,
            hub.clone(),
            Guard::new(port, &[]),
            ConnectionLimit::new(4),
        );
        std::thread::spawn(move || loop {
            for r in hub.take_requests() {
                let (Request::Goal(_, _, reply)
                | Request::Stop(_, reply)
                | Request::Pose(_, _, _, reply)) = r;
                let _ = reply.send((answer.0, answer.1.to_string()));
            }
            std::thread::sleep(Duration::from_millis(5));
        });
        port
    }

    fn send(port: u16, head: &str, body: &str) -> (u16, String) {
        let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        write!(
            s,
            "{head}\r\nHost: 127.0.0.1:{port}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
            body.len()
        )
        .unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        let code = out.split_whitespace().nth(1).unwrap().parse().unwrap();
        (code, out.split("\r\n\r\n").nth(1).unwrap_or("").to_string())
    }

    #[test]
    fn the_page_and_the_status_codes() {
        let port = server((200, "{\"stopped\":true}"));
        let (code, body) = send(port, "GET /?token=x HTTP/1.1", "");
        assert_eq!(code, 200);
        assert_eq!(body, PAGE);
        assert_eq!(send(port, "GET /nowhere HTTP/1.1", "").0, 404);
        assert_eq!(send(port, "PUT /stop HTTP/1.1", "").0, 405);
        // The map before the first grid: an empty image.
        assert_eq!(
            send(port, "GET /map.png HTTP/1.1", ""),
            (200, String::new())
        );
    }

    #[test]
    fn posts_are_answered_by_the_loop_or_refused_as_malformed() {
        let port = server((200, "{\"stopped\":true}"));
        let json = "Content-Type: application/json";
        let (code, body) = send(
            port,
            &format!("POST /stop HTTP/1.1\r\n{json}"),
            r#"{"stop": true}"#,
        );
        assert_eq!((code, body.as_str()), (200, "{\"stopped\":true}"));
        let (code, body) = send(port, &format!("POST /goal HTTP/1.1\r\n{json}"), "[1, 2]");
        assert_eq!(code, 400, "{body}");
        assert!(body.contains("\"status\":\"malformed\""), "{body}");
        // The guard comes first: no JSON content type, 415.
        assert_eq!(
            send(port, "POST /stop HTTP/1.1", r#"{"stop": true}"#).0,
            415
        );
    }

    #[test]
    fn the_places_and_the_switch_settings_are_served_as_json() {
        let places = shared_types::places::Places::parse(
            std::path::Path::new("p.yaml"),
            "kitchen: [1.0, 3.5, 1.57]\nstudy: [-7.7, 0.1]\n",
        )
        .unwrap();
        let cfg = crate::config::ConsoleConfig {
            scan_interval_s: 0.0,
            ..Default::default()
        };
        let rider = RiderSetup {
            places_json: crate::rider::places_json(&places),
            switch_json: crate::rider::switch_json(&cfg),
        };
        let port = server_with((200, "{}"), rider);
        let (code, body) = send(port, "GET /places HTTP/1.1", "");
        assert_eq!(code, 200, "{body}");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(v[0]["name"], "kitchen");
        assert_eq!(
            v[1],
            serde_json::json!({"name": "study", "x": -7.7, "y": 0.1, "theta": null})
        );
        let (code, body) = send(port, "GET /switch HTTP/1.1", "");
        assert_eq!(code, 200, "{body}");
        let v: serde_json::Value = serde_json::from_str(&body).unwrap();
        assert_eq!(v["scan_interval_s"], 0.0);
        assert_eq!(v["select_key"], "Enter");
        // Without a places file: an empty list.
        let (_, body) = send(server((200, "{}")), "GET /places HTTP/1.1", "");
        assert_eq!(body, "[]");
        // The guard still comes first.
        let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
        write!(
            s,
            "GET /places HTTP/1.1\r\nHost: evil.example:{port}\r\nConnection: close\r\n\r\n"
        )
        .unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        assert!(out.starts_with("HTTP/1.1 403"), "{out}");
    }
}
