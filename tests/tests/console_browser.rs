//! The rider's console in a real browser: the simulated mission runs with `--interactive
//! --console`, and headless Chromium (Debian's `chromium` and `chromium-driver`, driven over
//! the W3C WebDriver protocol) uses the page like a rider would.
//!
//! Must show (issue "browser console"): the map is drawn (the screenshot is saved as a test
//! artifact, and a wall and a free point of the world read dark and light in it); a click on a
//! free point makes the planner publish a path to it and the chair reaches it; a click on a
//! wall is refused on the page with the planner's reason; the stop button stops the chair
//! within 300 ms, and resume lets it go on; "I am here" (a press and drag on the map after the
//! carer's button) sends the pressed pose, and the localizer converges around it before it
//! tracks again.
//!
//! `.ci/run` installs Chromium where it is missing. Where no `chromedriver` is on the PATH
//! the test fails in CI (`CI=true`) and, on a fresh machine with only the Rust toolchain, says
//! so and checks nothing.

use shared_types::map::GridMap;
use shared_types::msg::{Path as PathMsg, PathStatus, PoseEstimate, PoseStatus, StopRequest};
use shared_types::topics;
use std::time::{Duration, Instant};
use wheelchair_runtime::Subscriber;
use wheelchair_tests::stop::{latest, time_stop, StopTiming};
use wheelchair_tests::webdriver::{free_port, Driver};
use wheelchair_tests::TestEnv;

/// A free point of the default world, 2.5 m from the start in the same room (see
/// deploy/worlds/flat.yaml; the test checks it is free with clearance).
const FREE_GOAL: [f64; 2] = [3.6, 1.6];
/// A point on a piece of furniture (a large table) in the start room.
const WALL: [f64; 2] = [1.7, 1.2];

/// The viewport position of map point (x, y) on the page's canvas.
fn map_point(driver: &Driver, x: f64, y: f64) -> (f64, f64) {
    let v = driver.script(&format!(
        "const p = window.mapToCanvas({x}, {y}); if (!p) return null; \
         const r = document.getElementById('map').getBoundingClientRect(); \
         return [r.left + p[0], r.top + p[1]];"
    ));
    let a = v
        .as_array()
        .unwrap_or_else(|| panic!("the page has no map view yet: {v}"));
    (a[0].as_f64().unwrap(), a[1].as_f64().unwrap())
}

fn message(driver: &Driver) -> String {
    driver
        .script("return document.getElementById('message').textContent;")
        .as_str()
        .unwrap_or_default()
        .to_string()
}

