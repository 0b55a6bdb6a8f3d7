//! The rider's page in a real browser, used with switches only: the simulated house runs with
//! its named places (`wheelchair sim --places --interactive --console`), and headless Chromium
//! gets key presses only (WebDriver key actions, no clicks), as a rider's switch interface
//! sends them.
//!
//! Must show: with two switches (the page opened with `?scan=0`: Space steps, Enter selects),
//! the rider steps to a place and selects it, and the chair reaches it without a collision,
//! four places in turn; with one switch (the default automatic scan), the highlight moves on by
//! itself and Enter selects; while the chair drives, any key is STOP, and the true speed is
//! zero within 300 ms of the console's stop request.
//!
//! Where no `chromedriver` is on the PATH the test fails in CI (`CI=true`) and elsewhere says
//! so and checks nothing (see console_browser.rs).

use serde_json::Value;
use shared_types::map::GridMap;
use shared_types::msg::{RunVerdict, StopRequest, TruthPose};
use shared_types::places::Places;
use shared_types::topics;
use std::path::PathBuf;
use std::time::{Duration, Instant};
use wheelchair_runtime::Subscriber;
use wheelchair_tests::stop::{latest, time_stop, StopTiming};
use wheelchair_tests::webdriver::{free_port, Driver};
use wheelchair_tests::TestEnv;

/// WebDriver key values (W3C WebDriver, "keyboard actions").
const SPACE: &str = "\u{E00D}";
const ENTER: &str = "\u{E007}";

/// The start: the dining room's place, so the first trip goes to another place.
const START: &str = "6.5,-2.0,0";
/// The places visited with two switches, in turn, from the dining room.
const TRIPS: [&str; 4] = ["kitchen", "living room", "bedroom", "study"];
/// The place of the one-switch trip that the rider stops on the way.
const LAST: &str = "bedroom";
/// The controlled point P_l is at the goal within this, m: the sim's own arrival check (the
/// controller's 0.10 m goal tolerance on its estimate, plus the estimate's error).
const AT_PLACE_M: f64 = 0.25;
/// The longest a trip may take, s (the longest is about 10 m at 0.25 m/s).
const TRIP_TIMEOUT: Duration = Duration::from_secs(120);

fn data(path: &str) -> PathBuf {
    wheelchair_tests::data_dir().join(path)
}

/// Distance of P_l (the point the controller steers, `lookahead` ahead of the axle) ahead of
/// the axle in the simulation config, m: `com_offset_m + lookahead_l_m`, as `wheelchair sim`
/// reads it.
fn lookahead() -> f64 {
    let text = std::fs::read_to_string(wheelchair_tests::deploy_dir().join("config/sim.toml"))
        .expect("deploy/config/sim.toml");
    let cfg: toml::Table = text.parse().expect("sim.toml");
    let c = &cfg["controller"];
    let num = |t: Option<&toml::Value>, k: &str, d: f64| {
        t.and_then(|t| t.get(k))
            .and_then(|v| v.as_float())
            .unwrap_or(d)
    };
    num(c.get("chair"), "com_offset_m", 0.12) + num(Some(c), "lookahead_l_m", 0.15)
}

/// Where the page's highlight is: `{index, label, since_ms, driving, scan_interval_s,
/// choices}`.
fn scan(driver: &Driver) -> Value {
    driver.script("return window.riderScan ? window.riderScan() : null;")
}

fn page_text(driver: &Driver) -> String {
    driver
        .script(
            "return document.getElementById('announce').textContent + ' | ' + \
             document.getElementById('message').textContent;",
        )
        .as_str()
        .unwrap_or_default()
        .to_string()
}

/// Presses Space until the highlight is on `place` (each press checked), at most once round.
fn step_to(driver: &Driver, place: &str) -> usize {
    let n = scan(driver)["choices"].as_array().map_or(0, Vec::len);
    for presses in 0..=n {
        let s = scan(driver);
        if s["label"] == place {
            return presses;
        }
        assert_eq!(
            s["driving"],
            false,
            "the page drives: {}",
            page_text(driver)
        );
        driver.press_key(SPACE);
        let index = s["index"].as_u64().unwrap();
        driver.wait_script(
            Duration::from_secs(2),
            "the highlight to move on",
            &format!("return window.riderScan().index !== {index};"),
        );
    }
    panic!("{place:?} is not among the choices: {}", scan(driver));
}

