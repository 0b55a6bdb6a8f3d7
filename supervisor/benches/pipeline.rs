//! Pipeline benchmark (issue "the whole mission"): a simulated mission of 60 s on the default
//! world, driving back and forth between its start and goal, then the CPU time per second of
//! wall time of each of the six services (from `/proc/<pid>/stat`, measured by `wheelchair sim`)
//! and the scan-to-wheel-command latency p50/p99, against the targets: the six together at most
//! 10 % of one core of this machine, e2e p99 at most 5 ms.
//!
//! ```text
//! cargo build --release --workspace --bins
//! cargo bench -p wheelchair --bench pipeline [-- --seconds 60]
//! ```
//!
//! It runs the real binaries (the supervisor finds the services next to itself), so build them
//! first. The mission report is kept in `target/pipeline-bench.json`. The load average is
//! printed with the figures: other work on the machine moves the latency tail most.

use std::path::PathBuf;
use std::process::Command;
use wheelchair::service::Service;

fn main() {
    let mut seconds = 60.0f64;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--seconds" {
            seconds = args
                .next()
                .and_then(|v| v.parse().ok())
                .filter(|s: &f64| s.is_finite() && *s > 0.0)
                .unwrap_or_else(|| {
                    eprintln!("pipeline: --seconds needs a positive number");
                    std::process::exit(2)
                });
        }
        // Anything else (cargo's `--bench`) is ignored.
    }
    let exe = PathBuf::from(env!("CARGO_BIN_EXE_wheelchair"));
    let dir = exe.parent().expect("binary directory").to_path_buf();
    // What the simulation starts (the console stays off in `wheelchair sim`).
    for svc in Service::START_ORDER
        .into_iter()
        .filter(|s| *s != Service::Console)
    {
        let bin = dir.join(svc.binary_name());
        if !bin.exists() {
            eprintln!(
                "pipeline: {} is missing; run `cargo build --release --workspace --bins` first",
                bin.display()
            );
            std::process::exit(2);
        }
    }
    let report = dir.join("../pipeline-bench.json");
    let run_dir = std::env::temp_dir().join(format!("wheelchair-pipeline-{}", std::process::id()));
    eprintln!("pipeline: {seconds} s simulated mission on the default world ...");
    let load_before = load_average();
    let status = Command::new(&exe)
        .args(["sim", "--laps", "1000", "--timeout"])
        .arg(seconds.to_string())
        .arg("--report")
        .arg(&report)
        .arg("--run-dir")
        .arg(&run_dir)
        .stdout(std::process::Stdio::null())
        .status()
        .expect("cannot run wheelchair sim");
    let load_after = load_average();
    let text = std::fs::read_to_string(&report).unwrap_or_else(|e| {
        eprintln!("pipeline: no report from wheelchair sim ({status}): {e}");
        std::process::exit(1)
    });
    let r: serde_json::Value = serde_json::from_str(&text).expect("report JSON");
    let f = |k: &str| r[k].as_f64().unwrap_or(f64::NAN);
    println!("pipeline benchmark, {:.1} s of navigation", f("time_s"));
    println!("  load average before/after: {load_before} / {load_after}");
    println!(
        "  legs reached {}, collisions {}, restarts {}",
        r["legs_reached"], r["collisions"], r["restarts"]
    );
    println!("  CPU per second of wall time, % of one core:");
    if let Some(cpu) = r["cpu_percent"].as_object() {
        for (svc, v) in cpu {
            println!("    {svc:<11} {:>6.2}", v.as_f64().unwrap_or(f64::NAN));
        }
    }
    let six = f("cpu_percent_six_services");
    let p99_ms = f("e2e_latency_p99_us") / 1e3;
    println!(
        "    {:<11} {six:>6.2}   target <= 10: {}",
        "six",
        verdict(six <= 10.0)
    );
    println!(
        "  e2e scan -> wheel command: p50 {:.2} ms, p99 {p99_ms:.2} ms   target p99 <= 5 ms: {}",
        f("e2e_latency_p50_us") / 1e3,
        verdict(p99_ms <= 5.0)
    );
    println!("  report: {}", report.display());
    let _ = std::fs::remove_dir_all(&run_dir);
    if r["collisions"].as_u64() != Some(0) || r["legs_reached"].as_u64().unwrap_or(0) == 0 {
        eprintln!("pipeline: the mission itself failed (a collision, or no leg reached)");
        std::process::exit(1);
    }
}

fn verdict(ok: bool) -> &'static str {
    if ok {
        "met"
    } else {
        "MISSED"
    }
}

fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .map(|s| s.split_whitespace().take(3).collect::<Vec<_>>().join(" "))
        .unwrap_or_else(|_| "?".into())
}
