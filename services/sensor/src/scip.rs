//! The Hokuyo SCIP 2.0 protocol, pure: no I/O, no clock.
//!
//! A command is ASCII text ending in LF. Every reply starts with the echo of the command, then a
//! status line (two characters plus a sum character), then payload lines, and ends with an empty
//! line. Each payload line carries a sum character: `(sum of the line's bytes before it) & 0x3F`
//! plus `0x30`. Numbers are split into 6-bit groups, each sent as the character `0x30 + group`,
//! most significant first: MD/GD send ranges in 3 characters, MS/GS in 2, the timestamp in 4 (a
//! 24-bit millisecond counter that wraps about every 4.66 h, see [`TimestampUnwrapper`]).
//!
//! [`ReplySplitter`] turns a byte stream into replies, [`parse_reply`] checks a reply's framing
//! and status, [`decode_scan`] decodes MD/MS/GD/GS replies, [`VersionInfo`] and
//! [`SensorParams`] parse VV and PP. Nothing here panics on any input (a property test feeds it
//! arbitrary bytes).

use shared_types::RANGE_INVALID;
use std::fmt;

/// Readings below this (mm) are URG error codes, not distances; they become
/// [`RANGE_INVALID`].
pub const MIN_VALID_RANGE_MM: u32 = 20;

/// Longest line the splitter keeps (a data block is 64 characters plus the sum; VV/PP lines are
/// shorter than 100). Longer lines are garbage and are cut, so a babbling line cannot grow
/// memory without bound.
pub const MAX_LINE_LEN: usize = 256;

/// Most lines in one reply (an MD reply of 1081 3-character ranges has 54 lines).
pub const MAX_REPLY_LINES: usize = 128;

/// Errors of decoding a reply.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ScipError {
    /// The reply has fewer lines than its kind needs.
    #[error("reply truncated: {0}")]
    Truncated(&'static str),
    /// A line's sum character does not match its bytes.
    #[error("checksum mismatch on line {line} of the {command} reply")]
    Checksum {
        /// Command echoed by the reply.
        command: String,
        /// Line index within the reply (0 = echo).
        line: usize,
    },
    /// A character outside the SCIP encoding alphabet (0x30..0x6F) or a length mismatch.
    #[error("malformed {0}")]
    Malformed(&'static str),
    /// The sensor answered with an error status.
    #[error("{command} failed with status {status}")]
    Status {
        /// Command echoed by the reply.
        command: String,
        /// The status the sensor sent.
        status: Status,
    },
    /// The reply is not the kind the caller asked to decode.
    #[error("unexpected reply to {0}")]
    Unexpected(String),
}

/// The SCIP sum character of `bytes`: `(sum & 0x3F) + 0x30`.
pub fn checksum(bytes: &[u8]) -> u8 {
    let sum = bytes.iter().fold(0u32, |a, &b| a.wrapping_add(b as u32));
    (sum & 0x3F) as u8 + 0x30
}

/// Encodes `value` in `chars` 6-bit characters, most significant first (values wider than
/// `6 * chars` bits are truncated to their low bits).
pub fn encode_value(value: u32, chars: usize) -> Vec<u8> {
    (0..chars)
        .rev()
        .map(|k| ((value.checked_shr(6 * k as u32).unwrap_or(0)) & 0x3F) as u8 + 0x30)
        .collect()
}

/// Decodes 1 to 4 SCIP characters into a number; `None` for a character outside 0x30..=0x6F or
/// a length outside 1..=4.
pub fn decode_value(chars: &[u8]) -> Option<u32> {
    if chars.is_empty() || chars.len() > 4 {
        return None;
    }
    chars.iter().try_fold(0u32, |acc, &c| {
        (0x30..=0x6F)
            .contains(&c)
            .then(|| (acc << 6) | (c - 0x30) as u32)
    })
}

/// A payload line with its sum character appended (used to build replies, e.g. in emulators).
pub fn with_sum(line: &[u8]) -> Vec<u8> {
    let mut v = line.to_vec();
    v.push(checksum(line));
    v
}

/// Whether `line` (without LF) ends in a correct sum character for the bytes before it.
pub fn line_sum_ok(line: &[u8]) -> bool {
    match line.split_last() {
        Some((&sum, body)) => checksum(body) == sum,
        None => false,
    }
}

/// Which distance command: continuous (MD/MS) or one-shot (GD/GS), 3- or 2-character values.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ScanKind {
    /// Continuous, 3-character ranges.
    Md,
    /// Continuous, 2-character ranges (at most 4095 mm).
    Ms,
    /// Latest scan, 3-character ranges.
    Gd,
    /// Latest scan, 2-character ranges.
    Gs,
}