#[test]
fn a_rider_with_switches_visits_four_places_and_stops_the_chair_with_any_key() {
    // The small house as another tool saves it: a PNG image with a block-style YAML.
    let world_path = data("maps/small-house-png.yaml");
    let places_path = data("maps/small-house.places.yaml");
    let world = GridMap::load_yaml(&world_path).expect("small house");
    let places = Places::load(&places_path).expect("small house places");
    assert!(
        places.check(&world, 0.30).is_empty(),
        "the places fit the chair"
    );
    let place = |name: &str| places.get(name).unwrap().clone();
    let lookahead = lookahead();

    let Some(driver) = Driver::start() else {
        wheelchair_tests::cannot_check(
            "rider_page",
            "no chromedriver on the PATH (install Debian's chromium and chromium-driver, as \
             .ci/run does)",
        );
        return;
    };

    let t_test = Instant::now();
    let mut env = TestEnv::new("rider");
    let addr = format!("127.0.0.1:{}", free_port());
    let run_dir = env.dir.path().join("run");
    env.spawn(
        "sim",
        "wheelchair",
        &[
            "sim",
            "--world",
            world_path.to_str().unwrap(),
            "--places",
            places_path.to_str().unwrap(),
            "--start",
            START,
            "--interactive",
            "--console",
            &addr,
            "--timeout",
            "600",
            "--run-dir",
            run_dir.to_str().unwrap(),
        ],
    );
    let rt = env.runtime("rider-probe");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let verdict: Subscriber<RunVerdict> = rt.subscriber(&topics::RUN_VERDICT).unwrap();
    let stops: Subscriber<StopRequest> = rt.subscriber(&topics::STOP).unwrap();
    let (mut last, mut last_verdict) = (None::<TruthPose>, None::<RunVerdict>);

    let base = format!("http://{addr}/");
    let deadline = Instant::now() + Duration::from_secs(90);
    while ureq::get(&base).call().is_err() {
        assert!(
            Instant::now() < deadline,
            "the console never served {base}; sim stderr: {}",
            env.stderr("sim")
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    // The run config hands the console the places file by its absolute path.
    let run_cfg: toml::Table = std::fs::read_to_string(run_dir.join("sim.toml"))
        .expect("the run's sim.toml")
        .parse()
        .expect("the run's sim.toml");
    assert_eq!(
        run_cfg["console"]["places"].as_str(),
        Some(places_path.canonicalize().unwrap().to_str().unwrap())
    );
    // The console offers the sim's places, in the file's order.
    let listed: Value = ureq::get(&format!("{base}places"))
        .call()
        .expect("GET /places")
        .body_mut()
        .read_json()
        .expect("places JSON");
    let names: Vec<&str> = listed
        .as_array()
        .expect("a list")
        .iter()
        .map(|p| p["name"].as_str().unwrap())
        .collect();
    assert_eq!(names, places.names());

    // Two switches: no automatic scan.
    driver.open(&format!("{base}?view=rider&scan=0"));
    driver.wait_script(
        Duration::from_secs(90),
        "the page to show the places and a tracking pose",
        "const s = window.consoleState(), r = window.riderScan && window.riderScan(); \
         return !!(s && s.pose && s.pose.status === 'tracking' && r && r.label \
                   && r.scan_interval_s === 0);",
    );
    let artifacts = wheelchair_tests::bin_dir().join("test-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    std::fs::write(artifacts.join("rider.png"), driver.screenshot()).unwrap();
    eprintln!(
        "rider page up {:.1} s after the start",
        t_test.elapsed().as_secs_f64()
    );

    let arrive = |name: &str, t0: Instant, last: &mut Option<TruthPose>| -> f64 {
        let p = place(name);
        let deadline = t0 + TRIP_TIMEOUT;
        loop {
            let t = latest(&truth, last).expect("a true pose");
            let (px, py) = (
                t.x + lookahead * t.theta.cos(),
                t.y + lookahead * t.theta.sin(),
            );
            let d = (px - p.x).hypot(py - p.y);
            let arrived = driver.script("const s = window.consoleState(); return s && s.trip;");
            if d < AT_PLACE_M && t.v.abs() < 0.02 && arrived == "arrived" {
                return d;
            }
            assert!(
                Instant::now() < deadline,
                "the chair did not reach {name} ({:.2}, {:.2}) within {TRIP_TIMEOUT:?}: P_l at \
                 ({px:.2}, {py:.2}), {d:.2} m off, trip {arrived}; page: {}",
                p.x,
                p.y,
                page_text(&driver)
            );
            std::thread::sleep(Duration::from_millis(50));
        }
    };

    let mut report = Vec::new();
    for name in TRIPS {
        let presses = step_to(&driver, name);
        let t0 = Instant::now();
        driver.press_key(ENTER);
        driver.wait_script(
            Duration::from_secs(5),
            "the page to say the chair drives",
            "return window.riderScan().driving;",
        );
        let off = arrive(name, t0, &mut last);
        let secs = t0.elapsed().as_secs_f64();
        let v = latest(&verdict, &mut last_verdict).expect("the world's verdict");
        assert_eq!(v.collisions, 0, "a collision on the way to {name}: {v:?}");
        eprintln!(
            "{name}: {presses} steps, reached in {secs:.1} s, P_l {off:.2} m from it, min \
             clearance {:.2} m",
            v.min_clearance_m
        );
        report.push((name, secs));
        driver.wait_script(
            Duration::from_secs(5),
            "the page to offer the places again",
            "return !window.riderScan().driving;",
        );
    }

    // One switch: the default scan moves the highlight by itself; Enter takes it when it is on
    // the place (with time to spare before it moves on).
    driver.open(&base);
    let s = driver.wait_script(
        Duration::from_secs(30),
        "the page with the automatic scan",
        "const s = window.consoleState(), r = window.riderScan && window.riderScan(); \
         return s && s.pose && r && r.label && r.scan_interval_s > 0 ? r : null;",
    );
    let interval_ms = s["scan_interval_s"].as_f64().unwrap() * 1000.0;
    let first = s["index"].as_u64().unwrap();
    let mut moves = 0;
    let mut seen = first;
    let deadline = Instant::now() + Duration::from_secs(30);
    loop {
        let s = scan(&driver);
        let index = s["index"].as_u64().unwrap();
        if index != seen {
            moves += 1;
            seen = index;
        }
        if moves >= 2 && s["label"] == LAST && s["since_ms"].as_f64().unwrap() < interval_ms / 3.0 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the automatic scan never rested on {LAST}: {s}"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    driver.press_key(ENTER);
    let t_last = Instant::now();
    driver.wait_script(
        Duration::from_secs(5),
        "the page to say the chair drives",
        "return window.riderScan().driving;",
    );
    // While it drives there: any key (here "x") is STOP, and the true speed is zero within
    // 300 ms of the console's stop request, measured as console_browser does.
    let deadline = Instant::now() + Duration::from_secs(30);
    while latest(&truth, &mut last).is_none_or(|t| t.v.abs() < 0.1) {
        assert!(
            Instant::now() < deadline,
            "the chair never set off to {LAST}"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let cruise = Instant::now() + Duration::from_secs(4);
    while Instant::now() < cruise && latest(&truth, &mut last).is_some_and(|t| t.v < 0.22) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert!(
        page_text(&driver).contains("Press any key"),
        "the page does not say a key stops: {}",
        page_text(&driver)
    );
    let StopTiming {
        v_before,
        from_request,
        from_action: stopped,
    } = time_stop(&truth, &mut last, &stops, "the key", || {
        driver.press_key("x")
    });
    eprintln!(
        "STOP key at {v_before:.2} m/s, {:.1} s into the trip to {LAST}: still \
         {from_request:?} after the console's stop request, {stopped:?} after the key",
        t_last.elapsed().as_secs_f64() - stopped.as_secs_f64()
    );
    assert!(
        from_request <= Duration::from_millis(300),
        "STOP key at {v_before:.2} m/s: true speed zero only {from_request:?} after the stop \
         request (want <= 300 ms; {stopped:?} after the key)"
    );
    assert!(
        stopped <= Duration::from_millis(600),
        "STOP key at {v_before:.2} m/s: still only {stopped:?} after the key"
    );
    std::thread::sleep(Duration::from_millis(700));
    let t = latest(&truth, &mut last).unwrap();
    assert!(t.v.abs() < 0.01, "moving again while stopped: {t:?}");
    let text = page_text(&driver);
    assert!(text.contains("STOPPED"), "{text}");
    let s = scan(&driver);
    assert_eq!(s["driving"], false, "{s}");
    assert_eq!(
        s["choices"][0], "RESUME",
        "stopped: RESUME is offered first: {s}"
    );
    assert!(
        s["index"].as_u64().unwrap() <= 1,
        "after STOP the highlight starts on RESUME (and the scan moves on from there): {s}"
    );
    std::fs::write(artifacts.join("rider-stopped.png"), driver.screenshot()).unwrap();
    let v = latest(&verdict, &mut last_verdict).unwrap();
    assert_eq!(v.collisions, 0, "{v:?}");
    eprintln!(
        "trips {report:?}; whole test {:.1} s",
        t_test.elapsed().as_secs_f64()
    );
}
