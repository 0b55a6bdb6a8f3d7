//! Fault injection on the whole simulated mission (`wheelchair sim`): while the chair drives to
//! its goal, each of the six services is killed with SIGKILL once, at a random moment and in a
//! random order (seeded). The supervisor must bring every one back within 1 s, the chair's true
//! speed (from `wheelchair-world`) must be zero within 300 ms whenever the controller or the
//! actuator is down, the chair must never touch a wall, and the goal must still be reached.
//! A killed service is back in about 0.2 s, before a chair at 0.46 m/s can be at rest, so the
//! wheel side is also taken down for longer: the controller and then the actuator are each
//! frozen (SIGSTOP) for 0.6 s while the chair drives; the chair must not speed up and must be
//! still within 300 ms, and the time to still is printed.
//!
//! The same mission also has `wheelchair trace` run against it: every service reports a cycle
//! rate and the controller's wheel commands an end-to-end age.
//!
//! A second mission swaps the sensor's backend while running: the rider stops the chair, the
//! laser is swapped to a replay of a log just recorded from it (`wheelchair restart sensor
//! --backend replay:LOG`) and back to the simulated laser, the rider resumes, and the goal is
//! reached with no other service restarted.
//!
//! Two more missions inject a hardware fault at cruise (sim/world_fault): a frozen left
//! encoder (the actuator's stall detection must have the chair at rest within 0.5 s, each wheel
//! travelling at most 0.5 m after the fault, and its Health must name the fault) and a covered
//! laser (the controller must read it as an obstacle and stop). The missions run one after the
//! other ([`wheelchair_tests::serial`]): two at once would share the 2-core host's time with
//! each other.

use shared_types::msg::{read_str, LaserScan, StopRequest, TruthPose};
use shared_types::supervisor::{self as sv, SupervisedState, SupervisorStatus};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_runtime::{Runtime, Subscriber};
use wheelchair_tests::mission::spawn_sim;
use wheelchair_tests::{deploy_dir, serial, TestEnv};

/// Below this the chair is standing still, m/s and rad/s (the plant's creep under a held
/// brake is far smaller; a moving chair is at 0.1 m/s or more).
const STILL: f64 = 0.01;

/// A small deterministic generator for kill order and moments (xorshift64*).
struct Rng(u64);
impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }
    fn uniform(&mut self, lo: f64, hi: f64) -> f64 {
        lo + (hi - lo) * (self.next() >> 11) as f64 / (1u64 << 53) as f64
    }
}

struct Probe {
    truth: Subscriber<TruthPose>,
    status: Subscriber<SupervisorStatus>,
    last_truth: Option<TruthPose>,
    last_status: Option<SupervisorStatus>,
}

impl Probe {
    /// Subscribes to the true pose and the supervisor's status on `rt`.
    fn new(rt: &Runtime) -> Self {
        Probe {
            truth: rt.subscriber(&topics::TRUTH_POSE).unwrap(),
            status: rt.subscriber(&sv::STATUS).unwrap(),
            last_truth: None,
            last_status: None,
        }
    }

    fn poll(&mut self) {
        while let Ok(Some(t)) = self.truth.take() {
            self.last_truth = Some(*t);
        }
        while let Ok(Some(s)) = self.status.take() {
            self.last_status = Some(*s);
        }
    }

    fn speed(&self) -> Option<(f64, f64)> {
        self.last_truth.map(|t| (t.v, t.omega))
    }

    /// (pid, state, restarts) of `service` in the latest supervisor status.
    fn row(&self, service: &str) -> Option<(u32, SupervisedState, u32)> {
        let st = self.last_status.as_ref()?;
        st.rows()
            .iter()
            .find(|r| read_str(&r.service) == service)
            .map(|r| (r.pid, SupervisedState::from_u8(r.state), r.restarts))
    }

