//! The serial backend: drives the motor output board and polls the motor input board over
//! [`serialport`], with the frames of [`crate::protocol`].
//!
//! [`SerialBoards::exchange`] is called once per loop period and never blocks for more than the
//! port's write timeout: it reads whatever bytes have arrived, matches encoder reports to their
//! requests by sequence number, then sends `Drive` and `ReadEncoders`. A missing, garbled or late
//! report is counted and the loop goes on with the previous measurement. An I/O error, or no valid
//! report for `link_timeout_s`, drops the ports; reconnection is attempted with exponential backoff
//! (`reconnect_initial_s` doubling up to `reconnect_max_s`), and the first frame after a reconnect
//! is a `Stop`. Ports are opened through a [`PortOpener`], so tests hand in pseudo-terminals.

use crate::protocol::{self, BoardFrame, Decoder};
use serde::{Deserialize, Serialize};
use serialport::SerialPort;
use std::collections::VecDeque;
use std::io::Write;
use std::time::Duration;

/// `[actuator.serial]`: the boards' ports and timeouts.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SerialConfig {
    /// Device of the motor output board. Default "/dev/ttyUSB0" (overridden by `--backend serial:DEVICE`).
    pub output_port: String,
    /// Device of the motor input board; "" = the same device as the output board. Default "".
    pub input_port: String,
    /// Baud rate of both ports. Default 115200 (a 2 ms period carries a Drive, a request and a report).
    pub baud: u32,
    /// A report later than this after its request counts as missing (and as late if it comes), s. Default 0.005.
    pub reply_timeout_s: f64,
    /// No valid report for this long: the link is down and is reopened, s. Default 0.1.
    pub link_timeout_s: f64,
    /// Write timeout of the ports, s: bounds how long a period can block on a stuck port. Default 0.002.
    pub write_timeout_s: f64,
    /// First reconnect delay, s; doubles after each failed attempt. Default 0.05.
    pub reconnect_initial_s: f64,
    /// Longest reconnect delay, s. Default 2.
    pub reconnect_max_s: f64,
}

impl Default for SerialConfig {
    fn default() -> Self {
        Self {
            output_port: "/dev/ttyUSB0".into(),
            input_port: String::new(),
            baud: 115_200,
            reply_timeout_s: protocol::DEFAULT_REPLY_TIMEOUT_S,
            link_timeout_s: protocol::DEFAULT_LINK_TIMEOUT_S,
            write_timeout_s: 0.002,
            reconnect_initial_s: 0.05,
            reconnect_max_s: 2.0,
        }
    }
}

/// The open ports: the output board's, and the input board's if it is a separate device.
pub struct BoardPorts {
    /// Port of the motor output board (Drive, Stop).
    pub output: Box<dyn SerialPort>,
    /// Port of the motor input board (ReadEncoders, reports); `None` = the output port.
    pub input: Option<Box<dyn SerialPort>>,
}

/// Opens the boards' ports (real devices, or pseudo-terminals in tests).
pub trait PortOpener {
    /// Tries to open the ports; the error is one line for the log.
    fn open(&mut self) -> Result<BoardPorts, String>;
}

/// Opens the devices named in [`SerialConfig`].
pub struct DeviceOpener {
    cfg: SerialConfig,
}

impl DeviceOpener {
    /// An opener for the configured devices.
    pub fn new(cfg: SerialConfig) -> Self {
        Self { cfg }
    }
}

fn open_device(path: &str, cfg: &SerialConfig) -> Result<Box<dyn SerialPort>, String> {
    serialport::new(path, cfg.baud)
        .timeout(Duration::from_secs_f64(cfg.write_timeout_s.max(0.0)))
        .open()
        .map_err(|e| format!("{path}: {e}"))
}

impl PortOpener for DeviceOpener {
    fn open(&mut self) -> Result<BoardPorts, String> {
        let output = open_device(&self.cfg.output_port, &self.cfg)?;
        let input = if self.cfg.input_port.is_empty() || self.cfg.input_port == self.cfg.output_port
        {
            None
        } else {
            Some(open_device(&self.cfg.input_port, &self.cfg)?)
        };
        Ok(BoardPorts { output, input })
    }
}

