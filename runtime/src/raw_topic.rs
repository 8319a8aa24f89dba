//! Ports on a topic whose sample type is known only by its description: the recorder,
//! replay and `reflex topic` handle every message type this way, a type defined in
//! another binary included.
//!
//! The service is opened with the description's type name, size and alignment, which is
//! what iceoryx2 matches a port against, so a raw port and a typed one (Rust or Python)
//! meet on the same service. This uses iceoryx2's interface for ports of run-time types
//! (`[CustomPayloadMarker]` with explicit type details), the one its language bindings use.

use iceoryx2::port::listener::Listener;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::marker::{CustomHeaderMarker, CustomPayloadMarker};
use iceoryx2::service::static_config::message_type_details::{TypeDetail, TypeVariant};
use reflex_message::{MessageType, SampleHeader};

use crate::topic::{
    EventFactory, RECORDER_BUFFER, SequenceAccounting, SubscriberCounters, TopicEntry, TopicError,
    TopicSpec, io_err, make_service_name, open_err, open_event_service, publisher_error,
    service_name, with_topic_limits,
};

type RawFactory = iceoryx2::service::port_factory::publish_subscribe::PortFactory<
    ipc::Service,
    [CustomPayloadMarker],
    CustomHeaderMarker,
>;

fn open_raw_services(
    node: &Node<ipc::Service>,
    full: &str,
    spec: &TopicSpec,
    ty: &MessageType,
) -> Result<(RawFactory, EventFactory), TopicError> {
    let payload = TypeDetail::__internal_new_from_parts(
        TypeVariant::FixedSize,
        &ty.type_name,
        ty.size,
        ty.align,
    )
    .map_err(|e| open_err(full, "type name", e))?;
    let header = TypeDetail::new::<()>(TypeVariant::FixedSize);
    let name = make_service_name(full)?;
    // SAFETY: the type details are the description's, and every sample this module
    // writes or reads is exactly `ty.size` bytes of that layout.
    let builder = unsafe {
        node.service_builder(&name)
            .publish_subscribe::<[CustomPayloadMarker]>()
            .user_header::<CustomHeaderMarker>()
            .__internal_set_payload_type_details(&payload)
            .__internal_set_user_header_type_details(&header)
    };
    let builder = with_topic_limits!(builder, spec);
    let pubsub = builder
        .open_or_create()
        .map_err(|e| open_err(full, "publish-subscribe service", e))?;
    Ok((pubsub, open_event_service(node, full, spec)?))
}

/// A subscriber that hands out each sample as its bytes.
pub struct RawSubscriber {
    full_name: String,
    relative: String,
    ty: MessageType,
    subscriber: Subscriber<ipc::Service, [CustomPayloadMarker], CustomHeaderMarker>,
    service: RawFactory,
    listener: Option<Listener<ipc::Service>>,
    accounting: core::cell::RefCell<SequenceAccounting>,
}

impl core::fmt::Debug for RawSubscriber {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RawSubscriber")
            .field("topic", &self.full_name)
            .field("type", &self.ty.type_name)
            .finish()
    }
}

impl RawSubscriber {
    /// Opens (or creates) `entry`'s topic in `domain` with a subscriber of `buffer`
    /// samples (at most [`RECORDER_BUFFER`]). `polled`: no event listener, so publishers
    /// do not wake it (the recorder's timer reads it).
    pub fn open(
        node: &Node<ipc::Service>,
        domain: &str,
        entry: &TopicEntry,
        buffer: usize,
        polled: bool,
    ) -> Result<Self, TopicError> {
        Self::open_described(
            node,
            domain,
            &entry.spec,
            entry.message_type(),
            buffer,
            polled,
        )
    }

    /// Like [`RawSubscriber::open`] for a topic described by `spec` and `ty`.
    pub fn open_described(
        node: &Node<ipc::Service>,
        domain: &str,
        spec: &TopicSpec,
        ty: &MessageType,
        buffer: usize,
        polled: bool,
    ) -> Result<Self, TopicError> {
        let full = service_name(domain, spec.name);
        let (pubsub, event) = open_raw_services(node, &full, spec, ty)?;
        let subscriber = pubsub
            .subscriber_builder()
            .buffer_size(buffer.clamp(1, spec.subscriber_buffer.max(RECORDER_BUFFER)))
            .create()
            .map_err(|e| open_err(&full, "subscriber", e))?;
        let listener = if polled {
            None
        } else {
            Some(
                event
                    .listener_builder()
                    .create()
                    .map_err(|e| open_err(&full, "listener", e))?,
            )
        };
        Ok(Self {
            full_name: full,
            relative: spec.name.to_string(),
            ty: ty.clone(),
            subscriber,
            service: pubsub,
            listener,
            accounting: Default::default(),
        })
    }

    /// The event listener to attach to a `WaitSet`; `None` when polled.
    pub fn listener(&self) -> Option<&Listener<ipc::Service>> {
        self.listener.as_ref()
    }

