//! A small typed topic API over iceoryx2 publish-subscribe.
//!
//! Every topic is an iceoryx2 publish-subscribe service paired with an event service of the
//! same name. A publisher notifies after each sample, so subscribers block in a `WaitSet` on
//! the listener instead of polling. Service limits are set explicitly for every topic
//! (see [`TopicSpec`]) and never left at iceoryx2's defaults, so two processes that open the
//! same topic always agree on its shape.

use core::marker::PhantomData;

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;

use crate::clock::monotonic_ns;
use crate::samples::{SampleHeader, Stamped};

/// Errors of the topic layer. They name the topic and say what iceoryx2 refused.
#[derive(Debug, thiserror::Error)]
pub enum TopicError {
    /// The service name built from the domain and topic is not a valid iceoryx2 name.
    #[error("invalid service name {name:?}: {reason}")]
    InvalidName {
        /// The offending name.
        name: String,
        /// What iceoryx2 said.
        reason: String,
    },
    /// Opening or creating the service, or one of its ports, failed.
    #[error("topic {topic:?}: cannot open {what}: {reason}")]
    Open {
        /// Full service name.
        topic: String,
        /// Which part (service, publisher, subscriber, notifier, listener).
        what: &'static str,
        /// What iceoryx2 said.
        reason: String,
    },
    /// The topic already has as many publishers as it admits. For `actuator/command` this
    /// is the exclusive-authority rule: only the safety supervisor commands the actuators.
    #[error(
        "topic {topic:?} admits {max} publisher(s) and already has them; refusing another{hint}"
    )]
    PublisherLimit {
        /// Full service name.
        topic: String,
        /// The topic's publisher limit.
        max: usize,
        /// Why the limit exists, when it is a rule rather than a size.
        hint: &'static str,
    },
    /// Sending, receiving or notifying failed at run time.
    #[error("topic {topic:?}: {what} failed: {reason}")]
    Io {
        /// Full service name.
        topic: String,
        /// Which operation.
        what: &'static str,
        /// What iceoryx2 said.
        reason: String,
    },
}

/// Shape and limits of one topic. Both ends must use the same spec.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize)]
pub struct TopicSpec {
    /// Topic name relative to the graph's domain, e.g. `trailer/state`.
    pub name: &'static str,
    /// Most publishers that may exist at once.
    pub max_publishers: usize,
    /// Most subscribers that may exist at once.
    pub max_subscribers: usize,
    /// Samples a control-loop subscriber holds before it must read.
    pub subscriber_buffer: usize,
    /// Samples a late subscriber receives on connect.
    pub history: usize,
    /// Lossless topics never drop a sample for a subscriber that reads: a full subscriber
    /// buffer makes the publisher wait, for up to
    /// [`LOSSLESS_PATIENCE`](crate::stalled_readers::LOSSLESS_PATIENCE) per subscriber
    /// ([`crate::stalled_readers`]). Lossy topics overwrite the oldest sample, the right
    /// choice for a control stream where only the newest value matters.
    pub lossless: bool,
    /// Most iceoryx2 nodes (processes) that may open the topic.
    pub max_nodes: usize,
}

/// A [`TopicSpec`] as read from a file. The name then lives as long as the process: a
/// handful per graph.
#[derive(serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct OwnedSpec {
    name: String,
    max_publishers: usize,
    max_subscribers: usize,
    subscriber_buffer: usize,
    history: usize,
    lossless: bool,
    max_nodes: usize,
}

impl<'de> serde::Deserialize<'de> for TopicSpec {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        OwnedSpec::deserialize(d).map(Self::from)
    }
}

impl From<OwnedSpec> for TopicSpec {
    fn from(o: OwnedSpec) -> Self {
        let name = crate::topics::spec(&o.name)
            .map_or_else(|| &*Box::leak(o.name.into_boxed_str()), |s| s.name);
        TopicSpec {
            name,
            max_publishers: o.max_publishers,
            max_subscribers: o.max_subscribers,
            subscriber_buffer: o.subscriber_buffer,
            history: o.history,
            lossless: o.lossless,
            max_nodes: o.max_nodes,
        }
    }
}