/// Reads a pixel (RGB) of a PNG screenshot at CSS pixel (x, y) (device scale 1).
fn pixel(png_bytes: &[u8], x: f64, y: f64) -> [u8; 3] {
    let decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    let mut reader = decoder.read_info().expect("screenshot PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("PNG frame");
    let ch = info.color_type.samples();
    let (xi, yi) = (x.round() as usize, y.round() as usize);
    let o = yi * info.line_size + xi * ch;
    [buf[o], buf[o + 1], buf[o + 2]]
}

#[test]
fn the_page_draws_the_map_sets_goals_refuses_walls_and_stops_the_chair() {
    let world = GridMap::load_yaml(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/worlds/flat.yaml"),
    )
    .expect("default world");
    let clearance = shared_types::geometry::obstacle_distance_m(&world);
    let (gi, gj) = world.cell_of(FREE_GOAL[0], FREE_GOAL[1]).unwrap();
    assert!(
        clearance[gj as usize * world.width as usize + gi as usize] > 0.5,
        "the free goal must be clear of walls"
    );
    let (wi, wj) = world.cell_of(WALL[0], WALL[1]).unwrap();
    assert!(
        GridMap::is_occupied_value(world.get(wi, wj)),
        "the furniture point must be occupied"
    );

    let Some(driver) = Driver::start() else {
        wheelchair_tests::cannot_check(
            "console_browser",
            "no chromedriver on the PATH (install Debian's chromium and chromium-driver, as \
             .ci/run does)",
        );
        return;
    };

    let mut env = TestEnv::new("console");
    let port = free_port();
    let addr = format!("127.0.0.1:{port}");
    let run_dir = env.dir.path().join("run");
    env.spawn(
        "sim",
        "wheelchair",
        &[
            "sim",
            "--interactive",
            "--console",
            &addr,
            "--timeout",
            "300",
            "--run-dir",
            run_dir.to_str().unwrap(),
        ],
    );
    let rt = env.runtime("browser-probe");
    let truth = rt.subscriber(&topics::TRUTH_POSE).unwrap();
    let paths: Subscriber<PathMsg> = rt.subscriber(&topics::PATH).unwrap();
    let mut last = None;

    // The page loads once the console serves it, and draws the map once the mapper's grid
    // and the localizer's pose have arrived.
    let url = format!("http://{addr}/");
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let up = ureq::get(&url).call().is_ok();
        if up {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the console never served {url}; sim stderr: {}",
            env.stderr("sim")
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    driver.open(&url);
    driver.wait_script(
        Duration::from_secs(90),
        "the page to show the map and a tracking pose",
        "const s = window.consoleState(); const img = document.querySelector('canvas'); \
         return !!(s && s.map && s.map.width > 0 && s.pose && s.pose.status === 'tracking' \
                   && img);",
    );
    std::thread::sleep(Duration::from_millis(500));
    let png_bytes = driver.screenshot();
    let artifacts = wheelchair_tests::bin_dir().join("test-artifacts");
    std::fs::create_dir_all(&artifacts).unwrap();
    let shot_path = artifacts.join("console.png");
    std::fs::write(&shot_path, &png_bytes).unwrap();
    eprintln!("console screenshot: {}", shot_path.display());
    let (wx, wy) = map_point(&driver, WALL[0], WALL[1]);
    let (fx, fy) = map_point(&driver, FREE_GOAL[0], FREE_GOAL[1]);
    let (wall_px, free_px) = (pixel(&png_bytes, wx, wy), pixel(&png_bytes, fx, fy));
    assert!(
        wall_px.iter().all(|&c| c < 100),
        "the wall at {WALL:?} is not drawn dark: {wall_px:?} ({})",
        shot_path.display()
    );
    assert!(
        free_px.iter().all(|&c| c > 180),
        "the free floor at {FREE_GOAL:?} is not drawn light: {free_px:?} ({})",
        shot_path.display()
    );

    // A click on a wall is refused with the reason, and nothing is planned.
    while let Ok(Some(_)) = paths.take() {}
    driver.click_at(wx, wy);
    let msg = driver
        .wait_script(
            Duration::from_secs(5),
            "the page's answer to the wall click",
            "const m = document.getElementById('message').textContent; \
             return m.includes('refused') ? m : null;",
        )
        .as_str()
        .unwrap()
        .to_string();
    assert!(msg.contains("goal_in_obstacle"), "{msg}");

    // A click on a free point: the planner publishes a path ending there.
    driver.click_at(fx, fy);
    let deadline = Instant::now() + Duration::from_secs(15);
    let path = loop {
        if let Ok(Some(p)) = paths.take() {
            if p.status() == PathStatus::Ok && p.count > 1 {
                let end = p.points[p.count as usize - 1];
                break (p.count, end);
            }
        }
        assert!(
            Instant::now() < deadline,
            "no path after the click on a free point; page says: {}",
            message(&driver)
        );
        std::thread::sleep(Duration::from_millis(20));
    };
    let end = (path.1[0], path.1[1]);
    assert!(
        (end.0 - FREE_GOAL[0]).hypot(end.1 - FREE_GOAL[1]) < 0.15,
        "the path ends at {end:?}, not at the clicked {FREE_GOAL:?}"
    );

    // While it drives there: STOP, and the true speed is zero within 300 ms.
    let deadline = Instant::now() + Duration::from_secs(30);
    while latest(&truth, &mut last).is_none_or(|t| t.v.abs() < 0.1) {
        assert!(Instant::now() < deadline, "the chair never started moving");
        std::thread::sleep(Duration::from_millis(5));
    }
    // Stop from near the 0.25 m/s top speed if it gets there within a few seconds.
    let cruise = Instant::now() + Duration::from_secs(4);
    while Instant::now() < cruise && latest(&truth, &mut last).is_some_and(|t| t.v < 0.22) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let stop =
        driver.script("return document.getElementById('stop').getBoundingClientRect().toJSON();");
    let (sx, sy) = (
        stop["x"].as_f64().unwrap() + stop["width"].as_f64().unwrap() / 2.0,
        stop["y"].as_f64().unwrap() + stop["height"].as_f64().unwrap() / 2.0,
    );
    let stops: Subscriber<StopRequest> = rt.subscriber(&topics::STOP).unwrap();
    // The click itself (WebDriver -> headless Chromium -> the page's fetch -> the console) is
    // reported; on this virtual machine it alone varies by up to ~100 ms.
    let StopTiming {
        v_before,
        from_request,
        from_action: stopped,
    } = time_stop(&truth, &mut last, &stops, "STOP", || {
        driver.click_at(sx, sy)
    });
    eprintln!(
        "STOP at {v_before:.2} m/s: still {from_request:?} after the console's stop request, \
         {stopped:?} after the click"
    );
    assert!(
        from_request <= Duration::from_millis(300),
        "STOP at {v_before:.2} m/s: true speed zero only {from_request:?} after the stop request \
         (want <= 300 ms; {stopped:?} after the click)"
    );
    assert!(
        stopped <= Duration::from_millis(600),
        "STOP at {v_before:.2} m/s: still only {stopped:?} after the click (the page took \
         {:?} to send it)",
        stopped.saturating_sub(from_request)
    );
    // It stays stopped until resumed.
    std::thread::sleep(Duration::from_millis(700));
    let t = latest(&truth, &mut last).unwrap();
    assert!(t.v.abs() < 0.01, "moving again while stopped: {t:?}");
    assert!(message(&driver).contains("STOPPED"), "{}", message(&driver));
    // The page on the way, stopped by the rider, with its path: the README's screenshot.
    std::fs::write(artifacts.join("console-stopped.png"), driver.screenshot()).unwrap();

    // RESUME, and the chair reaches the clicked point.
    driver.click_at(sx, sy);
    let deadline = Instant::now() + Duration::from_secs(90);
    loop {
        let t = latest(&truth, &mut last).unwrap();
        if (t.x - FREE_GOAL[0]).hypot(t.y - FREE_GOAL[1]) < 0.4 && t.v.abs() < 0.02 {
            break;
        }
        assert!(
            Instant::now() < deadline,
            "the chair did not reach the clicked goal {FREE_GOAL:?}: at ({:.2}, {:.2}); page: {}",
            t.x,
            t.y,
            message(&driver)
        );
        std::thread::sleep(Duration::from_millis(20));
    }

    // "I am here": the carer presses 0.2 m beside the standing chair and drags the way it faces.
    let t = latest(&truth, &mut last).unwrap();
    let hand: Subscriber<PoseEstimate> = rt.subscriber(&topics::INITIAL_POSE).unwrap();
    let poses: Subscriber<PoseEstimate> = rt.subscriber(&topics::POSE).unwrap();
    let pressed = [t.x + 0.2, t.y];
    let from = map_point(&driver, pressed[0], pressed[1]);
    let to = map_point(
        &driver,
        pressed[0] + 1.0 * t.theta.cos(),
        pressed[1] + 1.0 * t.theta.sin(),
    );
    let (bx, by) = button_centre(&driver, "iamhere");
    driver.click_at(bx, by);
    driver.drag(from, to);
    let sent = wait_for_msg(&hand, Duration::from_secs(5), "the console's initial_pose");
    // One CSS pixel of the map view is a few centimetres; the heading comes from a 1 m drag.
    assert!(
        (sent.x - pressed[0]).hypot(sent.y - pressed[1]) < 0.1,
        "pose sent at ({:.3}, {:.3}), pressed at {pressed:?}",
        sent.x,
        sent.y
    );
    let heading_err = shared_types::geometry::wrap_angle(sent.theta - t.theta).abs();
    assert!(
        heading_err < 0.1,
        "heading sent {:.3}, chair faces {:.3}",
        sent.theta,
        t.theta
    );
    // The localizer converges (global) around it, then tracks near the truth.
    let deadline = Instant::now() + Duration::from_secs(15);
    let (mut saw_global, mut tracked) = (false, None);
    while Instant::now() < deadline && tracked.is_none() {
        while let Ok(Some(p)) = poses.take() {
            if p.header.stamp_ns < sent.header.stamp_ns {
                continue;
            }
            match p.status() {
                PoseStatus::Global => saw_global = true,
                PoseStatus::Tracking if saw_global => tracked = Some(*p),
                _ => {}
            }
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    assert!(
        saw_global,
        "the localizer did not restart around the pose (no global status)"
    );
    let p = tracked.expect("the localizer did not track again within 15 s of I am here");
    assert!(
        (p.x - t.x).hypot(p.y - t.y) < 0.2,
        "tracking at ({:.2}, {:.2}), the chair stands at ({:.2}, {:.2})",
        p.x,
        p.y,
        t.x,
        t.y
    );
    assert!(
        message(&driver).contains("pose set"),
        "{}",
        message(&driver)
    );
}

/// The viewport position of the centre of the element with id `id`.
fn button_centre(driver: &Driver, id: &str) -> (f64, f64) {
    let v = driver.script(&format!(
        "const r = document.getElementById('{id}').getBoundingClientRect(); \
         return [r.left + r.width / 2, r.top + r.height / 2];"
    ));
    let a = v.as_array().expect("the element exists");
    (a[0].as_f64().unwrap(), a[1].as_f64().unwrap())
}

/// The first message on `sub` within `timeout`.
fn wait_for_msg(sub: &Subscriber<PoseEstimate>, timeout: Duration, what: &str) -> PoseEstimate {
    let deadline = Instant::now() + timeout;
    loop {
        if let Ok(Some(m)) = sub.take() {
            return *m;
        }
        assert!(Instant::now() < deadline, "no {what} within {timeout:?}");
        std::thread::sleep(Duration::from_millis(10));
    }
}
