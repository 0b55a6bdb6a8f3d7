//! An emulated URG-04LX on a pseudo-terminal pair, for tests of the driver and the binary.
//!
//! It speaks SCIP 2.0 (QT, SCIP2.0, VV, PP, BM, SS, MD, GD) with replies built from the bytes of
//! a real capture (`tests/data/urg04lx_gd_scan.bin`): every MD scan carries the capture's 32 data
//! lines unchanged, with a timestamp that advances 100 ms a scan and wraps at 2^24 ms. Its VV
//! reply sends the `SERI` line with a wrong sum, as some URG-04LX firmware does. Faults can be
//! scheduled by scan number: a flipped byte, a truncated line, silence, or the whole device
//! disappearing (the pty pair is closed and a new one appears under a new path later).

use crate::scip::{encode_value, info_line, with_sum, ReplySplitter};
use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// A fault injected into the scan stream.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Fault {
    /// One data character of this scan is changed (the line's sum no longer matches).
    FlipByte,
    /// The second half of one data line of this scan, with its sum, is cut off.
    TruncateLine,
    /// The sensor says nothing (and ignores commands) for this long, then goes on streaming.
    Silence(Duration),
    /// The device disappears (the pty closes) and reappears under a new path after this long,
    /// in the power-on state (laser off, no stream).
    Disappear(Duration),
}

/// What the emulator did, for the test to compare with the driver's counters.
#[derive(Debug, Default)]
pub struct EmulatorStats {
    /// MD scans written.
    pub scans_sent: AtomicU64,
    /// Faults injected.
    pub faults: AtomicU64,
    /// SS commands accepted.
    pub baud_changes: AtomicU64,
    /// Times the device reappeared under a new path.
    pub reappearances: AtomicU64,
}

/// Handle of a running emulator thread; stops it on drop.
pub struct UrgEmulator {
    /// Path of the pty slave the driver should open (changes when the device reappears).
    pub path: Arc<Mutex<String>>,
    /// What the emulator did.
    pub stats: Arc<EmulatorStats>,
    stop: Arc<AtomicBool>,
    thread: Option<std::thread::JoinHandle<()>>,
}

impl Drop for UrgEmulator {
    fn drop(&mut self) {
        self.stop.store(true, Ordering::Relaxed);
        if let Some(t) = self.thread.take() {
            let _ = t.join();
        }
    }
}

/// The data lines (with sums) and timestamp of a GD/MD capture.
fn capture_lines(capture: &[u8]) -> Vec<Vec<u8>> {
    let mut s = ReplySplitter::new();
    let mut lines = Vec::new();
    s.push(capture, |r| {
        if lines.is_empty() {
            lines = r;
        }
    });
    // echo, status, timestamp, data...
    lines.into_iter().skip(3).collect()
}

struct Device {
    master: TTYPort,
    _slave: TTYPort,
}

fn new_device() -> std::io::Result<(Device, String)> {
    let (mut master, slave) = TTYPort::pair().map_err(std::io::Error::from)?;
    master
        .set_timeout(Duration::from_millis(5))
        .map_err(std::io::Error::from)?;
    let name = slave.name().unwrap_or_default();
    Ok((
        Device {
            master,
            _slave: slave,
        },
        name,
    ))
}

impl UrgEmulator {
    /// Starts an emulator streaming `capture`'s data with `faults` at the given scan numbers
    /// (counted from 0 over the emulator's life). `first_timestamp_ms` is the sensor clock at
    /// the first scan (choose one near 2^24 to exercise the wrap).
    pub fn start(
        capture: &[u8],
        faults: Vec<(u64, Fault)>,
        first_timestamp_ms: u32,
    ) -> std::io::Result<Self> {
        Self::start_with(capture, faults, first_timestamp_ms, false)
    }