/// Counters of the link (Health).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct LinkCounters {
    /// Encoder reports accepted.
    pub reports: u64,
    /// Requests that got no report within `reply_timeout_s`.
    pub timeouts: u64,
    /// Reports that came after their request expired, or answered no request.
    pub late: u64,
    /// Frames rejected by the decoder (bad CRC, unknown type, wrong length).
    pub garbled: u64,
    /// Times the link went down (I/O error or `link_timeout_s` without a report).
    pub disconnects: u64,
    /// Failed attempts to reopen the ports.
    pub connect_failures: u64,
    /// Successful (re)connections after the first.
    pub reconnects: u64,
    /// Output board watchdog trips it reported.
    pub board_watchdog_trips: u64,
}

/// An encoder report accepted this period.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct EncoderSample {
    /// Counters `[left, right]`.
    pub counters: [u8; 2],
    /// When it was received, ns.
    pub received_ns: u64,
    /// When the counters were sampled, ns, on the loop's clock: the time the request was sent
    /// (the board samples on its arrival, a near-constant transfer later), so consecutive reads
    /// are differenced over the right interval. Using the receive time instead would add the
    /// 0-`reply_timeout_s` jitter of when the reply is processed to every interval.
    pub read_ns: u64,
}

/// What [`SerialBoards::exchange`] has to tell the loop.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub struct Exchange {
    /// The newest on-time encoder report, if any.
    pub sample: Option<EncoderSample>,
    /// True when the ports were (re)opened during this call: the boards hold 0 V after the Stop
    /// just sent, so the loop restarts its PIs from 0 V ([`crate::wheel_loop::WheelLoop::boards_restarted`]).
    pub reconnected: bool,
    /// True while the link is down (nothing was sent).
    pub down: bool,
}

enum Link {
    Up {
        ports: BoardPorts,
        last_report_ns: u64,
    },
    Down {
        next_attempt_ns: u64,
        backoff_ns: u64,
    },
}

/// The serial motor boards.
pub struct SerialBoards<O: PortOpener> {
    cfg: SerialConfig,
    opener: O,
    link: Link,
    decoder: Decoder,
    frames: Vec<BoardFrame>,
    outstanding: VecDeque<(u8, u64)>,
    seq: u8,
    ever_connected: bool,
    garbled_seen: u64,
    rx: Vec<u8>,
    /// Counters.
    pub counters: LinkCounters,
    /// The last error (I/O, timeout or failed connect), for the Health text.
    pub last_error: Option<String>,
    /// Why the link last went down.
    pub last_disconnect: Option<String>,
}

/// Most requests kept waiting for their report; beyond it the oldest counts as a timeout. A
/// period uses at most two of the 8-bit sequence numbers (Drive + ReadEncoders), so up to 127
/// outstanding requests have distinct numbers; 100 leaves a margin and, at 2 ms periods, lets
/// a reply come up to 0.2 s late before the cap rather than `reply_timeout_s` decides (the
/// default 5 ms keeps 3 outstanding; tests on a loaded host use longer timeouts).
pub const MAX_OUTSTANDING: usize = 100;

fn ns(s: f64) -> u64 {
    (s.max(0.0) * 1e9) as u64
}

impl<O: PortOpener> SerialBoards<O> {
    /// A backend that will open its ports on the first [`SerialBoards::exchange`].
    pub fn new(cfg: SerialConfig, opener: O) -> Self {
        let backoff_ns = ns(cfg.reconnect_initial_s);
        Self {
            cfg,
            opener,
            link: Link::Down {
                next_attempt_ns: 0,
                backoff_ns,
            },
            decoder: Decoder::new(),
            frames: Vec::with_capacity(16),
            outstanding: VecDeque::with_capacity(MAX_OUTSTANDING),
            seq: 0,
            ever_connected: false,
            garbled_seen: 0,
            rx: vec![0u8; 256],
            counters: LinkCounters::default(),
            last_error: None,
            last_disconnect: None,
        }
    }

    /// True while the ports are open.
    pub fn is_up(&self) -> bool {
        matches!(self.link, Link::Up { .. })
    }

    fn next_seq(&mut self) -> u8 {
        self.seq = self.seq.wrapping_add(1);
        self.seq
    }

    fn go_down(&mut self, now_ns: u64, why: String) {
        tracing::warn!("motor boards: link down: {why}");
        self.last_error = Some(why.clone());
        self.last_disconnect = Some(why);
        self.counters.disconnects += 1;
        let backoff_ns = ns(self.cfg.reconnect_initial_s);
        self.link = Link::Down {
            next_attempt_ns: now_ns + backoff_ns,
            backoff_ns,
        };
        self.outstanding.clear();
        self.decoder.clear();
    }

