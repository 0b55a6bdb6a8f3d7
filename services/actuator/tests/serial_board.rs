//! The serial backend against an emulated pair of motor boards on a pseudo-terminal
//! (`serialport::TTYPort::pair`): commands reach the board, encoder reports are parsed, garbled and
//! late reports are counted without stalling the loop, and a closed port leads to reconnect
//! attempts with backoff and a `Stop` as the first frame after reconnecting.

use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{mpsc, Arc, Mutex};
use std::thread;
use std::time::{Duration, Instant};
use wheelchair_actuator::protocol::{self, BoardFrame, Decoder};
use wheelchair_actuator::serial::{BoardPorts, PortOpener, SerialBoards, SerialConfig};

/// How the emulated board answers the next `ReadEncoders`.
const NORMAL: u8 = 0;
const GARBLE_NEXT: u8 = 1;
const LATE_NEXT: u8 = 2;
const SILENT: u8 = 3;

/// A board on the master side of a pty: records every frame, answers `ReadEncoders` with counters
/// that advance 3 ticks per request on the left and −2 on the right.
struct Board {
    frames: Arc<Mutex<Vec<BoardFrame>>>,
    mode: Arc<AtomicU8>,
    quit: Arc<AtomicBool>,
    handle: Option<thread::JoinHandle<()>>,
}

impl Board {
    fn start(mut master: TTYPort) -> Self {
        let frames = Arc::new(Mutex::new(Vec::new()));
        let mode = Arc::new(AtomicU8::new(NORMAL));
        let quit = Arc::new(AtomicBool::new(false));
        let (f, m, q) = (frames.clone(), mode.clone(), quit.clone());
        master.set_timeout(Duration::from_millis(1)).unwrap();
        let handle = thread::spawn(move || {
            let mut dec = Decoder::new();
            let mut buf = [0u8; 256];
            let mut got = Vec::new();
            let mut counters = [0u8; 2];
            while !q.load(Ordering::Relaxed) {
                let n = match master.read(&mut buf) {
                    Ok(n) => n,
                    Err(e) if e.kind() == std::io::ErrorKind::TimedOut => 0,
                    Err(_) => 0,
                };
                dec.feed(&buf[..n], &mut got);
                for fr in got.drain(..) {
                    f.lock().unwrap().push(fr);
                    if let BoardFrame::ReadEncoders { seq } = fr {
                        counters = [counters[0].wrapping_add(3), counters[1].wrapping_sub(2)];
                        let mut reply = protocol::encode_encoder_report(seq, counters, 0)
                            .as_bytes()
                            .to_vec();
                        match m.load(Ordering::Relaxed) {
                            GARBLE_NEXT => {
                                reply[5] ^= 0x10;
                                m.store(NORMAL, Ordering::Relaxed);
                            }
                            LATE_NEXT => {
                                thread::sleep(Duration::from_millis(150));
                                m.store(NORMAL, Ordering::Relaxed);
                            }
                            SILENT => continue,
                            _ => {}
                        }
                        let _ = master.write_all(&reply);
                    }
                }
            }
            // Dropping `master` closes the pty: the actuator's side sees the board vanish.
        });
        Self {
            frames,
            mode,
            quit,
            handle: Some(handle),
        }
    }

    fn frames(&self) -> Vec<BoardFrame> {
        self.frames.lock().unwrap().clone()
    }

    /// The frames once the board thread has caught up (no new frame for 50 ms, at most 2 s).
    fn settled_frames(&self) -> Vec<BoardFrame> {
        let t0 = Instant::now();
        let mut n = self.frames().len();
        while t0.elapsed() < Duration::from_secs(2) {
            thread::sleep(Duration::from_millis(50));
            let m = self.frames().len();
            if m == n {
                break;
            }
            n = m;
        }
        self.frames()
    }

    fn close(mut self) {
        self.quit.store(true, Ordering::Relaxed);
        self.handle.take().unwrap().join().unwrap();
    }
}

impl Drop for Board {
    fn drop(&mut self) {
        self.quit.store(true, Ordering::Relaxed);
        if let Some(h) = self.handle.take() {
            let _ = h.join();
        }
    }
}

/// Hands out pty slaves sent by the test; records when each attempt was made. With nothing in the
/// channel an attempt fails, like a USB adapter that is unplugged.
struct PtyOpener {
    rx: mpsc::Receiver<TTYPort>,
    attempts: Arc<Mutex<Vec<Instant>>>,
}