impl ScanKind {
    /// The two-letter command.
    pub fn code(self) -> &'static str {
        match self {
            Self::Md => "MD",
            Self::Ms => "MS",
            Self::Gd => "GD",
            Self::Gs => "GS",
        }
    }
    /// Characters per range value.
    pub fn encoding_chars(self) -> usize {
        match self {
            Self::Md | Self::Gd => 3,
            Self::Ms | Self::Gs => 2,
        }
    }
    /// Whether the command streams (MD/MS carry interval and scan-count fields).
    pub fn is_continuous(self) -> bool {
        matches!(self, Self::Md | Self::Ms)
    }
    /// Parses the two-letter code.
    pub fn from_code(code: &[u8]) -> Option<Self> {
        match code {
            b"MD" => Some(Self::Md),
            b"MS" => Some(Self::Ms),
            b"GD" => Some(Self::Gd),
            b"GS" => Some(Self::Gs),
            _ => None,
        }
    }
}

/// A SCIP 2.0 command.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Command {
    /// `SCIP2.0`: switch a SCIP 1.1 sensor to SCIP 2.0.
    Scip2,
    /// `VV`: vendor, product, firmware, protocol, serial number.
    Version,
    /// `PP`: sensor parameters (DMIN, DMAX, ARES, AMIN, AMAX, AFRT, SCAN).
    Parameters,
    /// `BM`: laser on.
    LaserOn,
    /// `QT`: laser off, also stops an MD/MS stream.
    LaserOff,
    /// `RS`: reset to the power-on state.
    Reset,
    /// `SSnnnnnn`: change the RS-232 bit rate.
    SetBaud(u32),
    /// MD/MS/GD/GS distance acquisition.
    Scan {
        /// Which command.
        kind: ScanKind,
        /// First step (0..9999).
        start: u16,
        /// Last step (0..9999).
        end: u16,
        /// Adjacent steps merged into one value (0..99; 0 and 1 both mean none).
        cluster: u8,
        /// MD/MS only: scans skipped between two sent (0..9).
        interval: u8,
        /// MD/MS only: scans to send, 0 = until QT (0..99).
        count: u8,
    },
}

impl Command {
    /// The bytes to send, LF included.
    pub fn encode(&self) -> Vec<u8> {
        let s = match self {
            Self::Scip2 => "SCIP2.0".to_string(),
            Self::Version => "VV".into(),
            Self::Parameters => "PP".into(),
            Self::LaserOn => "BM".into(),
            Self::LaserOff => "QT".into(),
            Self::Reset => "RS".into(),
            Self::SetBaud(b) => format!("SS{:06}", b % 1_000_000),
            Self::Scan {
                kind,
                start,
                end,
                cluster,
                interval,
                count,
            } => {
                let mut s = format!(
                    "{}{:04}{:04}{:02}",
                    kind.code(),
                    start % 10_000,
                    end % 10_000,
                    cluster % 100
                );
                if kind.is_continuous() {
                    s.push_str(&format!("{}{:02}", interval % 10, count % 100));
                }
                s
            }
        };
        let mut v = s.into_bytes();
        v.push(b'\n');
        v
    }
}