    fn try_connect(&mut self, now_ns: u64) -> bool {
        let Link::Down {
            next_attempt_ns,
            backoff_ns,
        } = self.link
        else {
            return true;
        };
        if now_ns < next_attempt_ns {
            return false;
        }
        match self.opener.open() {
            Ok(mut ports) => {
                // The first frame a board sees after (re)connecting is a Stop: whatever it was
                // doing before, it holds 0 V until the loop drives it again.
                let stop = protocol::encode_stop(self.next_seq());
                if let Err(e) = ports.output.write_all(stop.as_bytes()) {
                    self.counters.connect_failures += 1;
                    self.last_error = Some(format!("stop after connect: {e}"));
                    let next = (backoff_ns * 2).min(ns(self.cfg.reconnect_max_s));
                    self.link = Link::Down {
                        next_attempt_ns: now_ns + backoff_ns,
                        backoff_ns: next,
                    };
                    return false;
                }
                // Bytes already queued from before belong to no request of ours.
                let _ = ports
                    .input
                    .as_ref()
                    .unwrap_or(&ports.output)
                    .clear(serialport::ClearBuffer::Input);
                if self.ever_connected {
                    self.counters.reconnects += 1;
                    tracing::info!("motor boards: reconnected");
                }
                self.ever_connected = true;
                self.decoder.clear();
                self.outstanding.clear();
                self.link = Link::Up {
                    ports,
                    last_report_ns: now_ns,
                };
                true
            }
            Err(e) => {
                self.counters.connect_failures += 1;
                tracing::debug!("motor boards: connect failed: {e}");
                self.last_error = Some(e);
                let next = (backoff_ns * 2).min(ns(self.cfg.reconnect_max_s).max(1));
                self.link = Link::Down {
                    next_attempt_ns: now_ns + backoff_ns,
                    backoff_ns: next,
                };
                false
            }
        }
    }

    /// One loop period at `now_ns`: [`SerialBoards::receive`], then [`SerialBoards::send`] `volts`
    /// unless the link is down or was just reopened.
    pub fn exchange(&mut self, volts: [f64; 2], now_ns: u64) -> Exchange {
        let mut ex = self.receive(now_ns);
        if !ex.down && !ex.reconnected && !self.send(volts, now_ns) {
            ex.down = true;
        }
        ex
    }

    /// The first half of a period: (re)connect if due, read what has arrived and match reports to
    /// requests. Never blocks.
    pub fn receive(&mut self, now_ns: u64) -> Exchange {
        let mut out = Exchange::default();
        if !self.is_up() {
            if !self.try_connect(now_ns) {
                out.down = true;
                return out;
            }
            // The Stop just went out; drive from the next period on, from 0 V.
            out.reconnected = true;
            return out;
        }
        // 1. Read what has arrived.
        let read = {
            let Link::Up { ports, .. } = &mut self.link else {
                unreachable!()
            };
            let port = ports.input.as_mut().unwrap_or(&mut ports.output);
            read_available(
                port.as_mut(),
                &mut self.rx,
                &mut self.decoder,
                &mut self.frames,
            )
        };
        if let Err(e) = read {
            self.go_down(now_ns, e);
            out.down = true;
            return out;
        }
        self.counters.garbled += self.decoder.bad_frames - self.garbled_seen;
        self.garbled_seen = self.decoder.bad_frames;
        let timeout_ns = ns(self.cfg.reply_timeout_s);
        let mut frames = std::mem::take(&mut self.frames);
        for f in frames.drain(..) {
            let BoardFrame::EncoderReport(r) = f else {
                continue;
            };
            match self.outstanding.iter().position(|&(s, _)| s == r.seq) {
                Some(i) if now_ns.saturating_sub(self.outstanding[i].1) <= timeout_ns => {
                    let requested_ns = self.outstanding[i].1;
                    // Older requests than the one answered will not be answered any more.
                    self.counters.timeouts += i as u64;
                    self.outstanding.drain(..=i);
                    self.counters.reports += 1;
                    if r.status & protocol::STATUS_WATCHDOG != 0 {
                        self.counters.board_watchdog_trips += 1;
                    }
                    out.sample = Some(EncoderSample {
                        counters: r.counters,
                        received_ns: now_ns,
                        read_ns: requested_ns,
                    });
                    if let Link::Up { last_report_ns, .. } = &mut self.link {
                        *last_report_ns = now_ns;
                    }
                }
                _ => self.counters.late += 1,
            }
        }
        self.frames = frames;
        // Requests past their timeout are missing.
        while let Some(&(_, t)) = self.outstanding.front() {
            if now_ns.saturating_sub(t) > timeout_ns {
                self.outstanding.pop_front();
                self.counters.timeouts += 1;
            } else {
                break;
            }
        }
        let Link::Up { last_report_ns, .. } = &self.link else {
            unreachable!()
        };
        if now_ns.saturating_sub(*last_report_ns) > ns(self.cfg.link_timeout_s) {
            self.go_down(
                now_ns,
                format!(
                    "no encoder report for {:.0} ms",
                    self.cfg.link_timeout_s * 1e3
                ),
            );
            out.down = true;
        }
        out
    }