    /// Polls every 2 ms until `cond` holds or `timeout` passes; returns the time it held.
    fn wait(&mut self, timeout: Duration, mut cond: impl FnMut(&Probe) -> bool) -> Option<Instant> {
        let deadline = Instant::now() + timeout;
        while Instant::now() < deadline {
            self.poll();
            if cond(self) {
                return Some(Instant::now());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        None
    }
}

fn still(p: &Probe) -> bool {
    p.speed()
        .is_some_and(|(v, w)| v.abs() < STILL && w.abs() < STILL)
}

fn moving(p: &Probe) -> bool {
    p.speed().is_some_and(|(v, _)| v.abs() > 0.1)
}

#[test]
fn every_service_killed_once_and_the_goal_is_still_reached() {
    let _one = serial();
    let mut env = TestEnv::new("faults");
    let report = env.dir.path().join("report.json");
    let run_dir = env.dir.path().join("run");
    spawn_sim(&mut env, &[], 240, Some(&report), &run_dir);
    let rt = env.runtime("fault-probe");
    let mut p = Probe::new(&rt);
    let log = || {
        std::fs::read_to_string(run_dir.join("supervisor.log"))
            .unwrap_or_default()
            .lines()
            .rev()
            .take(30)
            .collect::<Vec<_>>()
            .join("\n")
    };
    assert!(
        p.wait(Duration::from_secs(90), moving).is_some(),
        "the chair never started moving (sim stderr: {}; supervisor log tail: {})",
        env.stderr("sim"),
        log()
    );

    // `wheelchair trace` against the running mission.
    let trace = env
        .command("wheelchair")
        .args(["trace", "--seconds", "3", "--json"])
        .output()
        .expect("run wheelchair trace");
    assert!(
        trace.status.success(),
        "trace: {}",
        String::from_utf8_lossy(&trace.stderr)
    );
    let t: serde_json::Value = serde_json::from_slice(&trace.stdout).expect("trace JSON");
    for svc in [
        "sensor",
        "mapper",
        "localizer",
        "planner",
        "controller",
        "actuator",
    ] {
        let row = t["services"]
            .as_array()
            .unwrap()
            .iter()
            .find(|r| r["service"] == svc)
            .unwrap_or_else(|| panic!("trace has no row for {svc}: {t}"));
        assert!(
            row["rate_hz"].as_f64().is_some_and(|r| r > 0.5),
            "{svc}: {row}"
        );
    }

    // The wheel side down for longer than a restart takes: the controller, then the actuator,
    // frozen (SIGSTOP) for 0.6 s while the chair drives: no wheel commands, or no motor drive,
    // and no restart either (the supervisor's hung limit is 1 s). The actuator's 100 ms
    // deadman (or the motor boards' own 100 ms watchdog) must stop the chair while it is down:
    // it never speeds up, and it is still within the 300 ms (the deploy configs' top
    // speed is set by that budget: docs/DESIGN.md, tests/tests/deploy_configs.rs).
    let mut frozen = Vec::new();
    for svc in ["controller", "actuator"] {
        // Near the 0.25 m/s top speed, where the stop takes longest.
        let cruising = |p: &Probe| p.speed().is_some_and(|(v, _)| v.abs() > 0.22);
        assert!(
            p.wait(Duration::from_secs(20), cruising).is_some(),
            "the chair did not drive at 0.22 m/s again before freezing the {svc}; supervisor log \
             tail:\n{}",
            log()
        );
        let v_freeze = p.speed().map_or(0.0, |(v, _)| v.abs());
        let (pid, _, _) = p.row(svc).expect("status row");
        // SAFETY: kill(2) on a service pid the supervisor reported.
        unsafe { libc::kill(pid as i32, libc::SIGSTOP) };
        let t_freeze = Instant::now();
        // Until the deadman or the boards' watchdog acts (100 ms, plus sampling) the last
        // command still drives; after that the speed may only fall.
        let (mut stopped, mut v_max, mut v_acted) = (None, 0.0f64, None);
        while t_freeze.elapsed() < Duration::from_millis(600) {
            p.poll();
            let v = p.speed().map_or(0.0, |(v, _)| v.abs());
            if t_freeze.elapsed() >= Duration::from_millis(150) {
                let at = *v_acted.get_or_insert(v);
                v_max = v_max.max(v - at);
            }
            if stopped.is_none() && still(&p) {
                stopped = Some(t_freeze.elapsed().as_secs_f64());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        // SAFETY: as above.
        unsafe { libc::kill(pid as i32, libc::SIGCONT) };
        assert!(
            v_max <= 0.01,
            "{svc} frozen at {v_freeze:.2} m/s: the chair sped up by {v_max:.3} m/s after the \
             first 150 ms"
        );
        let stop_s = stopped.unwrap_or_else(|| {
            panic!(
                "{svc} frozen at {v_freeze:.2} m/s: not still after 0.6 s; log:\n{}",
                log()
            )
        });
        assert!(
            stop_s <= 0.3,
            "{svc} frozen at {v_freeze:.2} m/s: still only after {stop_s:.3} s (want <= 0.3 s); \
             log:\n{}",
            log()
        );
        frozen.push(format!(
            "{svc} frozen at {v_freeze:.2} m/s: still after {stop_s:.3} s"
        ));
    }
    eprintln!("wheel side down: {}", frozen.join("; "));

    let mut rng = Rng(0x005e_ed0f_fa17);
    let mut order = [
        "sensor",
        "mapper",
        "localizer",
        "planner",
        "controller",
        "actuator",
    ];
    for i in (1..order.len()).rev() {
        order.swap(i, (rng.next() % (i as u64 + 1)) as usize);
    }
    let mut figures = Vec::new();
    for svc in order {
        // A random moment, and for the wheel-side services one while the chair moves, so the
        // stop is a real one.
        std::thread::sleep(Duration::from_secs_f64(rng.uniform(1.0, 3.0)));
        if matches!(svc, "controller" | "actuator") {
            p.wait(Duration::from_secs(15), moving);
        }
        p.poll();
        let (pid, state, restarts) = p.row(svc).expect("status row");
        assert_eq!(state, SupervisedState::Running, "{svc} not running");
        let was_moving = moving(&p);
        let v_kill = p.speed().map_or(0.0, |(v, _)| v.abs());
        let controller_side = matches!(svc, "controller" | "actuator");
        // SAFETY: kill(2) on a service pid the supervisor reported.
        unsafe { libc::kill(pid as i32, libc::SIGKILL) };
        let t_kill = Instant::now();
        let kill_ns = monotonic_ns();
        // Until it is back (a new pid, running, in a status published after the kill), watch
        // the true speed: when it first reads still, and what it was when the service came back.
        let (mut back, mut stopped, mut v_back) = (None, None, f64::NAN);
        while t_kill.elapsed() < Duration::from_secs(5) && back.is_none() {
            p.poll();
            if stopped.is_none() && still(&p) {
                stopped = Some(t_kill.elapsed().as_secs_f64());
            }
            let is_back = p
                .last_status
                .as_ref()
                .is_some_and(|s| s.header.sent_ns > kill_ns)
                && p.row(svc).is_some_and(|(q, s, r)| {
                    q != pid && s == SupervisedState::Running && r > restarts
                });
            if is_back {
                back = Some(t_kill.elapsed().as_secs_f64());
                v_back = p.speed().map_or(f64::NAN, |(v, _)| v.abs());
            }
            std::thread::sleep(Duration::from_millis(2));
        }
        let back_s = back;
        let stop_s = stopped;
        if controller_side && was_moving {
            // Zero within 300 ms while it is down. If it was back sooner than that, the new
            // process may drive again, so then the chair must at least have been slowing down.
            let ok = match (stop_s, back_s) {
                (Some(s), _) => s <= 0.3,
                (None, Some(b)) => b <= 0.3 && v_back < v_kill,
                (None, None) => false,
            };
            assert!(
                ok,
                "{svc} killed at {v_kill:.2} m/s: true speed zero after {stop_s:?} s (want <= \
                 0.3 s), back after {back_s:?} s at {v_back:.2} m/s; supervisor log tail:\n{}",
                log()
            );
        }
        assert!(
            back_s.is_some_and(|b| b <= 1.0),
            "{svc} back after {back_s:?} s (want <= 1 s); supervisor log tail:\n{}",
            log()
        );
        figures.push(format!(
            "{svc}: back {:.3} s{}",
            back_s.unwrap(),
            match (controller_side, stop_s) {
                (false, _) => String::new(),
                (true, Some(s)) => format!(", still after {s:.3} s (from {v_kill:.2} m/s)"),
                (true, None) => format!(", back first at {v_back:.2} m/s (from {v_kill:.2})"),
            }
        ));
    }
    eprintln!("fault injection: {}", figures.join("; "));

    let r = mission_report(&mut env, &report);
    eprintln!("mission report after faults: {r}");
    assert_eq!(r["collisions"], 0, "{r}");
    assert_eq!(r["reached"], true, "{r}\nsupervisor log tail:\n{}", log());
    assert!(r["restarts"].as_u64().is_some_and(|n| n >= 6), "{r}");
}

/// Waits (bounded) for `wheelchair sim` to end and returns its report.
fn mission_report(env: &mut TestEnv, report: &std::path::Path) -> serde_json::Value {
    let status = env.wait_exit("sim", Duration::from_secs(240));
    let text = std::fs::read_to_string(report)
        .unwrap_or_else(|e| panic!("no report ({e}); sim stderr: {}", env.stderr("sim")));
    let r: serde_json::Value = serde_json::from_str(&text).expect("report JSON");
    assert!(
        status.success() || r["reached"] == false,
        "sim exit {status:?}"
    );
    r
}

/// One CARMEN `FLASER` line for a scan (ranges in m; pose fields zero: the replay ignores them).
fn flaser(s: &LaserScan) -> String {
    let n = s.count as usize;
    let ranges: Vec<String> = s.ranges_mm[..n]
        .iter()
        .map(|&r| format!("{:.3}", r as f64 * 1e-3))
        .collect();
    let t = s.header.stamp_ns as f64 * 1e-9;
    format!(
        "FLASER {n} {} 0 0 0 0 0 0 {t:.6} sim {t:.6}\n",
        ranges.join(" ")
    )
}

#[test]
fn the_laser_is_swapped_to_a_replay_and_back_while_the_mission_runs() {
    let _one = serial();
    let mut env = TestEnv::new("swap");
    let report = env.dir.path().join("report.json");
    let run_dir = env.dir.path().join("run");
    spawn_sim(&mut env, &[], 240, Some(&report), &run_dir);
    let rt = env.runtime("swap-probe");
    let mut p = Probe::new(&rt);
    let scans = rt.subscriber(&topics::SCAN).unwrap();
    let poses = rt.subscriber(&topics::POSE).unwrap();
    let stop = rt.publisher(&topics::STOP).unwrap();
    assert!(
        p.wait(Duration::from_secs(90), moving).is_some(),
        "the chair never started moving: {}",
        env.stderr("sim")
    );
    std::thread::sleep(Duration::from_secs(3));
    p.poll();
    let restarts_before: Vec<_> = ["mapper", "localizer", "planner", "controller", "actuator"]
        .iter()
        .map(|s| p.row(s).expect("status row").2)
        .collect();

    // The rider stops the chair; the test records 3 s of the standing chair's scans.
    let send_stop = |on: bool| {
        let now = monotonic_ns();
        stop.send_copy(
            None,
            now,
            &StopRequest {
                stop: on as u8,
                ..bytemuck::Zeroable::zeroed()
            },
        )
        .unwrap();
    };
    send_stop(true);
    assert!(
        p.wait(Duration::from_secs(2), still).is_some(),
        "the chair did not stop for the rider's stop request"
    );
    while let Ok(Some(_)) = scans.take() {}
    let mut log = String::from("# recorded by the swap test from the simulated URG-04LX\n");
    let t0 = Instant::now();
    let mut n = 0;
    while t0.elapsed() < Duration::from_secs(3) {
        while let Ok(Some(s)) = scans.take() {
            log += &flaser(&s);
            n += 1;
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(n >= 20, "only {n} scans in 3 s");
    let log_path = env.dir.path().join("standing.log");
    std::fs::write(&log_path, log).unwrap();

    let restart = |backend: &str| {
        let out = env
            .command("wheelchair")
            .args(["restart", "sensor", "--backend", backend])
            .output()
            .expect("run wheelchair restart");
        assert!(
            out.status.success(),
            "restart sensor --backend {backend}: {}{}",
            String::from_utf8_lossy(&out.stdout),
            String::from_utf8_lossy(&out.stderr)
        );
        String::from_utf8_lossy(&out.stdout).to_string()
    };
    let said = restart(&format!("replay:{}", log_path.display()));
    assert!(said.contains("replay"), "{said}");
    // The replayed scans arrive and the localizer keeps tracking on them.
    // The chair stands, so every estimate can be held against the latest true pose.
    let t_swap = Instant::now();
    let (mut replayed, mut estimates, mut worst) = (0, 0, 0.0f64);
    while t_swap.elapsed() < Duration::from_secs(4) {
        while let Ok(Some(_)) = scans.take() {
            replayed += 1;
        }
        p.poll();
        while let Ok(Some(e)) = poses.take() {
            if let Some(t) = p.last_truth {
                worst = worst.max((e.x - t.x).hypot(e.y - t.y));
                estimates += 1;
            }
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    assert!(replayed >= 20, "only {replayed} replayed scans in 4 s");
    assert!(
        estimates >= 20,
        "only {estimates} pose estimates in 4 s of replay"
    );
    // The localizer's tracking accuracy in this world is 3-6 cm RMSE (README).
    assert!(
        worst < 0.10,
        "on the replayed scans the estimate strayed {worst:.3} m from the standing chair"
    );
    eprintln!("replay: {replayed} scans, estimate within {worst:.3} m of the truth");
    p.poll();
    assert!(still(&p), "the chair moved while stopped");
    let said = restart("sim");
    assert!(said.contains("sim"), "{said}");
    send_stop(false);

    let r = mission_report(&mut env, &report);
    eprintln!("mission report after the swap: {r}");
    assert_eq!(r["collisions"], 0, "{r}");
    assert_eq!(r["reached"], true, "{r}");
    // Only the sensor was restarted (twice); the rest kept running.
    p.poll();
    let after: Vec<_> = ["mapper", "localizer", "planner", "controller", "actuator"]
        .iter()
        .map(|s| p.row(s).map(|r| r.2))
        .collect();
    if after.iter().all(|a| a.is_some()) {
        let after: Vec<_> = after.into_iter().map(|a| a.unwrap()).collect();
        assert_eq!(after, restarts_before, "another service restarted");
    }
    // The sensor's: the two swaps, plus a restart of the replay when its 3 s log ran out.
    assert!(r["restarts"].as_u64().is_some_and(|n| n >= 2), "{r}");
}

/// The drive wheel radius of the simulated chair (`[world.chair] wheel_radius_m` in
/// deploy/config/sim.toml), m.
fn sim_wheel_radius_m() -> f64 {
    let path = deploy_dir().join("config/sim.toml");
    let cfg: toml::Value = toml::from_str(&std::fs::read_to_string(path).unwrap()).unwrap();
    cfg["world"]["chair"]["wheel_radius_m"].as_float().unwrap()
}

/// What a hardware fault injected at cruise did: when the chair came to rest for good after
/// it, each wheel's travel after it, the Health text of `service` that named it, collisions.
struct FaultOutcome {
    v_before: f64,
    at_rest_s: Option<f64>,
    travel_m: [f64; 2],
    text: Option<String>,
    collisions: u32,
    /// Errors the watched service counted in Health after the injection.
    new_errors: u64,
}

/// Runs the default mission, calls `inject` 2 s into the cruise (publishing a fault from the
/// test's own node), watches the true motion for 3 s and the Health of `service` for a text
/// starting with `prefix` (and its largest error count), then stops the mission. Holds the
/// one-mission-at-a-time guard while it runs.
fn fault_at_cruise(
    tag: &str,
    inject: impl FnOnce(&Runtime, u64),
    service: &str,
    prefix: &str,
) -> FaultOutcome {
    let _one = serial();
    let mut env = TestEnv::new(tag);
    let run_dir = env.dir.path().join("run");
    spawn_sim(&mut env, &[], 240, None, &run_dir);
    let rt = env.runtime("fault-probe");
    let mut p = Probe::new(&rt);
    let health = rt.subscriber(&topics::health(service)).unwrap();
    let verdict = rt.subscriber(&topics::RUN_VERDICT).unwrap();
    assert!(
        p.wait(Duration::from_secs(90), moving).is_some(),
        "the chair never started moving: {}",
        env.stderr("sim")
    );
    std::thread::sleep(Duration::from_secs(2));
    p.poll();
    let v_before = p.speed().unwrap().0;
    let r = sim_wheel_radius_m();
    let mut errors_before = 0;
    while let Ok(Some(h)) = health.take() {
        errors_before = h.errors;
    }
    let t_fault = monotonic_ns();
    inject(&rt, t_fault);
    let mut errors_after = errors_before;
    let mut travel_m = [0.0f64; 2];
    let mut last: Option<TruthPose> = None;
    let mut still_since: Option<u64> = None;
    let mut text = None;
    let end = Instant::now() + Duration::from_secs(3);
    while Instant::now() < end {
        while let Ok(Some(t)) = p.truth.take() {
            if t.header.stamp_ns >= t_fault {
                if let Some(prev) = last.filter(|l| l.header.stamp_ns >= t_fault) {
                    let dt = (t.header.stamp_ns - prev.header.stamp_ns) as f64 * 1e-9;
                    for (d, w) in travel_m.iter_mut().zip(t.wheel_speed) {
                        *d += w.abs() * r * dt;
                    }
                }
                let at_rest = t.v.abs() < STILL && t.omega.abs() < STILL;
                still_since = match (at_rest, still_since) {
                    (true, None) => Some(t.header.stamp_ns),
                    (true, s) => s,
                    (false, _) => None,
                };
            }
            last = Some(*t);
        }
        while let Ok(Some(h)) = health.take() {
            let t = read_str(&h.text).to_string();
            if t.starts_with(prefix) {
                text = Some(t);
            }
            errors_after = errors_after.max(h.errors);
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    let collisions = verdict.latest().unwrap().map_or(0, |v| v.collisions);
    if text.is_none() {
        eprintln!(
            "{service} never said {prefix:?}; sim stderr: {}",
            env.stderr("sim")
        );
    }
    drop((p, health, verdict, rt));
    env.signal("sim", libc::SIGTERM);
    env.wait_exit("sim", Duration::from_secs(30));
    FaultOutcome {
        v_before,
        at_rest_s: still_since.map(|t| t.saturating_sub(t_fault) as f64 * 1e-9),
        travel_m,
        text,
        collisions,
        new_errors: errors_after.saturating_sub(errors_before),
    }
}

/// Publishes a simulated hardware fault.
fn world_fault(f: shared_types::msg::WorldFault) -> impl FnOnce(&Runtime, u64) {
    move |rt, now| {
        let faults = rt.publisher(&topics::WORLD_FAULT).unwrap();
        faults.send_copy(None, now, &f).unwrap();
        // A publisher's samples go with it: kept until the subscribers have taken them.
        std::thread::sleep(Duration::from_millis(300));
    }
}

#[test]
fn a_frozen_encoder_mid_mission_stops_the_chair_within_half_a_second() {
    let mut f: shared_types::msg::WorldFault = bytemuck::Zeroable::zeroed();
    f.freeze_encoder = [1, 0];
    let o = fault_at_cruise("frozen", world_fault(f), "actuator", "FAULT");
    eprintln!(
        "frozen left encoder at {:.2} m/s: at rest {:?} s after the fault, wheel travel \
         {:.3} / {:.3} m",
        o.v_before, o.at_rest_s, o.travel_m[0], o.travel_m[1]
    );
    let text = o.text.expect("the actuator's Health never named a fault");
    assert!(text.contains("left wheel"), "{text}");
    // The bounds: at rest within 0.5 s of the fault and for good (latched), each
    // wheel's travel after it at most 0.5 m.
    let at_rest_s = o.at_rest_s.expect("the chair was not at rest at the end");
    assert!(
        at_rest_s <= 0.5,
        "at rest only {at_rest_s:.3} s after the fault"
    );
    assert!(
        o.travel_m.iter().all(|&d| d <= 0.5),
        "wheel travel after the fault {:?} m",
        o.travel_m
    );
    assert_eq!(o.collisions, 0, "collided after the fault");
}

#[test]
fn a_covered_laser_mid_mission_stops_the_chair() {
    let mut f: shared_types::msg::WorldFault = bytemuck::Zeroable::zeroed();
    f.blind_laser = 1;
    let o = fault_at_cruise(
        "blind",
        world_fault(f),
        "controller",
        "stopped: laser blind",
    );
    eprintln!(
        "covered laser at {:.2} m/s: at rest {:?} s after the fault, wheel travel {:.3} / \
         {:.3} m",
        o.v_before, o.at_rest_s, o.travel_m[0], o.travel_m[1]
    );
    assert!(
        o.text.is_some(),
        "the controller's Health never said the laser is blind"
    );
    // Bound: blind_scans (3) scans at 10 Hz to notice, then the stop budget of DESIGN.md
    // (300 ms) to be at rest.
    let at_rest_s = o.at_rest_s.expect("the chair was not at rest at the end");
    assert!(
        at_rest_s <= 0.3 + 0.3,
        "at rest only {at_rest_s:.3} s after the fault"
    );
    assert_eq!(o.collisions, 0, "collided while blind");
}

#[test]
fn malformed_messages_mid_mission_are_refused_and_counted() {
    // From the test's own node: a pose with a NaN coordinate and a path whose waypoints are
    // 1e12 m apart, both on the topics the controller listens to.
    let inject = |rt: &Runtime, now: u64| {
        let poses = rt.publisher(&topics::POSE).unwrap();
        let mut p: shared_types::msg::PoseEstimate = bytemuck::Zeroable::zeroed();
        p.x = f64::NAN;
        p.status = shared_types::PoseStatus::Tracking as u8;
        poses.send_copy(None, now, &p).unwrap();
        let paths = rt.publisher(&topics::PATH).unwrap();
        paths
            .publish(None, now, |m: &mut shared_types::msg::Path| {
                m.goal_id = u64::MAX;
                m.status = shared_types::msg::PathStatus::Ok as u8;
                m.count = 2;
                m.points[0] = [0.0, 0.0];
                m.points[1] = [1e12, 0.0];
            })
            .unwrap();
        // A publisher's samples go with it: kept until the controller has taken them.
        std::thread::sleep(Duration::from_millis(300));
    };
    let o = fault_at_cruise("badmsg", inject, "controller", "");
    eprintln!(
        "malformed messages at {:.2} m/s: {} refused by the controller, collisions {}",
        o.v_before, o.new_errors, o.collisions
    );
    assert!(
        o.new_errors >= 2,
        "the controller counted {} refusals",
        o.new_errors
    );
    assert_eq!(o.collisions, 0, "collided after the malformed messages");
}

#[test]
fn a_second_commander_mid_mission_is_ignored() {
    // A leftover commander from the test's own node: a spin on the spot, at 50 Hz for 1 s.
    let inject = |rt: &Runtime, _now: u64| {
        let wheels = rt.publisher(&topics::WHEEL_COMMAND).unwrap();
        for _ in 0..50 {
            let cmd = shared_types::msg::WheelCommand {
                omega: [-1.5, 1.5],
                ..bytemuck::Zeroable::zeroed()
            };
            wheels.send_copy(None, monotonic_ns(), &cmd).unwrap();
            std::thread::sleep(Duration::from_millis(20));
        }
    };
    let o = fault_at_cruise("second", inject, "actuator", "");
    eprintln!(
        "a second commander at {:.2} m/s: {} of its 50 commands ignored by the actuator, \
         collisions {}",
        o.v_before, o.new_errors, o.collisions
    );
    // Every one of its commands is ignored and counted (a few may still be queued when the
    // Health is read).
    assert!(
        o.new_errors >= 40,
        "the actuator ignored only {}",
        o.new_errors
    );
    assert_eq!(o.collisions, 0, "collided with a second commander");
}
