//! Unit tests of the log replay: CARMEN and BreezySLAM parsing, pacing, odometry.

use super::*;

fn data(name: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/data")
        .join(name)
}

#[test]
fn intel_log_has_910_scans_and_14541_odometry_readings() {
    let log = RecordedLog::load(&data("intel-corrected.log.gz"), &ReplayConfig::default()).unwrap();
    assert_eq!(log.scan_count(), 910);
    assert_eq!(log.odom_count(), 14541);
    let s = log.scans().next().unwrap();
    assert_eq!(s.ranges_mm.len(), 180);
    assert_eq!(s.ranges_mm[0], 1090); // "FLASER 180 1.09 ..."
    assert!((s.angle_increment.to_degrees() - 1.0).abs() < 1e-5);
    assert!((s.angle_min.to_degrees() + 90.0).abs() < 1e-4);
    assert!((s.time_s - 32.9068).abs() < 1e-9);
    // time-ordered
    assert!(log
        .records
        .windows(2)
        .all(|w| w[0].time_s() <= w[1].time_s()));
}

#[test]
fn breezy_log_has_756_scans_over_74_6_s() {
    let log = RecordedLog::load(&data("exp1.dat"), &ReplayConfig::default()).unwrap();
    assert_eq!(log.scan_count(), 756);
    assert_eq!(log.odom_count(), 756);
    // 212387282 us to 287007421 us
    assert!(
        (log.duration_s() - 74.620139).abs() < 1e-6,
        "{}",
        log.duration_s()
    );
    let s = log.scans().next().unwrap();
    assert_eq!(s.ranges_mm.len(), 682);
    assert!((s.angle_min.to_degrees() + 119.53125).abs() < 1e-4);
    // the first line's ranges start "0 0 0 ..." (error codes) and are invalid
    assert_eq!(s.ranges_mm[0], shared_types::RANGE_INVALID);
    // mean scan spacing ~ 0.0988 s (about 10 Hz)
    let mean = log.duration_s() / 755.0;
    assert!((mean - 0.0988).abs() < 0.001, "{mean}");
}

#[test]
fn replay_at_recorded_pace_on_a_virtual_clock() {
    let log = RecordedLog::load(&data("exp1.dat"), &ReplayConfig::default()).unwrap();
    let times: Vec<f64> = log.scans().map(|s| s.time_s).collect();
    let mut r = Replayer::new(log, 1.0, false, 2.0);
    let start = 1_000_000_000u64;
    let mut now = start;
    let mut scans = Vec::new();
    // Step a virtual clock in 10 ms ticks, as a service loop would wake.
    while !r.finished() && now < start + 100_000_000_000 {
        while let Some((rec, stamp)) = r.next_due(now) {
            assert!(stamp <= now && now - stamp < 10_000_000, "late or early");
            if let LogRecord::Scan(_) = rec {
                scans.push(stamp);
            }
        }
        now += 10_000_000;
    }
    assert_eq!(scans.len(), 756);
    // Stamps keep the recorded spacing exactly (to the ns rounding).
    for (k, s) in scans.iter().enumerate() {
        let want = start + ((times[k] - times[0]) * 1e9) as u64;
        assert!(s.abs_diff(want) <= 1, "scan {k}");
    }
    let span_s = (scans[755] - scans[0]) as f64 * 1e-9;
    assert!((span_s - 74.620139).abs() < 1e-6);
    // finished within one tick of the last record's due time
    assert!(now - scans[755] <= 20_000_000);
}

#[test]
fn speed_factor_scales_the_pace_and_loop_repeats() {
    let log = RecordedLog::load(&data("intel-corrected.log.gz"), &ReplayConfig::default()).unwrap();
    let dur = log.duration_s();
    let mut r = Replayer::new(log, 4.0, true, 2.0);
    let start = 0u64;
    let mut now = start;
    let mut scans = 0;
    let mut first_pass_end = None;
    while r.passes < 1 || scans < 910 + 10 {
        while let Some((rec, _)) = r.next_due(now) {
            if let LogRecord::Scan(_) = rec {
                scans += 1;
                if scans == 910 {
                    first_pass_end = Some(now);
                }
            }
        }
        now += 20_000_000;
        assert!(now < 2_000_000_000_000, "replay never looped");
    }
    // The first pass of the Intel log (~dur s recorded) took dur / 4 on the clock.
    let t = first_pass_end.unwrap() as f64 * 1e-9;
    assert!(t <= dur / 4.0 + 0.05, "{t} vs {}", dur / 4.0);
    assert!(t >= dur / 4.0 - 5.0, "{t} vs {}", dur / 4.0);
    assert_eq!(r.passes, 1);
}

