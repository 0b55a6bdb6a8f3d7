//! What the supervisor tells systemd, decided without touching the socket: `READY=1` once, the
//! first time every service is healthy; `WATCHDOG=1` every half `WATCHDOG_USEC`, but only while
//! the pipeline is healthy (a dead or failed service starves the watchdog, so systemd notices,
//! unlike a blind timer that keeps pinging); `STATUS=` when the one-line summary changes;
//! `STOPPING=1` on shutdown. The caller sends the messages with the `sd-notify` crate.

use std::time::Duration;

/// One notification for systemd.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum Note {
    Ready,
    Watchdog,
    Status(String),
    Stopping,
}

/// The systemd side of the supervisor.
#[derive(Clone, Debug)]
pub struct SystemdNotes {
    /// `NOTIFY_SOCKET` is set: systemd (or a test playing it) listens.
    pub enabled: bool,
    /// Half of `WATCHDOG_USEC`, when the watchdog is on.
    pub watchdog_interval: Option<Duration>,
    ready_sent: bool,
    last_ping_ns: Option<u64>,
    last_status: String,
    stopping_sent: bool,
}

impl SystemdNotes {
    /// From the environment systemd gives the service: `NOTIFY_SOCKET`, `WATCHDOG_USEC` and
    /// `WATCHDOG_PID` (the watchdog is meant for us only when that pid is ours, or unset).
    pub fn from_env(
        notify_socket: Option<&str>,
        watchdog_usec: Option<&str>,
        watchdog_pid: Option<&str>,
        my_pid: u32,
    ) -> Self {
        let enabled = notify_socket.is_some_and(|s| !s.is_empty());
        let for_us = watchdog_pid
            .map(|p| p.trim().parse::<u32>().ok() == Some(my_pid))
            .unwrap_or(true);
        let watchdog_interval = watchdog_usec
            .and_then(|u| u.trim().parse::<u64>().ok())
            .filter(|&u| u > 0 && enabled && for_us)
            .map(|u| Duration::from_micros(u / 2));
        Self {
            enabled,
            watchdog_interval,
            ready_sent: false,
            last_ping_ns: None,
            last_status: String::new(),
            stopping_sent: false,
        }
    }

    /// Whether `READY=1` has been sent.
    pub fn ready_sent(&self) -> bool {
        self.ready_sent
    }

    /// The notifications due at `now_ns`, given whether the pipeline is healthy and its summary.
    pub fn on_tick(&mut self, now_ns: u64, healthy: bool, summary: &str) -> Vec<Note> {
        let mut notes = Vec::new();
        if !self.enabled || self.stopping_sent {
            return notes;
        }
        if summary != self.last_status {
            self.last_status = summary.to_string();
            notes.push(Note::Status(summary.to_string()));
        }
        if healthy && !self.ready_sent {
            self.ready_sent = true;
            notes.push(Note::Ready);
        }
        if let Some(interval) = self.watchdog_interval {
            let due = self
                .last_ping_ns
                .is_none_or(|t| now_ns.saturating_sub(t) >= interval.as_nanos() as u64);
            // Never before READY: systemd's start timeout covers start-up.
            if healthy && self.ready_sent && due {
                self.last_ping_ns = Some(now_ns);
                notes.push(Note::Watchdog);
            }
        }
        notes
    }

    /// The notifications for the start of the shutdown (sent once).
    pub fn on_shutdown(&mut self, summary: &str) -> Vec<Note> {
        if !self.enabled || self.stopping_sent {
            return Vec::new();
        }
        self.stopping_sent = true;
        vec![Note::Stopping, Note::Status(summary.to_string())]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const MS: u64 = 1_000_000;

    #[test]
    fn nothing_without_a_notify_socket() {
        let mut n = SystemdNotes::from_env(None, Some("2000000"), None, 7);
        assert!(n.watchdog_interval.is_none());
        assert!(n.on_tick(0, true, "x").is_empty());
        assert!(n.on_shutdown("x").is_empty());
    }

    #[test]
    fn the_watchdog_is_for_us_only_when_the_pid_matches() {
        let n = SystemdNotes::from_env(Some("/run/x"), Some("2000000"), Some("8"), 7);
        assert!(n.watchdog_interval.is_none());
        let n = SystemdNotes::from_env(Some("/run/x"), Some("2000000"), Some("7"), 7);
        assert_eq!(n.watchdog_interval, Some(Duration::from_secs(1)));
        let n = SystemdNotes::from_env(Some("/run/x"), Some("junk"), None, 7);
        assert!(n.watchdog_interval.is_none());
    }

    #[test]
    fn ready_once_when_healthy_and_watchdog_only_while_healthy() {
        let mut n = SystemdNotes::from_env(Some("/run/x"), Some("400000"), None, 7);
        assert_eq!(n.watchdog_interval, Some(Duration::from_millis(200)));
        let mut t = 0;
        let mut pings = vec![];
        let mut ready_at = None;
        // Unhealthy for 1 s, healthy for 1 s, unhealthy for 1 s; 50 ms ticks.
        while t <= 3000 * MS {
            let healthy = (1000 * MS..2000 * MS).contains(&t);
            for note in n.on_tick(t, healthy, if healthy { "healthy" } else { "starting" }) {
                match note {
                    Note::Ready => {
                        assert!(ready_at.is_none(), "READY twice");
                        ready_at = Some(t / MS);
                    }
                    Note::Watchdog => pings.push(t / MS),
                    Note::Status(_) | Note::Stopping => {}
                }
            }
            t += 50 * MS;
        }
        assert_eq!(ready_at, Some(1000));
        assert_eq!(pings, [1000, 1200, 1400, 1600, 1800]);
    }

    #[test]
    fn status_only_on_change_and_stopping_ends_everything() {
        let mut n = SystemdNotes::from_env(Some("/run/x"), None, None, 7);
        assert_eq!(n.on_tick(0, false, "a"), [Note::Status("a".into())]);
        assert!(n.on_tick(1, false, "a").is_empty());
        assert_eq!(
            n.on_shutdown("stopping"),
            [Note::Stopping, Note::Status("stopping".into())]
        );
        assert!(n.on_shutdown("stopping").is_empty());
        assert!(n.on_tick(2, true, "b").is_empty());
    }
}