/// Samples the recorder's subscriber holds on every topic: deep enough to ride out a
/// disk stall of a few tens of milliseconds at 20 k samples/s, so that a lossy control
/// stream drops nothing on its way to the recording while the loop never waits for it.
pub const RECORDER_BUFFER: usize = 1024;

/// Samples a subscriber may hold at once (iceoryx2's `subscriber_max_borrowed_samples`):
/// reflex's readers hold one while they handle it.
pub const SUBSCRIBER_MAX_BORROWED: usize = 2;

/// A topic whose samples are of type `T`.
#[derive(Debug, Clone, Copy)]
pub struct Topic<T> {
    /// The topic's shape and limits.
    pub spec: TopicSpec,
    _sample: PhantomData<fn() -> T>,
}

impl<T> Topic<T> {
    /// A topic with the given spec.
    pub const fn new(spec: TopicSpec) -> Self {
        Self {
            spec,
            _sample: PhantomData,
        }
    }

    /// The topic name relative to the domain.
    pub const fn name(&self) -> &'static str {
        self.spec.name
    }
}

/// A topic with its sample type known only by description: what the recorder, replay and
/// `reflex topic` work with, whatever the type.
#[derive(Debug, Clone, Copy)]
pub struct TopicEntry {
    /// The topic's shape and limits.
    pub spec: TopicSpec,
    message: fn() -> &'static reflex_message::MessageType,
}

impl TopicEntry {
    /// The description of the topic's sample type.
    pub fn message_type(&self) -> &'static reflex_message::MessageType {
        (self.message)()
    }
}

impl<T: reflex_message::Message> Topic<T> {
    /// The topic with its type erased, for catalogues.
    pub const fn entry(&self) -> TopicEntry {
        TopicEntry {
            spec: self.spec,
            message: <T as reflex_message::Described>::message_type,
        }
    }
}

/// The iceoryx2 service name of a topic in a domain: `reflex/<domain>/<topic>`.
pub fn service_name(domain: &str, topic: &str) -> String {
    format!("reflex/{domain}/{topic}")
}

/// The topics whose publish-subscribe services exist in `domain` now (created by a running
/// graph, or left by one that died), relative names, sorted. Nothing is opened or created.
pub fn existing_topics(domain: &str) -> Result<Vec<String>, TopicError> {
    use iceoryx2::service::static_config::messaging_pattern::MessagingPattern;
    let list_err = |reason: String| TopicError::Io {
        topic: service_name(domain, "*"),
        what: "service list",
        reason,
    };
    let config = crate::ipc_config::ipc_config().map_err(|e| list_err(e.to_string()))?;
    let prefix = service_name(domain, "");
    let mut found = Vec::new();
    ipc::Service::list(config, |details| {
        let s = &details.static_details;
        if let (Some(rest), MessagingPattern::PublishSubscribe(_)) = (
            s.name().as_str().strip_prefix(&prefix),
            s.messaging_pattern(),
        ) {
            found.push(rest.to_string());
        }
        CallbackProgression::Continue
    })
    .map_err(|e| list_err(format!("{e:?}")))?;
    found.sort();
    found.dedup();
    Ok(found)
}

pub(crate) fn make_service_name(full: &str) -> Result<ServiceName, TopicError> {
    ServiceName::new(full).map_err(|e| TopicError::InvalidName {
        name: full.to_string(),
        reason: format!("{e:?}"),
    })
}

pub(crate) fn open_err(topic: &str, what: &'static str, e: impl core::fmt::Debug) -> TopicError {
    TopicError::Open {
        topic: topic.to_string(),
        what,
        reason: format!("{e:?}"),
    }
}

pub(crate) fn io_err(topic: &str, what: &'static str, e: impl core::fmt::Debug) -> TopicError {
    TopicError::Io {
        topic: topic.to_string(),
        what,
        reason: format!("{e:?}"),
    }
}

type PubSubFactory<T> =
    iceoryx2::service::port_factory::publish_subscribe::PortFactory<ipc::Service, T, ()>;
