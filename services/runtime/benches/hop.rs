//! One hop between two processes, event-driven: the receiver is blocked in its WaitSet (or
//! socket read) when each message is sent, so every figure includes the wake-up.
//!
//! Scenarios, each with a `LaserScan` and a full-capacity `OccupancyGrid` (4 MiB):
//! * `runtime`: this crate's `Publisher::publish` -> `Runtime::run` callback + `take()`;
//! * `bare`: bare iceoryx2, publisher + notifier against subscriber + listener in a WaitSet;
//! * `uds`: a Unix domain socket carrying the message bytes (the cheapest possible
//!   serialization, a straight copy, so the socket's figure is a lower bound).
//!
//! One-way latency = receive time - send time, both `CLOCK_MONOTONIC`. Run with
//! `cargo bench -p wheelchair-runtime --bench hop`; prints a table and writes
//! `target/hop-bench.json`.

use iceoryx2::prelude::*;
use shared_types::msg::*;
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::io::{BufRead, Read, Write};
use std::process::{Command, Stdio};
use std::time::Duration;
use wheelchair_runtime::latency::Distribution;
use wheelchair_runtime::{Cycle, Flow, Runtime, Wake};

const MESSAGES: u64 = 2000;
const WARMUP: u64 = 50;
const GAP: Duration = Duration::from_micros(1000);

#[derive(Clone, Copy, PartialEq, Debug)]
enum Kind {
    Scan,
    Grid,
}

fn main() {
    if let Ok(role) = std::env::var("HOP_ROLE") {
        receiver(&role);
        return;
    }
    if std::env::args().any(|a| a == "--list") {
        return;
    }
    let mut results = Vec::new();
    for transport in ["runtime", "bare", "uds"] {
        for kind in ["scan", "grid"] {
            let s = run_scenario(transport, kind);
            println!(
                "{transport:>8} {kind:>5}: p50 {:>8.1} us  p99 {:>8.1} us  max {:>9.1} us  (n={})",
                s.p50_ns as f64 / 1e3,
                s.p99_ns as f64 / 1e3,
                s.max_ns as f64 / 1e3,
                s.count
            );
            results.push(serde_json::json!({"transport": transport, "payload": kind,
                "p50_us": s.p50_ns as f64 / 1e3, "p99_us": s.p99_ns as f64 / 1e3,
                "max_us": s.max_ns as f64 / 1e3, "count": s.count}));
        }
    }
    let get = |t: &str, k: &str| {
        results
            .iter()
            .find(|r| r["transport"] == t && r["payload"] == k)
            .map(|r| r["p50_us"].as_f64().unwrap())
            .unwrap()
    };
    let ratios = serde_json::json!({
        "runtime_over_bare_scan_p50": get("runtime", "scan") / get("bare", "scan"),
        "runtime_over_bare_grid_p50": get("runtime", "grid") / get("bare", "grid"),
        "grid_over_scan_runtime_p50": get("runtime", "grid") / get("runtime", "scan"),
        "uds_grid_over_runtime_grid_p50": get("uds", "grid") / get("runtime", "grid"),
    });
    println!("ratios: {ratios}");
    let out = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../../target/hop-bench.json");
    let _ = std::fs::write(
        &out,
        serde_json::to_string_pretty(&serde_json::json!({"results": results, "ratios": ratios}))
            .unwrap(),
    );
}

fn kind_of(s: &str) -> Kind {
    if s == "grid" {
        Kind::Grid
    } else {
        Kind::Scan
    }
}

