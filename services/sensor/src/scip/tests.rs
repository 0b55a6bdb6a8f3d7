//! Unit tests of the SCIP 2.0 codec: encodings, checksums, replies, the real URG capture.

use super::*;

const CAPTURE: &[u8] = include_bytes!(concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../../tests/data/urg04lx_gd_scan.bin"
));

fn split_all(bytes: &[u8]) -> Vec<Vec<Vec<u8>>> {
    let mut s = ReplySplitter::new();
    let mut out = Vec::new();
    s.push(bytes, |r| out.push(r));
    out
}

#[test]
fn real_capture_decodes_to_682_ranges_with_every_sum_valid() {
    let replies = split_all(CAPTURE);
    assert_eq!(replies.len(), 1);
    let lines = &replies[0];
    // echo + status + timestamp + 32 data blocks
    assert_eq!(lines.len(), 35);
    for l in &lines[1..] {
        assert!(line_sum_ok(l), "{}", String::from_utf8_lossy(l));
    }
    let reply = parse_reply(lines).unwrap();
    assert_eq!(reply.echo, b"GD0044072501");
    assert!(reply.status.is_ok() && reply.status_sum_ok);
    let scan = decode_scan(&reply).unwrap();
    assert_eq!(scan.kind, ScanKind::Gd);
    assert_eq!((scan.start, scan.end, scan.cluster), (44, 725, 1));
    assert_eq!(scan.ranges_mm.len(), 682);
    assert_eq!(scan.checksum_errors, 0);
    assert_eq!(scan.invalid, 0);
    // "?ZYD" = 0x0F, 0x2A, 0x29, 0x14 in 6-bit groups.
    assert_eq!(
        scan.timestamp_ms,
        (0x0F_u32 << 18) | (0x2A << 12) | (0x29 << 6) | 0x14
    );
    assert_eq!(scan.timestamp_ms, 4_106_836);
    // The first data line begins "02Q02L02N02N": '0'=0, '2'=2, 'Q'=33 -> 2*64+33 = 161.
    assert_eq!(&scan.ranges_mm[..4], &[161, 156, 158, 158]);
    assert_eq!(*scan.ranges_mm.iter().min().unwrap(), 90);
    assert_eq!(*scan.ranges_mm.iter().max().unwrap(), 178);
}

#[test]
fn values_span_line_boundaries_in_the_capture() {
    // 64 characters a line is not a multiple of 3: value 21 starts with the last character
    // of the first data line and continues with two on the second.
    let lines = &split_all(CAPTURE)[0];
    let reply = parse_reply(lines).unwrap();
    let scan = decode_scan(&reply).unwrap();
    let mut joined = lines[3][63..64].to_vec();
    joined.extend_from_slice(&lines[4][..2]);
    assert_eq!(scan.ranges_mm[21] as u32, decode_value(&joined).unwrap());
}

#[test]
fn values_round_trip_in_2_3_4_characters() {
    for chars in 2..=4 {
        for v in [0u32, 1, 19, 20, 63, 64, 4095, 5600, 65535, (1 << 24) - 1] {
            if (v as u64) < (1u64 << (6 * chars)) {
                let e = encode_value(v, chars);
                assert_eq!(e.len(), chars);
                assert_eq!(decode_value(&e), Some(v), "{v} in {chars}");
            }
        }
    }
    assert_eq!(decode_value(b"0\x7f"), None);
    assert_eq!(decode_value(b""), None);
    assert_eq!(decode_value(b"00000"), None);
}

#[test]
fn sums_match_the_specification() {
    assert_eq!(checksum(b"00"), b'P');
    assert_eq!(checksum(b"99"), b'b');
    // PP lines of a URG-04LX as printed in the SCIP 2.0 specification.
    assert_eq!(checksum(b"DMIN:20"), b'4');
    assert_eq!(checksum(b"DMAX:5600"), b'_');
}