pub(crate) type EventFactory = iceoryx2::service::port_factory::event::PortFactory<ipc::Service>;

/// The limits of `spec` on a publish-subscribe service builder of any payload type: every
/// process that opens a topic, typed or raw, asks for the same shape.
macro_rules! with_topic_limits {
    ($builder:expr, $spec:expr) => {
        $builder
            .max_publishers($spec.max_publishers)
            .max_subscribers($spec.max_subscribers)
            .subscriber_max_buffer_size($spec.subscriber_buffer.max(RECORDER_BUFFER))
            .subscriber_max_borrowed_samples(crate::topic::SUBSCRIBER_MAX_BORROWED)
            .history_size($spec.history)
            .enable_safe_overflow(!$spec.lossless)
            .max_nodes($spec.max_nodes)
    };
}
pub(crate) use with_topic_limits;

/// The event service that goes with a topic: how publishers wake subscribers.
pub(crate) fn open_event_service(
    node: &Node<ipc::Service>,
    full: &str,
    spec: &TopicSpec,
) -> Result<EventFactory, TopicError> {
    node.service_builder(&make_service_name(full)?)
        .event()
        .max_notifiers(spec.max_publishers)
        .max_listeners(spec.max_subscribers)
        .max_nodes(spec.max_nodes)
        .event_id_max_value(1)
        .disable_deadline()
        .disable_notifier_created_event()
        .disable_notifier_dropped_event()
        .disable_notifier_dead_event()
        .open_or_create()
        .map_err(|e| open_err(full, "event service", e))
}

fn open_services<T: Stamped>(
    node: &Node<ipc::Service>,
    full: &str,
    spec: &TopicSpec,
) -> Result<(PubSubFactory<T>, EventFactory), TopicError> {
    let name = make_service_name(full)?;
    let pubsub = with_topic_limits!(node.service_builder(&name).publish_subscribe::<T>(), spec)
        .open_or_create()
        .map_err(|e| open_err(full, "publish-subscribe service", e))?;
    Ok((pubsub, open_event_service(node, full, spec)?))
}

/// Why a publisher could not be made, naming the rule when it is one.
pub(crate) fn publisher_error(
    e: iceoryx2::port::publisher::PublisherCreateError,
    full: &str,
    spec: &TopicSpec,
) -> TopicError {
    match e {
        iceoryx2::port::publisher::PublisherCreateError::ExceedsMaxSupportedPublishers => {
            TopicError::PublisherLimit {
                topic: full.to_string(),
                max: spec.max_publishers,
                hint: if spec.name == crate::actuation::ACTUATOR_COMMAND.name {
                    ": only the safety supervisor may command the actuators"
                } else {
                    ""
                },
            }
        }
        e => open_err(full, "publisher", e),
    }
}

/// Counters a publisher keeps for the node's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PublisherCounters {
    /// Samples published.
    pub published: u64,
}

/// The sending end of a topic.
pub struct TopicPublisher<T: Stamped> {
    topic: String,
    relative: &'static str,
    publisher: Publisher<ipc::Service, T, ()>,
    notifier: Notifier<ipc::Service>,
    service: PubSubFactory<T>,
    source_node: u32,
    incarnation: u32,
    next_sequence: u64,
    /// Samples published, shared with whoever reports the node's statistics.
    published: std::rc::Rc<core::cell::Cell<u64>>,
    /// The doorbells of the graph's nodes that wait on futexes for this topic.
    ringer: Option<crate::doorbell::Ringer>,
}

impl<T: Stamped> core::fmt::Debug for TopicPublisher<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TopicPublisher")
            .field("topic", &self.topic)
            .field("next_sequence", &self.next_sequence)
            .finish()
    }
}