    /// The second half of a period: `Drive(volts)` then `ReadEncoders`. Returns false (and takes the
    /// link down) on a write error; does nothing while the link is down.
    pub fn send(&mut self, volts: [f64; 2], now_ns: u64) -> bool {
        if !self.is_up() {
            return false;
        }
        let drive = protocol::encode_drive(self.next_seq(), volts);
        let req_seq = self.next_seq();
        let request = protocol::encode_read_encoders(req_seq);
        let written = {
            let Link::Up { ports, .. } = &mut self.link else {
                unreachable!()
            };
            write_frames(ports, drive.as_bytes(), request.as_bytes())
        };
        if let Err(e) = written {
            self.go_down(now_ns, e);
            return false;
        }
        if self.outstanding.len() >= MAX_OUTSTANDING {
            self.outstanding.pop_front();
            self.counters.timeouts += 1;
        }
        self.outstanding.push_back((req_seq, now_ns));
        true
    }

    /// Sends only a `ReadEncoders` request (the take-over window at start-up, when the loop reads
    /// the encoders but does not drive yet). Returns false (and takes the link down) on a write
    /// error; does nothing while the link is down.
    pub fn request_encoders(&mut self, now_ns: u64) -> bool {
        if !self.is_up() {
            return false;
        }
        let req_seq = self.next_seq();
        let request = protocol::encode_read_encoders(req_seq);
        let written = {
            let Link::Up { ports, .. } = &mut self.link else {
                unreachable!()
            };
            let port = ports.input.as_mut().unwrap_or(&mut ports.output);
            port.write_all(request.as_bytes())
                .map_err(|e| format!("write: {e}"))
        };
        if let Err(e) = written {
            self.go_down(now_ns, e);
            return false;
        }
        if self.outstanding.len() >= MAX_OUTSTANDING {
            self.outstanding.pop_front();
            self.counters.timeouts += 1;
        }
        self.outstanding.push_back((req_seq, now_ns));
        true
    }

    /// Sends a `Stop` frame now (shutdown); errors are returned, not retried.
    pub fn stop(&mut self) -> Result<(), String> {
        let seq = self.next_seq();
        let Link::Up { ports, .. } = &mut self.link else {
            return Err("link down".into());
        };
        let f = protocol::encode_stop(seq);
        ports
            .output
            .write_all(f.as_bytes())
            .map_err(|e| e.to_string())?;
        ports.output.flush().map_err(|e| e.to_string())
    }
}

fn read_available(
    port: &mut dyn SerialPort,
    buf: &mut [u8],
    decoder: &mut Decoder,
    frames: &mut Vec<BoardFrame>,
) -> Result<(), String> {
    // Bounded: at most a few buffers per period, so a babbling port cannot stall the loop.
    for _ in 0..8 {
        let n = port.bytes_to_read().map_err(|e| format!("read: {e}"))? as usize;
        if n == 0 {
            // Nothing queued. A hung-up port may look like this forever: the write that follows
            // fails, or `link_timeout_s` without a report takes the link down.
            return Ok(());
        }
        let k = n.min(buf.len());
        match port.read(&mut buf[..k]) {
            Ok(0) => return Err("port closed".into()),
            Ok(got) => decoder.feed(&buf[..got], frames),
            Err(e) if e.kind() == std::io::ErrorKind::TimedOut => return Ok(()),
            Err(e) => return Err(format!("read: {e}")),
        }
    }
    Ok(())
}

fn write_frames(ports: &mut BoardPorts, drive: &[u8], request: &[u8]) -> Result<(), String> {
    ports
        .output
        .write_all(drive)
        .map_err(|e| format!("write: {e}"))?;
    match ports.input.as_mut() {
        Some(p) => p.write_all(request).map_err(|e| format!("write: {e}"))?,
        None => ports
            .output
            .write_all(request)
            .map_err(|e| format!("write: {e}"))?,
    }
    Ok(())
}