/// A reply status: two characters in SCIP 2.0 (`00` success, `99` streamed data), one in
/// SCIP 1.1 (`0` success).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Status {
    /// The status characters (the second is 0 for a one-character SCIP 1.1 status).
    pub code: [u8; 2],
}

impl Status {
    /// A two-character status.
    pub fn new(code: &[u8; 2]) -> Self {
        Self { code: *code }
    }
    /// `00`: command accepted.
    pub fn is_ok(self) -> bool {
        &self.code == b"00"
    }
    /// `99`: a scan of a running MD/MS stream.
    pub fn is_stream_data(self) -> bool {
        &self.code == b"99"
    }
    /// A one-character status, which only a sensor still speaking SCIP 1.1 sends.
    pub fn is_scip1(self) -> bool {
        self.code[1] == 0
    }
    /// What the status means (SCIP 2.0 specification, common codes; command-specific codes
    /// `01`..`0F` mean a parameter error).
    pub fn description(self) -> &'static str {
        match &self.code {
            b"00" => "ok",
            b"99" => "streamed data",
            b"0A" => "unable to create the transmission data or reply",
            b"0B" => "buffer shortage or command repeated",
            b"0C" => "command with insufficient parameters",
            b"0D" | b"0E" => "undefined command",
            b"0F" => "unsupported command",
            b"0L" => "laser off or hardware trouble",
            b"02" => "already in that state, or parameter out of range",
            b"03" => "already at that setting, or parameter out of range",
            b"04" => "parameter not supported",
            b"10" => "laser off (BM needed before MD/GD)",
            b"98" => "resuming after a sensor error",
            _ if self.code[1] == 0 => "SCIP 1.1 status",
            _ if self.code[0] == b'0' => "command or parameter error",
            _ => "sensor error",
        }
    }
}

impl fmt::Display for Status {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let n = if self.code[1] == 0 { 1 } else { 2 };
        write!(
            f,
            "{} ({})",
            String::from_utf8_lossy(&self.code[..n]),
            self.description()
        )
    }
}

/// One reply: its echo, status, and the payload lines (each still ending in its sum character),
/// without the terminating empty line.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Reply {
    /// The echoed command line (without LF).
    pub echo: Vec<u8>,
    /// The status.
    pub status: Status,
    /// Whether the status line's sum matched (true for a SCIP 1.1 status, which has none).
    pub status_sum_ok: bool,
    /// Payload lines after the status.
    pub lines: Vec<Vec<u8>>,
}

impl Reply {
    /// The echoed command as text.
    pub fn echo_str(&self) -> String {
        String::from_utf8_lossy(&self.echo).into_owned()
    }
    /// Whether this reply answers a command whose encoding starts with `prefix` (e.g. `b"PP"`).
    pub fn answers(&self, prefix: &[u8]) -> bool {
        self.echo.starts_with(prefix)
    }
}

/// Checks a reply's framing: echo, then a status line of 1 character (SCIP 1.1), or 2 plus a sum
/// character (the sum of `00` is `P`, of `99` is `b`). A 2-character status without its sum is
/// accepted but marked unverified (`status_sum_ok = false`).
pub fn parse_reply(lines: &[Vec<u8>]) -> Result<Reply, ScipError> {
    let echo = lines.first().ok_or(ScipError::Truncated("no echo line"))?;
    let st = lines.get(1).ok_or(ScipError::Truncated("no status line"))?;
    let (status, sum_ok) = match st.as_slice() {
        [a] => (Status { code: [*a, 0] }, true),
        [a, b] => (Status::new(&[*a, *b]), false),
        [a, b, s] => (Status::new(&[*a, *b]), checksum(&[*a, *b]) == *s),
        _ => return Err(ScipError::Malformed("status line")),
    };
    if status.code.iter().any(|&c| c != 0 && !c.is_ascii_graphic()) {
        return Err(ScipError::Malformed("status line"));
    }
    Ok(Reply {
        echo: echo.clone(),
        status,
        status_sum_ok: sum_ok,
        lines: lines[2..].to_vec(),
    })
}

