//! `wheelchair-probe`: a test-only service built on the runtime, used by the process-level
//! tests to exercise the transport between real processes (ordering, history, namespaces,
//! layout checks) without depending on any real service.

use clap::{Parser, Subcommand};
use shared_types::msg::*;
use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::process::ExitCode;
use std::time::Duration;
use wheelchair_runtime::{Cycle, Flow, Runtime, Wake};

#[derive(Parser)]
#[command(about = "Test-only publisher/subscriber built on the wheelchair runtime")]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// Publish COUNT laser scans, one every INTERVAL_US microseconds, then exit.
    PublishScans {
        #[arg(long, default_value_t = 1000)]
        count: u64,
        #[arg(long, default_value_t = 2000)]
        interval_us: u64,
        /// Subscriber queue of the scan topic; 0 = the real topic's (4). Both ends must agree.
        #[arg(long, default_value_t = 0)]
        buffer: u32,
    },
    /// Receive COUNT scans (or time out) and print a JSON summary.
    SubscribeScans {
        #[arg(long, default_value_t = 1000)]
        count: u64,
        #[arg(long, default_value_t = 30)]
        timeout_s: u64,
        /// Subscriber queue of the scan topic; 0 = the real topic's (4). Both ends must agree.
        #[arg(long, default_value_t = 0)]
        buffer: u32,
    },
    /// Publish one full-capacity grid, then keep serving it (history) until terminated.
    PublishGrid,
    /// Wait for a grid (history) and print a JSON summary.
    SubscribeGrid {
        #[arg(long, default_value_t = 5)]
        timeout_s: u64,
    },
    /// Try to subscribe to `scan` with a different layout under the same type name.
    WrongLayout,
    /// Print the pipeline's state (true pose, estimate, path, controller) for SECONDS, sending a
    /// goal first when one is given.
    Watch {
        #[arg(long, default_value_t = 10)]
        seconds: u64,
        #[arg(long, num_args = 2, value_names = ["X", "Y"], allow_negative_numbers = true)]
        goal: Option<Vec<f64>>,
    },
    /// Publish a health-reporting idle loop until terminated (a stand-in service).
    Idle {
        /// Service name to report health as.
        #[arg(long, default_value = "probe")]
        name: String,
    },
}

/// The scan topic, with a deeper subscriber queue when `buffer` > 0.
fn scan_topic(buffer: u32) -> shared_types::Topic<LaserScan> {
    match buffer {
        0 => topics::SCAN,
        n => shared_types::Topic::new("scan", shared_types::topics::Qos::stream(n)),
    }
}

fn scan_pattern(seq: u64, i: usize) -> u16 {
    ((seq as usize * 31 + i * 7) % 5000 + 20) as u16
}

fn grid_pattern(k: usize) -> u8 {
    ((k * 13 + k / 2048) % 255) as u8
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    wheelchair_runtime::exit_code("wheelchair-probe", run(cli.cmd))
}