#[test]
fn speed_zero_is_unpaced() {
    let log = RecordedLog::load(&data("exp1.dat"), &ReplayConfig::default()).unwrap();
    let n = log.records.len();
    let mut r = Replayer::new(log, 0.0, false, 1.0);
    let mut now = 5u64;
    let mut got = 0;
    while !r.finished() {
        while r.next_due(now).is_some() {
            got += 1;
        }
        now += 1_000_000;
    }
    assert_eq!(got, n);
    // one record per ms: 1512 records in about 1.5 s instead of 74.6 s
    assert!((now as f64 * 1e-9) < 1.6);
}

#[test]
fn breezy_odometry_integrates_the_ticks() {
    let cfg = ReplayConfig::default();
    let log = RecordedLog::load(&data("exp1.dat"), &cfg).unwrap();
    let odo: Vec<&LogOdom> = log
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Odom(o) => Some(o),
            _ => None,
        })
        .collect();
    // first line "212387282 14710 29221 25178 ...": left 29221, right 25178 ticks
    let rad = std::f64::consts::TAU / 4000.0;
    assert!((odo[0].wheel_angle[0] - 29221.0 * rad).abs() < 1e-9);
    assert!((odo[0].wheel_angle[1] - 25178.0 * rad).abs() < 1e-9);
    assert_eq!((odo[0].x, odo[0].y), (0.0, 0.0));
    // The rover moves: the path length is the sum of forward steps.
    let last = odo.last().unwrap();
    assert!(last.x.hypot(last.y) > 1.0, "rover barely moved: {last:?}");
    assert!(odo.iter().all(|o| o.v.abs() < 3.0), "implausible speed");
}

/// Beam shift (in steps) that best aligns scan `b` to scan `a`: `a[i + s] ~ b[i]`, i.e.
/// the rover turned by `+s` steps between them. Median absolute difference over beams
/// valid in both (20 mm .. 4 m).
fn best_shift(a: &[u16], b: &[u16], max: i64) -> Option<i64> {
    let mut best: Option<(u32, i64)> = None;
    for s in -max..=max {
        let mut d: Vec<u32> = (0..b.len() as i64)
            .filter_map(|i| {
                let j = i + s;
                if j < 0 || j >= a.len() as i64 {
                    return None;
                }
                let (x, y) = (a[j as usize], b[i as usize]);
                ((20..4000).contains(&x) && (20..4000).contains(&y))
                    .then(|| (x as i32 - y as i32).unsigned_abs())
            })
            .collect();
        if d.len() < 200 {
            continue;
        }
        let mid = d.len() / 2;
        let med = *d.select_nth_unstable(mid).1;
        if best.is_none_or(|(m, _)| med < m) {
            best = Some((med, s));
        }
    }
    best.map(|(_, s)| s)
}

#[test]
fn breezy_odometry_heading_agrees_with_the_scans() {
    // The publishers' constants (77 / 165) checked against the laser itself: when the
    // rover turns, the range profile shifts by the turn angle. Over 1 s blocks (10 scan
    // pairs; long enough that a time offset between encoders and laser does not matter)
    // that turned more than 5 degrees, the least-squares ratio of scan rotation to
    // odometry rotation is the heading gain's error. Measured: 1.02 over 39 blocks.
    let log = RecordedLog::load(&data("exp1.dat"), &ReplayConfig::default()).unwrap();
    let scans: Vec<&LogScan> = log.scans().collect();
    let odo: Vec<&LogOdom> = log
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Odom(o) => Some(o),
            _ => None,
        })
        .collect();
    let step = std::f64::consts::TAU / 1024.0;
    let d_scan: Vec<f64> = (0..scans.len() - 1)
        .map(|k| {
            best_shift(&scans[k].ranges_mm, &scans[k + 1].ranges_mm, 40).unwrap_or(0) as f64 * step
        })
        .collect();
    let d_odo: Vec<f64> = (0..scans.len() - 1)
        .map(|k| odo[k + 1].theta - odo[k].theta)
        .collect();
    let (mut sxy, mut sxx, mut n) = (0.0, 0.0, 0);
    for block in 0..d_odo.len() / 10 {
        let r = block * 10..block * 10 + 10;
        let x: f64 = d_odo[r.clone()].iter().sum();
        let y: f64 = d_scan[r].iter().sum();
        if x.abs() >= 5f64.to_radians() {
            sxy += x * y;
            sxx += x * x;
            n += 1;
        }
    }
    let gain = sxy / sxx;
    // Per pair, the scans' rotation trails the odometry's: the cross-correlation of the two
    // rotation series peaks one or two scans later (the encoders on a line lead its scan
    // by about 0.1-0.15 s; `dat_odometry_shift_s` can compensate).
    let corr = |lag: usize| -> f64 {
        (0..d_odo.len() - lag)
            .map(|k| d_odo[k] * d_scan[k + lag])
            .sum()
    };
    let c: Vec<f64> = (0..4).map(corr).collect();
    eprintln!("{n} turning blocks, scan/odometry rotation {gain:.3}; correlation by lag {c:.4?}");
    assert!(n >= 30, "only {n} turning blocks");
    assert!((gain - 1.0).abs() < 0.1, "heading gain off: ratio {gain}");
    assert!(c[1] > c[0] && c[2] > c[0], "no encoder lead: {c:?}");
}