impl PortOpener for PtyOpener {
    fn open(&mut self) -> Result<BoardPorts, String> {
        self.attempts.lock().unwrap().push(Instant::now());
        match self.rx.try_recv() {
            Ok(slave) => Ok(BoardPorts {
                output: Box::new(slave),
                input: None,
            }),
            Err(_) => Err("no such device".into()),
        }
    }
}

fn pty_board() -> (Board, TTYPort) {
    let (master, mut slave) = TTYPort::pair().expect("pseudo-terminal pair");
    slave.set_timeout(Duration::from_millis(2)).unwrap();
    (Board::start(master), slave)
}

fn now_ns(t0: Instant) -> u64 {
    t0.elapsed().as_nanos() as u64
}

/// Runs the backend's loop at 2 ms periods for `seconds` of wall time, returns the accepted
/// samples and the longest single exchange.
fn run<O: PortOpener>(
    b: &mut SerialBoards<O>,
    t0: Instant,
    seconds: f64,
    volts: [f64; 2],
) -> (Vec<[u8; 2]>, Duration) {
    let mut samples = Vec::new();
    let mut worst = Duration::ZERO;
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        let s = Instant::now();
        let ex = b.exchange(volts, now_ns(t0));
        worst = worst.max(s.elapsed());
        if let Some(x) = ex.sample {
            samples.push(x.counters);
        }
        thread::sleep(Duration::from_millis(2));
    }
    (samples, worst)
}

fn setup() -> (
    SerialBoards<PtyOpener>,
    mpsc::Sender<TTYPort>,
    Arc<Mutex<Vec<Instant>>>,
) {
    let (tx, rx) = mpsc::channel();
    let attempts = Arc::new(Mutex::new(Vec::new()));
    let cfg = SerialConfig {
        // Generous for a loaded test host (the board thread can be descheduled for tens of ms;
        // the protocol's 5 ms / 100 ms defaults assume a dedicated board); the late reply below is
        // 150 ms, well past the reply timeout.
        reply_timeout_s: 0.05,
        link_timeout_s: 0.5,
        reconnect_initial_s: 0.05,
        reconnect_max_s: 0.4,
        ..Default::default()
    };
    (
        SerialBoards::new(
            cfg,
            PtyOpener {
                rx,
                attempts: attempts.clone(),
            },
        ),
        tx,
        attempts,
    )
}

#[test]
fn commands_reach_the_board_and_reports_are_parsed() {
    let (board, slave) = pty_board();
    let (mut b, tx, _) = setup();
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    let (samples, _) = run(&mut b, t0, 0.3, [3.5, -1.25]);
    let frames = board.settled_frames();
    // The first frame after connecting is a Stop; then Drive + ReadEncoders every period.
    assert!(
        matches!(frames.first(), Some(BoardFrame::Stop { .. })),
        "{:?}",
        frames.first()
    );
    let drives: Vec<_> = frames
        .iter()
        .filter_map(|f| match f {
            BoardFrame::Drive { volts, .. } => Some(*volts),
            _ => None,
        })
        .collect();
    // One per period (≥ 2 ms): at most 150 in 0.3 s; a loaded host stretches periods, so ask for
    // a sixth of that.
    assert!(
        drives.len() >= 25,
        "only {} drive frames in 0.3 s: {:?} {:?}",
        drives.len(),
        b.counters,
        b.last_disconnect
    );
    assert!(
        drives.iter().all(|v| *v == [3.5, -1.25]),
        "{:?}",
        drives.first()
    );
    // Reports: most periods answered (the board answers each request within ~1 ms), and the
    // counters advance by the board's +3/−2 per request, modulo 256.
    assert!(
        samples.len() * 10 >= drives.len() * 8,
        "only {} reports for {} requests ({:?})",
        samples.len(),
        drives.len(),
        b.counters
    );
    for w in samples.windows(2) {
        let dl = w[1][0].wrapping_sub(w[0][0]);
        let dr = w[0][1].wrapping_sub(w[1][1]);
        assert!(
            dl % 3 == 0 && dl > 0 && dr % 2 == 0 && dr > 0 && dl / 3 == dr / 2,
            "{w:?}"
        );
    }
    assert_eq!(b.counters.garbled, 0);
    assert_eq!(b.counters.disconnects, 0);
    drop(board);
}