    /// Like [`UrgEmulator::start`]; with `scip1` the sensor powers up speaking SCIP 1.1 (it
    /// answers every command but `SCIP2.0` with a one-character status) until told `SCIP2.0`.
    pub fn start_with(
        capture: &[u8],
        faults: Vec<(u64, Fault)>,
        first_timestamp_ms: u32,
        scip1: bool,
    ) -> std::io::Result<Self> {
        let data = capture_lines(capture);
        if data.is_empty() {
            return Err(std::io::Error::other("capture has no data lines"));
        }
        let (dev, name) = new_device()?;
        let path = Arc::new(Mutex::new(name));
        let stats = Arc::new(EmulatorStats::default());
        let stop = Arc::new(AtomicBool::new(false));
        let thread = {
            let (path, stats, stop) = (path.clone(), stats.clone(), stop.clone());
            std::thread::spawn(move || {
                Emu {
                    dev: Some(dev),
                    data,
                    faults,
                    ts: first_timestamp_ms,
                    scan_no: 0,
                    streaming: false,
                    md_echo: Vec::new(),
                    next_scan: Instant::now(),
                    silent_until: None,
                    cmd: Vec::new(),
                    scip1_at_power_on: scip1,
                    scip1,
                    path,
                    stats,
                }
                .run(&stop)
            })
        };
        Ok(Self {
            path,
            stats,
            stop,
            thread: Some(thread),
        })
    }

    /// The current device path.
    pub fn device_path(&self) -> String {
        self.path.lock().map(|p| p.clone()).unwrap_or_default()
    }
}

struct Emu {
    dev: Option<Device>,
    data: Vec<Vec<u8>>,
    faults: Vec<(u64, Fault)>,
    ts: u32,
    scan_no: u64,
    streaming: bool,
    md_echo: Vec<u8>,
    next_scan: Instant,
    silent_until: Option<Instant>,
    cmd: Vec<u8>,
    scip1_at_power_on: bool,
    scip1: bool,
    path: Arc<Mutex<String>>,
    stats: Arc<EmulatorStats>,
}

fn reply(echo: &[u8], status: &[u8; 2], lines: &[Vec<u8>]) -> Vec<u8> {
    let mut v = echo.to_vec();
    v.push(b'\n');
    v.extend(with_sum(status));
    v.push(b'\n');
    for l in lines {
        v.extend_from_slice(l);
        v.push(b'\n');
    }
    v.push(b'\n');
    v
}

impl Emu {
    fn run(mut self, stop: &AtomicBool) {
        while !stop.load(Ordering::Relaxed) {
            let now = Instant::now();
            if let Some(until) = self.silent_until {
                if now < until {
                    // Silent: swallow commands, say nothing.
                    let mut buf = [0u8; 256];
                    if let Some(d) = self.dev.as_mut() {
                        let _ = d.master.read(&mut buf);
                    } else {
                        std::thread::sleep(Duration::from_millis(5));
                    }
                    continue;
                }
                self.silent_until = None;
                self.next_scan = now;
            }
            if self.dev.is_none() {
                // Disappeared and the time is up: reappear under a new path, power-on state.
                match new_device() {
                    Ok((d, name)) => {
                        if let Ok(mut p) = self.path.lock() {
                            *p = name;
                        }
                        self.dev = Some(d);
                        self.streaming = false;
                        self.scip1 = self.scip1_at_power_on;
                        self.stats.reappearances.fetch_add(1, Ordering::Relaxed);
                    }
                    Err(_) => std::thread::sleep(Duration::from_millis(50)),
                }
                continue;
            }
            self.read_commands();
            if self.streaming && Instant::now() >= self.next_scan {
                self.next_scan += Duration::from_millis(100);
                self.send_scan();
            }
        }
    }

    fn write(&mut self, bytes: &[u8]) {
        if let Some(d) = self.dev.as_mut() {
            // A full pty (nobody reading) times out; the bytes are lost, as on a real line.
            let _ = d.master.write_all(bytes);
        }
    }

    fn read_commands(&mut self) {
        let mut buf = [0u8; 256];
        let n = match self.dev.as_mut().map(|d| d.master.read(&mut buf)) {
            Some(Ok(n)) => n,
            _ => return,
        };
        for &b in &buf[..n] {
            if b == b'\n' || b == b'\r' {
                if !self.cmd.is_empty() {
                    let cmd = std::mem::take(&mut self.cmd);
                    self.answer(&cmd);
                }
            } else if self.cmd.len() < 64 {
                self.cmd.push(b);
            }
        }
    }

