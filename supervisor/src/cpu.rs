//! CPU time of the service processes, from `/proc/<pid>/stat`, for the pipeline benchmark:
//! how much of one core each service uses while the chair drives (DESIGN.md's budget is the
//! 1 GHz single-core board, roughly ten times slower than one core of the build machine).
//!
//! [`CpuMeter::sample`] is called with each service's current pid whenever the supervisor's
//! status arrives; it adds the user + system time the process used since the previous sample
//! of the same pid, so a restarted service (new pid) keeps accumulating under its name.

use std::collections::BTreeMap;

/// utime + stime (fields 14 and 15, clock ticks) of a `/proc/<pid>/stat` line. The command
/// name (field 2) is in parentheses and may contain spaces, so fields are counted after the
/// last `)`.
pub fn stat_ticks(stat: &str) -> Option<u64> {
    let rest = &stat[stat.rfind(')')? + 1..];
    let mut f = rest.split_whitespace();
    // After ")": field 3 (state) is the first; utime is field 14, i.e. the 12th here.
    let utime: u64 = f.nth(11)?.parse().ok()?;
    let stime: u64 = f.next()?.parse().ok()?;
    Some(utime + stime)
}

/// Clock ticks per second of `/proc` times.
pub fn ticks_per_second() -> f64 {
    // SAFETY: sysconf has no preconditions.
    let t = unsafe { libc::sysconf(libc::_SC_CLK_TCK) };
    if t > 0 {
        t as f64
    } else {
        100.0
    }
}

/// Accumulated CPU ticks per service name; see the module doc.
#[derive(Default, Debug)]
pub struct CpuMeter {
    last: BTreeMap<u32, u64>,
    totals: BTreeMap<String, u64>,
}

impl CpuMeter {
    /// An empty meter.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds the ticks `pid` used since it was last sampled (nothing on its first sample).
    pub fn add(&mut self, service: &str, pid: u32, ticks: u64) {
        let total = self.totals.entry(service.to_string()).or_insert(0);
        if let Some(prev) = self.last.insert(pid, ticks) {
            *total += ticks.saturating_sub(prev);
        }
    }

    /// Reads `/proc/<pid>/stat` and [`CpuMeter::add`]s it; a vanished process is skipped.
    pub fn sample(&mut self, service: &str, pid: u32) {
        if pid == 0 {
            return;
        }
        if let Some(t) = std::fs::read_to_string(format!("/proc/{pid}/stat"))
            .ok()
            .as_deref()
            .and_then(stat_ticks)
        {
            self.add(service, pid, t);
        }
    }

    /// Percent of one core per service over `seconds`.
    pub fn percent(&self, seconds: f64, ticks_per_s: f64) -> BTreeMap<String, f64> {
        self.totals
            .iter()
            .map(|(k, &t)| {
                let pct = if seconds > 0.0 {
                    t as f64 / ticks_per_s / seconds * 100.0
                } else {
                    f64::NAN
                };
                (k.clone(), (pct * 100.0).round() / 100.0)
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_utime_and_stime_after_a_name_with_spaces() {
        let line = "4242 (wheelchair loc) S 1 4242 4242 0 -1 4194560 100 0 0 0 250 31 0 0 20 0 \
                    3 0 1234 0 0";
        assert_eq!(stat_ticks(line), Some(281));
        assert_eq!(stat_ticks("garbage"), None);
        // Our own process has a parseable stat.
        let me = std::fs::read_to_string("/proc/self/stat").unwrap();
        assert!(stat_ticks(&me).is_some(), "{me}");
    }

    #[test]
    fn restarts_keep_accumulating_under_the_service_name() {
        let mut m = CpuMeter::new();
        m.add("localizer", 10, 100);
        m.add("localizer", 10, 150);
        // Restarted: a new pid's first sample only sets its baseline.
        m.add("localizer", 11, 5);
        m.add("localizer", 11, 25);
        let p = m.percent(1.0, 100.0);
        assert_eq!(p["localizer"], 70.0);
    }
}
