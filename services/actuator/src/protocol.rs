//! The framed serial protocol of the motor output and motor input interface boards.
//!
//! The seed's boards are PIC-based and their protocol is unpublished, so this one is ours. It is
//! the only module that knows the byte layout: supporting another board means replacing this file
//! (keeping [`encode_drive`], [`encode_stop`], [`encode_read_encoders`], [`Decoder`] and
//! [`BoardReply`]).
//!
//! # Frame
//!
//! ```text
//!  byte 0   1      2     3     4 .. 4+len-1   4+len    5+len
//!  0xA5   | type | seq | len | payload      | crc_hi | crc_lo
//! ```
//!
//! * `0xA5` start byte ([`START`]); it may also occur inside a frame, the decoder resynchronises
//!   on the CRC, not on the start byte alone.
//! * `type`: one of [`FrameType`].
//! * `seq`: the host's 8-bit sequence number, incremented per frame it sends; a board echoes the
//!   sequence of the request it answers, so a late reply is recognised.
//! * `len`: payload length, at most [`MAX_PAYLOAD`]; a frame whose `len` does not match its type is
//!   rejected.
//! * CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, no reflection, no xor-out) over `type`, `seq`,
//!   `len` and the payload, big-endian. Check value of "123456789" is 0x29B1.
//!
//! # Messages
//!
//! | type | name | direction | payload |
//! |---|---|---|---|
//! | 0x10 | `Drive` | host → output board | i16 LE left mV, i16 LE right mV (±12 000) |
//! | 0x11 | `Stop` | host → output board | none: armatures to 0 V at once, held until the next `Drive` |
//! | 0x20 | `ReadEncoders` | host → input board | none |
//! | 0xA0 | `EncoderReport` | input board → host | u8 left counter, u8 right counter, u8 status |
//!
//! The counters are the boards' free-running 8-bit tick counters (wrapping, like the seed's motor
//! input interface); the host differences consecutive values. Status bits: [`STATUS_WATCHDOG`]
//! (the output board's own 100 ms watchdog has zeroed the motors since the last report),
//! [`STATUS_STOPPED`] (the output board is holding a `Stop`).
//!
//! # Timing
//!
//! At 115 200 baud a `Drive` frame (10 bytes) takes 0.87 ms and a report (9 bytes) 0.78 ms, so one
//! `Drive` + `ReadEncoders` + report fits in a 2 ms period. The host sends `Drive` and
//! `ReadEncoders` once per loop period and reads whatever has arrived without blocking. A report
//! counts as on time if it arrives within `reply_timeout_s` of its request ([`DEFAULT_REPLY_TIMEOUT_S`]);
//! a request unanswered by then is a timeout, a report that answers an expired or unknown request is
//! late. No valid report for `link_timeout_s` ([`DEFAULT_LINK_TIMEOUT_S`]) or an I/O error means the
//! link is down; the host reconnects and sends `Stop` first. The output board zeroes the motors by
//! itself when no `Drive` came for 100 ms ([`BOARD_WATCHDOG_S`]).

/// First byte of every frame.
pub const START: u8 = 0xA5;
/// Largest payload of any frame type, bytes.
pub const MAX_PAYLOAD: usize = 8;
/// Bytes of framing around the payload: start, type, seq, len, two CRC bytes.
pub const OVERHEAD: usize = 6;
/// Largest frame on the wire, bytes.
pub const MAX_FRAME: usize = MAX_PAYLOAD + OVERHEAD;
/// Status bit: the output board's watchdog zeroed the motors since the last report.
pub const STATUS_WATCHDOG: u8 = 0x01;
/// Status bit: the output board is holding a `Stop`.
pub const STATUS_STOPPED: u8 = 0x02;
/// The output board's own command watchdog, s: no `Drive` for this long zeroes the motors.
pub const BOARD_WATCHDOG_S: f64 = 0.1;
/// Default time a report may take after its request before it counts as missing, s.
pub const DEFAULT_REPLY_TIMEOUT_S: f64 = 0.005;
/// Default time without any valid report after which the link counts as down, s.
pub const DEFAULT_LINK_TIMEOUT_S: f64 = 0.1;
/// Largest drive voltage the frame can carry, V (the hardware limit).
pub const MAX_DRIVE_VOLTS: f64 = 12.0;

