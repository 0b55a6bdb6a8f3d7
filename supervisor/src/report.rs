//! What the command line prints: the status table (text and JSON, from the supervisor's
//! [`SupervisorStatus`]), goal coordinates checked before they are sent, and a planner's answer.

use shared_types::msg::{read_str, Path, PathStatus};
use shared_types::supervisor::{ServiceStatus, SupervisedState, SupervisorPhase, SupervisorStatus};

fn seconds(age_ns: u64) -> Option<f64> {
    (age_ns != u64::MAX).then_some(age_ns as f64 * 1e-9)
}

fn round(v: f64, digits: i32) -> f64 {
    let k = 10f64.powi(digits);
    (v * k).round() / k
}

/// Each service's own one-line status (the `text` of its latest `Health`: "planning",
/// "tracking", ...), by service name. A service with no Health yet has no entry.
pub type ServiceTexts = std::collections::BTreeMap<String, String>;

fn row_json(r: &ServiceStatus, texts: &ServiceTexts) -> serde_json::Value {
    let state = SupervisedState::from_u8(r.state);
    let backend = read_str(&r.backend);
    serde_json::json!({
        "text": texts.get(read_str(&r.service)),
        "service": read_str(&r.service),
        "pid": if r.pid == 0 { serde_json::Value::Null } else { r.pid.into() },
        "backend": if backend.is_empty() { serde_json::Value::Null } else { backend.into() },
        "state": state.name(),
        "restarts": r.restarts,
        "uptime_s": round(r.uptime_ns as f64 * 1e-9, 3),
        "cycle_rate_hz": round(r.cycle_rate_hz, 2),
        "last_output_age_s": seconds(r.last_output_age_ns).map(|s| round(s, 3)),
        "health_age_s": seconds(r.health_age_ns).map(|s| round(s, 3)),
        "last_exit": if r.last_exit < 0 { serde_json::Value::Null } else { r.last_exit.into() },
    })
}

/// The status as JSON, for scripts and tests; `age_ns` is how old the status message is.
/// Times are seconds, `null` where there is nothing to report.
pub fn status_json(
    st: &SupervisorStatus,
    texts: &ServiceTexts,
    namespace: &str,
    age_ns: u64,
) -> serde_json::Value {
    serde_json::json!({
        "namespace": namespace,
        "supervisor_pid": st.pid,
        "phase": SupervisorPhase::from_u8(st.phase).name(),
        "ready": st.ready == 1,
        "healthy": st.healthy == 1,
        "wheels_stopped": st.wheels_stopped == 1,
        "uptime_s": round(st.uptime_ns as f64 * 1e-9, 3),
        "status_age_s": round(age_ns as f64 * 1e-9, 3),
        "services": st.rows().iter().map(|r| row_json(r, texts)).collect::<Vec<_>>(),
    })
}

fn age_text(age_ns: u64) -> String {
    match seconds(age_ns) {
        None => "-".into(),
        Some(s) if s < 10.0 => format!("{:.0} ms", s * 1e3),
        Some(s) => format!("{s:.0} s"),
    }
}

fn uptime_text(ns: u64) -> String {
    let s = ns / 1_000_000_000;
    if ns == 0 {
        "-".into()
    } else if s < 60 {
        format!("{:.1} s", ns as f64 * 1e-9)
    } else if s < 3600 {
        format!("{}m{:02}s", s / 60, s % 60)
    } else {
        format!("{}h{:02}m", s / 3600, (s / 60) % 60)
    }
}

/// The status as a table for people.
pub fn status_table(st: &SupervisorStatus, texts: &ServiceTexts, namespace: &str) -> String {
    let mut out = format!(
        "supervisor pid {} in namespace {namespace}: {}{}{}, up {}\n",
        st.pid,
        SupervisorPhase::from_u8(st.phase).name(),
        if st.healthy == 1 {
            ", healthy"
        } else {
            ", NOT healthy"
        },
        if st.wheels_stopped == 1 {
            ", wheels stopped by the supervisor"
        } else {
            ""
        },
        uptime_text(st.uptime_ns)
    );
    out.push_str(&format!(
        "{:<11} {:>7} {:<14} {:<9} {:>8} {:>9} {:>9} {:>11}  {}\n",
        "SERVICE", "PID", "BACKEND", "STATE", "RESTARTS", "UPTIME", "RATE", "LAST OUTPUT", "STATUS"
    ));
    for r in st.rows() {
        let state = SupervisedState::from_u8(r.state);
        if state == SupervisedState::Disabled {
            continue;
        }
        let backend = read_str(&r.backend);
        let name = read_str(&r.service);
        let text = match texts.get(name) {
            Some(t) if r.pid != 0 => t.as_str(),
            _ => "-",
        };
        out.push_str(&format!(
            "{:<11} {:>7} {:<14} {:<9} {:>8} {:>9} {:>9} {:>11}  {}\n",
            name,
            if r.pid == 0 {
                "-".to_string()
            } else {
                r.pid.to_string()
            },
            if backend.is_empty() { "-" } else { backend },
            state.name(),
            r.restarts,
            uptime_text(r.uptime_ns),
            if r.pid == 0 {
                "-".to_string()
            } else {
                format!("{:.1} Hz", r.cycle_rate_hz)
            },
            age_text(r.last_output_age_ns),
            text,
        ));
    }
    out
}

/// Why a goal coordinate was refused.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{0}")]
pub struct GoalError(pub String);