impl<T: Stamped> TopicPublisher<T> {
    /// Opens (or creates) the topic in `domain` and a publisher on it.
    pub fn open(
        node: &Node<ipc::Service>,
        domain: &str,
        topic: &Topic<T>,
        source_node: u32,
    ) -> Result<Self, TopicError> {
        let full = service_name(domain, topic.spec.name);
        let (pubsub, event) = open_services::<T>(node, &full, &topic.spec)?;
        let strategy = if topic.spec.lossless {
            BackpressureStrategy::RetryUntilDelivered
        } else {
            BackpressureStrategy::DiscardData
        };
        let mut builder = pubsub
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(strategy);
        if topic.spec.lossless {
            // Waits for a full queue, but not for a subscriber that stopped reading.
            builder =
                builder.set_backpressure_handler(crate::stalled_readers::handler(full.clone()));
        }
        let publisher = builder
            .create()
            .map_err(|e| publisher_error(e, &full, &topic.spec))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| open_err(&full, "notifier", e))?;
        Ok(Self {
            topic: full,
            relative: topic.spec.name,
            publisher,
            notifier,
            service: pubsub,
            source_node,
            incarnation: 0,
            next_sequence: 0,
            published: Default::default(),
            ringer: crate::doorbell::ringer(topic.spec.name),
        })
    }

    /// Stamps this publisher's samples with `incarnation` (see [`SampleHeader`]).
    pub fn with_incarnation(mut self, incarnation: u32) -> Self {
        self.incarnation = incarnation;
        self
    }

    /// Publishes `value` for `tick`, filling in its header, and wakes the subscribers.
    /// Returns the header that was sent.
    pub fn publish(&mut self, tick: u64, mut value: T) -> Result<SampleHeader, TopicError> {
        let header = SampleHeader {
            sequence: self.next_sequence,
            tick,
            timestamp_ns: monotonic_ns(),
            source_node: self.source_node,
            incarnation: self.incarnation,
        };
        *value.header_mut() = header;
        self.publish_recorded(value)?;
        Ok(header)
    }

    /// Publishes `value` with its header exactly as it is (sequence, tick, timestamp and
    /// source node of the original): replay of a recording.
    pub fn publish_recorded(&mut self, value: T) -> Result<(), TopicError> {
        let sample = self
            .publisher
            .loan_uninit()
            .map_err(|e| io_err(&self.topic, "loan", e))?;
        let sample = sample.write_payload(value);
        sample.send().map_err(|e| io_err(&self.topic, "send", e))?;
        self.next_sequence += 1;
        self.published.set(self.next_sequence);
        self.notifier
            .notify()
            .map_err(|e| io_err(&self.topic, "notify", e))?;
        if let Some(r) = &self.ringer {
            r.ring();
        }
        Ok(())
    }

    /// Subscribers currently connected to the topic (any process).
    pub fn subscribers(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory as _;
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Samples published so far.
    pub fn published(&self) -> u64 {
        self.next_sequence
    }

    /// A handle on the published count that outlives borrows of the publisher.
    pub fn published_handle(&self) -> std::rc::Rc<core::cell::Cell<u64>> {
        self.published.clone()
    }

    /// The topic name relative to the domain.
    pub fn topic(&self) -> &'static str {
        self.relative
    }
}

/// Counters a subscriber keeps for the node's statistics.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SubscriberCounters {
    /// Samples received.
    pub received: u64,
    /// Samples that never arrived, judged from gaps in the publishers' sequence numbers.
    pub gaps: u64,
}

/// A subscriber's count of what it received and what its publishers' sequence numbers say
/// it missed.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct SequenceAccounting {
    /// Next expected sequence per publisher, by iceoryx2's id of the publisher port (not
    /// the header's node and incarnation, which another process can copy, as a replay
    /// does): so each publisher's gaps are its own, never more than it sent.
    expected: Vec<(u128, u64)>,
    /// The totals.
    pub counters: SubscriberCounters,
}

/// Publishers a subscriber tracks at once; swaps and restarts bring new ones, and the
/// oldest is forgotten.
const TRACKED_PUBLISHERS: usize = 32;

