//! The export side: local samples to the link, as they are, with their attachment.

use std::cell::Cell;

use reflex_runtime::clock::monotonic_ns;
use reflex_runtime::graph::GraphTopic;
use reflex_runtime::node::NodeContext;
use reflex_runtime::raw_topic::RawSubscriber;
use zenoh::Wait;
use zenoh::qos::CongestionControl;

use crate::BridgeError;
use crate::config::BridgedTopic;
use crate::wire::{Attachment, topic_key};

/// One exported topic.
pub struct Export {
    key: String,
    topic: GraphTopic,
    layout_hash: u64,
    every: u64,
    subscriber: RawSubscriber,
    publisher: zenoh::pubsub::Publisher<'static>,
    /// Local samples seen, and sent (cells: the loop waits on the subscriber's listener
    /// while it forwards).
    seen: Cell<u64>,
    sent: Cell<u64>,
    failed: Cell<u64>,
}

impl core::fmt::Debug for Export {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Export").field("key", &self.key).finish()
    }
}

/// The graph's entry for `name`: every bridged topic is one, the graph check saw to it.
pub fn graph_topic(ctx: &NodeContext, name: &str) -> Result<GraphTopic, BridgeError> {
    ctx.graph
        .topics()
        .iter()
        .find(|t| t.name == name)
        .cloned()
        .ok_or_else(|| BridgeError::Topic(name.to_string()))
}

/// A subscriber here to `topic`, of the topic's own type and buffer.
pub fn local_subscriber(
    ctx: &NodeContext,
    topic: &GraphTopic,
) -> Result<RawSubscriber, BridgeError> {
    Ok(RawSubscriber::open_described(
        &ctx.ipc,
        &ctx.domain,
        &topic.spec,
        &topic.message,
        topic.spec.subscriber_buffer,
        false,
    )?)
}

impl Export {
    /// Subscribes to `t` here and declares its publisher on the link. Lockstep blocks
    /// rather than drop (a loop waits for every tick); realtime drops the oldest.
    pub fn open(
        ctx: &NodeContext,
        session: &zenoh::Session,
        t: &BridgedTopic,
    ) -> Result<Self, BridgeError> {
        let topic = graph_topic(ctx, &t.topic)?;
        let subscriber = local_subscriber(ctx, &topic)?;
        let key = topic_key(&ctx.domain, &t.topic);
        let congestion = match ctx.mode() {
            reflex_runtime::clock::ClockMode::Lockstep => CongestionControl::Block,
            reflex_runtime::clock::ClockMode::Realtime => CongestionControl::Drop,
        };
        let publisher = session
            .declare_publisher(key.clone())
            .congestion_control(congestion)
            .express(true)
            .wait()
            .map_err(|e| BridgeError::Zenoh(format!("{key}: publisher: {e}")))?;
        Ok(Self {
            key,
            layout_hash: topic.message.layout_hash(),
            topic,
            every: u64::from(t.every),
            subscriber,
            publisher,
            seen: Cell::new(0),
            sent: Cell::new(0),
            failed: Cell::new(0),
        })
    }

    /// The local subscriber's listener, to wait on.
    pub fn subscriber(&self) -> &RawSubscriber {
        &self.subscriber
    }

    /// The key it is sent on.
    pub fn key(&self) -> &str {
        &self.key
    }

    /// Whether a subscriber on the link takes it.
    pub fn matched(&self) -> bool {
        self.publisher
            .matching_status()
            .wait()
            .is_ok_and(|m| m.matching())
    }

    /// Sends what arrived locally; returns how many were sent.
    pub fn forward(&self) -> Result<u64, BridgeError> {
        let before = self.sent.get();
        self.subscriber.drain(|bytes| {
            let seen = self.seen.get();
            self.seen.set(seen + 1);
            if !seen.is_multiple_of(self.every) {
                return;
            }
            let sent = self.sent.get();
            let a = Attachment::of(&self.topic.message, self.layout_hash, sent, monotonic_ns());
            match self
                .publisher
                .put(bytes.to_vec())
                .attachment(a.encode())
                .wait()
            {
                Ok(()) => self.sent.set(sent + 1),
                Err(e) => {
                    self.failed.set(self.failed.get() + 1);
                    if self.failed.get() == 1 {
                        reflex_runtime::log_line!("zenoh-bridge: {}: send failed: {e}", self.key);
                    }
                }
            }
        })?;
        Ok(self.sent.get() - before)
    }

    /// Adds this export's counters to `counters`.
    pub fn record(&self, counters: &mut std::collections::BTreeMap<String, u64>) {
        counters.insert(format!("exported.{}", self.topic.name), self.sent.get());
        if self.failed.get() > 0 {
            counters.insert(
                format!("export_failed.{}", self.topic.name),
                self.failed.get(),
            );
        }
    }

    /// The local topic's name.
    pub fn topic(&self) -> &str {
        &self.topic.name
    }
}
