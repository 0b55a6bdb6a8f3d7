//! The link to `wheelchair-world`'s simulated boards, judged from the `EncoderTicks` it
//! publishes: when a report counts as on time, when the link is down, when it is back.
//!
//! The simulated boards answer no request: they publish their counters on their own. The
//! actuator therefore judges the link by the age of the last report it saw, with the serial
//! backend's two timeouts (`[actuator.serial]`): a period with no fresh report older than the
//! reply timeout counts as a reply timeout, one older than the link timeout takes the link down
//! (once: one disconnect per silence). While the link is down nothing is sent; the next report
//! brings it back up, and the loop then restarts its PIs from 0 V (as after a serial reconnect).
//! Before the first report there is no age: a world that has not started yet is no timeout.

use crate::serial::LinkCounters;

/// What a period of silence did to the link ([`SimLink::on_silence`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Silence {
    /// No report yet since start-up, or the last one is recent enough.
    Quiet,
    /// The last report is older than the reply timeout (counted).
    Late,
    /// The last report is older than the link timeout and the link went down in this period;
    /// carries the age of the last report, ns.
    WentDown(u64),
}

/// Link state of the simulated boards.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct SimLink {
    /// When the last report was seen, ns on the loop's clock; 0 before the first.
    last_ns: u64,
    /// The link is down (a silence beyond the link timeout, no report since).
    down: bool,
    /// The link's counters (reports, timeouts, disconnects, reconnects).
    pub counters: LinkCounters,
}

impl SimLink {
    /// A report arrived in the period at `now_ns`. Returns true when it brings a down link back
    /// up (counted as a reconnect).
    pub fn on_report(&mut self, now_ns: u64) -> bool {
        self.counters.reports += 1;
        self.last_ns = now_ns;
        if self.down {
            self.down = false;
            self.counters.reconnects += 1;
            true
        } else {
            false
        }
    }

    /// The period at `now_ns` brought no fresh report: counts a reply timeout when the last report
    /// is older than `reply_timeout_ns`, and takes the link down when it is older than
    /// `link_timeout_ns`.
    pub fn on_silence(
        &mut self,
        now_ns: u64,
        reply_timeout_ns: u64,
        link_timeout_ns: u64,
    ) -> Silence {
        if self.last_ns == 0 {
            return Silence::Quiet;
        }
        let age = now_ns.saturating_sub(self.last_ns);
        let mut verdict = Silence::Quiet;
        if age > reply_timeout_ns {
            self.counters.timeouts += 1;
            verdict = Silence::Late;
        }
        if age > link_timeout_ns && !self.down {
            self.down = true;
            self.counters.disconnects += 1;
            verdict = Silence::WentDown(age);
        }
        verdict
    }

    /// True while the link is down.
    pub fn is_down(&self) -> bool {
        self.down
    }
}

/// The time of a simulated encoder read on the loop's clock: the world stamps each read with its
/// (monotonic) read time, and that is the time of the counter, however old (a stale report
/// stamped with its receive time would be differenced over the wrong interval and read as a
/// runaway). The receive time is used only for a stamp from another clock (0 or in the future).
pub fn read_time(stamp_ns: u64, received_ns: u64, now_ns: u64) -> u64 {
    if stamp_ns != 0 && stamp_ns <= now_ns {
        stamp_ns
    } else {
        received_ns
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const REPLY: u64 = 6 * MS;
    const LINK: u64 = 100 * MS;

    #[test]
    fn no_report_yet_is_no_timeout() {
        let mut l = SimLink::default();
        assert_eq!(l.on_silence(10_000 * MS, REPLY, LINK), Silence::Quiet);
        assert!(!l.is_down());
        assert_eq!(l.counters, LinkCounters::default());
    }

    #[test]
    fn a_recent_report_keeps_the_link_quiet() {
        let mut l = SimLink::default();
        assert!(!l.on_report(1_000 * MS));
        assert_eq!(
            l.on_silence(1_000 * MS + REPLY, REPLY, LINK),
            Silence::Quiet
        );
        assert_eq!(l.counters.reports, 1);
        assert_eq!(l.counters.timeouts, 0);
    }

    #[test]
    fn every_period_past_the_reply_timeout_counts() {
        let mut l = SimLink::default();
        l.on_report(1_000 * MS);
        for k in 1..=3 {
            let now = 1_000 * MS + REPLY + k * 2 * MS;
            assert_eq!(l.on_silence(now, REPLY, LINK), Silence::Late);
            assert_eq!(l.counters.timeouts, k);
        }
        assert!(!l.is_down());
        assert_eq!(l.counters.disconnects, 0);
    }

    #[test]
    fn past_the_link_timeout_the_link_goes_down_once() {
        let mut l = SimLink::default();
        l.on_report(1_000 * MS);
        // Exactly the link timeout is not beyond it.
        assert_eq!(l.on_silence(1_000 * MS + LINK, REPLY, LINK), Silence::Late);
        assert!(!l.is_down());
        let now = 1_000 * MS + LINK + 1;
        assert_eq!(l.on_silence(now, REPLY, LINK), Silence::WentDown(LINK + 1));
        assert!(l.is_down());
        // Still silent: timeouts go on counting, the disconnect does not.
        assert_eq!(l.on_silence(now + 2 * MS, REPLY, LINK), Silence::Late);
        assert!(l.is_down());
        assert_eq!(l.counters.disconnects, 1);
        assert_eq!(l.counters.timeouts, 3);
    }

    #[test]
    fn a_report_brings_a_down_link_back_once() {
        let mut l = SimLink::default();
        l.on_report(1_000 * MS);
        l.on_silence(1_200 * MS, REPLY, LINK);
        assert!(l.is_down());
        assert!(l.on_report(1_300 * MS), "reconnected");
        assert!(!l.is_down());
        assert!(!l.on_report(1_302 * MS), "already up");
        assert_eq!(l.counters.reconnects, 1);
        assert_eq!(l.counters.reports, 3);
        // The age is measured from the newest report.
        assert_eq!(l.on_silence(1_302 * MS + LINK, REPLY, LINK), Silence::Late);
        assert!(!l.is_down());
    }

    #[test]
    fn a_clock_earlier_than_the_last_report_is_age_zero() {
        let mut l = SimLink::default();
        l.on_report(1_000 * MS);
        assert_eq!(l.on_silence(900 * MS, REPLY, LINK), Silence::Quiet);
    }

    #[test]
    fn the_read_time_is_the_world_stamp_unless_from_another_clock() {
        assert_eq!(read_time(90, 100, 120), 90);
        assert_eq!(read_time(120, 100, 120), 120);
        assert_eq!(read_time(0, 100, 120), 100, "unstamped");
        assert_eq!(read_time(130, 100, 120), 100, "from the future");
    }
}
