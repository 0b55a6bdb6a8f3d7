//! What every wheelchair service needs, so that each service's `main.rs` stays a few dozen
//! lines of wiring: an iceoryx2 node named after the service in the `WHEELCHAIR_NS` namespace,
//! typed publishers and subscribers made from topic constants (every send also signals an event,
//! so a subscriber blocked in its WaitSet wakes at once), a cycle loop on a WaitSet (interval
//! ticks, wake on input, a deadline per input that reports a silent upstream, clean exit on
//! SIGINT and SIGTERM), header stamping, latency accounting (transport per input, processing per
//! cycle, end-to-end age per output, a [`LatencyReport`] once a second), [`Health`] at 10 Hz,
//! tracing set-up, and configuration loading.
//!
//! ```no_run
//! use std::time::Duration;
//! use shared_types::topics;
//! use wheelchair_runtime::{Cycle, Flow, Runtime, Wake};
//! # fn main() -> anyhow::Result<()> {
//! let rt = Runtime::new("example")?;
//! let scans = rt.subscriber(&topics::SCAN)?;
//! rt.run(Cycle::every(Duration::from_millis(100)).input(&scans, Some(Duration::from_millis(500))), |wake| {
//!     match wake {
//!         Wake::Input(_) => while let Some(scan) = scans.take()? { let _ = scan.count; },
//!         Wake::Silent(_) => tracing::warn!("no scan for 500 ms"),
//!         Wake::Tick => {}
//!     }
//!     Ok(Flow::Continue)
//! })?;
//! # Ok(()) }
//! ```

pub mod cli;
pub mod config;
pub mod exit;
pub mod latency;
pub mod logging;
pub mod namespace;
mod port;

pub use exit::{exit_code, UsageError};
pub use logging::init_tracing;
pub use port::{Input, Publisher, Received, Subscriber};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use port::Shared;
use shared_types::msg::{write_str, Health, LatencyReport, Message, ServiceState};
use shared_types::time::monotonic_ns;
use shared_types::{topics, Topic};
use std::cell::RefCell;
use std::rc::Rc;
use std::time::Duration;

/// Why the cycle callback was called.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Wake {
    /// The cycle interval elapsed.
    Tick,
    /// Input `k` (in the order given to [`Cycle::input`]) has data.
    Input(usize),
    /// Input `k` has been silent for longer than its deadline.
    Silent(usize),
}

/// What the loop does after a callback.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Flow {
    Continue,
    Stop,
}

/// How often health is published (the supervisor expects it at 5 Hz or more).
pub const HEALTH_PERIOD: Duration = Duration::from_millis(100);
/// How often the latency report is published.
pub const LATENCY_PERIOD: Duration = Duration::from_secs(1);

/// The inputs and interval of a service's loop.
pub struct Cycle<'a> {
    interval: Option<Duration>,
    inputs: Vec<(&'a dyn Input, Option<Duration>)>,
}

impl<'a> Cycle<'a> {
    /// A loop that ticks every `interval`.
    pub fn every(interval: Duration) -> Self {
        Self {
            interval: Some(interval),
            inputs: Vec::new(),
        }
    }
    /// A loop driven only by its inputs.
    pub fn on_input() -> Self {
        Self {
            interval: None,
            inputs: Vec::new(),
        }
    }
    /// Wake when `input` has data; with a deadline, report [`Wake::Silent`] when it stays silent
    /// that long (repeatedly, once per deadline, until data arrives).
    pub fn input(mut self, input: &'a dyn Input, deadline: Option<Duration>) -> Self {
        self.inputs.push((input, deadline));
        self
    }
}

/// One service's connection to the pipeline.
pub struct Runtime {
    service: String,
    namespace: String,
    node: Node<ipc::Service>,
    shared: Rc<Shared>,
    health: RefCell<Health>,
    health_pub: Publisher<Health>,
    latency_pub: Publisher<LatencyReport>,
    latency_window_start: std::cell::Cell<u64>,
}

impl Runtime {
    /// Sets up tracing and an iceoryx2 node called `service` in this process's namespace, and
    /// the service's `health/<service>` and `latency/<service>` publishers.
    pub fn new(service: &str) -> anyhow::Result<Self> {
        init_tracing();
        let namespace = topics::namespace().map_err(UsageError)?;
        Self::with_namespace(service, &namespace)
    }