/// Parses coordinate `name` (`goal X`, `pose THETA`): a finite decimal number. NaN, infinities
/// and anything that is not a number are refused with a message naming the value.
pub fn parse_coordinate(name: &str, unit: &str, text: &str) -> Result<f64, GoalError> {
    let v: f64 = text.trim().parse().map_err(|_| {
        GoalError(format!(
            "{name} {text:?} is not a number (expected {unit}, e.g. 1.5)"
        ))
    })?;
    if !v.is_finite() {
        return Err(GoalError(format!(
            "{name} {text:?} is not finite: real coordinates in {unit} are needed"
        )));
    }
    Ok(v)
}

/// One line describing a planner's answer; `Ok(line)` for a path, `Err(line)` for a refusal.
pub fn describe_path(p: &Path) -> Result<String, String> {
    let pts = p.points();
    match p.status() {
        PathStatus::Ok => {
            let length: f64 = pts
                .windows(2)
                .map(|w| ((w[1][0] - w[0][0]).powi(2) + (w[1][1] - w[0][1]).powi(2)).sqrt())
                .sum();
            Ok(format!(
                "path to ({:.2}, {:.2}): {} waypoints, {:.2} m",
                p.goal_x,
                p.goal_y,
                pts.len(),
                length
            ))
        }
        other => Err(format!(
            "no path to ({:.2}, {:.2}): the planner says {}",
            p.goal_x,
            p.goal_y,
            other.name()
        )),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared_types::msg::write_str;

    #[test]
    fn coordinates_must_be_finite_numbers() {
        assert_eq!(parse_coordinate("X", "m", "1.5").unwrap(), 1.5);
        assert_eq!(parse_coordinate("Y", "m", "-2").unwrap(), -2.0);
        assert_eq!(parse_coordinate("X", "m", "1e1").unwrap(), 10.0);
        for bad in ["NaN", "nan", "inf", "-inf", "infinity", "1e999"] {
            let e = parse_coordinate("X", "m", bad).unwrap_err().0;
            assert!(e.contains("not finite") && e.contains(bad), "{e}");
        }
        for bad in ["", "1,5", "abc", "1.5m", "0x10"] {
            let e = parse_coordinate("THETA", "rad", bad).unwrap_err().0;
            assert!(e.contains("not a number") && e.contains("THETA"), "{e}");
        }
    }

    #[test]
    fn a_path_is_described_with_its_length() {
        let mut p: Path = bytemuck::Zeroable::zeroed();
        p.status = PathStatus::Ok as u8;
        p.count = 3;
        p.goal_x = 3.0;
        p.goal_y = 4.0;
        p.points[1] = [3.0, 0.0];
        p.points[2] = [3.0, 4.0];
        assert_eq!(
            describe_path(&p).unwrap(),
            "path to (3.00, 4.00): 3 waypoints, 7.00 m"
        );
        p.status = PathStatus::GoalInObstacle as u8;
        assert!(describe_path(&p)
            .unwrap_err()
            .ends_with("the planner says goal_in_obstacle"));
    }

    #[test]
    fn status_json_has_one_row_per_service_with_nulls_for_nothing() {
        let mut st: SupervisorStatus = bytemuck::Zeroable::zeroed();
        st.pid = 10;
        st.phase = SupervisorPhase::Running as u8;
        st.healthy = 1;
        st.count = 2;
        write_str(&mut st.services[0].service, "sensor");
        write_str(&mut st.services[0].backend, "sim");
        st.services[0].state = SupervisedState::Running as u8;
        st.services[0].pid = 11;
        st.services[0].uptime_ns = 1_500_000_000;
        st.services[0].cycle_rate_hz = 10.04;
        st.services[0].last_output_age_ns = 50_000_000;
        st.services[0].health_age_ns = 20_000_000;
        write_str(&mut st.services[1].service, "mapper");
        st.services[1].state = SupervisedState::Failed as u8;
        st.services[1].restarts = 5;
        st.services[1].last_output_age_ns = u64::MAX;
        st.services[1].health_age_ns = u64::MAX;
        st.services[1].last_exit = 134;
        let v = status_json(&st, &ServiceTexts::new(), "ns", 1_000_000);
        assert_eq!(v["healthy"], true);
        let rows = v["services"].as_array().unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[0]["service"], "sensor");
        assert_eq!(rows[0]["pid"], 11);
        assert_eq!(rows[0]["backend"], "sim");
        assert_eq!(rows[0]["uptime_s"], 1.5);
        assert_eq!(rows[0]["cycle_rate_hz"], 10.04);
        assert_eq!(rows[0]["last_output_age_s"], 0.05);
        assert_eq!(rows[1]["state"], "failed");
        assert!(rows[1]["pid"].is_null() && rows[1]["backend"].is_null());
        assert!(rows[1]["last_output_age_s"].is_null());
        assert_eq!(rows[1]["last_exit"], 134);
        assert!(rows[0]["text"].is_null(), "no Health text given");
        // Each service's own status line, where it has one and is running.
        let texts = ServiceTexts::from([
            ("sensor".to_string(), "planning".to_string()),
            ("mapper".to_string(), "stale".to_string()),
        ]);
        assert_eq!(
            status_json(&st, &texts, "ns", 0)["services"][0]["text"],
            "planning"
        );
        let t = status_table(&st, &texts, "ns");
        assert!(t.lines().nth(2).unwrap().starts_with("sensor"), "{t}");
        assert!(t.lines().nth(2).unwrap().ends_with("  planning"), "{t}");
        assert!(
            t.lines().nth(3).unwrap().ends_with("  -"),
            "not running: {t}"
        );
        assert!(t.contains("failed") && t.contains("10.0 Hz"), "{t}");
    }
}