fn run_scenario(transport: &str, kind: &str) -> LatencyStats {
    let ns = format!("hop{}{}{}", std::process::id(), &transport[..1], &kind[..1]);
    let sock = std::env::temp_dir().join(format!("{ns}.sock"));
    let _ = std::fs::remove_file(&sock);
    let listener =
        (transport == "uds").then(|| std::os::unix::net::UnixListener::bind(&sock).unwrap());
    let mut child = Command::new(std::env::current_exe().unwrap())
        .env("HOP_ROLE", format!("{transport}:{kind}"))
        .env("WHEELCHAIR_NS", &ns)
        .env("HOP_SOCK", &sock)
        .env("RUST_LOG", "warn")
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let mut out = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut line = String::new();
    out.read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "receiver did not start");
    let kind = kind_of(kind);
    let total = MESSAGES + WARMUP;
    match transport {
        "runtime" => {
            let rt = Runtime::with_namespace("hop-sender", &ns).unwrap();
            match kind {
                Kind::Scan => {
                    let p = rt.publisher(&topics::SCAN).unwrap();
                    for i in 0..total {
                        p.publish(None, monotonic_ns(), |s| {
                            s.count = 682;
                            s.ranges_mm[0] = i as u16;
                        })
                        .unwrap();
                        std::thread::sleep(GAP);
                    }
                }
                Kind::Grid => {
                    let p = rt.publisher(&topics::GRID).unwrap();
                    for i in 0..total {
                        p.publish(None, monotonic_ns(), |g| {
                            g.width = GRID_MAX_WIDTH;
                            g.height = GRID_MAX_HEIGHT;
                            g.version = i;
                        })
                        .unwrap();
                        std::thread::sleep(GAP);
                    }
                }
            }
        }
        "bare" => bare_sender(&ns, kind, total),
        _ => {
            let (mut stream, _) = listener.unwrap().accept().unwrap();
            match kind {
                Kind::Scan => {
                    let mut m: Box<LaserScan> = bytemuck::zeroed_box();
                    for _ in 0..total {
                        m.header.sent_ns = monotonic_ns();
                        stream.write_all(bytemuck::bytes_of(&*m)).unwrap();
                        std::thread::sleep(GAP);
                    }
                }
                Kind::Grid => {
                    let mut m: Box<OccupancyGrid> = bytemuck::zeroed_box();
                    for _ in 0..total {
                        m.header.sent_ns = monotonic_ns();
                        stream.write_all(bytemuck::bytes_of(&*m)).unwrap();
                        std::thread::sleep(GAP);
                    }
                }
            }
        }
    }
    let mut result = String::new();
    out.read_to_string(&mut result).unwrap();
    let _ = child.wait();
    let _ = std::fs::remove_file(&sock);
    wheelchair_runtime::namespace::remove_namespace_files(&ns);
    let v: serde_json::Value =
        serde_json::from_str(result.trim()).unwrap_or_else(|_| panic!("receiver said {result:?}"));
    LatencyStats {
        count: v["count"].as_u64().unwrap(),
        p50_ns: v["p50_ns"].as_u64().unwrap(),
        p99_ns: v["p99_ns"].as_u64().unwrap(),
        max_ns: v["max_ns"].as_u64().unwrap(),
    }
}

fn bare_sender(ns: &str, kind: Kind, total: u64) {
    let cfg = wheelchair_runtime::namespace::config(ns).unwrap();
    let node = NodeBuilder::new()
        .config(&cfg)
        .create::<ipc::Service>()
        .unwrap();
    let name = ServiceName::new(&format!("bare/{kind:?}")).unwrap();
    let event = node
        .service_builder(&name)
        .event()
        .open_or_create()
        .unwrap();
    let notifier = event.notifier_builder().create().unwrap();
    macro_rules! send_loop {
        ($t:ty, $fill:expr) => {{
            let svc = node
                .service_builder(&name)
                .publish_subscribe::<$t>()
                .enable_safe_overflow(true)
                .subscriber_max_buffer_size(4)
                .open_or_create()
                .unwrap();
            let publisher = svc.publisher_builder().create().unwrap();
            for i in 0..total {
                let s = publisher.loan_uninit().unwrap();
                // SAFETY: Pod payload in zero-filled shared memory (see the runtime's publish).
                let mut s = unsafe { s.assume_init() };
                let fill: fn(&mut $t, u64) = $fill;
                fill(s.payload_mut(), i);
                s.payload_mut().header.sent_ns = monotonic_ns();
                s.send().unwrap();
                notifier.notify().unwrap();
                std::thread::sleep(GAP);
            }
        }};
    }
    match kind {
        Kind::Scan => send_loop!(LaserScan, |s, i| {
            s.count = 682;
            s.ranges_mm[0] = i as u16;
        }),
        Kind::Grid => send_loop!(OccupancyGrid, |g, i| g.version = i),
    }
}

fn report(d: &Distribution) {
    let s = d.stats();
    println!(
        "{}",
        serde_json::json!({"count": s.count, "p50_ns": s.p50_ns, "p99_ns": s.p99_ns, "max_ns": s.max_ns})
    );
}