fn run(cmd: Cmd) -> anyhow::Result<()> {
    match cmd {
        Cmd::PublishScans {
            count,
            interval_us,
            buffer,
        } => {
            let rt = Runtime::new("probe-pub")?;
            let scans = rt.publisher(&scan_topic(buffer))?;
            let mut sent = 0u64;
            rt.run(Cycle::every(Duration::from_micros(interval_us)), |_| {
                let seq = sent + 1;
                scans.publish(None, monotonic_ns(), |s| {
                    s.count = 682;
                    s.angle_min = -2.0944;
                    s.angle_increment = 0.006136;
                    s.range_min_m = 0.02;
                    s.range_max_m = 5.6;
                    s.scan_time_s = 0.1;
                    for i in 0..682 {
                        s.ranges_mm[i] = scan_pattern(seq, i);
                    }
                })?;
                sent += 1;
                Ok(if sent >= count {
                    Flow::Stop
                } else {
                    Flow::Continue
                })
            })
        }
        Cmd::SubscribeScans {
            count,
            timeout_s,
            buffer,
        } => {
            let rt = Runtime::new("probe-sub")?;
            let scans = rt.subscriber(&scan_topic(buffer))?;
            println!("ready");
            let start = monotonic_ns();
            let (mut received, mut last_seq, mut in_order, mut intact) = (0u64, 0u64, true, true);
            let mut first_seq = 0;
            rt.run(
                Cycle::every(Duration::from_millis(100)).input(&scans, None),
                |wake| {
                    if let Wake::Input(_) = wake {
                        while let Some(s) = scans.take()? {
                            let h = s.header();
                            if received == 0 {
                                first_seq = h.seq;
                            }
                            in_order &= h.seq == last_seq + 1;
                            intact &= h.origin_seq == h.seq
                                && h.origin_stamp_ns == h.stamp_ns
                                && h.sent_ns >= h.stamp_ns
                                && s.count == 682
                                && (0..682).all(|i| s.ranges_mm[i] == scan_pattern(h.seq, i));
                            last_seq = h.seq;
                            received += 1;
                        }
                    }
                    let timed_out = monotonic_ns() - start > timeout_s * 1_000_000_000;
                    Ok(if received >= count || timed_out {
                        Flow::Stop
                    } else {
                        Flow::Continue
                    })
                },
            )?;
            println!(
                "{}",
                serde_json::json!({"received": received, "first_seq": first_seq, "last_seq": last_seq,
                                   "in_order": in_order, "headers_intact": intact})
            );
            Ok(())
        }
        Cmd::PublishGrid => {
            let rt = Runtime::new("probe-grid")?;
            let grid = rt.publisher(&topics::GRID)?;
            grid.publish(None, monotonic_ns(), |g| {
                g.width = GRID_MAX_WIDTH;
                g.height = GRID_MAX_HEIGHT;
                g.resolution = 0.05;
                g.origin_x = -51.2;
                g.origin_y = -51.2;
                g.version = 1;
                for (k, c) in g.cells.iter_mut().enumerate() {
                    *c = grid_pattern(k);
                }
            })?;
            println!("sent");
            rt.run(Cycle::on_input(), |_| Ok(Flow::Continue))
        }
        Cmd::SubscribeGrid { timeout_s } => {
            let rt = Runtime::new("probe-grid-sub")?;
            let grid = rt.subscriber(&topics::GRID)?;
            let start = monotonic_ns();
            let mut summary = serde_json::json!({"received": false});
            rt.run(Cycle::every(Duration::from_millis(50)).input(&grid, None), |_| {
                if let Some(g) = grid.latest()? {
                    let ok = g.cells().iter().enumerate().all(|(k, &c)| c == grid_pattern(k));
                    summary = serde_json::json!({"received": true, "width": g.width, "height": g.height,
                                                 "version": g.version, "cells_intact": ok});
                    return Ok(Flow::Stop);
                }
                Ok(if monotonic_ns() - start > timeout_s * 1_000_000_000 { Flow::Stop } else { Flow::Continue })
            })?;
            println!("{summary}");
            Ok(())
        }
        Cmd::WrongLayout => {
            use iceoryx2::prelude::ZeroCopySend;
            /// Same type name as the real scan, but 4 bytes shorter: a stale build.
            #[repr(C)]
            #[derive(Clone, Copy, Debug, bytemuck::Pod, bytemuck::Zeroable, ZeroCopySend)]
            #[type_name("wheelchair::LaserScan")]
            struct OldScan {
                header: Header,
                ranges: [u16; 1000],
            }
            impl Message for OldScan {
                fn header(&self) -> &Header {
                    &self.header
                }
                fn header_mut(&mut self) -> &mut Header {
                    &mut self.header
                }
            }
            let rt = Runtime::new("probe-old")?;
            let topic: shared_types::Topic<OldScan> =
                shared_types::Topic::new("scan", topics::SCAN.qos);
            rt.subscriber(&topic)?;
            Ok(())
        }
        Cmd::Watch { seconds, goal } => {
            let rt = Runtime::new("probe-watch")?;
            let truth = rt.subscriber(&topics::TRUTH_POSE)?;
            let pose = rt.subscriber(&topics::POSE)?;
            let path = rt.subscriber(&topics::PATH)?;
            let ctl = rt.subscriber(&topics::health("controller"))?;
            let verdict = rt.subscriber(&topics::RUN_VERDICT)?;
            let goals = rt.publisher(&topics::GOAL)?;
            let start = monotonic_ns();
            let mut last = 0u64;
            let (mut t, mut p, mut pa, mut c, mut v) = (None, None, None, None, None);
            rt.run(Cycle::every(Duration::from_millis(50)), |_| {
                let now = monotonic_ns();
                if let Some(g) = &goal {
                    if now - start > 500_000_000
                        && now - start < 3_000_000_000
                        && (now - last) > 400_000_000
                    {
                        goals.send_copy(
                            None,
                            now,
                            &Goal {
                                goal_id: start,
                                x: g[0],
                                y: g[1],
                                ..bytemuck::Zeroable::zeroed()
                            },
                        )?;
                    }
                }
                if let Some(x) = truth.latest()? {
                    t = Some(*x);
                }
                if let Some(x) = pose.latest()? {
                    p = Some(*x);
                }
                if let Some(x) = path.latest()? {
                    pa = Some((x.status().name(), x.count, x.goal_id));
                }
                if let Some(x) = ctl.latest()? {
                    c = Some((x.counters, read_str(&x.text).to_string(), x.flags));
                }
                if let Some(x) = verdict.latest()? {
                    v = Some((x.collisions, x.min_clearance_m));
                }
                if now - last > 500_000_000 {
                    last = now;
                    println!(
                        "t={:.1} truth={:?} est={:?} path={:?} ctl={:?} verdict={:?}",
                        (now - start) as f64 * 1e-9,
                        t.map(|t| (
                            format!("{:.2}", t.x),
                            format!("{:.2}", t.y),
                            format!("{:.2}", t.theta),
                            format!("{:.2}", t.v)
                        )),
                        p.map(|p| (
                            format!("{:.2}", p.x),
                            format!("{:.2}", p.y),
                            p.status().name(),
                            p.particles
                        )),
                        pa,
                        c,
                        v
                    );
                }
                Ok(if now - start > seconds * 1_000_000_000 {
                    Flow::Stop
                } else {
                    Flow::Continue
                })
            })
        }
        Cmd::Idle { name } => {
            let rt = Runtime::new(&name)?;
            rt.run(Cycle::every(Duration::from_millis(100)), |_| {
                Ok(Flow::Continue)
            })
        }
    }
}