#[test]
fn garbled_and_late_replies_are_counted_without_stalling() {
    let (board, slave) = pty_board();
    let (mut b, tx, _) = setup();
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    run(&mut b, t0, 0.05, [1.0, 1.0]);
    let before = b.counters;
    board.mode.store(GARBLE_NEXT, Ordering::Relaxed);
    let (_, worst1) = run(&mut b, t0, 0.05, [1.0, 1.0]);
    board.mode.store(LATE_NEXT, Ordering::Relaxed);
    let (_, worst2) = run(&mut b, t0, 0.4, [1.0, 1.0]);
    let c = b.counters;
    assert!(c.garbled > before.garbled, "garbled not counted: {c:?}");
    assert!(c.late > before.late, "late reply not counted: {c:?}");
    assert!(
        c.timeouts > before.timeouts,
        "missing reply not counted as a timeout: {c:?}"
    );
    // Still up and still parsing reports after both faults.
    assert!(b.is_up() && c.disconnects == 0, "{c:?}");
    assert!(c.reports > before.reports + 20, "{c:?}");
    // No stall: an exchange never waits for a report. One that waited would take the 150 ms of
    // the late reply; the bound leaves room for host scheduling hiccups.
    assert!(
        worst1.max(worst2) < Duration::from_millis(100),
        "an exchange took {:?}",
        worst1.max(worst2)
    );
    drop(board);
}

#[test]
fn a_closed_port_reconnects_with_backoff_and_stops_first() {
    let (board, slave) = pty_board();
    let (mut b, tx, attempts) = setup();
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    run(&mut b, t0, 0.05, [2.0, 2.0]);
    assert!(b.is_up());
    // The board (and its pty) vanishes.
    board.close();
    let (_, worst) = run(&mut b, t0, 1.6, [2.0, 2.0]);
    assert!(
        !b.is_up(),
        "link still up after the port closed: {:?}",
        b.counters
    );
    assert_eq!(b.counters.disconnects, 1, "{:?}", b.last_disconnect);
    assert!(
        worst < Duration::from_millis(100),
        "an exchange took {worst:?}"
    );
    // Attempts back off: 50, 100, 200, 400, 400 ms ... so the gaps grow and stay at the maximum.
    let at = attempts.lock().unwrap().clone();
    assert!(at.len() >= 5, "only {} reconnect attempts", at.len() - 1);
    let gaps: Vec<f64> = at
        .windows(2)
        .skip(1)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .collect();
    assert!(
        gaps[1] > 1.5 * gaps[0] && gaps[2] > 1.5 * gaps[1],
        "no backoff: {gaps:?}"
    );
    assert!(
        gaps.iter().all(|g| *g < 0.4 + 0.1),
        "backoff above its maximum: {gaps:?}"
    );
    // A new board appears: the first frame it gets is a Stop, then the loop drives it again.
    let (board2, slave2) = pty_board();
    tx.send(slave2).unwrap();
    run(&mut b, t0, 0.6, [2.0, 2.0]);
    assert!(b.is_up(), "{:?}", b.counters);
    assert_eq!(b.counters.reconnects, 1);
    let frames = board2.settled_frames();
    assert!(
        matches!(frames.first(), Some(BoardFrame::Stop { .. })),
        "first frame {:?}",
        frames.first()
    );
    assert!(frames.iter().any(|f| matches!(f, BoardFrame::Drive { .. })));
    // Shutdown: a Stop frame is the last thing the board gets.
    b.stop().unwrap();
    thread::sleep(Duration::from_millis(20));
    let frames = board2.settled_frames();
    assert!(
        matches!(frames.last(), Some(BoardFrame::Stop { .. })),
        "last frame {:?}",
        frames.last()
    );
    drop(board2);
}

#[test]
fn a_silent_board_takes_the_link_down() {
    let (board, slave) = pty_board();
    let (mut b, tx, _) = setup();
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    run(&mut b, t0, 0.05, [0.0, 0.0]);
    board.mode.store(SILENT, Ordering::Relaxed);
    run(&mut b, t0, 0.7, [0.0, 0.0]);
    assert_eq!(b.counters.disconnects, 1, "{:?}", b.counters);
    assert!(
        b.last_disconnect
            .as_deref()
            .unwrap_or("")
            .contains("no encoder report"),
        "{:?}",
        b.last_disconnect
    );
    drop(board);
}
