//! The controller binary as a process: the offline `track` figures, config errors, and the live
//! service on real topics: it drives with a fresh pose, traces its command back to the scan,
//! honours the rider's stop button at once, and stops when the pose goes stale.

use shared_types::msg::{Header, PathStatus, PoseStatus, WheelCommand, HEALTH_FLAG_GOAL_REACHED};
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::time::Duration;
use wheelchair_runtime::Subscriber;
use wheelchair_tests::{wait_for, TestEnv};

#[test]
fn track_json_meets_the_seed_figure_on_the_cosine() {
    let env = TestEnv::new("ctl_trk");
    let out = env
        .command("wheelchair-controller")
        .args(["track", "--reference", "cosine", "--json"])
        .output()
        .expect("run wheelchair-controller track");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON");
    // The bound (the seed reports 6 cm^2 for its system simulation).
    let mse = v["mse_cm2"].as_f64().expect("mse_cm2");
    assert!(mse > 0.0 && mse <= 2.0, "{v}");
    assert!(v["max_error_m"].as_f64().unwrap() < 0.10, "{v}");
    // The wheel-speed limit of the default config is 4.5 rad/s.
    let w = v["max_wheel_speed_rad_s"].as_f64().unwrap();
    assert!(w > 1.0 && w < 4.5 * 1.05, "{v}");
    assert_eq!(v["goal_reached"], true);
    // As the service drives (`--axle-on-path`): the axle centre keeps closer to the path than
    // in the seed's formulation, where it trails P_l on the inside of the bends.
    let axle = env
        .command("wheelchair-controller")
        .args(["track", "--reference", "cosine", "--json", "--axle-on-path"])
        .output()
        .expect("run wheelchair-controller track --axle-on-path");
    assert!(axle.status.success());
    let a: serde_json::Value = serde_json::from_slice(&axle.stdout).expect("JSON");
    assert_eq!(a["goal_reached"], true);
    let (seed_rms, axle_rms) = (
        v["rms_axle_off_path_m"].as_f64().unwrap(),
        a["rms_axle_off_path_m"].as_f64().unwrap(),
    );
    assert!(axle_rms < 0.7 * seed_rms, "{a} against {v}");
}

#[test]
fn bad_config_key_exits_2_naming_it() {
    let env = TestEnv::new("ctl_cfg");
    env.assert_config_rejected(
        "wheelchair-controller",
        "[controller]\nmax_sped_m_s = 1.0\n",
        "max_sped_m_s",
    );
}

/// Newest wheel command received within `timeout` that satisfies `pred`.
fn command_where(
    cmds: &Subscriber<WheelCommand>,
    timeout: Duration,
    what: &str,
    mut pred: impl FnMut(&WheelCommand) -> bool,
) -> WheelCommand {
    wait_for(timeout, what, || {
        let mut found = None;
        while let Some(c) = cmds.take().unwrap() {
            if pred(&c) {
                found = Some(*c);
            }
        }
        found
    })
}

