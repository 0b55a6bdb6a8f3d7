//! The console binary's HTTP boundary as a process, spoken to over raw TCP the way another web
//! page in the tablet's browser (or a DNS-rebinding page, or a pile of idle clients) would:
//! a cross-origin POST, a form post and a foreign Host are refused, the page's own requests pass,
//! and open connections are capped.

use shared_types::topics;
use std::io::{Read, Write};
use std::net::{TcpListener, TcpStream};
use std::time::{Duration, Instant};
use wheelchair_tests::{wait_for, TestEnv};

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port()
}

/// Sends one request and returns the status code and body.
fn send(port: u16, head: &str, body: &str) -> (u16, String) {
    let mut s = TcpStream::connect(("127.0.0.1", port)).expect("connect to the console");
    s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
    let req = format!(
        "{head}\r\nContent-Length: {}\r\nConnection: close\r\n\r\n{body}",
        body.len()
    );
    s.write_all(req.as_bytes()).unwrap();
    let mut out = String::new();
    let _ = s.read_to_string(&mut out);
    let code = out
        .split_whitespace()
        .nth(1)
        .and_then(|c| c.parse().ok())
        .unwrap_or_else(|| panic!("no HTTP status in {out:?} for {head:?}"));
    let body = out.split("\r\n\r\n").nth(1).unwrap_or("").to_string();
    (code, body)
}