/// Frame types (the `type` byte).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
#[repr(u8)]
pub enum FrameType {
    /// Host → output board: armature voltages.
    Drive = 0x10,
    /// Host → output board: zero both armatures now.
    Stop = 0x11,
    /// Host → input board: report the tick counters.
    ReadEncoders = 0x20,
    /// Input board → host: the tick counters and status.
    EncoderReport = 0xA0,
}

impl FrameType {
    /// The type for a `type` byte, `None` if unknown.
    pub fn from_u8(b: u8) -> Option<Self> {
        match b {
            0x10 => Some(Self::Drive),
            0x11 => Some(Self::Stop),
            0x20 => Some(Self::ReadEncoders),
            0xA0 => Some(Self::EncoderReport),
            _ => None,
        }
    }

    /// The payload length this type must carry.
    pub fn payload_len(self) -> usize {
        match self {
            Self::Drive => 4,
            Self::Stop | Self::ReadEncoders => 0,
            Self::EncoderReport => 3,
        }
    }
}

/// CRC-16/CCITT-FALSE over `data` (poly 0x1021, init 0xFFFF).
pub fn crc16(data: &[u8]) -> u16 {
    let mut crc: u16 = 0xFFFF;
    for &b in data {
        crc ^= (b as u16) << 8;
        for _ in 0..8 {
            crc = if crc & 0x8000 != 0 {
                (crc << 1) ^ 0x1021
            } else {
                crc << 1
            };
        }
    }
    crc
}

/// An encoded frame (fixed buffer, no allocation in the loop).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Frame {
    bytes: [u8; MAX_FRAME],
    len: u8,
}

impl Frame {
    /// The frame's bytes as they go on the wire.
    pub fn as_bytes(&self) -> &[u8] {
        &self.bytes[..self.len as usize]
    }
}

fn encode(ty: FrameType, seq: u8, payload: &[u8]) -> Frame {
    debug_assert_eq!(payload.len(), ty.payload_len());
    let mut bytes = [0u8; MAX_FRAME];
    bytes[0] = START;
    bytes[1] = ty as u8;
    bytes[2] = seq;
    bytes[3] = payload.len() as u8;
    bytes[4..4 + payload.len()].copy_from_slice(payload);
    let end = 4 + payload.len();
    let crc = crc16(&bytes[1..end]);
    bytes[end] = (crc >> 8) as u8;
    bytes[end + 1] = crc as u8;
    Frame {
        bytes,
        len: (end + 2) as u8,
    }
}

/// Volts to the wire's millivolts, clamped to ±[`MAX_DRIVE_VOLTS`]; non-finite gives 0 (safe).
pub fn volts_to_mv(v: f64) -> i16 {
    if !v.is_finite() {
        return 0;
    }
    (v.clamp(-MAX_DRIVE_VOLTS, MAX_DRIVE_VOLTS) * 1000.0).round() as i16
}

/// A `Drive` frame with armature voltages `[left, right]`, V (quantized to 1 mV, clamped to ±12 V).
pub fn encode_drive(seq: u8, volts: [f64; 2]) -> Frame {
    let l = volts_to_mv(volts[0]).to_le_bytes();
    let r = volts_to_mv(volts[1]).to_le_bytes();
    encode(FrameType::Drive, seq, &[l[0], l[1], r[0], r[1]])
}

/// A `Stop` frame.
pub fn encode_stop(seq: u8) -> Frame {
    encode(FrameType::Stop, seq, &[])
}

/// A `ReadEncoders` request.
pub fn encode_read_encoders(seq: u8) -> Frame {
    encode(FrameType::ReadEncoders, seq, &[])
}

/// An `EncoderReport` (what a board sends; used by the emulated board in tests).
pub fn encode_encoder_report(seq: u8, counters: [u8; 2], status: u8) -> Frame {
    encode(
        FrameType::EncoderReport,
        seq,
        &[counters[0], counters[1], status],
    )
}