impl SequenceAccounting {
    /// Counts one sample received from the publisher port `publisher` (iceoryx2's id).
    pub fn account(&mut self, header: &SampleHeader, publisher: u128) {
        let c = &mut self.counters;
        c.received += 1;
        // Launcher and tool publishers (index >= 1024) are not sequence-tracked.
        if header.source_node < 1024 {
            if self.expected.len() >= TRACKED_PUBLISHERS
                && !self.expected.iter().any(|(p, _)| *p == publisher)
            {
                self.expected.remove(0);
            }
            match self.expected.iter_mut().find(|(p, _)| *p == publisher) {
                Some((_, next)) => {
                    // A smaller sequence means the publisher restarted; counting starts
                    // afresh.
                    if header.sequence > *next {
                        c.gaps += header.sequence - *next;
                    }
                    *next = header.sequence + 1;
                }
                None => self.expected.push((publisher, header.sequence + 1)),
            }
        }
    }
}

/// The receiving end of a topic. Attach [`TopicSubscriber::listener`] to a `WaitSet` and
/// call [`TopicSubscriber::drain`] when it fires.
pub struct TopicSubscriber<T: Stamped> {
    topic: String,
    relative: &'static str,
    subscriber: Subscriber<ipc::Service, T, ()>,
    service: PubSubFactory<T>,
    /// `None` for a polled subscriber: publishers then have nobody to notify, so it costs
    /// the control loop nothing.
    listener: Option<Listener<ipc::Service>>,
    event: EventFactory,
    // Interior mutability lets `drain` take `&self` while a WaitSet guard borrows the
    // listener.
    accounting: std::rc::Rc<core::cell::RefCell<SequenceAccounting>>,
}

impl<T: Stamped> core::fmt::Debug for TopicSubscriber<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("TopicSubscriber")
            .field("topic", &self.topic)
            .field("counters", &self.counters())
            .finish()
    }
}

impl<T: Stamped> TopicSubscriber<T> {
    /// Opens (or creates) the topic in `domain` and a subscriber on it with the topic's
    /// control-loop buffer.
    pub fn open(
        node: &Node<ipc::Service>,
        domain: &str,
        topic: &Topic<T>,
    ) -> Result<Self, TopicError> {
        Self::open_with_buffer(node, domain, topic, topic.spec.subscriber_buffer)
    }

    /// A subscriber without an event listener, read on its reader's own schedule (the
    /// recorder's timer), with a buffer of `buffer` samples, at most [`RECORDER_BUFFER`].
    /// Publishers do not notify it, so it adds no work to the control loop.
    pub fn open_polled(
        node: &Node<ipc::Service>,
        domain: &str,
        topic: &Topic<T>,
        buffer: usize,
    ) -> Result<Self, TopicError> {
        Self::open_impl(node, domain, topic, buffer, false)
    }

    /// Like [`TopicSubscriber::open`] with a buffer of `buffer` samples, at most
    /// [`RECORDER_BUFFER`].
    pub fn open_with_buffer(
        node: &Node<ipc::Service>,
        domain: &str,
        topic: &Topic<T>,
        buffer: usize,
    ) -> Result<Self, TopicError> {
        Self::open_impl(node, domain, topic, buffer, true)
    }

