//! Timing a STOP the way the rider's page tests do: from the console's stop request (its send
//! time) and from the rider's action (a click or a key) to the moment the true chair is still.

use shared_types::msg::{Message, StopRequest, TruthPose};
use shared_types::time::monotonic_ns;
use std::time::{Duration, Instant};
use wheelchair_runtime::Subscriber;

/// The newest sample on `sub`, or the last one seen when nothing new came.
pub fn latest<T: Message>(sub: &Subscriber<T>, last: &mut Option<T>) -> Option<T> {
    while let Ok(Some(t)) = sub.take() {
        *last = Some(*t);
    }
    *last
}

/// How a STOP went.
#[derive(Clone, Copy, Debug)]
pub struct StopTiming {
    /// The true forward speed just before the action, m/s.
    pub v_before: f64,
    /// From the console's stop request to the true chair still (speed and yaw rate under 0.01):
    /// the chair's part of the chain (console -> controller -> actuator -> wheels).
    pub from_request: Duration,
    /// From the action to still, the page's part included.
    pub from_action: Duration,
}

/// Does `act` (press STOP, a key), then waits at most 3 s for the true chair to be still and
/// returns the timings. Panics, naming `what`, when the chair does not stop or the console
/// publishes no stop request.
pub fn time_stop(
    truth: &Subscriber<TruthPose>,
    last: &mut Option<TruthPose>,
    stops: &Subscriber<StopRequest>,
    what: &str,
    act: impl FnOnce(),
) -> StopTiming {
    while let Ok(Some(_)) = stops.take() {}
    let v_before = latest(truth, last).expect("a true pose").v;
    let t_action = Instant::now();
    act();
    let mut request_ns = None;
    let mut note_request = || {
        while let Ok(Some(r)) = stops.take() {
            if r.stop == 1 && request_ns.is_none() {
                request_ns = Some(r.header.sent_ns);
            }
        }
    };
    let (from_action, still_ns) = loop {
        note_request();
        let t = latest(truth, last).expect("a true pose");
        if t.v.abs() < 0.01 && t.omega.abs() < 0.01 {
            break (t_action.elapsed(), monotonic_ns());
        }
        assert!(
            t_action.elapsed() < Duration::from_secs(3),
            "the chair did not stop within 3 s of {what}"
        );
        std::thread::sleep(Duration::from_millis(2));
    };
    note_request();
    let request_ns =
        request_ns.unwrap_or_else(|| panic!("the console published no stop request for {what}"));
    StopTiming {
        v_before,
        // Measured late rather than early: the still moment is when this test saw it.
        from_request: Duration::from_nanos(still_ns.saturating_sub(request_ns)),
        from_action,
    }
}