    /// Like [`Runtime::new`] with an explicit namespace (tests, tools).
    pub fn with_namespace(service: &str, namespace: &str) -> anyhow::Result<Self> {
        let cfg = namespace::config(namespace)?;
        let node_name =
            NodeName::new(service).map_err(|e| anyhow::anyhow!("node name {service:?}: {e:?}"))?;
        let node = NodeBuilder::new()
            .name(&node_name)
            .config(&cfg)
            .create::<ipc::Service>()
            .map_err(|e| {
                anyhow::anyhow!(
                    "cannot create iceoryx2 node {service:?} in namespace {namespace}: {e:?}"
                )
            })?;
        let shared = Rc::new(Shared::default());
        let health_pub =
            Publisher::new(&node, namespace, &topics::health(service), shared.clone())?;
        let latency_pub =
            Publisher::new(&node, namespace, &topics::latency(service), shared.clone())?;
        let mut health: Health = bytemuck::Zeroable::zeroed();
        write_str(&mut health.service, service);
        health.pid = std::process::id();
        health.state = ServiceState::Starting as u8;
        let rt = Self {
            service: service.to_string(),
            namespace: namespace.to_string(),
            node,
            shared,
            health: RefCell::new(health),
            health_pub,
            latency_pub,
            latency_window_start: std::cell::Cell::new(monotonic_ns()),
        };
        // The health and latency publishers are not application outputs.
        rt.shared.latency.borrow_mut().outputs.clear();
        rt.publish_health()?;
        Ok(rt)
    }

    /// The service name.
    pub fn service(&self) -> &str {
        &self.service
    }

    /// The namespace this runtime lives in.
    pub fn namespace(&self) -> &str {
        &self.namespace
    }

    /// A publisher for `topic`.
    pub fn publisher<T: Message>(&self, topic: &Topic<T>) -> anyhow::Result<Publisher<T>> {
        Publisher::new(&self.node, &self.namespace, topic, self.shared.clone())
    }

    /// A subscriber for `topic`.
    pub fn subscriber<T: Message>(&self, topic: &Topic<T>) -> anyhow::Result<Subscriber<T>> {
        Subscriber::new(&self.node, &self.namespace, topic, self.shared.clone())
    }

    /// Sets the state reported in [`Health`].
    pub fn set_state(&self, state: ServiceState) {
        self.health.borrow_mut().state = state as u8;
    }
    /// Sets service-specific counter `i` (0..8) reported in [`Health`]; the service documents
    /// what each means. The sum of all counters is not computed: use [`Runtime::set_errors`].
    pub fn set_counter(&self, i: usize, value: u64) {
        if let Some(c) = self.health.borrow_mut().counters.get_mut(i) {
            *c = value;
        }
    }
    /// Sets the total error count reported in [`Health`].
    pub fn set_errors(&self, errors: u64) {
        self.health.borrow_mut().errors = errors;
    }
    /// Sets the `HEALTH_FLAG_*` bits.
    pub fn set_flags(&self, flags: u8) {
        self.health.borrow_mut().flags = flags;
    }
    /// Sets the short status text (truncated to 64 bytes).
    pub fn set_text(&self, text: &str) {
        write_str(&mut self.health.borrow_mut().text, text);
    }

    /// Publishes [`Health`] now (the loop does it every [`HEALTH_PERIOD`]).
    pub fn publish_health(&self) -> anyhow::Result<()> {
        let mut h = *self.health.borrow();
        h.last_output_ns = self.shared.last_output_ns.get();
        let now = monotonic_ns();
        self.health_pub.publish(None, now, |m| *m = h)
    }

    fn housekeeping(&self) {
        for p in self.shared.publishers.borrow().iter() {
            if let Some(p) = p.upgrade() {
                p.refresh();
            }
        }
        if let Err(e) = self.publish_health() {
            tracing::warn!("health: {e:#}");
        }
        let now = monotonic_ns();
        let start = self.latency_window_start.get();
        if now.saturating_sub(start) >= LATENCY_PERIOD.as_nanos() as u64 {
            self.latency_window_start.set(now);
            let mut book = self.shared.latency.borrow_mut();
            let service = self.service.clone();
            let r = self.latency_pub.publish(None, now, |m| {
                write_str(&mut m.service, &service);
                book.report_into(m, now - start);
            });
            if let Err(e) = r {
                tracing::warn!("latency report: {e:#}");
            }
        }
    }

