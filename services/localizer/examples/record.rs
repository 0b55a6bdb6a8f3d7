//! Records what the localizer sees in a live pipeline, for replaying it offline:
//! `WHEELCHAIR_NS=<ns> cargo run --release --example record -- OUT.bin [SECONDS]`.
//!
//! Subscribes `scan`, `odom`, `truth_pose` (simulation) and `pose` in the namespace of the
//! environment and appends one record per message: tag byte (`S`, `O`, `T`, `P`), the receive
//! time (u64 ns, little endian), the message length (u32) and the message bytes. The
//! `replay_live` example feeds such a file through the library in the order it was received.

use shared_types::time::monotonic_ns;
use shared_types::topics;
use std::io::Write;
use std::time::Duration;
use wheelchair_runtime::{Cycle, Flow, Runtime};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = args.get(1).cloned().unwrap_or_else(|| "live.bin".into());
    let secs: f64 = args.get(2).and_then(|s| s.parse().ok()).unwrap_or(120.0);
    let rt = Runtime::new("loc-record")?;
    let scans = rt.subscriber(&topics::SCAN)?;
    let odom = rt.subscriber(&topics::ODOMETRY)?;
    let truth = rt.subscriber(&topics::TRUTH_POSE)?;
    let pose = rt.subscriber(&topics::POSE)?;
    let mut f = std::io::BufWriter::new(std::fs::File::create(&out)?);
    let end = monotonic_ns() + (secs * 1e9) as u64;
    let mut put = |tag: u8, bytes: &[u8]| -> std::io::Result<()> {
        f.write_all(&[tag])?;
        f.write_all(&monotonic_ns().to_le_bytes())?;
        f.write_all(&(bytes.len() as u32).to_le_bytes())?;
        f.write_all(bytes)
    };
    rt.run(Cycle::every(Duration::from_millis(2)), |_| {
        while let Some(m) = odom.take()? {
            put(b'O', bytemuck::bytes_of(&*m))?;
        }
        while let Some(m) = truth.take()? {
            put(b'T', bytemuck::bytes_of(&*m))?;
        }
        while let Some(m) = scans.take()? {
            put(b'S', bytemuck::bytes_of(&*m))?;
        }
        while let Some(m) = pose.take()? {
            put(b'P', bytemuck::bytes_of(&*m))?;
        }
        Ok(if monotonic_ns() > end {
            Flow::Stop
        } else {
            Flow::Continue
        })
    })?;
    Ok(())
}