#[test]
fn live_service_drives_traces_stops_on_request_and_on_a_stale_pose() {
    let mut env = TestEnv::new("ctl_live");
    let rt = env.runtime("controller_test");
    let path_pub = rt.publisher(&topics::PATH).unwrap();
    let pose_pub = rt.publisher(&topics::POSE).unwrap();
    let scan_pub = rt.publisher(&topics::SCAN).unwrap();
    let stop_pub = rt.publisher(&topics::STOP).unwrap();
    let cmds = rt.subscriber(&topics::WHEEL_COMMAND).unwrap();
    let health = rt.subscriber(&topics::health("controller")).unwrap();
    env.spawn("controller", "wheelchair-controller", &["run"]);

    // Wait until the service loop runs (its first command: all its subscribers exist, so a
    // path sent now reaches it), then give it a 5 m straight path.
    let first = command_where(
        &cmds,
        Duration::from_secs(20),
        "the first wheel command",
        |_| true,
    );
    assert_eq!(first.stop, 1, "no pose, no path: it must command a stop");
    path_pub
        .publish(None, monotonic_ns(), |p| {
            p.status = PathStatus::Ok as u8;
            p._pad = [0; 3];
            p.goal_id = 1;
            p.count = 2;
            p.points[0] = [0.0, 0.0];
            p.points[1] = [5.0, 0.0];
            p.goal_x = 5.0;
            p.goal_y = 0.0;
        })
        .unwrap();

    // Feed a clear scan and a tracking pose (P_l at the path start) at 20 Hz, each pose
    // caused by the scan just sent: the command's origin must be that scan.
    let publish_inputs = |scan_seq: u64| -> u64 {
        let t = monotonic_ns();
        scan_pub
            .publish(None, t, |s| {
                s.count = 682;
                s.angle_min = -120f32.to_radians();
                s.angle_increment = (240f32 / 681.0).to_radians();
                s.range_min_m = 0.02;
                s.range_max_m = 5.6;
                s.scan_time_s = 0.1;
                s.ranges_mm[..682].fill(5600);
                s._pad = [0; 6];
            })
            .unwrap();
        let scan_header = Header {
            seq: scan_seq,
            stamp_ns: t,
            sent_ns: t,
            origin_stamp_ns: t,
            origin_seq: scan_seq,
        };
        pose_pub
            .publish(Some(&scan_header), t, |p| {
                p.x = -0.27;
                p.y = 0.0;
                p.theta = 0.0;
                p.covariance = [0.0; 9];
                p.status = PoseStatus::Tracking as u8;
                p._pad = [0; 3];
                p.particles = 100;
            })
            .unwrap();
        t
    };

    let mut scan_seq = 1000;
    let mut sent: Vec<u64> = Vec::new();
    let moving = wait_for(Duration::from_secs(10), "a moving wheel command", || {
        scan_seq += 1;
        sent.push(publish_inputs(scan_seq));
        std::thread::sleep(Duration::from_millis(50));
        let mut found = None;
        while let Some(c) = cmds.take().unwrap() {
            if c.stop == 0 && c.omega[0] > 0.0 {
                found = Some(*c);
            }
        }
        found
    });
    assert!(
        (moving.omega[0] - moving.omega[1]).abs() < 1e-9,
        "{moving:?}"
    );
    // End-to-end tracing: the command's origin is one of the scans we sent, with its sequence.
    let h = moving.header;
    assert!(
        sent.contains(&h.origin_stamp_ns) && h.origin_seq > 1000,
        "origin {h:?} is not one of the scans"
    );

    // The console's stop button: honoured at once (the next command stops).
    stop_pub
        .publish(None, monotonic_ns(), |s| {
            s.stop = 1;
            s._pad = [0; 7];
        })
        .unwrap();
    publish_inputs(scan_seq + 1);
    command_where(
        &cmds,
        Duration::from_secs(2),
        "a stop command after stop=1",
        |c| c.stop == 1 && c.omega == [0.0, 0.0],
    );
    let h = wait_for(Duration::from_secs(2), "health showing the stop", || {
        health
            .take()
            .unwrap()
            .filter(|h| h.counters[1] == 1)
            .map(|h| *h)
    });
    assert_eq!(h.flags & HEALTH_FLAG_GOAL_REACHED, 0);
    // Resume.
    stop_pub
        .publish(None, monotonic_ns(), |s| {
            s.stop = 0;
            s._pad = [0; 7];
        })
        .unwrap();
    let mut last_pose_ns = 0;
    wait_for(Duration::from_secs(5), "moving again after stop=0", || {
        scan_seq += 1;
        last_pose_ns = publish_inputs(scan_seq);
        std::thread::sleep(Duration::from_millis(50));
        let mut found = None;
        while let Some(c) = cmds.take().unwrap() {
            if c.stop == 0 {
                found = Some(());
            }
        }
        found
    });

    // The localizer falls silent: within the 300 ms timeout (plus scheduling slack) the
    // commands stop, and health reports the stale pose (reason code 3).
    let c = command_where(
        &cmds,
        Duration::from_secs(3),
        "a stop for the stale pose",
        |c| c.stop == 1,
    );
    let age_ms = c.header.stamp_ns.saturating_sub(last_pose_ns) as f64 * 1e-6;
    assert!(
        age_ms > 300.0,
        "stopped when the pose was only {age_ms} ms old"
    );
    wait_for(
        Duration::from_secs(2),
        "health reason code 3 (pose stale)",
        || {
            health
                .take()
                .unwrap()
                .filter(|h| h.counters[1] == 3)
                .map(|_| ())
        },
    );
}