#[test]
fn commands_encode_as_the_specification_shows() {
    let md = Command::Scan {
        kind: ScanKind::Md,
        start: 44,
        end: 725,
        cluster: 1,
        interval: 0,
        count: 0,
    };
    assert_eq!(md.encode(), b"MD0044072501000\n");
    let gs = Command::Scan {
        kind: ScanKind::Gs,
        start: 0,
        end: 768,
        cluster: 3,
        interval: 0,
        count: 0,
    };
    assert_eq!(gs.encode(), b"GS0000076803\n");
    assert_eq!(Command::SetBaud(115200).encode(), b"SS115200\n");
    assert_eq!(Command::SetBaud(19200).encode(), b"SS019200\n");
    assert_eq!(Command::Scip2.encode(), b"SCIP2.0\n");
    assert_eq!(Command::LaserOn.encode(), b"BM\n");
}

fn reply_bytes(echo: &str, status: &str, lines: &[Vec<u8>]) -> Vec<u8> {
    let mut v = format!("{echo}\n").into_bytes();
    v.extend(with_sum(status.as_bytes()));
    v.push(b'\n');
    for l in lines {
        v.extend_from_slice(l);
        v.push(b'\n');
    }
    v.push(b'\n');
    v
}

#[test]
fn version_reply_with_a_bad_serial_sum_is_accepted_and_flagged() {
    let mut seri = info_line("SERI", "H0807228");
    *seri.last_mut().unwrap() ^= 1;
    let lines = vec![
        info_line("VEND", "Hokuyo Automatic Co.,Ltd."),
        info_line("PROD", "SOKUIKI Sensor URG-04LX"),
        seri,
    ];
    let bytes = reply_bytes("VV", "00", &lines);
    let r = parse_reply(&split_all(&bytes)[0]).unwrap();
    let v = VersionInfo::parse(&r).unwrap();
    assert_eq!(v.vendor, "Hokuyo Automatic Co.,Ltd.");
    assert_eq!(v.product, "SOKUIKI Sensor URG-04LX");
    assert_eq!(v.serial, "H0807228");
    assert_eq!(v.bad_sum_lines, vec!["SERI".to_string()]);
}

fn pp_lines() -> Vec<Vec<u8>> {
    [
        ("MODL", "URG-04LX(Hokuyo Automatic Co.,Ltd.)"),
        ("DMIN", "20"),
        ("DMAX", "5600"),
        ("ARES", "1024"),
        ("AMIN", "44"),
        ("AMAX", "725"),
        ("AFRT", "384"),
        ("SCAN", "600"),
    ]
    .iter()
    .map(|(l, v)| info_line(l, v))
    .collect()
}

#[test]
fn parameters_parse_and_give_the_urg_geometry() {
    let bytes = reply_bytes("PP", "00", &pp_lines());
    let r = parse_reply(&split_all(&bytes)[0]).unwrap();
    let p = SensorParams::parse(&r).unwrap();
    assert_eq!(
        p,
        SensorParams {
            model: "URG-04LX(Hokuyo Automatic Co.,Ltd.)".into(),
            ..SensorParams::URG_04LX
        }
    );
    assert!((p.step_increment().to_degrees() - 0.3515625).abs() < 1e-12);
    assert_eq!(p.step_angle(384), 0.0);
    assert!((p.step_angle(44).to_degrees() + 119.53125).abs() < 1e-9);
    assert!((p.scan_period_s() - 0.1).abs() < 1e-12);
}

#[test]
fn parameters_with_a_bad_sum_are_refused() {
    let mut lines = pp_lines();
    *lines[2].last_mut().unwrap() ^= 1;
    let bytes = reply_bytes("PP", "00", &lines);
    let r = parse_reply(&split_all(&bytes)[0]).unwrap();
    assert!(matches!(
        SensorParams::parse(&r),
        Err(ScipError::Checksum { .. })
    ));
}

#[test]
fn flipped_data_byte_is_counted_as_a_checksum_error() {
    let mut bytes = CAPTURE.to_vec();
    bytes[40] ^= 0x01; // inside the first data line, stays in the encoding alphabet
    let r = parse_reply(&split_all(&bytes)[0]).unwrap();
    let s = decode_scan(&r).unwrap();
    assert_eq!(s.checksum_errors, 1);
}

#[test]
fn truncated_data_is_an_error() {
    let mut bytes = CAPTURE.to_vec();
    bytes.drain(30..40);
    let r = parse_reply(&split_all(&bytes)[0]).unwrap();
    assert!(matches!(decode_scan(&r), Err(ScipError::Malformed(_))));
}

