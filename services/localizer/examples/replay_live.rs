//! Replays a file written by the `record` example through the library and compares the poses
//! with the simulation's true pose:
//! `cargo run --release --example replay_live -- LIVE.bin CONFIG.toml [--every]`.
//!
//! Prints one line per scan: time, true pose, the replayed estimate's error, the live
//! localizer's error (from the recorded `pose` messages), status, fit and particle count; and a
//! summary. Used to find why the live pipeline drifted where the in-process simulation did not.

use shared_types::msg::{LaserScan, Odometry, PoseEstimate, TruthPose};
use std::collections::VecDeque;
use wheelchair_localizer::pose::wrap_angle;
use wheelchair_localizer::{Localizer, LocalizerConfig, Pose};

enum Rec {
    Scan(Box<LaserScan>),
    Odom(Odometry),
    Truth(TruthPose),
    Pose(PoseEstimate),
}

fn read(path: &str) -> anyhow::Result<Vec<(u64, Rec)>> {
    let b = std::fs::read(path)?;
    let mut k = 0;
    let mut out = Vec::new();
    while k + 13 <= b.len() {
        let tag = b[k];
        let t = u64::from_le_bytes(b[k + 1..k + 9].try_into()?);
        let n = u32::from_le_bytes(b[k + 9..k + 13].try_into()?) as usize;
        let body = &b[k + 13..k + 13 + n];
        k += 13 + n;
        let r = match tag {
            b'S' => Rec::Scan(Box::new(bytemuck::pod_read_unaligned(body))),
            b'O' => Rec::Odom(bytemuck::pod_read_unaligned(body)),
            b'T' => Rec::Truth(bytemuck::pod_read_unaligned(body)),
            b'P' => Rec::Pose(bytemuck::pod_read_unaligned(body)),
            _ => anyhow::bail!("bad tag at {k}"),
        };
        out.push((t, r));
    }
    Ok(out)
}

fn truth_at(truth: &VecDeque<TruthPose>, stamp: u64) -> Option<Pose> {
    let k = truth.partition_point(|t| t.header.stamp_ns <= stamp);
    if k == 0 || k >= truth.len() {
        return None;
    }
    let (a, b) = (&truth[k - 1], &truth[k]);
    let f =
        (stamp - a.header.stamp_ns) as f64 / (b.header.stamp_ns - a.header.stamp_ns).max(1) as f64;
    Some(Pose::new(
        a.x + f * (b.x - a.x),
        a.y + f * (b.y - a.y),
        wrap_angle(a.theta + f * wrap_angle(b.theta - a.theta)),
    ))
}

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let recs = read(&args[1])?;
    let text = std::fs::read_to_string(&args[2])?;
    let table: toml::Table = text.parse()?;
    let mut section = match table.get("localizer") {
        Some(toml::Value::Table(t)) => t.clone(),
        _ => toml::Table::new(),
    };
    // KEY=VALUE arguments override the config (TOML values).
    for a in &args[3..] {
        if let Some((k, v)) = a.split_once('=') {
            let t: toml::Table = format!("x = {v}").parse()?;
            section.insert(k.to_string(), t["x"].clone());
        }
    }
    let cfg: LocalizerConfig = toml::Value::Table(section).try_into()?;
    let every = args.iter().any(|a| a == "--every");
    let map_path = cfg.map.clone().expect("a static map");
    let map = shared_types::map::GridMap::load_yaml(std::path::Path::new(&map_path))?;
    let mut loc = Localizer::new(&cfg);
    loc.set_map(map)?;
    let mut truth = VecDeque::new();
    let mut live: Vec<PoseEstimate> = Vec::new();
    let mut scans = Vec::new();
    for (_, r) in &recs {
        match r {
            Rec::Truth(t) => truth.push_back(*t),
            Rec::Pose(p) => live.push(*p),
            _ => {}
        }
    }
    let (mut se, mut n, mut worst) = (0.0, 0usize, 0.0f64);
    let (mut se_live, mut n_live) = (0.0, 0usize);
    let mut min_ratio = f64::INFINITY;
    let (mut along, mut cross, mut nmove) = (0.0, 0.0, 0usize);
    let t0 = recs.first().map(|r| r.0).unwrap_or(0);
    for (t, r) in &recs {
        match r {
            Rec::Odom(o) => loc.on_odometry_msg(o),
            Rec::Scan(s) => {
                let Some(out) = loc.on_scan(s) else { continue };
                let Some(tp) = truth_at(&truth, s.header.stamp_ns) else {
                    continue;
                };
                let e = out.pose.distance(tp);
                let d = tp.between(out.pose);
                let moving = truth
                    .iter()
                    .rev()
                    .find(|t| t.header.stamp_ns <= s.header.stamp_ns)
                    .is_some_and(|t| t.v.abs() > 0.2);
                if moving {
                    along += d.x;
                    cross += d.y;
                    nmove += 1;
                }
                let ea = wrap_angle(out.pose.theta - tp.theta).to_degrees();
                se += e * e;
                n += 1;
                worst = worst.max(e);
                let lp = live
                    .iter()
                    .find(|p| p.header.stamp_ns == s.header.stamp_ns)
                    .map(|p| Pose::new(p.x, p.y, p.theta));
                let el = lp.map(|p| p.distance(tp)).unwrap_or(f64::NAN);
                if el.is_finite() {
                    se_live += el * el;
                    n_live += 1;
                }
                let st = loc.last_update();
                if out.update.is_some()
                    && out.status == shared_types::PoseStatus::Tracking
                    && st.w_slow > 0.0
                {
                    min_ratio = min_ratio.min(st.w_fast / st.w_slow);
                }
                if every || e > 0.1 || out.update.is_some() && st.w_fast < cfg.lost_fit_min {
                    println!(
                        "{:7.2} truth ({:6.2},{:6.2},{:6.1}) err {:5.3} m {:5.1} deg live {:5.3} {:?} fit {:.2}/{:.2} n {} {}",
                        (*t - t0) as f64 * 1e-9,
                        tp.x,
                        tp.y,
                        tp.theta.to_degrees(),
                        e,
                        ea,
                        el,
                        out.status,
                        st.w_fast,
                        st.w_slow,
                        out.particles,
                        if out.update.is_some() { "U" } else { "" }
                    );
                }
                scans.push(e);
            }
            _ => {}
        }
    }
    println!(
        "moving: mean along-track error {:+.1} mm, cross-track {:+.1} mm over {nmove} scans",
        along / nmove.max(1) as f64 * 1e3,
        cross / nmove.max(1) as f64 * 1e3
    );
    println!(
        "replayed {n} scans: rmse {:.3} m, worst {:.3} m; live rmse {:.3} m over {n_live}; lost events {}, min fit ratio {:.2}",
        (se / n.max(1) as f64).sqrt(),
        worst,
        (se_live / n_live.max(1) as f64).sqrt(),
        loc.counters().lost_events,
        min_ratio
    );
    Ok(())
}