/// A decoded, CRC-checked frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum BoardFrame {
    /// Armature voltages `[left, right]`, V.
    Drive { seq: u8, volts: [f64; 2] },
    /// Zero the armatures.
    Stop { seq: u8 },
    /// Report request.
    ReadEncoders { seq: u8 },
    /// The counters `[left, right]` and status bits, answering request `seq`.
    EncoderReport(BoardReply),
}

/// The input board's answer to a `ReadEncoders` request.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct BoardReply {
    /// Sequence number of the request it answers.
    pub seq: u8,
    /// 8-bit wrapping tick counters `[left, right]`.
    pub counters: [u8; 2],
    /// `STATUS_*` bits.
    pub status: u8,
}

fn parse(ty: FrameType, seq: u8, p: &[u8]) -> BoardFrame {
    match ty {
        FrameType::Drive => BoardFrame::Drive {
            seq,
            volts: [
                i16::from_le_bytes([p[0], p[1]]) as f64 / 1000.0,
                i16::from_le_bytes([p[2], p[3]]) as f64 / 1000.0,
            ],
        },
        FrameType::Stop => BoardFrame::Stop { seq },
        FrameType::ReadEncoders => BoardFrame::ReadEncoders { seq },
        FrameType::EncoderReport => BoardFrame::EncoderReport(BoardReply {
            seq,
            counters: [p[0], p[1]],
            status: p[2],
        }),
    }
}

/// Streaming frame decoder: feed it bytes as they arrive, in any chunking; it yields every valid
/// frame and skips garbage. On a bad CRC, unknown type or wrong length it drops only the start
/// byte it had locked onto and rescans the rest, so a valid frame right after (or inside) garbage
/// is still found. Counts what it discarded.
#[derive(Clone, Debug, Default)]
pub struct Decoder {
    buf: Vec<u8>,
    /// Frames rejected (bad CRC, unknown type, wrong length) since creation.
    pub bad_frames: u64,
    /// Bytes skipped while looking for a start byte or after a rejected frame.
    pub skipped_bytes: u64,
}

impl Decoder {
    /// An empty decoder.
    pub fn new() -> Self {
        Self {
            buf: Vec::with_capacity(4 * MAX_FRAME),
            ..Default::default()
        }
    }

    /// Appends `bytes` and returns every complete valid frame now in the buffer, in order.
    pub fn feed(&mut self, bytes: &[u8], out: &mut Vec<BoardFrame>) {
        self.buf.extend_from_slice(bytes);
        let mut i = 0;
        loop {
            // Find the next start byte.
            match self.buf[i..].iter().position(|&b| b == START) {
                None => {
                    self.skipped_bytes += (self.buf.len() - i) as u64;
                    i = self.buf.len();
                    break;
                }
                Some(k) => {
                    self.skipped_bytes += k as u64;
                    i += k;
                }
            }
            let rest = &self.buf[i..];
            if rest.len() < 4 {
                break; // need the header
            }
            let ty = FrameType::from_u8(rest[1]);
            let len = rest[3] as usize;
            let ok_header = matches!(ty, Some(t) if t.payload_len() == len);
            if !ok_header {
                self.bad_frames += 1;
                self.skipped_bytes += 1;
                i += 1;
                continue;
            }
            let total = len + OVERHEAD;
            if rest.len() < total {
                break; // wait for the rest of the frame
            }
            let crc = crc16(&rest[1..4 + len]);
            let got = u16::from_be_bytes([rest[4 + len], rest[5 + len]]);
            if crc != got {
                self.bad_frames += 1;
                self.skipped_bytes += 1;
                i += 1;
                continue;
            }
            out.push(parse(
                ty.expect("checked above"),
                rest[2],
                &rest[4..4 + len],
            ));
            i += total;
        }
        self.buf.drain(..i);
    }

