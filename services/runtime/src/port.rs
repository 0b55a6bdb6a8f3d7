//! Typed publishers and subscribers made from a [`Topic`] constant.
//!
//! Each topic is two iceoryx2 services of the same name: a publish-subscribe service carrying
//! the message, and an event service on which every send is signalled, so a subscriber blocked
//! in its WaitSet wakes at once; nothing sleeps and polls.

use crate::latency::LatencyBook;
use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::update_connections::UpdateConnections;
use iceoryx2::prelude::*;
use iceoryx2::sample::Sample;
use shared_types::msg::{Header, Message};
use shared_types::time::monotonic_ns;
use shared_types::Topic;
use std::cell::{Cell, RefCell};
use std::rc::Rc;

/// State shared between a runtime and its ports (single-threaded).
#[derive(Default)]
pub(crate) struct Shared {
    pub latency: RefCell<LatencyBook>,
    pub last_output_ns: Cell<u64>,
    pub publishers: RefCell<Vec<std::rc::Weak<dyn Connect>>>,
}

/// Something whose connections the runtime refreshes periodically (delivering history to late
/// subscribers).
pub(crate) trait Connect {
    fn refresh(&self);
}

struct PubInner<T: Message> {
    publisher: iceoryx2::port::publisher::Publisher<ipc::Service, T, ()>,
}

impl<T: Message> Connect for PubInner<T> {
    fn refresh(&self) {
        let _ = self.publisher.update_connections();
    }
}

fn service_name(full: &str) -> anyhow::Result<ServiceName> {
    ServiceName::new(full).map_err(|e| anyhow::anyhow!("topic {full}: invalid service name: {e:?}"))
}

fn event_service(
    node: &Node<ipc::Service>,
    full: &str,
    qos: shared_types::Qos,
) -> anyhow::Result<iceoryx2::service::port_factory::event::PortFactory<ipc::Service>> {
    node.service_builder(&service_name(full)?)
        .event()
        .max_listeners(qos.max_subscribers as usize + 4)
        .max_notifiers(qos.max_publishers as usize + 4)
        .max_nodes(48)
        .open_or_create()
        .map_err(|e| anyhow::anyhow!("topic {full}: cannot open its wake-up event service: {e:?}"))
}

fn pubsub_service<T: Message>(
    node: &Node<ipc::Service>,
    full: &str,
    qos: shared_types::Qos,
) -> anyhow::Result<
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>,
> {
    node.service_builder(&service_name(full)?)
        .publish_subscribe::<T>()
        .history_size(qos.history as usize)
        .subscriber_max_buffer_size(qos.subscriber_buffer.max(qos.history) as usize)
        .max_subscribers(qos.max_subscribers as usize)
        .max_publishers(qos.max_publishers as usize)
        .max_nodes(48)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| {
            anyhow::anyhow!(
                "topic {full}: cannot open it for {} ({e:?}); if this says IncompatibleTypes, \
                 the other side was built with a different layout of the message",
                core::any::type_name::<T>()
            )
        })
}

/// Publishes `T` on one topic, stamping headers and signalling every send.
pub struct Publisher<T: Message> {
    topic: String,
    inner: Rc<PubInner<T>>,
    notifier: Notifier<ipc::Service>,
    seq: Cell<u64>,
    slot: usize,
    shared: Rc<Shared>,
}

impl<T: Message> Publisher<T> {
    pub(crate) fn new(
        node: &Node<ipc::Service>,
        ns: &str,
        topic: &Topic<T>,
        shared: Rc<Shared>,
    ) -> anyhow::Result<Self> {
        let full = topic.resolved(ns);
        let publisher = pubsub_service::<T>(node, &full, topic.qos)?
            .publisher_builder()
            .max_loaned_samples(2)
            .create()
            .map_err(|e| anyhow::anyhow!("topic {full}: cannot create publisher: {e:?}"))?;
        let notifier = event_service(node, &full, topic.qos)?
            .notifier_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("topic {full}: cannot create notifier: {e:?}"))?;
        let inner = Rc::new(PubInner { publisher });
        let weak: std::rc::Weak<dyn Connect> = Rc::downgrade(&(inner.clone() as Rc<dyn Connect>));
        shared.publishers.borrow_mut().push(weak);
        let slot = shared.latency.borrow_mut().add_output(&topic.name);
        Ok(Self {
            topic: topic.name.to_string(),
            inner,
            notifier,
            seq: Cell::new(0),
            slot,
            shared,
        })
    }

    /// Topic name (without namespace).
    pub fn topic(&self) -> &str {
        &self.topic
    }

    /// Writes a message in place into a loaned shared-memory sample and sends it.
    ///
    /// `fill` gets the sample as it is in shared memory (the previous contents of that slot, or
    /// zeros): it must set every field the consumers read. The header is stamped afterwards:
    /// sequence, `stamp_ns` (the data time), send time, and the origin taken from `origin` (the
    /// header of the input that caused this output) or, for a root reading, this message itself.
    pub fn publish(
        &self,
        origin: Option<&Header>,
        stamp_ns: u64,
        fill: impl FnOnce(&mut T),
    ) -> anyhow::Result<()> {
        let sample =
            self.inner.publisher.loan_uninit().map_err(|e| {
                anyhow::anyhow!("topic {}: cannot loan a sample: {e:?}", self.topic)
            })?;
        // SAFETY: `T: Pod`, so every bit pattern is a valid `T`; the sample memory lives in a
        // shared-memory segment that the kernel zero-fills on creation and that only ever holds
        // whole `T` values written by publishers, so it is initialized memory.
        let mut sample = unsafe { sample.assume_init() };
        let msg = sample.payload_mut();
        fill(msg);
        let seq = self.seq.get() + 1;
        self.seq.set(seq);
        let now = monotonic_ns();
        let (origin_stamp_ns, origin_seq) = match origin {
            Some(h) if h.origin_stamp_ns != 0 => (h.origin_stamp_ns, h.origin_seq),
            Some(h) => (h.stamp_ns, h.seq),
            None => (stamp_ns, seq),
        };
        *msg.header_mut() = Header {
            seq,
            stamp_ns,
            sent_ns: now,
            origin_stamp_ns,
            origin_seq,
        };
        sample
            .send()
            .map_err(|e| anyhow::anyhow!("topic {}: send failed: {e:?}", self.topic))?;
        let _ = self.notifier.notify();
        self.shared.last_output_ns.set(now);
        if origin.is_some() {
            self.shared.latency.borrow_mut().outputs[self.slot]
                .1
                .record(now.saturating_sub(origin_stamp_ns));
        }
        Ok(())
    }

    /// Copies `value` into a sample and sends it (for small messages).
    pub fn send_copy(
        &self,
        origin: Option<&Header>,
        stamp_ns: u64,
        value: &T,
    ) -> anyhow::Result<()> {
        self.publish(origin, stamp_ns, |m| *m = *value)
    }

    /// Sequence number of the last message sent (0 before the first).
    pub fn last_seq(&self) -> u64 {
        self.seq.get()
    }
}