fn receiver(role: &str) {
    let (transport, kind) = role.split_once(':').unwrap();
    let kind = kind_of(kind);
    let ns = std::env::var("WHEELCHAIR_NS").unwrap();
    let total = MESSAGES + WARMUP;
    let mut dist = Distribution::default();
    // Ends at the sender's last message, by its index, not by a count: under load a stream
    // topic's small subscriber queue drops samples (safe overflow), and a count would then wait
    // for ever. `index` is None for the socket, which loses nothing.
    let mut seen = 0u64;
    let mut record = |sent_ns: u64, index: Option<u64>, dist: &mut Distribution| {
        let now = monotonic_ns();
        seen += 1;
        let i = index.unwrap_or(seen - 1);
        if i >= WARMUP {
            dist.record(now.saturating_sub(sent_ns));
        }
        i + 1 >= total
    };
    match transport {
        "runtime" => {
            let rt = Runtime::with_namespace("hop-receiver", &ns).unwrap();
            macro_rules! recv_loop {
                ($topic:expr, $index:expr) => {{
                    let sub = rt.subscriber(&$topic).unwrap();
                    println!("ready");
                    rt.run(Cycle::on_input().input(&sub, None), |w| {
                        if let Wake::Input(_) = w {
                            while let Some(m) = sub.take()? {
                                if record(m.header().sent_ns, Some($index(&*m)), &mut dist) {
                                    return Ok(Flow::Stop);
                                }
                            }
                        }
                        Ok(Flow::Continue)
                    })
                    .unwrap();
                }};
            }
            match kind {
                Kind::Scan => recv_loop!(topics::SCAN, |m: &LaserScan| m.ranges_mm[0] as u64),
                Kind::Grid => recv_loop!(topics::GRID, |m: &OccupancyGrid| m.version),
            }
        }
        "bare" => {
            let cfg = wheelchair_runtime::namespace::config(&ns).unwrap();
            let node = NodeBuilder::new()
                .config(&cfg)
                .create::<ipc::Service>()
                .unwrap();
            let name = ServiceName::new(&format!("bare/{kind:?}")).unwrap();
            let event = node
                .service_builder(&name)
                .event()
                .open_or_create()
                .unwrap();
            let listener = event.listener_builder().create().unwrap();
            let ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
            let _g = ws.attach_notification(&listener).unwrap();
            macro_rules! recv_loop {
                ($t:ty, $index:expr) => {{
                    let svc = node
                        .service_builder(&name)
                        .publish_subscribe::<$t>()
                        .enable_safe_overflow(true)
                        .subscriber_max_buffer_size(4)
                        .open_or_create()
                        .unwrap();
                    let sub = svc.subscriber_builder().create().unwrap();
                    println!("ready");
                    let mut done = false;
                    ws.wait_and_process(|_| {
                        let _ = listener.try_wait(|_| {});
                        while let Some(s) = sub.receive().unwrap() {
                            let index: fn(&$t) -> u64 = $index;
                            done |= record(
                                s.payload().header.sent_ns,
                                Some(index(s.payload())),
                                &mut dist,
                            );
                        }
                        if done {
                            CallbackProgression::Stop
                        } else {
                            CallbackProgression::Continue
                        }
                    })
                    .unwrap();
                }};
            }
            match kind {
                Kind::Scan => recv_loop!(LaserScan, |m| m.ranges_mm[0] as u64),
                Kind::Grid => recv_loop!(OccupancyGrid, |g| g.version),
            }
        }
        _ => {
            let path = std::env::var("HOP_SOCK").unwrap();
            println!("ready");
            let mut stream = std::os::unix::net::UnixStream::connect(path).unwrap();
            macro_rules! recv_loop {
                ($t:ty) => {{
                    let mut buf = vec![0u8; core::mem::size_of::<$t>()];
                    let mut msg: Box<$t> = bytemuck::zeroed_box();
                    loop {
                        stream.read_exact(&mut buf).unwrap();
                        // Deserialize: copy the bytes into a typed message.
                        bytemuck::bytes_of_mut(&mut *msg).copy_from_slice(&buf);
                        if record(msg.header.sent_ns, None, &mut dist) {
                            break;
                        }
                    }
                }};
            }
            match kind {
                Kind::Scan => recv_loop!(LaserScan),
                Kind::Grid => recv_loop!(OccupancyGrid),
            }
        }
    }
    report(&dist);
}