    fn answer(&mut self, cmd: &[u8]) {
        if self.scip1 {
            // SCIP 1.1: one-character status, no sum; only SCIP2.0 is understood here.
            let mut r = cmd.to_vec();
            if cmd == b"SCIP2.0" {
                self.scip1 = false;
                r.extend_from_slice(b"\n0\n\n");
            } else {
                r.extend_from_slice(b"\nE\n\n");
            }
            self.write(&r);
            return;
        }
        let r = match cmd {
            b"QT" => {
                self.streaming = false;
                reply(cmd, b"00", &[])
            }
            b"RS" => {
                self.streaming = false;
                reply(cmd, b"00", &[])
            }
            b"SCIP2.0" => reply(cmd, b"0E", &[]), // already in SCIP 2.0
            b"BM" => reply(cmd, b"00", &[]),
            b"VV" => {
                let mut seri = info_line("SERI", "H0807228");
                if let Some(s) = seri.last_mut() {
                    *s = if *s == b'0' { b'1' } else { *s - 1 }; // the firmware quirk
                }
                reply(
                    cmd,
                    b"00",
                    &[
                        info_line("VEND", "Hokuyo Automatic Co.,Ltd."),
                        info_line("PROD", "SOKUIKI Sensor URG-04LX"),
                        info_line("FIRM", "3.3.00,07/05/08(Aug 2007)"),
                        info_line("PROT", "SCIP 2.0"),
                        seri,
                    ],
                )
            }
            b"PP" => reply(
                cmd,
                b"00",
                &[
                    info_line("MODL", "URG-04LX(Hokuyo Automatic Co.,Ltd.)"),
                    info_line("DMIN", "20"),
                    info_line("DMAX", "5600"),
                    info_line("ARES", "1024"),
                    info_line("AMIN", "44"),
                    info_line("AMAX", "725"),
                    info_line("AFRT", "384"),
                    info_line("SCAN", "600"),
                ],
            ),
            c if c.starts_with(b"SS") && c.len() == 8 => {
                self.stats.baud_changes.fetch_add(1, Ordering::Relaxed);
                reply(cmd, b"00", &[])
            }
            c if c == b"MD0044072501000" => {
                self.streaming = true;
                self.md_echo = cmd.to_vec();
                self.next_scan = Instant::now() + Duration::from_millis(10);
                reply(cmd, b"00", &[])
            }
            c if c == b"GD0044072501" => {
                let mut lines = vec![with_sum(&encode_value(self.ts, 4))];
                lines.extend(self.data.iter().cloned());
                reply(cmd, b"00", &lines)
            }
            _ => reply(cmd, b"0E", &[]),
        };
        self.write(&r);
    }

    fn send_scan(&mut self) {
        let no = self.scan_no;
        self.scan_no += 1;
        let fault = self.faults.iter().find(|(n, _)| *n == no).map(|(_, f)| *f);
        let mut lines = vec![with_sum(&encode_value(self.ts, 4))];
        self.ts = (self.ts + 100) & 0x00FF_FFFF;
        lines.extend(self.data.iter().cloned());
        match fault {
            Some(Fault::FlipByte) => {
                let l = &mut lines[5];
                l[10] = if l[10] == b'0' { b'1' } else { l[10] - 1 };
            }
            Some(Fault::TruncateLine) => {
                let l = &mut lines[8];
                let half = l.len() / 2;
                l.truncate(half);
            }
            Some(Fault::Silence(d)) => {
                self.stats.faults.fetch_add(1, Ordering::Relaxed);
                self.silent_until = Some(Instant::now() + d);
                return;
            }
            Some(Fault::Disappear(d)) => {
                self.stats.faults.fetch_add(1, Ordering::Relaxed);
                self.dev = None; // closes master and slave: the path vanishes
                self.silent_until = Some(Instant::now() + d);
                return;
            }
            None => {}
        }
        if fault.is_some() {
            self.stats.faults.fetch_add(1, Ordering::Relaxed);
        }
        let echo = self.md_echo.clone();
        let r = reply(&echo, b"99", &lines);
        self.write(&r);
        self.stats.scans_sent.fetch_add(1, Ordering::Relaxed);
    }
}