#[test]
fn foreign_origins_hosts_and_form_posts_are_refused_and_connections_are_capped() {
    let mut env = TestEnv::new("con_http");
    let port = free_port();
    let cfg = env.dir.path().join("console.toml");
    std::fs::write(&cfg, "[console]\nmax_connections = 4\n").unwrap();
    let listen = format!("127.0.0.1:{port}");
    env.spawn(
        "console",
        "wheelchair-console",
        &[
            "run",
            "--config",
            cfg.to_str().unwrap(),
            "--listen",
            &listen,
        ],
    );
    let host = format!("Host: 127.0.0.1:{port}");
    let own = format!("Origin: http://127.0.0.1:{port}");
    // Up within 10 s.
    let deadline = Instant::now() + Duration::from_secs(10);
    while TcpStream::connect(("127.0.0.1", port)).is_err() {
        assert!(
            Instant::now() < deadline,
            "the console did not listen within 10 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let json = "Content-Type: application/json";
    // Another site's page undoing the rider's STOP: 403, and nothing is published.
    let (code, body) = send(
        port,
        &format!("POST /stop HTTP/1.1\r\n{host}\r\nOrigin: http://evil.example\r\n{json}"),
        r#"{"stop": false}"#,
    );
    assert_eq!(code, 403, "{body}");
    assert!(body.contains("forbidden_origin"), "{body}");
    // A form post (text/plain needs no CORS preflight): 415.
    let (code, body) = send(
        port,
        &format!("POST /goal HTTP/1.1\r\n{host}\r\n{own}\r\nContent-Type: text/plain"),
        r#"{"x": 1, "y": 1}"#,
    );
    assert_eq!(code, 415, "{body}");
    // A DNS-rebinding page reading the live view: 403.
    let (code, body) = send(port, "GET /events HTTP/1.1\r\nHost: evil.example", "");
    assert_eq!(code, 403, "{body}");
    // The page's own stop, and one from a client without an Origin: answered.
    for origin in [own.as_str(), "X-Client: test"] {
        let (code, body) = send(
            port,
            &format!("POST /stop HTTP/1.1\r\n{host}\r\n{origin}\r\n{json}"),
            r#"{"stop": true}"#,
        );
        assert_eq!(code, 200, "{origin}: {body}");
        assert!(body.contains("\"stopped\":true"), "{body}");
    }
    // An event stream delivers snapshots as they are pushed (5 Hz), not when a buffer fills:
    // the first `data:` line within 3 s.
    let mut events = TcpStream::connect(("127.0.0.1", port)).unwrap();
    write!(events, "GET /events HTTP/1.1\r\n{host}\r\n\r\n").unwrap();
    events
        .set_read_timeout(Some(Duration::from_millis(200)))
        .unwrap();
    let (t0, mut got) = (Instant::now(), String::new());
    while !got.contains("\ndata: {") {
        let mut buf = [0u8; 4096];
        if let Ok(n) = events.read(&mut buf) {
            got.push_str(&String::from_utf8_lossy(&buf[..n]));
        }
        assert!(
            t0.elapsed() < Duration::from_secs(3),
            "no snapshot on the event stream within 3 s: {got:?}"
        );
    }
    assert!(got.starts_with("HTTP/1.1 200"), "{got}");
    assert!(got.contains("text/event-stream"), "{got}");
    drop(events);
    // Four idle event streams fill the cap (the console counts its open requests in Health
    // counter 1); the fifth request gets 503; closing one frees its place.
    let rt = env.runtime("test");
    let health = rt.subscriber(&topics::health("console")).unwrap();
    let mut streams: Vec<TcpStream> = (0..4)
        .map(|_| {
            let mut s = TcpStream::connect(("127.0.0.1", port)).unwrap();
            write!(s, "GET /events HTTP/1.1\r\n{host}\r\n\r\n").unwrap();
            s
        })
        .collect();
    wait_for(Duration::from_secs(10), "four open event streams", || {
        let mut open = None;
        while let Some(h) = health.take().unwrap() {
            open = Some(h.counters[1]);
        }
        (open == Some(4)).then_some(())
    });
    let (code, body) = send(port, &format!("GET / HTTP/1.1\r\n{host}"), "");
    assert_eq!(code, 503, "{body}");
    assert!(body.contains("busy"), "{body}");
    drop(streams.pop());
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let (code, _) = send(port, &format!("GET / HTTP/1.1\r\n{host}"), "");
        if code == 200 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "a closed event stream never freed its place"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
    assert!(
        env.child("console").try_wait().unwrap().is_none(),
        "the console exited"
    );
}

/// A non-loopback IPv4 address of this machine, if it has one.
fn outside_address() -> Option<std::net::Ipv4Addr> {
    let mut found = None;
    // SAFETY: getifaddrs fills a list we walk read-only and free with freeifaddrs.
    unsafe {
        let mut list: *mut libc::ifaddrs = std::ptr::null_mut();
        if libc::getifaddrs(&mut list) != 0 {
            return None;
        }
        let mut p = list;
        while !p.is_null() {
            let a = (*p).ifa_addr;
            if !a.is_null() && (*a).sa_family as i32 == libc::AF_INET {
                let sin = &*(a as *const libc::sockaddr_in);
                let ip = std::net::Ipv4Addr::from(u32::from_be(sin.sin_addr.s_addr));
                if !ip.is_loopback() {
                    found = Some(ip);
                    break;
                }
            }
            p = (*p).ifa_next;
        }
        libc::freeifaddrs(list);
    }
    found
}

#[test]
fn a_console_open_to_the_network_asks_other_machines_for_its_token() {
    let Some(ip) = outside_address() else {
        wheelchair_tests::cannot_check(
            "a_console_open_to_the_network_asks_other_machines_for_its_token",
            "this machine has no non-loopback IPv4 address to connect from",
        );
        return;
    };
    let env = TestEnv::new("con_tok");
    let port = free_port();
    let listen = format!("0.0.0.0:{port}");
    let token = "0123456789abcdef0123";
    let mut cmd = env.command("wheelchair-console");
    cmd.args(["run", "--listen", &listen])
        .env("WHEELCHAIR_CONSOLE_TOKEN", token)
        .stdout(std::process::Stdio::null())
        .stderr(std::process::Stdio::null());
    let mut child = cmd.spawn().expect("start the console");
    let deadline = Instant::now() + Duration::from_secs(10);
    while TcpStream::connect((ip, port)).is_err() {
        assert!(
            Instant::now() < deadline,
            "the console did not listen within 10 s"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let get = |from: std::net::IpAddr, head: &str| {
        let mut s = TcpStream::connect((from, port)).unwrap();
        s.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        write!(s, "{head}\r\nConnection: close\r\n\r\n").unwrap();
        let mut out = String::new();
        let _ = s.read_to_string(&mut out);
        out.split_whitespace()
            .nth(1)
            .and_then(|c| c.parse::<u16>().ok())
    };
    let host = format!("Host: {ip}:{port}");
    let outside = std::net::IpAddr::V4(ip);
    let result = std::panic::catch_unwind(|| {
        assert_eq!(
            get(outside, &format!("GET / HTTP/1.1\r\n{host}")),
            Some(401)
        );
        let bearer = format!("GET / HTTP/1.1\r\n{host}\r\nAuthorization: Bearer {token}");
        assert_eq!(get(outside, &bearer), Some(200));
        let query = format!("GET /map.png?v=1&token={token} HTTP/1.1\r\n{host}");
        assert_eq!(get(outside, &query), Some(200));
        // The chair's own screen needs no token.
        let local = format!("GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}");
        assert_eq!(get(std::net::Ipv4Addr::LOCALHOST.into(), &local), Some(200));
    });
    let _ = child.kill();
    let _ = child.wait();
    if let Err(e) = result {
        std::panic::resume_unwind(e);
    }
}
