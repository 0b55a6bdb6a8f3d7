//! Unit tests of the URG-04LX driver against emulated devices.

use super::*;

#[test]
fn timeouts_and_counts_that_switch_the_checks_off_are_refused_by_name() {
    assert!(UrgConfig::default().validate().is_ok());
    for (cfg, key) in [
        (
            UrgConfig {
                read_timeout_ms: 0,
                ..Default::default()
            },
            "read_timeout_ms",
        ),
        (
            UrgConfig {
                max_consecutive_errors: 0,
                ..Default::default()
            },
            "max_consecutive_errors",
        ),
        (
            UrgConfig {
                scan_timeout_ms: u64::MAX,
                ..Default::default()
            },
            "scan_timeout_ms",
        ),
        (
            UrgConfig {
                backoff_max_ms: 10,
                ..Default::default()
            },
            "backoff_max_ms",
        ),
        (
            UrgConfig {
                baud_rates: vec![0],
                ..Default::default()
            },
            "baud",
        ),
    ] {
        assert_eq!(cfg.validate().unwrap_err().0, key);
    }
}

#[test]
fn clock_offset_is_the_minimum_delay() {
    let mut c = ClockSync::new(10);
    // true offset 1_000_000_000 ns; delays 30, 5, 12 ms
    let off = 1_000_000_000u64;
    let s1 = c.stamp(100, off + 100_000_000 + 30_000_000);
    // First sample: its own delay is taken as zero, so the stamp is the receive time.
    assert_eq!(s1, off + 130_000_000);
    c.stamp(200, off + 200_000_000 + 5_000_000);
    let s3 = c.stamp(300, off + 300_000_000 + 12_000_000);
    // estimate now off + 5 ms: the scan at 300 ms maps to 305 ms
    assert_eq!(s3, off + 305_000_000);
}

#[test]
fn clock_window_forgets_old_samples() {
    let mut c = ClockSync::new(2);
    c.stamp(0, 1_000); // offset 1000
    c.stamp(1, 1_000_000 + 5_000); // offset 5000
    c.stamp(2, 2_000_000 + 6_000); // offset 6000, first sample gone
    assert_eq!(c.offset_ns(), Some(5_000));
}

#[test]
fn auto_link_tells_usb_from_rs232() {
    let mut c = UrgConfig::default();
    assert!(!c.is_rs232());
    c.device = "/dev/ttyUSB0".into();
    assert!(c.is_rs232());
    c.link = LinkKind::Usb;
    assert!(!c.is_rs232());
}

#[test]
fn missing_device_is_an_error_not_a_panic() {
    let cfg = UrgConfig {
        device: "/dev/does-not-exist-urg".into(),
        ..UrgConfig::default()
    };
    let mut d = UrgDriver::new(cfg);
    assert!(matches!(d.connect(true), Err(UrgError::Open { .. })));
}
