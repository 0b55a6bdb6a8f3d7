//! Restart policy: a delay that doubles with each restart inside a window (100 ms, 200 ms,
//! 400 ms ... up to 5 s by default), and a cap on restarts inside that window, past which the
//! service is left down and reported failed (a crash loop is a fault to fix, not to hide).

use std::collections::VecDeque;
use std::time::Duration;

/// When a service is restarted after it exits.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum RestartMode {
    /// After any exit, crash, hang or start timeout.
    Always,
    /// Like `always`, except that exit status 0 leaves it down (`exited`).
    OnFailure,
    /// Never: the first exit leaves it `failed`.
    Never,
}

/// Restart parameters of one service.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RestartPolicy {
    pub mode: RestartMode,
    /// First delay.
    pub delay_min: Duration,
    /// Longest delay.
    pub delay_max: Duration,
    /// Restarts allowed inside `window`; the next exit marks the service failed.
    pub max_restarts: u32,
    /// Sliding window over which restarts are counted.
    pub window: Duration,
}

impl Default for RestartPolicy {
    fn default() -> Self {
        Self {
            mode: RestartMode::Always,
            delay_min: Duration::from_millis(100),
            delay_max: Duration::from_secs(5),
            max_restarts: 5,
            window: Duration::from_secs(60),
        }
    }
}

/// What to do after a service ended.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Decision {
    /// Start it again after this delay.
    RestartAfter(Duration),
    /// Leave it down and report it failed.
    GiveUp,
    /// It exited cleanly under `on-failure`: leave it down, not failed.
    LeaveExited,
}

/// The restarts of one service inside the policy window.
#[derive(Clone, Debug, Default)]
pub struct RestartHistory {
    /// Monotonic times (ns) of the restarts still inside the window, oldest first.
    times: VecDeque<u64>,
}

impl RestartHistory {
    /// Decides what follows an exit at `now_ns` (`clean` = exit status 0 on its own, not killed
    /// by the supervisor) and records the restart when there is one.
    ///
    /// With `k` restarts already inside the window, the delay is `delay_min * 2^k` capped at
    /// `delay_max`; with `k == max_restarts` the service has used its budget and is given up.
    pub fn on_exit(&mut self, policy: &RestartPolicy, now_ns: u64, clean: bool) -> Decision {
        match policy.mode {
            RestartMode::Never => return Decision::GiveUp,
            RestartMode::OnFailure if clean => return Decision::LeaveExited,
            _ => {}
        }
        let window = policy.window.as_nanos() as u64;
        while self
            .times
            .front()
            .is_some_and(|&t| now_ns.saturating_sub(t) >= window)
        {
            self.times.pop_front();
        }
        let k = self.times.len() as u32;
        if k >= policy.max_restarts {
            return Decision::GiveUp;
        }
        self.times.push_back(now_ns);
        Decision::RestartAfter(backoff(policy, k))
    }

    /// Restarts currently inside the window (as of the last exit).
    pub fn recent(&self) -> usize {
        self.times.len()
    }

    /// Forgets past restarts (an operator restarted the service on purpose).
    pub fn clear(&mut self) {
        self.times.clear();
    }
}

/// The delay before restart number `k + 1` inside the window: `delay_min * 2^k`, at most
/// `delay_max`.
pub fn backoff(policy: &RestartPolicy, k: u32) -> Duration {
    let factor = 1u32.checked_shl(k.min(31)).unwrap_or(u32::MAX);
    policy
        .delay_min
        .checked_mul(factor)
        .unwrap_or(policy.delay_max)
        .min(policy.delay_max)
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn delay_doubles_from_100_ms_and_stops_at_5_s() {
        let p = RestartPolicy::default();
        let d: Vec<u64> = (0..10).map(|k| backoff(&p, k).as_millis() as u64).collect();
        assert_eq!(d, [100, 200, 400, 800, 1600, 3200, 5000, 5000, 5000, 5000]);
        assert_eq!(backoff(&p, 200), Duration::from_secs(5));
    }

    #[test]
    fn the_cap_inside_the_window_gives_up() {
        let p = RestartPolicy {
            max_restarts: 3,
            window: Duration::from_secs(10),
            ..Default::default()
        };
        let mut h = RestartHistory::default();
        let mut t = 0;
        let mut delays = vec![];
        loop {
            match h.on_exit(&p, t, false) {
                Decision::RestartAfter(d) => {
                    delays.push(d.as_millis());
                    t += d.as_nanos() as u64 + 50 * MS;
                }
                Decision::GiveUp => break,
                Decision::LeaveExited => panic!("not clean"),
            }
        }
        assert_eq!(delays, [100, 200, 400]);
    }

    #[test]
    fn restarts_older_than_the_window_are_forgotten() {
        let p = RestartPolicy {
            max_restarts: 2,
            window: Duration::from_secs(10),
            ..Default::default()
        };
        let mut h = RestartHistory::default();
        assert_eq!(
            h.on_exit(&p, 0, false),
            Decision::RestartAfter(Duration::from_millis(100))
        );
        assert_eq!(
            h.on_exit(&p, 1_000 * MS, false),
            Decision::RestartAfter(Duration::from_millis(200))
        );
        // 10 s after the first restart it has left the window: one restart left in it.
        assert_eq!(
            h.on_exit(&p, 10_000 * MS, false),
            Decision::RestartAfter(Duration::from_millis(200))
        );
        assert_eq!(h.recent(), 2);
        assert_eq!(h.on_exit(&p, 10_500 * MS, false), Decision::GiveUp);
        // A long quiet spell resets the delay to its minimum.
        assert_eq!(
            h.on_exit(&p, 100_000 * MS, false),
            Decision::RestartAfter(Duration::from_millis(100))
        );
    }

    #[test]
    fn modes_never_and_on_failure() {
        let mut h = RestartHistory::default();
        let never = RestartPolicy {
            mode: RestartMode::Never,
            ..Default::default()
        };
        assert_eq!(h.on_exit(&never, 0, false), Decision::GiveUp);
        let on_failure = RestartPolicy {
            mode: RestartMode::OnFailure,
            ..Default::default()
        };
        assert_eq!(h.on_exit(&on_failure, 0, true), Decision::LeaveExited);
        assert!(matches!(
            h.on_exit(&on_failure, 0, false),
            Decision::RestartAfter(_)
        ));
    }
}
