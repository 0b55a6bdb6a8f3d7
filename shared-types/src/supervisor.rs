//! Messages between the supervisor (`wheelchair up`) and the `wheelchair` command line:
//! the supervisor's status table ([`SupervisorStatus`], history 1, so `wheelchair status` gets
//! the latest one at once) and run-time requests ([`SupervisorRequest`], e.g. restart a service
//! with another backend). Same rules as [`crate::msg`]: `#[repr(C)]`, plain old data, fixed
//! capacity, explicit padding, a size assertion for each.

use crate::msg::{assert_layout, wire_enum, Header, Message};
use crate::topics::{Qos, Topic};
use bytemuck::{Pod, Zeroable};
use iceoryx2::prelude::ZeroCopySend;

/// Services a status can describe (the six services plus the simulated world).
pub const MAX_SUPERVISED: usize = 8;

/// Bytes of a backend spec (`replay:/var/log/wheelchair/run.log`), NUL-padded.
pub const BACKEND_CAPACITY: usize = 120;

wire_enum! {
    /// What the supervisor is doing with one service.
    pub enum SupervisedState {
        /// Not launched (`enabled = false`).
        Disabled = 0 => "disabled",
        /// Waiting for the services before it in the start order.
        Waiting = 1 => "waiting",
        /// Started, no `Health` from it yet.
        Starting = 2 => "starting",
        /// Publishing `Health`.
        Running = 3 => "running",
        /// Exited or killed; restarts after the back-off delay.
        Backoff = 4 => "backoff",
        /// Being stopped (restart request, hung, shutdown); waiting for it to exit.
        Stopping = 5 => "stopping",
        /// Restarted too often within the window (or `restart = "never"`); left down.
        Failed = 6 => "failed",
        /// Exited with status 0 under `restart = "on-failure"`; left down.
        Exited = 7 => "exited",
        /// Stopped by the supervisor's shutdown.
        Stopped = 8 => "stopped",
    }
    unknown => Failed ("a service that is not known to be up")
}

wire_enum! {
    /// The supervisor's life-cycle phase.
    pub enum SupervisorPhase {
        /// Starting services in dependency order.
        Starting = 0 => "starting",
        /// Every enabled service has been started once; supervising.
        Running = 1 => "running",
        /// Shutting down (SIGTERM/SIGINT).
        Stopping = 2 => "stopping",
    }
    unknown => Stopping ("a supervisor that is not known to supervise")
}

/// One row of the status table: one supervised service.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::ServiceStatus")]
pub struct ServiceStatus {
    /// Service name (`sensor`), NUL-padded.
    pub service: [u8; 16],
    /// Backend spec (`urg`, `replay:/path/log`), NUL-padded; empty for services without one.
    pub backend: [u8; BACKEND_CAPACITY],
    /// A [`SupervisedState`] value.
    pub state: u8,
    pub _pad: [u8; 3],
    /// Process id of the running child (0: none).
    pub pid: u32,
    /// Restarts since the supervisor started (crashes, hangs and requests).
    pub restarts: u32,
    /// Exit status of the previous process: exit code, or 128 + signal (-1: none yet).
    pub last_exit: i32,
    /// Time since the current process was started, ns (0: none).
    pub uptime_ns: u64,
    /// Cycles per second reported by its `Health` over the last second.
    pub cycle_rate_hz: f64,
    /// Time since its latest output message, ns (`u64::MAX`: no output yet).
    pub last_output_age_ns: u64,
    /// Time since its latest `Health`, ns (`u64::MAX`: none from this process).
    pub health_age_ns: u64,
}
assert_layout!(ServiceStatus, 184, 8);

/// The supervisor's status table, published every supervisor tick with history 1.
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::SupervisorStatus")]
pub struct SupervisorStatus {
    pub header: Header,
    /// Process id of the supervisor.
    pub pid: u32,
    /// A [`SupervisorPhase`] value.
    pub phase: u8,
    /// 1 once every enabled service has reported healthy (systemd gets `READY=1` in the
    /// same supervisor tick, just after the first status with this set).
    pub ready: u8,
    /// 1 while every enabled service is running with fresh `Health` (the watchdog is fed).
    pub healthy: u8,
    /// 1 while the supervisor is publishing stop commands on the wheels (controller down).
    pub wheels_stopped: u8,
    /// Rows in use in `services`.
    pub count: u32,
    pub _pad: [u8; 4],
    /// Time since the supervisor started, ns.
    pub uptime_ns: u64,
    /// The `request_id` of the latest [`SupervisorRequest`] handled (0: none).
    pub last_request_id: u64,
    /// 1 when that request was accepted, 0 when refused.
    pub last_request_ok: u8,
    pub _pad2: [u8; 7],
    /// One line saying what was done with that request, or why it was refused.
    pub last_request_text: [u8; 96],
    pub services: [ServiceStatus; MAX_SUPERVISED],
}
assert_layout!(SupervisorStatus, 176 + 184 * MAX_SUPERVISED, 8);

impl SupervisorStatus {
    /// The populated rows.
    pub fn rows(&self) -> &[ServiceStatus] {
        &self.services[..(self.count as usize).min(MAX_SUPERVISED)]
    }
}

/// What a [`SupervisorRequest`] asks for.
#[repr(u8)]
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RequestKind {
    /// Restart `service`, with `backend` when given (run-time backend swap).
    Restart = 1,
}

/// A request from the command line to the running supervisor (`wheelchair restart`).
#[repr(C)]
#[derive(Clone, Copy, Debug, Pod, Zeroable, ZeroCopySend)]
#[type_name("wheelchair::SupervisorRequest")]
pub struct SupervisorRequest {
    pub header: Header,
    /// Chosen by the sender (its send time); echoed in [`SupervisorStatus::last_request_id`].
    pub request_id: u64,
    /// A [`RequestKind`] value.
    pub kind: u8,
    /// 1 when `backend` holds a new backend spec.
    pub has_backend: u8,
    pub _pad: [u8; 6],
    /// Service name, NUL-padded.
    pub service: [u8; 16],
    /// New backend spec `NAME[:ARG]`, NUL-padded (meaningful when `has_backend` is 1).
    pub backend: [u8; BACKEND_CAPACITY],
}
assert_layout!(SupervisorRequest, 40 + 16 + 16 + BACKEND_CAPACITY, 8);

impl Message for SupervisorStatus {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

impl Message for SupervisorRequest {
    fn header(&self) -> &Header {
        &self.header
    }
    fn header_mut(&mut self) -> &mut Header {
        &mut self.header
    }
}

/// The supervisor's status table (history 1: a late reader gets the latest at once).
pub const STATUS: Topic<SupervisorStatus> = Topic::new("supervisor/status", Qos::state(2));
/// Requests to the supervisor (a stream: an old request is never replayed to a new supervisor).
pub const REQUEST: Topic<SupervisorRequest> = Topic::new("supervisor/request", Qos::stream(8));

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn states_round_trip_through_the_wire_value() {
        for v in 0..=8u8 {
            assert_eq!(SupervisedState::from_u8(v) as u8, v);
        }
        assert_eq!(SupervisedState::from_u8(200), SupervisedState::Failed);
        for v in 0..=2u8 {
            assert_eq!(SupervisorPhase::from_u8(v) as u8, v);
        }
    }

    #[test]
    fn status_is_history_one_and_requests_are_not_replayed() {
        assert_eq!(STATUS.qos.history, 1);
        assert_eq!(REQUEST.qos.history, 0);
    }
}
