//! How the loop's thread is scheduled: the wheel loop wakes every 1.97 ms, so the kernel's
//! wake-up latency is part of its period jitter (`benches/loop_jitter.rs` measures it).
//!
//! The runtime's interval already sits on an absolute grid (iceoryx2's deadline queue wakes at
//! start + k·T, so late wake-ups do not accumulate drift); what is left is when the kernel runs
//! the thread. [`tight_timers`] (unprivileged) removes the default 50 µs timer slack by which
//! the kernel may defer each wake-up to batch it with others (p50 of |period − T| 125 → 90 µs
//! measured); on a loaded host only [`fifo`] (SCHED_FIFO, needs CAP_SYS_NICE) bounds the p99,
//! because a normal-priority thread then waits for the CPU behind everything else.

/// Puts the calling thread (the actuator is single-threaded: the process) under SCHED_FIFO at
/// `priority` (1-99). Fails without CAP_SYS_NICE (or root).
pub fn fifo(priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: sched_setscheduler on pid 0 (the caller) with a valid, initialized sched_param.
    if unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

/// Sets the calling thread's timer slack to 1 ns (Linux default 50 µs), so its 2 ms wake-ups
/// are not deferred to batch them with other timers. Costs a few more wake-ups of the CPU; needs
/// no privilege.
pub fn tight_timers() -> std::io::Result<()> {
    // SAFETY: prctl(PR_SET_TIMERSLACK) takes one integer argument; the rest are ignored zeros.
    if unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, 1u64, 0u64, 0u64, 0u64) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn tight_timers_sets_a_1ns_slack() {
        super::tight_timers().unwrap();
        // SAFETY: prctl(PR_GET_TIMERSLACK) returns the slack in ns.
        let slack = unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0u64, 0u64, 0u64, 0u64) };
        assert_eq!(slack, 1);
    }
}