/// Splits a byte stream into replies at empty lines. Keeps partial input between pushes, so a
/// reply may arrive in any number of pieces. CR bytes are ignored; an over-long line
/// ([`MAX_LINE_LEN`]) or a reply with too many lines ([`MAX_REPLY_LINES`]) discards that reply
/// and counts in [`ReplySplitter::overflows`], so garbage never grows memory without bound.
#[derive(Debug, Default)]
pub struct ReplySplitter {
    line: Vec<u8>,
    lines: Vec<Vec<u8>>,
    overflowed: bool,
    /// Replies discarded for being too long since creation.
    pub overflows: u64,
}

impl ReplySplitter {
    /// An empty splitter.
    pub fn new() -> Self {
        Self::default()
    }

    /// Drops any partial reply (after a reconnect or a resync).
    pub fn clear(&mut self) {
        self.line.clear();
        self.lines.clear();
        self.overflowed = false;
    }

    /// Whether a partial reply is buffered.
    pub fn is_mid_reply(&self) -> bool {
        !self.line.is_empty() || !self.lines.is_empty()
    }

    /// Feeds bytes; calls `on_reply` with the lines of each complete reply.
    pub fn push(&mut self, bytes: &[u8], mut on_reply: impl FnMut(Vec<Vec<u8>>)) {
        for &b in bytes {
            match b {
                b'\r' => {}
                b'\n' => {
                    if self.line.is_empty() {
                        if !self.lines.is_empty() || self.overflowed {
                            let reply = std::mem::take(&mut self.lines);
                            if !std::mem::take(&mut self.overflowed) {
                                on_reply(reply);
                            }
                        }
                    } else if self.lines.len() >= MAX_REPLY_LINES {
                        self.line.clear();
                        self.mark_overflow();
                    } else {
                        self.lines.push(std::mem::take(&mut self.line));
                    }
                }
                _ => {
                    if self.line.len() < MAX_LINE_LEN {
                        self.line.push(b);
                    } else {
                        self.mark_overflow();
                    }
                }
            }
        }
    }

    fn mark_overflow(&mut self) {
        if !self.overflowed {
            self.overflowed = true;
            self.overflows += 1;
        }
    }
}

/// A decoded MD/MS/GD/GS reply.
#[derive(Clone, Debug, PartialEq)]
pub struct ScanReply {
    /// Which command.
    pub kind: ScanKind,
    /// First step, from the echo.
    pub start: u16,
    /// Last step, from the echo.
    pub end: u16,
    /// Cluster count from the echo (1 when the echo says 0).
    pub cluster: u16,
    /// MD/MS: scans still to come (0 for an endless stream).
    pub remaining: u8,
    /// The status (`00` for GD/GS, `99` for streamed MD/MS data).
    pub status: Status,
    /// The sensor's 24-bit millisecond timestamp.
    pub timestamp_ms: u32,
    /// Ranges in mm, one per (clustered) step; error codes below 20 mm already replaced by
    /// [`RANGE_INVALID`].
    pub ranges_mm: Vec<u16>,
    /// How many of those were error codes.
    pub invalid: u32,
    /// Lines (status, timestamp or data) whose sum character did not match.
    pub checksum_errors: u32,
}

impl ScanReply {
    /// Number of values the echo's start/end/cluster promise.
    pub fn expected_count(&self) -> usize {
        expected_count(self.start, self.end, self.cluster)
    }
}

fn expected_count(start: u16, end: u16, cluster: u16) -> usize {
    if end < start {
        return 0;
    }
    (end - start) as usize / cluster.max(1) as usize + 1
}