    fn open_impl(
        node: &Node<ipc::Service>,
        domain: &str,
        topic: &Topic<T>,
        buffer: usize,
        listen: bool,
    ) -> Result<Self, TopicError> {
        let full = service_name(domain, topic.spec.name);
        let (pubsub, event) = open_services::<T>(node, &full, &topic.spec)?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, topic.spec.subscriber_buffer.max(RECORDER_BUFFER)))
            .create()
            .map_err(|e| open_err(&full, "subscriber", e))?;
        let listener = if listen {
            Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| open_err(&full, "listener", e))?,
            )
        } else {
            None
        };
        Ok(Self {
            topic: full,
            relative: topic.spec.name,
            subscriber,
            service: pubsub,
            listener,
            event,
            accounting: Default::default(),
        })
    }

    /// The event listener to attach to a `WaitSet`.
    ///
    /// # Panics
    /// On a subscriber made with [`TopicSubscriber::open_polled`], which has none.
    pub fn listener(&self) -> &Listener<ipc::Service> {
        self.listener
            .as_ref()
            .expect("a polled subscriber has no listener")
    }

    /// Consumes pending wake-ups, then hands every available sample to `on_sample`, oldest
    /// first. Wake-ups are consumed before reading so that a sample published meanwhile
    /// leaves its wake-up pending for the next wait.
    pub fn drain(&self, on_sample: impl FnMut(&T)) -> Result<usize, TopicError> {
        self.drain_at_most(usize::MAX, on_sample)
    }

    /// Like [`TopicSubscriber::drain`], but takes at most `max` samples: what a reader that
    /// must never be held up by a flooding publisher (the launcher) calls; the rest stay
    /// queued for the next call.
    pub fn drain_at_most(
        &self,
        max: usize,
        mut on_sample: impl FnMut(&T),
    ) -> Result<usize, TopicError> {
        if let Some(listener) = &self.listener {
            listener
                .try_wait(|_| {})
                .map_err(|e| io_err(&self.topic, "listener wait", e))?;
        }
        let mut n = 0;
        while n < max {
            let sample = self
                .subscriber
                .receive()
                .map_err(|e| io_err(&self.topic, "receive", e))?;
            let Some(sample) = sample else { break };
            let value: &T = sample.payload();
            self.account(value.header(), sample.header().publisher_id().value());
            on_sample(value);
            n += 1;
        }
        Ok(n)
    }

    /// Whether a sample waits in the queue (without taking it).
    pub fn has_samples(&self) -> Result<bool, TopicError> {
        self.subscriber
            .has_samples()
            .map_err(|e| io_err(&self.topic, "look at the queue", e))
    }

    fn account(&self, header: &SampleHeader, publisher: u128) {
        self.accounting.borrow_mut().account(header, publisher);
    }

    /// Publishers on the topic now (every process's, across the domain).
    pub fn publisher_count(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory;
        self.service.dynamic_config().number_of_publishers()
    }

    /// Subscribers on the topic now, this one included.
    pub fn subscriber_count(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory;
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Received and lost counts so far.
    pub fn counters(&self) -> SubscriberCounters {
        self.accounting.borrow().counters
    }

    /// A handle on the counts that outlives borrows of the subscriber.
    pub fn counters_handle(&self) -> std::rc::Rc<core::cell::RefCell<SequenceAccounting>> {
        self.accounting.clone()
    }

    /// The event service the topic's publishers notify: another listener on it wakes a
    /// wait set for this subscriber's samples (a polled subscriber has none of its own).
    pub(crate) fn event_service(&self) -> &EventFactory {
        &self.event
    }

    /// The topic name relative to the domain.
    pub fn topic(&self) -> &'static str {
        self.relative
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn header(node: u32, sequence: u64) -> SampleHeader {
        SampleHeader {
            source_node: node,
            sequence,
            ..SampleHeader::default()
        }
    }

    #[test]
    fn gaps_are_counted_per_publisher_port_not_per_header_identity() {
        let mut a = SequenceAccounting::default();
        // The live learner (port 1) and a replay of its recording (port 2) carry the same
        // node and incarnation, with their own sequences interleaved: nothing is lost.
        for s in 0..100 {
            a.account(&header(1, s), 1);
            a.account(&header(1, 5_000_000 + s), 2);
        }
        assert_eq!(
            a.counters,
            SubscriberCounters {
                received: 200,
                gaps: 0
            }
        );
        // A real gap in one publisher's sequence is counted, once.
        a.account(&header(1, 103), 1);
        assert_eq!(a.counters.gaps, 3);
        // Tools' publishers (index >= 1024) are not tracked.
        a.account(&header(2000, 9), 3);
        a.account(&header(2000, 90), 3);
        assert_eq!(a.counters.gaps, 3);
    }

    #[test]
    fn a_churn_of_publishers_is_bounded() {
        let mut a = SequenceAccounting::default();
        for port in 0..1000u128 {
            a.account(&header(1, 0), port);
        }
        assert!(a.expected.len() <= TRACKED_PUBLISHERS);
        assert_eq!(a.counters.gaps, 0);
    }
}
