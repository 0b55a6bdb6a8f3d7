//! The serial backend against an emulated pair of motor boards on a pseudo-terminal
//! (`serialport::TTYPort::pair`): commands reach the board, encoder reports are parsed, garbled and
//! late reports are counted without stalling the loop, and a closed port leads to reconnect
//! attempts with backoff and a `Stop` as the first frame after reconnecting.
//!
//! The four tests run one at a time ([`one_at_a_time`]): each has a board thread polling its pty
//! every millisecond and a loop thread with 2 ms periods, and four such pairs at once on a loaded
//! 2-core host starve each other's board threads into reply timeouts that say nothing about the
//! backend.

use serialport::{SerialPort, TTYPort};
use std::io::{Read, Write};
use std::sync::atomic::{AtomicBool, AtomicU8, Ordering};
use std::sync::{mpsc, Arc, Mutex, MutexGuard};
use std::thread;
use std::time::{Duration, Instant};
use wheelchair_actuator::protocol::{self, BoardFrame, Decoder};
use wheelchair_actuator::serial::{BoardPorts, PortOpener, SerialBoards, SerialConfig};

/// Serializes the tests of this file (see the file doc); a test that failed while holding it
/// does not block the others.
fn one_at_a_time() -> MutexGuard<'static, ()> {
    static LOCK: Mutex<()> = Mutex::new(());
    LOCK.lock().unwrap_or_else(|e| e.into_inner())
}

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
    /// When the board began holding back its late reply, and when it sent it.
    late_window: Arc<Mutex<Option<(Instant, Instant)>>>,
    quit: Arc<AtomicBool>,
    handle: Option<thread::JoinHandle<()>>,
}