fn ascii_num(bytes: &[u8]) -> Option<u32> {
    if bytes.is_empty() || !bytes.iter().all(u8::is_ascii_digit) {
        return None;
    }
    std::str::from_utf8(bytes).ok()?.parse().ok()
}

/// Converts one raw reading to the wire value: error codes (< 20 mm) become
/// [`RANGE_INVALID`], anything above `u16::MAX` saturates.
pub fn range_from_raw(raw: u32) -> u16 {
    if raw < MIN_VALID_RANGE_MM {
        RANGE_INVALID
    } else {
        raw.min(u16::MAX as u32) as u16
    }
}

/// Decodes an MD/MS/GD/GS reply. Checksum errors are counted, not fatal, so a capture can be
/// inspected (`wheelchair-sensor check`); the driver drops any scan with `checksum_errors > 0`.
/// A reply with an error status, a missing timestamp, a bad character or a data length that
/// does not match the echo is an error.
pub fn decode_scan(reply: &Reply) -> Result<ScanReply, ScipError> {
    let echo = &reply.echo;
    let kind = echo
        .get(..2)
        .and_then(ScanKind::from_code)
        .ok_or_else(|| ScipError::Unexpected(reply.echo_str()))?;
    let need = if kind.is_continuous() { 15 } else { 12 };
    if echo.len() < need {
        return Err(ScipError::Malformed("scan echo"));
    }
    let start = ascii_num(&echo[2..6]).ok_or(ScipError::Malformed("start step"))? as u16;
    let end = ascii_num(&echo[6..10]).ok_or(ScipError::Malformed("end step"))? as u16;
    let cluster = (ascii_num(&echo[10..12]).ok_or(ScipError::Malformed("cluster"))? as u16).max(1);
    let remaining = if kind.is_continuous() {
        ascii_num(&echo[13..15]).ok_or(ScipError::Malformed("scan count"))? as u8
    } else {
        0
    };
    let status_ok = if kind.is_continuous() {
        reply.status.is_stream_data()
    } else {
        reply.status.is_ok()
    };
    if !status_ok {
        return Err(ScipError::Status {
            command: reply.echo_str(),
            status: reply.status,
        });
    }
    let mut checksum_errors = u32::from(!reply.status_sum_ok);
    let ts_line = reply
        .lines
        .first()
        .ok_or(ScipError::Truncated("no timestamp"))?;
    if ts_line.len() != 5 {
        return Err(ScipError::Malformed("timestamp line"));
    }
    checksum_errors += u32::from(!line_sum_ok(ts_line));
    let timestamp_ms = decode_value(&ts_line[..4]).ok_or(ScipError::Malformed("timestamp"))?;

    let chars = kind.encoding_chars();
    let count = expected_count(start, end, cluster);
    let mut data = Vec::with_capacity(count * chars);
    for line in &reply.lines[1..] {
        let Some((_, body)) = line.split_last() else {
            return Err(ScipError::Malformed("empty data line"));
        };
        checksum_errors += u32::from(!line_sum_ok(line));
        data.extend_from_slice(body);
    }
    if data.len() != count * chars {
        return Err(ScipError::Malformed("data length does not match the echo"));
    }
    let mut ranges_mm = Vec::with_capacity(count);
    let mut invalid = 0;
    for c in data.chunks_exact(chars) {
        let raw = decode_value(c).ok_or(ScipError::Malformed("range character"))?;
        let r = range_from_raw(raw);
        invalid += u32::from(r == RANGE_INVALID);
        ranges_mm.push(r);
    }
    Ok(ScanReply {
        kind,
        start,
        end,
        cluster,
        remaining,
        status: reply.status,
        timestamp_ms,
        ranges_mm,
        invalid,
        checksum_errors,
    })
}