#[test]
fn breezy_odometry_distance_agrees_with_the_scans() {
    // Driving straight by s shortens the range of the beam straight ahead by exactly s on
    // any flat surface it keeps hitting. Over 0.5 s blocks that went straight (< 3 degrees)
    // and more than 0.1 m by odometry, the median shortening of the beams within 3 degrees
    // of straight ahead, against the odometry travel, checks the distance constant (77 mm
    // per radian of left + right wheel angle). Measured: 0.96 over 11 blocks (the rover
    // mostly turns or creeps, so few blocks qualify; 10 % tolerance).
    let log = RecordedLog::load(&data("exp1.dat"), &ReplayConfig::default()).unwrap();
    let scans: Vec<&LogScan> = log.scans().collect();
    let odo: Vec<&LogOdom> = log
        .records
        .iter()
        .filter_map(|r| match r {
            LogRecord::Odom(o) => Some(o),
            _ => None,
        })
        .collect();
    let (mut sxy, mut sxx, mut n) = (0.0, 0.0, 0);
    const BLOCK: usize = 5;
    let mut k = 0;
    while k + BLOCK < scans.len() {
        let (a, b) = (odo[k], odo[k + BLOCK]);
        let dth = b.theta - a.theta;
        let ds = (b.x - a.x).hypot(b.y - a.y);
        let forward = (b.x - a.x) * a.theta.cos() + (b.y - a.y) * a.theta.sin();
        if dth.abs() < 3f64.to_radians() && ds > 0.1 && forward > 0.0 {
            let mut d: Vec<f64> = (340 - 8..=340 + 8)
                .filter_map(|i| {
                    let (r0, r1) = (scans[k].ranges_mm[i], scans[k + BLOCK].ranges_mm[i]);
                    ((20..4000).contains(&r0) && (20..4000).contains(&r1))
                        .then_some((r0 as f64 - r1 as f64) * 1e-3)
                })
                .collect();
            if d.len() >= 9 {
                d.sort_by(f64::total_cmp);
                let y = d[d.len() / 2];
                sxy += ds * y;
                sxx += ds * ds;
                n += 1;
            }
        }
        k += BLOCK;
    }
    let gain = sxy / sxx;
    eprintln!("{n} straight blocks, scan/odometry travel {gain:.3}");
    assert!(n >= 10, "only {n} straight blocks");
    assert!(
        (gain - 1.0).abs() < 0.1,
        "distance constant off: ratio {gain}"
    );
}

#[test]
fn replay_settings_that_would_panic_or_stall_are_refused_by_name() {
    assert!(ReplayConfig::default().validate().is_ok());
    for (cfg, key) in [
        (
            ReplayConfig {
                fast_gap_ms: f64::NAN,
                ..Default::default()
            },
            "fast_gap_ms",
        ),
        (
            ReplayConfig {
                fast_gap_ms: 0.0,
                ..Default::default()
            },
            "fast_gap_ms",
        ),
        (
            ReplayConfig {
                speed: -1.0,
                ..Default::default()
            },
            "speed",
        ),
        (
            ReplayConfig {
                carmen_fov_deg: 0.0,
                ..Default::default()
            },
            "carmen_fov_deg",
        ),
        (
            ReplayConfig {
                dat_range_max_m: f64::INFINITY,
                ..Default::default()
            },
            "dat_range_max_m",
        ),
    ] {
        assert_eq!(cfg.validate().unwrap_err().0, key);
    }
}

#[test]
fn bad_lines_are_reported_with_their_number() {
    let text = "# comment\nFLASER 3 1.0 2.0\n";
    let e = RecordedLog::parse_carmen(text.as_bytes(), &ReplayConfig::default(), "x.log")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("x.log:2:"), "{e}");
    let e = RecordedLog::parse_dat("1 2 3\n".as_bytes(), &ReplayConfig::default(), "y.dat")
        .unwrap_err()
        .to_string();
    assert!(e.starts_with("y.dat:1:"), "{e}");
}