/// A received message, still in shared memory (zero copy).
pub struct Received<T: Message> {
    sample: Sample<ipc::Service, T, ()>,
    /// Monotonic time at which it was taken from the queue.
    pub received_ns: u64,
}

impl<T: Message> core::ops::Deref for Received<T> {
    type Target = T;
    fn deref(&self) -> &T {
        self.sample.payload()
    }
}

impl<T: Message> Received<T> {
    /// The message header.
    pub fn header(&self) -> &Header {
        self.sample.payload().header()
    }

    /// The id of the publisher that sent it (iceoryx2's unique publisher id): tells two
    /// commanders on one topic apart.
    pub fn publisher_id(&self) -> u128 {
        self.sample.header().publisher_id().value()
    }
}

/// Something a [`crate::Cycle`] can wait on.
pub trait Input {
    /// The event listener the WaitSet watches.
    fn listener(&self) -> &Listener<ipc::Service>;
    /// Consumes the pending wake-up events.
    fn drain_events(&self);
    /// Whether data is waiting (history delivered without a wake-up event, for instance).
    fn has_data(&self) -> bool;
    /// Topic name, for logs.
    fn topic(&self) -> &str;
}

/// Subscribes to `T` on one topic.
pub struct Subscriber<T: Message> {
    topic: String,
    subscriber: iceoryx2::port::subscriber::Subscriber<ipc::Service, T, ()>,
    listener: Listener<ipc::Service>,
    slot: usize,
    shared: Rc<Shared>,
    errors: Cell<u64>,
}

impl<T: Message> Subscriber<T> {
    pub(crate) fn new(
        node: &Node<ipc::Service>,
        ns: &str,
        topic: &Topic<T>,
        shared: Rc<Shared>,
    ) -> anyhow::Result<Self> {
        let full = topic.resolved(ns);
        let subscriber = pubsub_service::<T>(node, &full, topic.qos)?
            .subscriber_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("topic {full}: cannot create subscriber: {e:?}"))?;
        let listener = event_service(node, &full, topic.qos)?
            .listener_builder()
            .create()
            .map_err(|e| anyhow::anyhow!("topic {full}: cannot create listener: {e:?}"))?;
        let slot = shared.latency.borrow_mut().add_input(&topic.name);
        Ok(Self {
            topic: topic.name.to_string(),
            subscriber,
            listener,
            slot,
            shared,
            errors: Cell::new(0),
        })
    }

    /// The oldest queued message, or `None`. Records its transport latency.
    pub fn take(&self) -> anyhow::Result<Option<Received<T>>> {
        match self.subscriber.receive() {
            Ok(Some(sample)) => {
                let now = monotonic_ns();
                let sent = sample.payload().header().sent_ns;
                self.shared.latency.borrow_mut().inputs[self.slot]
                    .1
                    .record(now.saturating_sub(sent));
                tracing::Span::current().record("origin_seq", sample.payload().header().origin_seq);
                Ok(Some(Received {
                    sample,
                    received_ns: now,
                }))
            }
            Ok(None) => Ok(None),
            Err(e) => {
                self.errors.set(self.errors.get() + 1);
                Err(anyhow::anyhow!(
                    "topic {}: receive failed: {e:?}",
                    self.topic
                ))
            }
        }
    }

    /// Drains the queue and returns the newest message, or `None` when nothing was queued.
    pub fn latest(&self) -> anyhow::Result<Option<Received<T>>> {
        let mut newest = None;
        while let Some(s) = self.take()? {
            newest = Some(s);
        }
        Ok(newest)
    }

    /// Receive errors seen so far.
    pub fn errors(&self) -> u64 {
        self.errors.get()
    }
}

impl<T: Message> Input for Subscriber<T> {
    fn listener(&self) -> &Listener<ipc::Service> {
        &self.listener
    }
    fn drain_events(&self) {
        let _ = self.listener.try_wait(|_| {});
    }
    fn has_data(&self) -> bool {
        self.subscriber.has_samples().unwrap_or(false)
    }
    fn topic(&self) -> &str {
        &self.topic
    }
}
