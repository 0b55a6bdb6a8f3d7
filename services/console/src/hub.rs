//! What the IPC loop and the HTTP threads share. The loop posts snapshots and the map image;
//! the HTTP side posts the two things a page may ask for, a goal and a stop, each with a
//! channel on which the loop answers (status code and JSON body).

use std::sync::mpsc;
use std::sync::{Arc, Condvar, Mutex};
use std::time::Duration;

/// Where the loop answers a request: HTTP status code and JSON body.
pub type Reply = mpsc::Sender<(u16, String)>;

/// A request from the page for the loop.
#[derive(Debug)]
pub enum Request {
    /// Drive to (x, y), metres in the map frame.
    Goal(f64, f64, Reply),
    /// Stop (true) or resume (false).
    Stop(bool, Reply),
    /// "I am here": the chair is at (x, y) heading theta (map frame).
    Pose(f64, f64, f64, Reply),
}

#[derive(Default)]
struct HubState {
    snapshot: String,
    seq: u64,
    map_png: Arc<Vec<u8>>,
    requests: Vec<Request>,
}

/// The shared state between the loop and the HTTP threads.
#[derive(Default)]
pub struct Hub {
    state: Mutex<HubState>,
    changed: Condvar,
    rider: RiderSetup,
}

/// What the rider's page reads once: the places (`GET /places`) and the switch settings
/// (`GET /switch`), as JSON.
#[derive(Clone, Debug, PartialEq)]
pub struct RiderSetup {
    /// See [`crate::rider::places_json`].
    pub places_json: String,
    /// See [`crate::rider::switch_json`].
    pub switch_json: String,
}

impl Default for RiderSetup {
    /// No places, the default switch settings.
    fn default() -> Self {
        Self {
            places_json: "[]".into(),
            switch_json: crate::rider::switch_json(&crate::config::ConsoleConfig::default()),
        }
    }
}

impl Hub {
    /// A hub whose page offers `rider`.
    pub fn new(rider: RiderSetup) -> Self {
        Self {
            rider,
            ..Default::default()
        }
    }

    /// The places and switch settings the page reads.
    pub fn rider(&self) -> &RiderSetup {
        &self.rider
    }

    /// The map image the page fetches (`/map.png`); empty before the first map.
    pub fn map_png(&self) -> Arc<Vec<u8>> {
        self.state.lock().expect("hub").map_png.clone()
    }

    /// Replaces the map image.
    pub fn set_map_png(&self, png: Arc<Vec<u8>>) {
        self.state.lock().expect("hub").map_png = png;
    }

    /// Hands a request to the loop.
    pub fn post(&self, r: Request) {
        self.state.lock().expect("hub").requests.push(r);
    }

    /// The requests posted since the last call, oldest first.
    pub fn take_requests(&self) -> Vec<Request> {
        std::mem::take(&mut self.state.lock().expect("hub").requests)
    }

    /// Publishes a new snapshot and wakes every event stream.
    pub fn publish_snapshot(&self, snapshot: String) {
        let mut h = self.state.lock().expect("hub");
        h.snapshot = snapshot;
        h.seq += 1;
        self.changed.notify_all();
    }

    /// Waits up to `timeout` for a snapshot newer than number `seen`: its number and text, or
    /// `None` when none came.
    pub fn next_snapshot(&self, seen: u64, timeout: Duration) -> Option<(u64, String)> {
        let guard = self.state.lock().expect("hub");
        let (guard, waited) = self
            .changed
            .wait_timeout_while(guard, timeout, |s| s.seq == seen)
            .expect("hub");
        if waited.timed_out() {
            None
        } else {
            Some((guard.seq, guard.snapshot.clone()))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn requests_are_taken_once_in_order() {
        let hub = Hub::default();
        let (tx, _rx) = mpsc::channel();
        hub.post(Request::Stop(true, tx.clone()));
        hub.post(Request::Goal(1.0, 2.0, tx));
        let r = hub.take_requests();
        assert!(
            matches!(r[..], [Request::Stop(true, _), Request::Goal(x, y, _)] if (x, y) == (1.0, 2.0))
        );
        assert!(hub.take_requests().is_empty());
    }

    #[test]
    fn the_map_image_is_replaced() {
        let hub = Hub::default();
        assert!(hub.map_png().is_empty());
        hub.set_map_png(Arc::new(vec![1, 2, 3]));
        assert_eq!(*hub.map_png(), vec![1, 2, 3]);
    }

    #[test]
    fn a_stream_sees_each_new_snapshot_or_times_out() {
        let hub = Arc::new(Hub::default());
        assert_eq!(hub.next_snapshot(0, Duration::from_millis(10)), None);
        hub.publish_snapshot("{\"a\":1}".into());
        assert_eq!(
            hub.next_snapshot(0, Duration::from_millis(10)),
            Some((1, "{\"a\":1}".into()))
        );
        assert_eq!(hub.next_snapshot(1, Duration::from_millis(10)), None);
        let h = hub.clone();
        let waiter = std::thread::spawn(move || h.next_snapshot(1, Duration::from_secs(10)));
        std::thread::sleep(Duration::from_millis(20));
        hub.publish_snapshot("{\"a\":2}".into());
        assert_eq!(waiter.join().unwrap(), Some((2, "{\"a\":2}".into())));
    }
}