    /// Hands every pending sample's bytes to `on_sample`, oldest first; returns how many.
    pub fn drain(&self, mut on_sample: impl FnMut(&[u8])) -> Result<usize, TopicError> {
        if let Some(listener) = &self.listener {
            listener
                .try_wait(|_| {})
                .map_err(|e| io_err(&self.full_name, "listener wait", e))?;
        }
        let mut n = 0;
        while let Some(sample) = self
            .subscriber
            .receive()
            .map_err(|e| io_err(&self.full_name, "receive", e))?
        {
            let payload = sample.payload();
            // SAFETY: `CustomPayloadMarker` is a `repr(C)` wrapper of one byte.
            let bytes: &[u8] = unsafe {
                core::slice::from_raw_parts(payload.as_ptr().cast::<u8>(), payload.len())
            };
            if let Some(h) = read_header(bytes) {
                let publisher = sample.header().publisher_id().value();
                self.accounting.borrow_mut().account(&h, publisher);
            }
            on_sample(bytes);
            n += 1;
        }
        Ok(n)
    }

    /// Publishers on the topic now.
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

    /// The topic name relative to the domain.
    pub fn topic(&self) -> &str {
        &self.relative
    }

    /// The description of the topic's sample type.
    pub fn message_type(&self) -> &MessageType {
        &self.ty
    }
}

/// The header at the start of a stream sample's bytes.
pub fn read_header(bytes: &[u8]) -> Option<SampleHeader> {
    use reflex_message::Described;
    SampleHeader::message_type().read(bytes.get(..size_of::<SampleHeader>())?)
}

/// A publisher of samples given as bytes, headers as they are (replay).
pub struct RawPublisher {
    full_name: String,
    relative: String,
    size: usize,
    publisher: Publisher<ipc::Service, [CustomPayloadMarker], CustomHeaderMarker>,
    notifier: Notifier<ipc::Service>,
    service: RawFactory,
    published: u64,
    /// The graph nodes' doorbells to ring after each send (a bridge node's imports).
    ringer: Option<crate::doorbell::Ringer>,
}

impl core::fmt::Debug for RawPublisher {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RawPublisher")
            .field("topic", &self.full_name)
            .finish()
    }
}

impl RawPublisher {
    /// Opens (or creates) the topic `spec` of type `ty` in `domain` and a publisher on it.
    pub fn open(
        node: &Node<ipc::Service>,
        domain: &str,
        spec: &TopicSpec,
        ty: &MessageType,
    ) -> Result<Self, TopicError> {
        let full = service_name(domain, spec.name);
        let (pubsub, event) = open_raw_services(node, &full, spec, ty)?;
        let strategy = if spec.lossless {
            BackpressureStrategy::RetryUntilDelivered
        } else {
            BackpressureStrategy::DiscardData
        };
        let publisher = pubsub
            .publisher_builder()
            .max_loaned_samples(2)
            .backpressure_strategy(strategy)
            .create()
            .map_err(|e| publisher_error(e, &full, spec))?;
        let notifier = event
            .notifier_builder()
            .create()
            .map_err(|e| open_err(&full, "notifier", e))?;
        Ok(Self {
            full_name: full,
            relative: spec.name.to_string(),
            size: ty.size,
            publisher,
            notifier,
            service: pubsub,
            published: 0,
            ringer: crate::doorbell::ringer(spec.name),
        })
    }

    /// Publishes one sample, `bytes` exactly as they are, and wakes the subscribers.
    pub fn publish(&mut self, bytes: &[u8]) -> Result<(), TopicError> {
        if bytes.len() != self.size {
            return Err(io_err(
                &self.full_name,
                "publish",
                format!("{} bytes, the type has {}", bytes.len(), self.size),
            ));
        }
        // SAFETY: one element of the fixed-size type, whose `size` bytes are written
        // below before the sample is sent.
        let mut sample = unsafe { self.publisher.loan_custom_payload(1) }
            .map_err(|e| io_err(&self.full_name, "loan", e))?;
        let slots = sample.payload_mut();
        debug_assert_eq!(slots.len(), bytes.len());
        // SAFETY: `slots` is `bytes.len()` bytes of loaned shared memory.
        unsafe {
            core::ptr::copy_nonoverlapping(
                bytes.as_ptr(),
                slots.as_mut_ptr().cast::<u8>(),
                bytes.len(),
            );
        }
        // SAFETY: every byte was written above.
        let sample = unsafe { sample.assume_init() };
        sample
            .send()
            .map_err(|e| io_err(&self.full_name, "send", e))?;
        self.published += 1;
        self.notifier
            .notify()
            .map_err(|e| io_err(&self.full_name, "notify", e))?;
        if let Some(r) = &self.ringer {
            r.ring();
        }
        Ok(())
    }

    /// Subscribers connected now.
    pub fn subscribers(&self) -> usize {
        use iceoryx2::service::port_factory::PortFactory;
        self.service.dynamic_config().number_of_subscribers()
    }

    /// Samples published.
    pub fn published(&self) -> u64 {
        self.published
    }

    /// The topic name relative to the domain.
    pub fn topic(&self) -> &str {
        &self.relative
    }
}
