//! Which beam-angle rule fits the CARMEN logs: every log's scans projected from their corrected
//! poses with each candidate rule, and the number of distinct 5 cm cells their endpoints hit.
//! Walls drawn with the wrong angles smear over more cells, so fewer cells is a sharper map.
//!
//! ```text
//! cargo run --release -p shared-types --example beam_rule -- LOG...
//! ```
//! (default: the four logs of `tests/data/` and `tests/data/logs/`).

use shared_types::carmen::{read_flaser, NO_RETURN_M};
use std::collections::HashSet;
use std::path::PathBuf;

fn main() {
    let mut logs: Vec<PathBuf> = std::env::args().skip(1).map(PathBuf::from).collect();
    if logs.is_empty() {
        let data = PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/../tests/data"));
        logs.push(data.join("intel-corrected.log.gz"));
        for name in ["freiburg-101", "seattle", "orebro"] {
            logs.push(data.join(format!("logs/{name}-corrected.log.gz")));
        }
    }
    const PI: f64 = std::f64::consts::PI;
    type Rule = fn(usize) -> (f64, f64);
    let rules: [(&str, Rule); 3] = [
        ("fov/n", |n| (-PI / 2.0, PI / n as f64)),
        ("fov/(n-1)", |n| (-PI / 2.0, PI / (n - 1) as f64)),
        ("centred fov/n", |n| {
            (-PI / 2.0 + PI / (2 * n) as f64, PI / n as f64)
        }),
    ];
    println!(
        "{:<28} {:>6} {:>14} {:>14} {:>14}",
        "log", "beams", rules[0].0, rules[1].0, rules[2].0
    );
    for log in &logs {
        let scans = read_flaser(log).unwrap_or_else(|e| panic!("{e}"));
        let n = scans.first().map_or(0, |s| s.ranges_m.len());
        let counts: Vec<usize> = rules
            .iter()
            .map(|(_, rule)| {
                let mut cells = HashSet::new();
                for s in &scans {
                    let (min, step) = rule(s.ranges_m.len());
                    let [x, y, th] = s.pose;
                    for (i, &r) in s.ranges_m.iter().enumerate() {
                        if r <= 0.0 || r >= NO_RETURN_M || r > 20.0 {
                            continue;
                        }
                        let a = th + min + i as f64 * step;
                        let (ex, ey) = (x + r as f64 * a.cos(), y + r as f64 * a.sin());
                        cells.insert(((ex / 0.05).floor() as i64, (ey / 0.05).floor() as i64));
                    }
                }
                cells.len()
            })
            .collect();
        let name = log
            .file_name()
            .map_or_else(String::new, |f| f.to_string_lossy().into_owned());
        println!(
            "{name:<28} {n:>6} {:>14} {:>14} {:>14}",
            counts[0], counts[1], counts[2]
        );
    }
}
