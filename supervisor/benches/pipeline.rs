//! Pipeline benchmark (issue "the whole mission"): a simulated mission of 60 s on the default
//! world, driving back and forth between its start and goal, then the CPU time per second of
//! wall time of each of the six services (from `/proc/<pid>/stat`, measured by `wheelchair sim`)
//! and the scan-to-wheel-command latency p50/p99, against the targets: the six together at most
//! 10 % of one core of this machine, e2e p99 at most 5 ms.
//!
//! ```text
//! cargo build --release --workspace --bins
//! cargo bench -p wheelchair --bench pipeline [-- --seconds 60]
//! cargo bench -p wheelchair --bench pipeline -- --warehouse [--seconds 180]
//! cargo bench -p wheelchair --bench pipeline -- --host-only --seconds 60   # the probe alone
//! ```
//!
//! `--warehouse` drives back and forth along a 44 m trip of nav2's warehouse map
//! (`tests/data/maps/warehouse.yaml`, 1006 x 1674 cells; a new goal and a whole-floor solve at
//! every leg) and also prints the planner's share of a core and its longest Health gap (its loop
//! stalls), against the targets for a building-sized map: planner at most 5 %, the six at most
//! 15 %, no Health gap of 200 ms.
//!
//! It runs the real binaries (the supervisor finds the services next to itself), so build them
//! first. The mission report is kept in `target/pipeline-bench.json`. The load average is
//! printed with the figures: other work on the machine moves the latency tail most.
//!
//! Alongside the mission a host probe (a thread of this process that sleeps 1 ms at a time,
//! under SCHED_FIFO when allowed) records how late each wake-up is, and `/proc/stat` gives the
//! steal time. A stall of the host itself delays whatever chain of the pipeline it falls on:
//! when the probe, which preempts every service, is itself late by more than 5 ms a few times
//! a second, the e2e tail measures the host, not the pipeline. The probe also keeps each stall
//! (a wake-up over 2 ms late) and the mission writes each chain's start and latency
//! (`e2e.csv`), so the benchmark prints the e2e p99 of the chains no stall overlapped beside
//! that of all of them.

use std::path::PathBuf;
use std::process::Command;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};
use wheelchair::service::Service;