#[test]
fn error_codes_become_invalid_beams() {
    assert_eq!(range_from_raw(0), RANGE_INVALID);
    assert_eq!(range_from_raw(19), RANGE_INVALID);
    assert_eq!(range_from_raw(20), 20);
    assert_eq!(range_from_raw(70_000), u16::MAX);
}

#[test]
fn error_status_is_reported() {
    let bytes = reply_bytes("MD0044072501000", "10", &[]);
    let r = parse_reply(&split_all(&bytes)[0]).unwrap();
    match decode_scan(&r) {
        Err(ScipError::Status { status, .. }) => {
            assert_eq!(&status.code, b"10");
            assert!(status.description().contains("laser"));
        }
        other => panic!("{other:?}"),
    }
}

#[test]
fn scip1_status_is_recognised() {
    let r = parse_reply(&[b"VV".to_vec(), b"E".to_vec()]).unwrap();
    assert!(r.status.is_scip1());
}

#[test]
fn timestamp_unwraps_across_the_24_bit_wrap() {
    let mut u = TimestampUnwrapper::new();
    let m = TIMESTAMP_MODULUS as u32;
    assert_eq!(u.unwrap(m - 150), (m - 150) as u64);
    assert_eq!(u.unwrap(m - 50), (m - 50) as u64);
    assert_eq!(u.unwrap(50), TIMESTAMP_MODULUS + 50);
    assert_eq!(u.unwrap(150), TIMESTAMP_MODULUS + 150);
    // a small step back is not a wrap
    assert_eq!(u.unwrap(140), TIMESTAMP_MODULUS + 140);
    u.unwrap(m - 10);
    assert_eq!(u.unwrap(5), 2 * TIMESTAMP_MODULUS + 5);
}

#[test]
fn splitter_reassembles_replies_from_single_bytes() {
    let mut s = ReplySplitter::new();
    let mut n = 0;
    for chunk in CAPTURE.chunks(1) {
        s.push(chunk, |r| {
            n += 1;
            assert_eq!(r.len(), 35);
        });
    }
    assert_eq!(n, 1);
    assert!(!s.is_mid_reply());
}

#[test]
fn splitter_bounds_garbage() {
    let mut s = ReplySplitter::new();
    let mut n = 0;
    s.push(&vec![b'x'; 10_000], |_| n += 1);
    s.push(b"\n\n", |_| n += 1);
    assert_eq!(n, 0);
    assert_eq!(s.overflows, 1);
    s.push(CAPTURE, |_| n += 1);
    assert_eq!(n, 1);
}

mod prop {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        // Bounded so the crate's tests stay fast; each case is a few thousand bytes.
        #![proptest_config(ProptestConfig { cases: 2000, ..ProptestConfig::default() })]

        #[test]
        fn decoder_never_panics_on_arbitrary_bytes(
            bytes in proptest::collection::vec(any::<u8>(), 0..3000)
        ) {
            let mut s = ReplySplitter::new();
            s.push(&bytes, |lines| {
                if let Ok(r) = parse_reply(&lines) {
                    let _ = decode_scan(&r);
                    let _ = VersionInfo::parse(&r);
                    let _ = SensorParams::parse(&r);
                }
            });
        }

        #[test]
        fn decoder_never_panics_on_a_corrupted_capture(
            flips in proptest::collection::vec((0usize..2134, any::<u8>()), 1..20),
            cut in 0usize..2134,
        ) {
            let mut bytes = CAPTURE.to_vec();
            for (i, b) in flips {
                let n = bytes.len();
                bytes[i % n] = b;
            }
            bytes.truncate(cut.max(1));
            bytes.extend_from_slice(b"\n\n");
            let mut s = ReplySplitter::new();
            let mut scans = Vec::new();
            s.push(&bytes, |lines| {
                if let Ok(r) = parse_reply(&lines) {
                    if let Ok(scan) = decode_scan(&r) {
                        scans.push(scan);
                    }
                }
            });
            for scan in scans {
                prop_assert_eq!(scan.ranges_mm.len(), scan.expected_count());
            }
        }
    }
}
