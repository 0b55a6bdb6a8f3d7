//! When the actuator starts driving the boards, and from which voltages.
//!
//! A (re)started actuator may find the chair moving: a previous actuator drove it until a moment
//! ago, and the boards go on applying its last voltages until their watchdog zeroes them. So the
//! actuator first only reads: for one speed window (`speed_window_s`) plus two loop periods it
//! sends nothing, and it goes on waiting while the link is down or the wheel speeds are not yet
//! measured over a full window (it never drives without a measured speed). Then it takes over
//! once, bumplessly ([`crate::wheel_loop::WheelLoop::take_over`]), from what the boards apply:
//! the previous actuator's last `MotorState` voltages when that message is younger than
//! `takeover_max_age_s` (the watchdog has not zeroed them yet), else 0 V. From then on it drives
//! every period. A shutdown during the window skips the take-over: braking starts at once.

/// What the loop does in one period ([`TakeOver::step`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Step {
    /// Read the encoders only: send nothing to the boards.
    Wait,
    /// Take over now from these voltages `[left, right]`, V, then drive.
    Start([f64; 2]),
    /// Drive (the take-over is done).
    Drive,
}

/// The take-over at start-up.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct TakeOver {
    /// No take-over before this time, ns.
    at_ns: u64,
    /// The previous actuator's voltages are taken over when younger than this, ns.
    max_age_ns: u64,
    /// The previous actuator's last `MotorState`: when it was sent, ns, and its voltages.
    previous: Option<(u64, [f64; 2])>,
    /// The take-over is done (or skipped): the loop drives.
    done: bool,
}

impl TakeOver {
    /// A take-over no earlier than one speed window (`speed_window_s`) and two loop periods
    /// (`period_ns`) after `start_ns`, taking over the previous actuator's voltages when they are
    /// younger than `max_age_s`.
    pub fn new(start_ns: u64, speed_window_s: f64, period_ns: u64, max_age_s: f64) -> Self {
        Self {
            at_ns: start_ns + (speed_window_s * 1e9) as u64 + 2 * period_ns,
            max_age_ns: (max_age_s * 1e9) as u64,
            previous: None,
            done: false,
        }
    }

    /// True once the loop drives the boards.
    pub fn is_done(&self) -> bool {
        self.done
    }

    /// The previous actuator's newest `MotorState`, sent at `sent_ns` with `volts`.
    pub fn on_previous_state(&mut self, sent_ns: u64, volts: [f64; 2]) {
        self.previous = Some((sent_ns, volts));
    }

    /// Decides the period at `now_ns`: `link_down` is the boards' link state in this period and
    /// `speed_ready` whether both wheel speeds are measured over a full window.
    pub fn step(&mut self, now_ns: u64, link_down: bool, speed_ready: bool) -> Step {
        if self.done {
            return Step::Drive;
        }
        if now_ns < self.at_ns || link_down || !speed_ready {
            return Step::Wait;
        }
        let volts = match self.previous {
            Some((sent, v)) if now_ns.saturating_sub(sent) < self.max_age_ns => v,
            _ => [0.0; 2],
        };
        self.done = true;
        Step::Start(volts)
    }

    /// Skips the take-over (shutdown): the loop drives, that is brakes, from now on.
    pub fn skip(&mut self) {
        self.done = true;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;
    const START: u64 = 1_000 * MS;
    const PERIOD: u64 = 2 * MS;
    /// START + 20 ms window + 2 periods.
    const AT: u64 = START + 24 * MS;

    fn takeover() -> TakeOver {
        TakeOver::new(START, 0.02, PERIOD, 0.1)
    }

    #[test]
    fn waits_for_one_speed_window_and_two_periods() {
        let mut t = takeover();
        assert_eq!(t.step(START, false, true), Step::Wait);
        assert_eq!(t.step(AT - 1, false, true), Step::Wait);
        assert!(!t.is_done());
        assert_eq!(t.step(AT, false, true), Step::Start([0.0; 2]));
        assert!(t.is_done());
    }

    #[test]
    fn waits_while_the_link_is_down_or_the_speed_unmeasured() {
        let mut t = takeover();
        assert_eq!(t.step(AT + 50 * MS, true, true), Step::Wait);
        assert_eq!(t.step(AT + 52 * MS, false, false), Step::Wait);
        assert_eq!(t.step(AT + 54 * MS, true, false), Step::Wait);
        assert!(!t.is_done());
        assert_eq!(t.step(AT + 56 * MS, false, true), Step::Start([0.0; 2]));
    }

    #[test]
    fn takes_over_once_then_drives() {
        let mut t = takeover();
        assert!(matches!(t.step(AT, false, true), Step::Start(_)));
        // Once driving, neither a down link nor an unknown speed brings the window back.
        assert_eq!(t.step(AT + PERIOD, false, true), Step::Drive);
        assert_eq!(t.step(AT + 2 * PERIOD, true, false), Step::Drive);
    }

    #[test]
    fn takes_over_the_previous_voltages_while_younger_than_the_max_age() {
        let mut t = takeover();
        t.on_previous_state(AT - 99 * MS, [3.0, -2.0]);
        assert_eq!(t.step(AT, false, true), Step::Start([3.0, -2.0]));
    }

    #[test]
    fn previous_voltages_as_old_as_the_max_age_are_zeroed_by_the_watchdog() {
        let mut t = takeover();
        t.on_previous_state(AT - 100 * MS, [3.0, -2.0]);
        assert_eq!(t.step(AT, false, true), Step::Start([0.0; 2]));
    }

    #[test]
    fn the_newest_previous_state_counts() {
        let mut t = takeover();
        t.on_previous_state(AT - 200 * MS, [5.0, 5.0]);
        t.on_previous_state(AT - 10 * MS, [1.0, 1.5]);
        assert_eq!(t.step(AT, false, true), Step::Start([1.0, 1.5]));
        // A previous state sent after now (another clock) is not older than the max age.
        let mut t = takeover();
        t.on_previous_state(AT + 10 * MS, [2.0, 2.0]);
        assert_eq!(t.step(AT, false, true), Step::Start([2.0, 2.0]));
    }

    #[test]
    fn a_shutdown_in_the_window_skips_the_take_over() {
        let mut t = takeover();
        assert_eq!(t.step(START, false, false), Step::Wait);
        t.skip();
        assert!(t.is_done());
        assert_eq!(t.step(START + PERIOD, true, false), Step::Drive);
    }
}