fn main() {
    let mut seconds = 60.0f64;
    let mut host_only = false;
    let mut warehouse = false;
    let mut args = std::env::args().skip(1);
    while let Some(a) = args.next() {
        if a == "--host-only" {
            host_only = true;
        }
        if a == "--warehouse" {
            warehouse = true;
        }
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
    if host_only {
        // The host's own stalls with nothing of ours running: the baseline for the figures
        // printed alongside a mission.
        eprintln!("pipeline: host probe alone for {seconds} s ...");
        let ((), host, steal) =
            while_probing(|| std::thread::sleep(Duration::from_secs_f64(seconds)));
        println!("host alone, load average {}", load_average());
        host.print(steal);
        return;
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
    let world =
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../tests/data/maps/warehouse.yaml");
    let world_args: Vec<String> = if warehouse {
        [
            "--world",
            world.to_str().expect("UTF-8 path"),
            "--start=-12,-22,1.5708",
            "--goal=0,16",
        ]
        .map(String::from)
        .to_vec()
    } else {
        Vec::new()
    };
    let name = if warehouse {
        "the warehouse"
    } else {
        "the default world"
    };
    eprintln!("pipeline: {seconds} s simulated mission on {name} ...");
    let load_before = load_average();
    let (status, host, steal) = while_probing(|| {
        Command::new(&exe)
            .arg("sim")
            .args(&world_args)
            .args(["--laps", "1000", "--timeout"])
            .arg(seconds.to_string())
            .arg("--report")
            .arg(&report)
            .arg("--run-dir")
            .arg(&run_dir)
            .stdout(std::process::Stdio::null())
            .status()
            .expect("cannot run wheelchair sim")
    });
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
    let six_target = if warehouse { 15.0 } else { 10.0 };
    println!(
        "    {:<11} {six:>6.2}   target <= {six_target}: {}",
        "six",
        verdict(six <= six_target)
    );
    let planner = r["cpu_percent"]["planner"].as_f64().unwrap_or(f64::NAN);
    let gap = r["longest_health_gap_ms"]["planner"]
        .as_f64()
        .unwrap_or(f64::NAN);
    if warehouse {
        println!(
            "  planner {planner:.2} % of a core   target <= 5: {}",
            verdict(planner <= 5.0)
        );
    }
    println!(
        "  planner's longest Health gap {gap:.1} ms (published every 100 ms)   target < 200 ms: {}",
        verdict(gap < 200.0)
    );
    println!(
        "  e2e scan -> wheel command: p50 {:.2} ms, p99 {p99_ms:.2} ms   target p99 <= 5 ms: {}",
        f("e2e_latency_p50_us") / 1e3,
        verdict(p99_ms <= 5.0)
    );
    host.print(steal);
    match std::fs::read_to_string(run_dir.join("e2e.csv")) {
        Ok(csv) => print_split(&csv, &host.stalls),
        Err(e) => println!("  (no e2e.csv from the mission: {e})"),
    }
    println!("  report: {}", report.display());
    let _ = std::fs::remove_dir_all(&run_dir);
    if r["collisions"].as_u64() != Some(0) || r["legs_reached"].as_u64().unwrap_or(0) == 0 {
        eprintln!("pipeline: the mission itself failed (a collision, or no leg reached)");
        std::process::exit(1);
    }
}

/// Splits the mission's scan-to-command chains (`e2e.csv`: origin stamp, latency) into those
/// that a host stall seen by the probe overlapped and the rest, and prints the p99 of each. The
/// probe runs on one CPU at a time, so a stall of the other alone goes unseen: the p99 of the
/// clear chains is an upper bound of the pipeline's own.
fn print_split(csv: &str, stalls: &[(u64, u64)]) {
    let chains: Vec<(u64, u64)> = csv
        .lines()
        .skip(1)
        .filter_map(|l| {
            let (o, e) = l.split_once(',')?;
            Some((o.parse().ok()?, e.parse().ok()?))
        })
        .collect();
    // Stalls are in time order: a chain [o, o + e] is hit when some stall starts before its
    // end and ends after its start.
    let hit = |&(o, e): &(u64, u64)| {
        let k = stalls.partition_point(|s| s.1 < o);
        stalls.get(k).is_some_and(|s| s.0 <= o + e)
    };
    let (hit_chains, clear_chains): (Vec<_>, Vec<_>) = chains.iter().partition(|c| hit(c));
    let latencies = |v: &[&(u64, u64)]| v.iter().map(|c| c.1).collect::<Vec<u64>>();
    let (hit_ns, clear_ns) = (latencies(&hit_chains), latencies(&clear_chains));
    // The mission report's own percentile definition, so the split compares with its p99.
    let p = |v: &[u64], q: f64| wheelchair::trace::percentile(v, q) / 1e6;
    let clear_p99 = p(&clear_ns, 0.99);
    let n_hit = hit_ns.len();
    println!(
        "  chains untouched by a host stall (the probe late by over {} ms): {} of {}, e2e p50 \
         {:.2} ms, p99 {:.2} ms   target p99 <= 5 ms: {}; the {n_hit} chains a stall \
         overlapped: p50 {:.2} ms, p99 {:.2} ms",
        STALL_NS / 1_000_000,
        clear_ns.len(),
        chains.len(),
        p(&clear_ns, 0.5),
        clear_p99,
        verdict(clear_p99 <= 5.0),
        p(&hit_ns, 0.5),
        p(&hit_ns, 0.99),
    );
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

/// What the host probe saw: how late its 1 ms sleeps woke.
struct HostStalls {
    wall_s: f64,
    wakeups: u64,
    /// Wake-ups later than 5 ms, and the wall time they covered, s.
    over_5ms: u64,
    in_5ms_s: f64,
    over_20ms: u64,
    worst_ms: f64,
    fifo: bool,
    /// Every wake-up later than [`STALL_NS`]: (from, to) in monotonic ns, the stretch the
    /// probe should have run but did not.
    stalls: Vec<(u64, u64)>,
}

/// A wake-up of the SCHED_FIFO probe later than this counts as a host stall.
const STALL_NS: u64 = 2_000_000;

impl HostStalls {
    /// Prints the figures. A thread that preempts every normal-priority process and still
    /// wakes more than 5 ms late was held up by the host (kernel or hypervisor), not by the
    /// pipeline; any chain of the pipeline that such a stall falls on is late by it too.
    fn print(&self, steal_ticks: Option<u64>) {
        let per_s = |n: u64| n as f64 / self.wall_s.max(1e-9);
        println!(
            "  host probe ({} 1 ms sleeper, {} wake-ups over {:.0} s): late by over 5 ms {} \
             times ({:.2} per s, {:.2} % of the wall time), over 20 ms {} times ({:.2} per s), \
             worst {:.1} ms",
            if self.fifo {
                "SCHED_FIFO"
            } else {
                "normal-priority"
            },
            self.wakeups,
            self.wall_s,
            self.over_5ms,
            per_s(self.over_5ms),
            100.0 * self.in_5ms_s / self.wall_s.max(1e-9),
            self.over_20ms,
            per_s(self.over_20ms),
            self.worst_ms
        );
        if let Some(t) = steal_ticks {
            println!(
                "  steal time (/proc/stat, both CPUs): {:.2} s over the run",
                t as f64 / clock_ticks()
            );
        }
    }
}

/// Runs `work` with the host probe beside it; returns its result, what the probe saw and the
/// steal ticks of both CPUs meanwhile (if /proc/stat is readable).
fn while_probing<T>(work: impl FnOnce() -> T) -> (T, HostStalls, Option<u64>) {
    let steal_before = steal_ticks();
    let stop = AtomicBool::new(false);
    let (out, host) = std::thread::scope(|s| {
        let probe = s.spawn(|| host_probe(&stop));
        let out = work();
        stop.store(true, Ordering::Relaxed);
        (out, probe.join().expect("host probe thread"))
    });
    let steal = steal_ticks()
        .zip(steal_before)
        .map(|(a, b)| a.saturating_sub(b));
    (out, host, steal)
}

/// Sleeps 1 ms at a time until `stop`, recording how late each wake-up is.
fn host_probe(stop: &AtomicBool) -> HostStalls {
    let param = libc::sched_param { sched_priority: 10 };
    // SAFETY: sched_setscheduler(2) on the calling thread (pid 0) with a valid parameter.
    let fifo = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0;
    let t0 = Instant::now();
    let mut h = HostStalls {
        wall_s: 0.0,
        wakeups: 0,
        over_5ms: 0,
        in_5ms_s: 0.0,
        over_20ms: 0,
        worst_ms: 0.0,
        fifo,
        stalls: Vec::new(),
    };
    while !stop.load(Ordering::Relaxed) {
        let t = Instant::now();
        let t_ns = shared_types::time::monotonic_ns();
        std::thread::sleep(Duration::from_millis(1));
        let late = t.elapsed().as_secs_f64() - 1e-3;
        let due_ns = t_ns + 1_000_000;
        let woke_ns = shared_types::time::monotonic_ns();
        if woke_ns > due_ns + STALL_NS {
            h.stalls.push((due_ns, woke_ns));
        }
        h.wakeups += 1;
        h.worst_ms = h.worst_ms.max(late * 1e3);
        if late > 0.005 {
            h.over_5ms += 1;
            h.in_5ms_s += late;
        }
        if late > 0.020 {
            h.over_20ms += 1;
        }
    }
    h.wall_s = t0.elapsed().as_secs_f64();
    h
}

/// Total steal ticks of all CPUs (the 8th number of /proc/stat's `cpu` line), if readable.
fn steal_ticks() -> Option<u64> {
    let text = std::fs::read_to_string("/proc/stat").ok()?;
    text.lines().next()?.split_whitespace().nth(8)?.parse().ok()
}

fn clock_ticks() -> f64 {
    // SAFETY: sysconf(3) has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}