/// Splits `label:value;sum` (VV/PP lines). The sum covers the bytes before the `;`. Returns
/// the label, the value and whether the sum matched.
fn parse_info_line(line: &[u8]) -> Option<(String, String, bool)> {
    let semi = line.iter().rposition(|&b| b == b';')?;
    let body = &line[..semi];
    let sum_ok = match &line[semi + 1..] {
        [s] => checksum(body) == *s,
        _ => false,
    };
    let colon = body.iter().position(|&b| b == b':')?;
    let label = String::from_utf8_lossy(&body[..colon]).into_owned();
    let value = String::from_utf8_lossy(&body[colon + 1..]).into_owned();
    Some((label, value, sum_ok))
}

/// The bytes of an info line `label:value;sum` with a correct sum (for emulators and tests).
pub fn info_line(label: &str, value: &str) -> Vec<u8> {
    let body = format!("{label}:{value}");
    let mut l = format!("{body};").into_bytes();
    l.push(checksum(body.as_bytes()));
    l
}

/// The sensor's identity from `VV`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct VersionInfo {
    /// `VEND`, e.g. `Hokuyo Automatic Co.,Ltd.`
    pub vendor: String,
    /// `PROD`, e.g. `SOKUIKI Sensor URG-04LX`
    pub product: String,
    /// `FIRM`
    pub firmware: String,
    /// `PROT`, e.g. `SCIP 2.0`
    pub protocol: String,
    /// `SERI`
    pub serial: String,
    /// Labels of lines whose sum did not match. Some URG-04LX firmware sends the `SERI` line
    /// with a wrong sum; the caller accepts the reply and logs a warning.
    pub bad_sum_lines: Vec<String>,
}

impl VersionInfo {
    /// Parses a VV reply (status must be `00`). Lines with a wrong sum are kept and listed in
    /// `bad_sum_lines`: identity is informational and worth having even from a quirky
    /// firmware.
    pub fn parse(reply: &Reply) -> Result<Self, ScipError> {
        if !reply.answers(b"VV") {
            return Err(ScipError::Unexpected(reply.echo_str()));
        }
        if !reply.status.is_ok() {
            return Err(ScipError::Status {
                command: reply.echo_str(),
                status: reply.status,
            });
        }
        let mut v = Self::default();
        for line in &reply.lines {
            let Some((label, value, ok)) = parse_info_line(line) else {
                continue;
            };
            if !ok {
                v.bad_sum_lines.push(label.clone());
            }
            match label.as_str() {
                "VEND" => v.vendor = value,
                "PROD" => v.product = value,
                "FIRM" => v.firmware = value,
                "PROT" => v.protocol = value,
                "SERI" => v.serial = value,
                _ => {}
            }
        }
        Ok(v)
    }
}

/// The sensor's parameters from `PP`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct SensorParams {
    /// `MODL`, e.g. `URG-04LX(Hokuyo Automatic Co.,Ltd.)`
    pub model: String,
    /// `DMIN`: shortest measurable distance, mm.
    pub dmin_mm: u32,
    /// `DMAX`: longest measurable distance, mm.
    pub dmax_mm: u32,
    /// `ARES`: steps per full revolution.
    pub ares: u32,
    /// `AMIN`: first measured step.
    pub amin: u32,
    /// `AMAX`: last measured step.
    pub amax: u32,
    /// `AFRT`: the step that looks straight ahead.
    pub afrt: u32,
    /// `SCAN`: motor speed, revolutions per minute.
    pub scan_rpm: u32,
}

impl SensorParams {
    /// The URG-04LX datasheet values: 20..5600 mm, 1024 steps, 44..725, front 384, 600 rpm.
    pub const URG_04LX: Self = Self {
        model: String::new(),
        dmin_mm: 20,
        dmax_mm: 5600,
        ares: 1024,
        amin: 44,
        amax: 725,
        afrt: 384,
        scan_rpm: 600,
    };

