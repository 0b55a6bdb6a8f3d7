//! `wheelchair-actuator run --backend serial:DEVICE` as a process against a board emulated on
//! the master side of a pseudo-terminal: it connects with a Stop, polls the encoders, drives the
//! board once it has a speed, latches a runaway fault on a wheel that braking does not slow, and
//! on SIGTERM exits 0 with a Stop frame as the last thing sent.
//!
//! The board speaks the crate's documented protocol (start 0xA5, type, seq, len, payload,
//! CRC-16/CCITT-FALSE big-endian) through its public codec (`wheelchair_actuator::protocol`,
//! whose unit tests hold the byte layout and the CRC's published check value), so this test is
//! about the process: what it sends, in which order, and when.

use std::os::fd::RawFd;
use std::time::{Duration, Instant};
use wheelchair_actuator::protocol::{
    encode_encoder_report, volts_to_mv, BoardFrame, Decoder, FrameType,
};
use wheelchair_tests::TestEnv;

/// Opens a pty master (non-blocking) and returns it with the slave's path.
fn open_pty() -> (RawFd, String) {
    // SAFETY: plain libc pty calls on a descriptor we own; ptsname_r writes into our buffer.
    unsafe {
        let fd = libc::posix_openpt(libc::O_RDWR | libc::O_NOCTTY | libc::O_NONBLOCK);
        assert!(fd >= 0, "posix_openpt: {}", std::io::Error::last_os_error());
        assert_eq!(libc::grantpt(fd), 0);
        assert_eq!(libc::unlockpt(fd), 0);
        let mut buf = [0 as libc::c_char; 128];
        assert_eq!(libc::ptsname_r(fd, buf.as_mut_ptr(), buf.len()), 0);
        let name = std::ffi::CStr::from_ptr(buf.as_ptr())
            .to_string_lossy()
            .into_owned();
        (fd, name)
    }
}

/// The emulated board: decodes the host's frames, answers ReadEncoders with counters that
/// advance 5 ticks per request (a wheel turning at ~1.9 rad/s at 2 ms requests), records frame
/// types and the Drive voltages in mV.
struct Board {
    fd: RawFd,
    decoder: Decoder,
    counter: u8,
    types: Vec<FrameType>,
    drive_mv: Vec<[i16; 2]>,
}

impl Board {
    fn poll(&mut self) {
        let mut tmp = [0u8; 512];
        let mut frames = Vec::new();
        loop {
            // SAFETY: read into our buffer from the non-blocking master descriptor.
            let n = unsafe { libc::read(self.fd, tmp.as_mut_ptr().cast(), tmp.len()) };
            if n <= 0 {
                break;
            }
            self.decoder.feed(&tmp[..n as usize], &mut frames);
        }
        for frame in frames {
            match frame {
                BoardFrame::Drive { volts, .. } => {
                    self.types.push(FrameType::Drive);
                    self.drive_mv.push(volts.map(volts_to_mv));
                }
                BoardFrame::Stop { .. } => self.types.push(FrameType::Stop),
                BoardFrame::ReadEncoders { seq } => {
                    self.types.push(FrameType::ReadEncoders);
                    self.counter = self.counter.wrapping_add(5);
                    let f = encode_encoder_report(seq, [self.counter, self.counter], 0);
                    let f = f.as_bytes();
                    // SAFETY: write our buffer to the master descriptor.
                    unsafe { libc::write(self.fd, f.as_ptr().cast(), f.len()) };
                }
                BoardFrame::EncoderReport(_) => self.types.push(FrameType::EncoderReport),
            }
        }
    }
}