    /// Runs the service loop until SIGINT/SIGTERM (returns `Ok`), until `on_wake` returns
    /// [`Flow::Stop`] (`Ok`), or until it returns an error (that error). Between callbacks it
    /// publishes health, the latency report, and delivers history to late subscribers; a
    /// subscriber whose data arrived without a wake-up (history) is reported as [`Wake::Input`]
    /// within one health period.
    pub fn run(
        &self,
        cycle: Cycle<'_>,
        mut on_wake: impl FnMut(Wake) -> anyhow::Result<Flow>,
    ) -> anyhow::Result<()> {
        let ws = WaitSetBuilder::new()
            .create::<ipc::Service>()
            .map_err(|e| anyhow::anyhow!("cannot create WaitSet: {e:?}"))?;
        let tick = match cycle.interval {
            Some(d) => Some(
                ws.attach_interval(d)
                    .map_err(|e| anyhow::anyhow!("cannot attach interval: {e:?}"))?,
            ),
            None => None,
        };
        let housekeeping = ws
            .attach_interval(HEALTH_PERIOD)
            .map_err(|e| anyhow::anyhow!("cannot attach health interval: {e:?}"))?;
        let mut guards = Vec::with_capacity(cycle.inputs.len());
        for (input, deadline) in &cycle.inputs {
            let g = match deadline {
                Some(d) => ws.attach_deadline(input.listener(), *d),
                None => ws.attach_notification(input.listener()),
            }
            .map_err(|e| {
                anyhow::anyhow!("topic {}: cannot attach to WaitSet: {e:?}", input.topic())
            })?;
            guards.push(g);
        }
        {
            let mut h = self.health.borrow_mut();
            if h.state == ServiceState::Starting as u8 {
                h.state = ServiceState::Running as u8;
            }
        }
        self.publish_health()?;
        tracing::info!(service = %self.service, namespace = %self.namespace, "running");

        let mut failure: Option<anyhow::Error> = None;
        let mut dispatch = |wake: Wake,
                            failure: &mut Option<anyhow::Error>|
         -> CallbackProgression {
            let t0 = monotonic_ns();
            let cycles = self.health.borrow().cycles + 1;
            let span = tracing::debug_span!("cycle", n = cycles, wake = ?wake, origin_seq = tracing::field::Empty);
            let _entered = span.enter();
            let r = on_wake(wake);
            let dt = monotonic_ns() - t0;
            {
                let mut h = self.health.borrow_mut();
                h.cycles = cycles;
                h.last_cycle_ns = dt;
            }
            self.shared.latency.borrow_mut().processing.record(dt);
            match r {
                Ok(Flow::Continue) => CallbackProgression::Continue,
                Ok(Flow::Stop) => CallbackProgression::Stop,
                Err(e) => {
                    *failure = Some(e);
                    CallbackProgression::Stop
                }
            }
        };
        let mut on_event = |id: WaitSetAttachmentId<ipc::Service>| {
            if tick.as_ref().is_some_and(|t| id.has_event_from(t)) {
                return dispatch(Wake::Tick, &mut failure);
            }
            if id.has_event_from(&housekeeping) {
                self.housekeeping();
                for (k, (input, _)) in cycle.inputs.iter().enumerate() {
                    if input.has_data() {
                        if let CallbackProgression::Stop = dispatch(Wake::Input(k), &mut failure) {
                            return CallbackProgression::Stop;
                        }
                    }
                }
                return CallbackProgression::Continue;
            }
            for (k, g) in guards.iter().enumerate() {
                if id.has_event_from(g) {
                    cycle.inputs[k].0.drain_events();
                    return dispatch(Wake::Input(k), &mut failure);
                }
                if id.has_missed_deadline(g) {
                    return dispatch(Wake::Silent(k), &mut failure);
                }
            }
            CallbackProgression::Continue
        };
        // Any signal interrupts the wait (SIGCHLD, SIGCONT, SIGUSR1, ...); only SIGINT and
        // SIGTERM end the loop, every other interruption just resumes waiting.
        let result = loop {
            match ws.wait_and_process_once(&mut on_event) {
                Ok(WaitSetRunResult::AllEventsHandled) => {}
                Ok(WaitSetRunResult::Interrupt) => {
                    if iceoryx2_bb_posix::signal::SignalHandler::termination_requested() {
                        break Ok(WaitSetRunResult::TerminationRequest);
                    }
                }
                other => break other,
            }
        };
        self.set_state(ServiceState::Stopping);
        let _ = self.publish_health();
        if let Some(e) = failure {
            self.set_state(ServiceState::Failed);
            let _ = self.publish_health();
            return Err(e);
        }
        match result {
            Ok(r) => {
                tracing::info!(service = %self.service, reason = ?r, "stopping");
                Ok(())
            }
            Err(e) => Err(anyhow::anyhow!("WaitSet failed: {e:?}")),
        }
    }
}
