//! Host time: `CLOCK_MONOTONIC` in nanoseconds, shared by every process on the machine, so
//! header stamps written by one service can be compared by another without a central clock.

/// Nanoseconds since an arbitrary fixed point (boot), from `CLOCK_MONOTONIC`.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: clock_gettime writes one timespec into the pointer we pass; CLOCK_MONOTONIC
    // always exists on Linux, so the call cannot fail.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

/// Seconds as `f64` from nanoseconds, for algorithms that work in SI units.
pub fn ns_to_s(ns: u64) -> f64 {
    ns as f64 * 1e-9
}

/// Nanoseconds from seconds (negative values clamp to zero).
pub fn s_to_ns(s: f64) -> u64 {
    if s <= 0.0 {
        0
    } else {
        (s * 1e9).round() as u64
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
        assert!(a > 0);
    }

    #[test]
    fn conversions_round_trip() {
        assert_eq!(s_to_ns(ns_to_s(1_500_000_000)), 1_500_000_000);
        assert_eq!(s_to_ns(-1.0), 0);
    }
}