#[test]
fn serial_backend_connects_drives_and_stops_on_sigterm() {
    let mut env = TestEnv::new("act_ser");
    let (fd, slave) = open_pty();
    let cfg = env.dir.path().join("robot.toml");
    // Timeouts relaxed for a loaded test host (the board below is polled every 0.5 ms from a
    // normal-priority thread); the protocol's own defaults are 5 ms / 100 ms.
    std::fs::write(
        &cfg,
        "[actuator.serial]\nreply_timeout_s = 0.05\nlink_timeout_s = 1.0\n",
    )
    .unwrap();
    let backend = format!("serial:{slave}");
    env.spawn(
        "actuator",
        "wheelchair-actuator",
        &[
            "run",
            "--backend",
            &backend,
            "--config",
            cfg.to_str().unwrap(),
        ],
    );
    let mut board = Board {
        fd,
        decoder: Decoder::new(),
        counter: 0,
        types: Vec::new(),
        drive_mv: Vec::new(),
    };

    // Connect (Stop first), encoder polling, then Drive frames once a speed window is full.
    let t0 = Instant::now();
    // At least 300 Drive frames, and until the wheel fault below has latched 0 V for 50 frames
    // (its moment depends on when the take-over and the deadman happened).
    let latched =
        |mv: &[[i16; 2]]| mv.len() >= 50 && mv[mv.len() - 50..].iter().all(|v| *v == [0, 0]);
    while board.drive_mv.len() < 300 || !latched(&board.drive_mv) {
        board.poll();
        assert!(
            t0.elapsed() < Duration::from_secs(20),
            "{} Drive frames after 20 s, 0 V latched: {} (frames {:?}...); stderr: {}",
            board.drive_mv.len(),
            latched(&board.drive_mv),
            &board.types[..board.types.len().min(20)],
            env.stderr("actuator")
        );
        std::thread::sleep(Duration::from_micros(500));
    }
    assert_eq!(
        board.types.first(),
        Some(&FrameType::Stop),
        "first frame {:?}",
        board.types.first()
    );
    let first_drive = board
        .types
        .iter()
        .position(|&t| t == FrameType::Drive)
        .unwrap();
    assert!(
        board.types[..first_drive]
            .iter()
            .filter(|&&t| t == FrameType::ReadEncoders)
            .count()
            >= 5,
        "drove before reading the encoders: {:?}",
        &board.types[..first_drive]
    );
    // No command was ever sent: the take-over starts at the measured speed (5 ticks per request),
    // and 100 ms later the deadman ramps the set-point to zero, so the loop brakes the wheel.
    // This emulated wheel turns on whatever it is told: braked at the voltage limit it neither
    // slows nor turns the braked way, a wheel that does not answer its voltage (the stall rule;
    // the runaway rule says the same a block later). Within two blocks of `fault_time_s`
    // (0.4 s) the actuator latches 0 V with the brakes and says so.
    let braked = board
        .drive_mv
        .iter()
        .filter(|v| v[0] < 0 && v[1] < 0)
        .count();
    assert!(braked >= 10, "never braked: {braked} negative Drive frames");
    let tail = &board.drive_mv[board.drive_mv.len() - 50..];
    assert!(
        tail.iter().all(|v| *v == [0, 0]),
        "not latched at 0 V: {tail:?}"
    );
    let err = env.stderr("actuator");
    assert!(
        err.contains("FAULT: left wheel") || err.contains("FAULT: right wheel"),
        "no wheel fault logged: {err}"
    );
    env.signal("actuator", libc::SIGTERM);
    let t1 = Instant::now();
    let status = loop {
        board.poll();
        if let Some(s) = env.child("actuator").try_wait().unwrap() {
            break s;
        }
        assert!(
            t1.elapsed() < Duration::from_secs(5),
            "still running 5 s after SIGTERM"
        );
        std::thread::sleep(Duration::from_micros(500));
    };
    std::thread::sleep(Duration::from_millis(50));
    board.poll();
    assert!(
        status.success(),
        "exit {status:?}: {}",
        env.stderr("actuator")
    );
    assert_eq!(
        board.types.last(),
        Some(&FrameType::Stop),
        "last frames {:?}",
        &board.types[board.types.len().saturating_sub(5)..]
    );
    // Before the Stop: a 0 V Drive.
    assert_eq!(board.drive_mv.last(), Some(&[0, 0]));
    // SAFETY: closing the master descriptor we opened.
    unsafe { libc::close(fd) };
}