    /// Parses a PP reply. Unlike VV, every line's sum must match: the geometry drives every
    /// range's angle, so a corrupted value must not be used.
    pub fn parse(reply: &Reply) -> Result<Self, ScipError> {
        if !reply.answers(b"PP") {
            return Err(ScipError::Unexpected(reply.echo_str()));
        }
        if !reply.status.is_ok() {
            return Err(ScipError::Status {
                command: reply.echo_str(),
                status: reply.status,
            });
        }
        let mut p = Self {
            model: String::new(),
            dmin_mm: 0,
            dmax_mm: 0,
            ares: 0,
            amin: 0,
            amax: 0,
            afrt: 0,
            scan_rpm: 0,
        };
        let mut seen = 0u8;
        for (k, line) in reply.lines.iter().enumerate() {
            let (label, value, ok) =
                parse_info_line(line).ok_or(ScipError::Malformed("PP line"))?;
            if !ok {
                return Err(ScipError::Checksum {
                    command: "PP".into(),
                    line: k + 2,
                });
            }
            let (slot, bit) = match label.as_str() {
                "MODL" => {
                    p.model = value;
                    continue;
                }
                "DMIN" => (&mut p.dmin_mm, 0),
                "DMAX" => (&mut p.dmax_mm, 1),
                "ARES" => (&mut p.ares, 2),
                "AMIN" => (&mut p.amin, 3),
                "AMAX" => (&mut p.amax, 4),
                "AFRT" => (&mut p.afrt, 5),
                "SCAN" => (&mut p.scan_rpm, 6),
                _ => continue,
            };
            *slot = value
                .trim()
                .parse::<u32>()
                .map_err(|_| ScipError::Malformed("PP value"))?;
            seen |= 1 << bit;
        }
        if seen != 0x7F {
            return Err(ScipError::Truncated("PP reply lacks a parameter"));
        }
        if p.ares == 0 || p.amin > p.amax || p.amax >= 10_000 || p.dmax_mm <= p.dmin_mm {
            return Err(ScipError::Malformed("PP values inconsistent"));
        }
        Ok(p)
    }

    /// Angle of a step in radians, counter-clockwise from straight ahead.
    pub fn step_angle(&self, step: u32) -> f64 {
        (step as f64 - self.afrt as f64) * self.step_increment()
    }

    /// Angle between adjacent steps, radians.
    pub fn step_increment(&self) -> f64 {
        std::f64::consts::TAU / self.ares.max(1) as f64
    }

    /// Time for one revolution, s (0.1 s at 600 rpm).
    pub fn scan_period_s(&self) -> f64 {
        if self.scan_rpm == 0 {
            0.1
        } else {
            60.0 / self.scan_rpm as f64
        }
    }
}

/// The timestamp counter's modulus: 2^24 ms, about 4.66 h.
pub const TIMESTAMP_MODULUS: u64 = 1 << 24;

/// Unwraps the sensor's 24-bit millisecond counter into a monotonically increasing 64-bit
/// count. A step backwards of more than half the range is taken as a wrap; the first value
/// starts the count.
#[derive(Clone, Debug, Default)]
pub struct TimestampUnwrapper {
    last: Option<u32>,
    wraps: u64,
}

impl TimestampUnwrapper {
    /// A fresh unwrapper.
    pub fn new() -> Self {
        Self::default()
    }
    /// Forgets the history (after a reconnect the sensor may have been power-cycled).
    pub fn reset(&mut self) {
        *self = Self::default();
    }
    /// The unwrapped millisecond count for a raw 24-bit value.
    pub fn unwrap(&mut self, raw: u32) -> u64 {
        let raw = raw & (TIMESTAMP_MODULUS as u32 - 1);
        if let Some(last) = self.last {
            // A jump back by more than half the range is a wrap; a small step back (a repeated
            // stamp) is not.
            if raw < last && (last - raw) as u64 > TIMESTAMP_MODULUS / 2 {
                self.wraps += 1;
            }
        }
        self.last = Some(raw);
        self.wraps * TIMESTAMP_MODULUS + raw as u64
    }
}

#[cfg(test)]
mod tests;