impl Board {
    fn start(mut master: TTYPort) -> Self {
        let frames = Arc::new(Mutex::new(Vec::new()));
        let mode = Arc::new(AtomicU8::new(NORMAL));
        let quit = Arc::new(AtomicBool::new(false));
        let late_window = Arc::new(Mutex::new(None));
        let (f, m, q, lw) = (
            frames.clone(),
            mode.clone(),
            quit.clone(),
            late_window.clone(),
        );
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
                                let from = Instant::now();
                                thread::sleep(Duration::from_millis(150));
                                *lw.lock().unwrap() = Some((from, Instant::now()));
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
            late_window,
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

/// What [`run`] saw.
struct Run {
    /// The samples the loop accepted, in order.
    samples: Vec<[u8; 2]>,
    /// The longest single exchange.
    worst: Duration,
    /// Periods that sent a Drive and a ReadEncoders request.
    requests: u64,
    /// Exchanges made.
    exchanges: u64,
    /// The longest interval between the starts of two exchanges (2 ms nominally; a loaded host
    /// stretches it, and with it every deadline the backend keeps).
    max_period: Duration,
}

/// Runs the backend's loop at 2 ms periods for `seconds` of wall time.
fn run<O: PortOpener>(b: &mut SerialBoards<O>, t0: Instant, seconds: f64, volts: [f64; 2]) -> Run {
    run_while(b, t0, volts, |_, elapsed| elapsed.as_secs_f64() < seconds)
}

/// Runs the backend's loop at 2 ms periods while `go(run so far, elapsed)` holds.
fn run_while<O: PortOpener>(
    b: &mut SerialBoards<O>,
    t0: Instant,
    volts: [f64; 2],
    go: impl Fn(&Run, Duration) -> bool,
) -> Run {
    let mut out = Run {
        samples: Vec::new(),
        worst: Duration::ZERO,
        requests: 0,
        exchanges: 0,
        max_period: Duration::ZERO,
    };
    let start = Instant::now();
    let mut prev: Option<Instant> = None;
    while go(&out, start.elapsed()) {
        let s = Instant::now();
        if let Some(p) = prev {
            out.max_period = out.max_period.max(s - p);
        }
        prev = Some(s);
        out.exchanges += 1;
        let ex = b.exchange(volts, now_ns(t0));
        out.worst = out.worst.max(s.elapsed());
        if let Some(x) = ex.sample {
            out.samples.push(x.counters);
        }
        if !ex.down && !ex.reconnected {
            out.requests += 1;
        }
        thread::sleep(Duration::from_millis(2));
    }
    out
}

/// Only receives (no new requests) every millisecond for `seconds`: every outstanding request is
/// then either answered or past its reply timeout. Returns the samples accepted meanwhile.
fn drain<O: PortOpener>(b: &mut SerialBoards<O>, t0: Instant, seconds: f64) -> Vec<[u8; 2]> {
    let mut samples = Vec::new();
    let start = Instant::now();
    while start.elapsed().as_secs_f64() < seconds {
        if let Some(x) = b.receive(now_ns(t0)).sample {
            samples.push(x.counters);
        }
        thread::sleep(Duration::from_millis(1));
    }
    samples
}

fn setup() -> (
    SerialBoards<PtyOpener>,
    mpsc::Sender<TTYPort>,
    Arc<Mutex<Vec<Instant>>>,
) {
    // Generous for a loaded test host (the board thread can be descheduled for tens of ms; the
    // protocol's 5 ms / 100 ms defaults assume a dedicated board); the late reply below is
    // 150 ms, well past the reply timeout.
    setup_with(0.05, 0.5)
}

fn setup_with(
    reply_timeout_s: f64,
    link_timeout_s: f64,
) -> (
    SerialBoards<PtyOpener>,
    mpsc::Sender<TTYPort>,
    Arc<Mutex<Vec<Instant>>>,
) {
    let (tx, rx) = mpsc::channel();
    let attempts = Arc::new(Mutex::new(Vec::new()));
    let cfg = SerialConfig {
        reply_timeout_s,
        link_timeout_s,
        reconnect_initial_s: 0.05,
        reconnect_max_s: 0.4,
        // The 2 ms default bounds a period on a real port; on a loaded host a pty write can wait
        // that long for the kernel to move bytes, which would take the link down.
        write_timeout_s: 0.1,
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
    let _one = one_at_a_time();
    let (board, slave) = pty_board();
    // This test is about every request being answered or accounted for, not about timing: a
    // 1 s reply timeout (2 s link timeout) only counts a reply as missing when the board thread
    // or the pty's kernel worker (which moves the bytes between the two sides) was starved for a
    // second. Seen on a loaded 2-core host: replies 0.25-0.5 s late. The late-reply test below
    // covers short timeouts.
    let (mut b, tx, _) = setup_with(1.0, 2.0);
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    // A number of periods, not a time: a loaded host may give the loop only a few in 0.3 s.
    const REQUESTS: u64 = 100;
    let limit = Duration::from_secs(10);
    let r = run_while(&mut b, t0, [3.5, -1.25], |r, el| {
        r.requests < REQUESTS && el < limit
    });
    let mut samples = r.samples;
    samples.extend(drain(&mut b, t0, 1.1));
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
    // One per period that sent.
    assert!(
        r.requests == REQUESTS && drives.len() as u64 == r.requests,
        "{} drive frames for {} requests ({REQUESTS} asked, within {limit:?}): {:?} {:?}",
        drives.len(),
        r.requests,
        b.counters,
        b.last_disconnect
    );
    assert!(
        drives.iter().all(|v| *v == [3.5, -1.25]),
        "{:?}",
        drives.first()
    );
    // Every request reached the board, and every one is accounted for: answered, or counted as
    // a timeout (the drain above waited out the reply timeout).
    let c = b.counters;
    eprintln!(
        "{} requests: {} reports, {} timeouts, {} late",
        r.requests, c.reports, c.timeouts, c.late
    );
    let received = frames
        .iter()
        .filter(|f| matches!(f, BoardFrame::ReadEncoders { .. }))
        .count() as u64;
    assert_eq!(
        received, r.requests,
        "the board got {received} of {} requests",
        r.requests
    );
    assert_eq!(
        c.reports + c.timeouts,
        r.requests,
        "{} requests but {} reports + {} timeouts ({c:?}, {:?})",
        r.requests,
        c.reports,
        c.timeouts,
        b.last_disconnect
    );
    // Most answered in time (the board answers each request within ~1 ms; only a board starved
    // for 1 s misses one), and the counters advance by the board's +3/−2 per request, modulo 256.
    assert!(
        c.reports * 10 >= r.requests * 9,
        "only {} reports for {} requests ({c:?}, {:?})",
        c.reports,
        r.requests,
        b.last_disconnect
    );
    // Between two samples the board answered k ≥ 1 requests (several when a burst of reports
    // arrives in one period: only the newest becomes the sample): left +3k, right −2k, mod 256.
    // 3 is invertible mod 256 (3 × 171 = 513 ≡ 1), so the left counter gives k.
    for w in samples.windows(2) {
        let dl = w[1][0].wrapping_sub(w[0][0]);
        let dr = w[0][1].wrapping_sub(w[1][1]);
        let k = dl.wrapping_mul(171);
        assert!(k != 0 && k.wrapping_mul(2) == dr, "{w:?}: k {k}");
    }
    assert_eq!(b.counters.garbled, 0);
    assert_eq!(b.counters.disconnects, 0, "{:?}", b.last_disconnect);
    drop(board);
}

/// One exchange of [`run_until`]: when it ended, how long it took, the late count after it.
type Ended = (Instant, Duration, u64);

/// Runs the loop (as [`run`]) until `done(backend, exchanges so far)` holds, at most `limit`;
/// appends every exchange to `ends` and returns whether `done` came true.
fn run_until<O: PortOpener>(
    b: &mut SerialBoards<O>,
    t0: Instant,
    limit: Duration,
    done: impl Fn(&SerialBoards<O>, &[Ended]) -> bool,
    ends: &mut Vec<Ended>,
) -> bool {
    let start = Instant::now();
    while start.elapsed() < limit {
        if done(b, ends) {
            return true;
        }
        let s = Instant::now();
        b.exchange([1.0, 1.0], now_ns(t0));
        ends.push((Instant::now(), s.elapsed(), b.counters.late));
        thread::sleep(Duration::from_millis(2));
    }
    done(b, ends)
}

#[test]
fn garbled_and_late_replies_are_counted_without_stalling() {
    let _one = one_at_a_time();
    let (board, slave) = pty_board();
    // 50 ms reply timeout (the late reply is 150 ms); a 2 s link timeout, so a host that stalls
    // the pty for half a second does not take the link down in this test (the silent-board test
    // covers that).
    let (mut b, tx, _) = setup_with(0.05, 2.0);
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    run(&mut b, t0, 0.05, [1.0, 1.0]);
    let before = b.counters;
    let mut ends = Vec::new();
    let limit = Duration::from_secs(3);
    // Each fault waits (bounded) until the board has made it and the loop has seen it, so a
    // descheduled board thread delays the test instead of failing it.
    board.mode.store(GARBLE_NEXT, Ordering::Relaxed);
    let garbled = run_until(
        &mut b,
        t0,
        limit,
        |b, _| b.counters.garbled > before.garbled,
        &mut ends,
    );
    assert!(garbled, "garbled reply not counted: {:?}", b.counters);
    let before_late = b.counters;
    board.mode.store(LATE_NEXT, Ordering::Relaxed);
    // Until the board has sent its held-back reply and a late report was counted after it: more
    // than after the last exchange that ended before the reply was sent (on a loaded host a slow
    // pty can make other replies late too).
    let held = |board: &Board| *board.late_window.lock().unwrap();
    let late = run_until(
        &mut b,
        t0,
        limit,
        |b, ends| match held(&board) {
            None => false,
            Some((_, sent)) => {
                let before_reply = ends
                    .iter()
                    .rev()
                    .find(|e| e.0 < sent)
                    .map_or(before_late.late, |e| e.2);
                b.counters.late > before_reply
            }
        },
        &mut ends,
    );
    assert!(late, "late reply not counted: {:?}", b.counters);
    // Still up and still parsing reports after both faults.
    let parsing = run_until(
        &mut b,
        t0,
        limit,
        |b, _| b.counters.reports > before_late.reports + 20,
        &mut ends,
    );
    let c = b.counters;
    assert!(parsing, "reports stopped after the faults: {c:?}");
    assert!(
        c.timeouts > before_late.timeouts,
        "missing reply not counted as a timeout: {c:?}"
    );
    assert!(b.is_up() && c.disconnects == 0, "{c:?}");
    // No stall: an exchange never waits for a report. While the board held its reply back for
    // 150 ms, the loop kept exchanging (nominally 75 periods; one that waited for the reply would
    // complete none in that window). Counted on exchange end times, not on the longest exchange,
    // which a loaded host stretches by preempting the test.
    let (from, to) = held(&board).expect("late window");
    let during = ends.iter().filter(|(e, _, _)| *e > from && *e < to).count();
    let worst = ends.iter().map(|(_, d, _)| *d).max().unwrap_or_default();
    eprintln!("{during} exchanges while the late reply was held back; longest exchange {worst:?}");
    assert!(
        during >= 3,
        "only {during} exchanges completed while the board held its reply for 150 ms (longest \
         exchange {worst:?}): the loop waits for replies"
    );
    drop(board);
}

#[test]
fn a_closed_port_reconnects_with_backoff_and_stops_first() {
    let _one = one_at_a_time();
    let (board, slave) = pty_board();
    // The closed port is found by the I/O error; a 2 s link timeout keeps a loaded host's slow
    // pty from taking the new board's link down again (the silent-board test covers that).
    let (mut b, tx, attempts) = setup_with(0.05, 2.0);
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    run(&mut b, t0, 0.05, [2.0, 2.0]);
    assert!(b.is_up());
    // The board (and its pty) vanishes.
    board.close();
    let down = run(&mut b, t0, 1.6, [2.0, 2.0]);
    assert!(
        !b.is_up(),
        "link still up after the port closed: {:?}",
        b.counters
    );
    assert_eq!(b.counters.disconnects, 1, "{:?}", b.last_disconnect);
    // The loop keeps its periods while the boards are gone (nominally 800 in 1.6 s; one that
    // blocked on the dead port for the 50-400 ms between attempts would make a handful).
    assert!(
        down.exchanges >= 100 && down.worst < Duration::from_millis(500),
        "{} exchanges in 1.6 s, the longest {:?}",
        down.exchanges,
        down.worst
    );
    // Attempts back off: after the first retry 50 ms after the loss, the gaps are 50, 100, 200,
    // then 400 ms (the maximum). An attempt is made in the first period at or after its time, so
    // each gap is its nominal value plus at most one period (the longest period measured, which
    // a loaded host stretches), and never less.
    let at = attempts.lock().unwrap().clone();
    assert!(at.len() >= 5, "only {} reconnect attempts", at.len() - 1);
    let gaps: Vec<f64> = at
        .windows(2)
        .skip(1)
        .map(|w| (w[1] - w[0]).as_secs_f64())
        .collect();
    let slack = down.max_period.as_secs_f64() + 0.005;
    for (k, g) in gaps.iter().enumerate() {
        let nominal = (0.05 * 2f64.powi(k as i32)).min(0.4);
        assert!(
            *g >= 0.95 * nominal && *g <= nominal + slack,
            "gap {k} between attempts {g:.3} s, expected {nominal:.3} s (+ up to {slack:.3} s of \
             loop period): {gaps:?}"
        );
    }
    // A new board appears: the first frame it gets is a Stop, then the loop drives it again.
    let (board2, slave2) = pty_board();
    tx.send(slave2).unwrap();
    // The next attempt is at most 0.4 s away; then 20 periods of driving (bounded: a loaded host
    // stretches both).
    let limit = Duration::from_secs(5);
    let back = run_while(&mut b, t0, [2.0, 2.0], |r, el| {
        r.requests < 20 && el < limit
    });
    assert!(
        b.is_up() && back.requests == 20,
        "{} periods drove the new board within {limit:?}: {:?} {:?}",
        back.requests,
        b.counters,
        b.last_disconnect
    );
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
    let _one = one_at_a_time();
    let (board, slave) = pty_board();
    let (mut b, tx, _) = setup();
    tx.send(slave).unwrap();
    let t0 = Instant::now();
    run(&mut b, t0, 0.05, [0.0, 0.0]);
    board.mode.store(SILENT, Ordering::Relaxed);
    let silent = Instant::now();
    // The link goes down 0.5 s (link_timeout_s) after the last report; bounded wait of 5 s.
    while b.counters.disconnects == 0 && silent.elapsed() < Duration::from_secs(5) {
        run(&mut b, t0, 0.01, [0.0, 0.0]);
    }
    let after = silent.elapsed();
    assert_eq!(
        b.counters.disconnects, 1,
        "{:?} after {after:?}",
        b.counters
    );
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