    /// Forgets buffered bytes (after a reconnect, a half frame from the old port is garbage).
    pub fn clear(&mut self) {
        self.buf.clear();
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn decode_all(bytes: &[u8]) -> (Vec<BoardFrame>, Decoder) {
        let mut d = Decoder::new();
        let mut out = Vec::new();
        d.feed(bytes, &mut out);
        (out, d)
    }

    #[test]
    fn crc_matches_the_published_check_value() {
        // CRC-16/CCITT-FALSE check value from the CRC catalogue.
        assert_eq!(crc16(b"123456789"), 0x29B1);
    }

    #[test]
    fn frames_round_trip() {
        let mut bytes = Vec::new();
        bytes.extend_from_slice(encode_drive(7, [3.25, -11.999]).as_bytes());
        bytes.extend_from_slice(encode_stop(8).as_bytes());
        bytes.extend_from_slice(encode_read_encoders(9).as_bytes());
        bytes.extend_from_slice(encode_encoder_report(9, [250, 3], STATUS_WATCHDOG).as_bytes());
        let (out, d) = decode_all(&bytes);
        assert_eq!(
            out,
            vec![
                BoardFrame::Drive {
                    seq: 7,
                    volts: [3.25, -11.999]
                },
                BoardFrame::Stop { seq: 8 },
                BoardFrame::ReadEncoders { seq: 9 },
                BoardFrame::EncoderReport(BoardReply {
                    seq: 9,
                    counters: [250, 3],
                    status: 1
                }),
            ]
        );
        assert_eq!((d.bad_frames, d.skipped_bytes), (0, 0));
    }

    #[test]
    fn drive_voltage_is_clamped_and_nan_is_zero() {
        assert_eq!(volts_to_mv(20.0), 12000);
        assert_eq!(volts_to_mv(-20.0), -12000);
        assert_eq!(volts_to_mv(f64::NAN), 0);
        assert_eq!(volts_to_mv(0.0005), 1); // rounds to the nearest millivolt
    }

    #[test]
    fn byte_at_a_time_gives_the_same_frames() {
        let f = encode_encoder_report(200, [1, 2], 0);
        let mut d = Decoder::new();
        let mut out = Vec::new();
        for b in f.as_bytes() {
            d.feed(std::slice::from_ref(b), &mut out);
        }
        assert_eq!(out.len(), 1);
    }

    #[test]
    fn resyncs_after_garbage_including_fake_start_bytes() {
        let good = encode_encoder_report(5, [10, 20], 0);
        let mut bytes = vec![0x00, START, 0xA0, 3, 0xFF, START, START, 0x13, 0x37];
        bytes.extend_from_slice(good.as_bytes());
        // A corrupted copy (flipped payload bit) and then another good one.
        let mut bad = encode_encoder_report(6, [11, 21], 0).as_bytes().to_vec();
        bad[5] ^= 0x40;
        bytes.extend_from_slice(&bad);
        bytes.extend_from_slice(encode_encoder_report(7, [12, 22], 0).as_bytes());
        let (out, d) = decode_all(&bytes);
        let seqs: Vec<u8> = out
            .iter()
            .map(|f| match f {
                BoardFrame::EncoderReport(r) => r.seq,
                other => panic!("unexpected {other:?}"),
            })
            .collect();
        assert_eq!(seqs, vec![5, 7]);
        assert!(d.bad_frames >= 2, "bad frames {}", d.bad_frames);
    }

    #[test]
    fn a_start_byte_inside_a_payload_does_not_lose_the_frame() {
        // Counter value 0xA5 is legal payload.
        let f = encode_encoder_report(START, [START, START], 0);
        let (out, d) = decode_all(f.as_bytes());
        assert_eq!(out.len(), 1);
        assert_eq!(d.bad_frames, 0);
    }

    proptest::proptest! {
        #[test]
        fn never_panics_and_finds_a_frame_after_any_garbage(
            garbage in proptest::collection::vec(proptest::prelude::any::<u8>(), 0..64),
            seq in 0u8..=255, l in 0u8..=255, r in 0u8..=255,
        ) {
            let mut bytes = garbage.clone();
            // Garbage that ends in a partial header could swallow the next frame's first bytes only
            // if they completed a valid CRC, which for random garbage is about 2^-16; a gap of one
            // full frame's worth of filler removes even that.
            bytes.extend_from_slice(&[0u8; MAX_FRAME]);
            let good = encode_encoder_report(seq, [l, r], 0);
            bytes.extend_from_slice(good.as_bytes());
            let (out, _) = decode_all(&bytes);
            let want = BoardFrame::EncoderReport(BoardReply { seq, counters: [l, r], status: 0 });
            proptest::prop_assert_eq!(out.last(), Some(&want));
        }
    }
}
