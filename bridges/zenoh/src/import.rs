//! The import side: samples from the link, checked against this graph's type for the
//! topic, published here as they are.
//!
//! Zenoh hands samples to its own threads' callbacks, and iceoryx2 ports stay on the
//! thread that made them, so the callbacks queue the samples for one thread of the
//! bridge's that owns the local publishers (and its own iceoryx2 node).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::thread::JoinHandle;

use zenoh::Wait;

use reflex_runtime::clock::monotonic_ns;
use reflex_runtime::graph::GraphTopic;
use reflex_runtime::message::bytes_of;
use reflex_runtime::node::{NodeContext, create_ipc_node};
use reflex_runtime::raw_topic::{RawPublisher, read_header};
use reflex_runtime::samples::SampleHeader;

use crate::BridgeError;
use crate::config::BridgedTopic;
use crate::export::graph_topic;
use crate::ros2::RmwAttachment;
use crate::ros2::codec::{RosMessage, odometry_from_cdr, scan_from_cdr};
use crate::ros2::endpoints::RosSubscription;
use crate::wire::{Attachment, ended_key, topic_key};

/// Samples waiting for the import thread, per bridge: far more than a loop has in
/// flight; beyond it, samples are dropped and counted.
const QUEUE: usize = 4096;

/// One sample off the link.
struct Arrival {
    index: usize,
    payload: Vec<u8>,
    attachment: Option<Vec<u8>>,
}

/// What the import thread counts, read by the bridge's main thread.
#[derive(Debug, Default)]
pub struct ImportCounters {
    /// Samples published here, per import.
    pub imported: Vec<AtomicU64>,
    /// Samples refused (another type, or not a reflex sample), per import.
    pub refused: Vec<AtomicU64>,
    /// Gaps in the link sequence: samples the link lost, per import.
    pub gaps: Vec<AtomicU64>,
    /// Samples dropped because the import queue was full.
    pub queue_dropped: AtomicU64,
    /// The newest tick imported on any topic, plus one (0: none yet).
    pub newest_tick: AtomicU64,
    /// The other host's graph said it ended.
    pub peer_ended: AtomicBool,
    /// The tick ROS samples are stamped with: the newest this bridge has sent to the
    /// robot (the command it is executing as they are measured).
    pub ros_tick: AtomicU64,
}

/// What an imported sample is.
enum Source {
    /// Another reflex graph's: checked against the local type by its attachment.
    Reflex { layout_hash: u64 },
    /// A ROS 2 node's: CDR of this type, decoded into its reflex copy.
    Ros(RosMessage),
}

/// An imported topic, as the import thread publishes it.
struct Imported {
    key: String,
    topic: GraphTopic,
    source: Source,
    next_sequence: Option<u64>,
    published: u64,
}

/// The imports of one bridge: the thread that publishes them, and the Zenoh subscribers
/// once declared.
pub struct Imports {
    keys: Vec<String>,
    tx: Option<crossbeam_channel::Sender<Arrival>>,
    thread: Option<JoinHandle<Result<(), BridgeError>>>,
    subscribers: Vec<zenoh::pubsub::Subscriber<()>>,
    /// Shared with the thread.
    pub counters: Arc<ImportCounters>,
    topics: Vec<String>,
}

impl core::fmt::Debug for Imports {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Imports").field("keys", &self.keys).finish()
    }
}

impl Imports {
    /// Starts the import thread with a local publisher per topic of `list`, which comes
    /// from domain `peer_domain` on the link. Fails if a publisher cannot be opened.
    /// ROS 2 subscriptions (`ros`) are published by the same thread.
    pub fn start(
        ctx: &NodeContext,
        peer_domain: &str,
        list: &[BridgedTopic],
        ros: &[RosSubscription],
    ) -> Result<Self, BridgeError> {
        let mut imported = Vec::new();
        for t in list {
            let topic = graph_topic(ctx, &t.topic)?;
            imported.push(Imported {
                key: topic_key(peer_domain, &t.topic),
                source: Source::Reflex {
                    layout_hash: topic.message.layout_hash(),
                },
                topic,
                next_sequence: None,
                published: 0,
            });
        }
        for r in ros {
            imported.push(Imported {
                key: r.key.clone(),
                topic: graph_topic(ctx, &r.topic)?,
                source: Source::Ros(r.message),
                next_sequence: None,
                published: 0,
            });
        }
        let n = imported.len();
        let counters = Arc::new(ImportCounters {
            imported: (0..n).map(|_| AtomicU64::new(0)).collect(),
            refused: (0..n).map(|_| AtomicU64::new(0)).collect(),
            gaps: (0..n).map(|_| AtomicU64::new(0)).collect(),
            ..ImportCounters::default()
        });
        let keys = imported.iter().map(|i| i.key.clone()).collect();
        let topics = imported.iter().map(|i| i.topic.name.clone()).collect();
        let (tx, rx) = crossbeam_channel::bounded::<Arrival>(QUEUE);
        let (opened_tx, opened_rx) = crossbeam_channel::bounded(1);
        let (name, domain) = (format!("{}-import", ctx.name()), ctx.domain.clone());
        let publisher = (ctx.index, ctx.incarnation);
        let shared = counters.clone();
        let thread = std::thread::Builder::new()
            .name("zenoh-import".into())
            .spawn(move || {
                let here = Here {
                    name: &name,
                    domain: &domain,
                    publisher,
                };
                import_thread(here, imported, &rx, &shared, &opened_tx)
            })
            .map_err(|e| BridgeError::Zenoh(format!("import thread: {e}")))?;
        match opened_rx.recv() {
            Ok(Ok(())) => {}
            Ok(Err(e)) => return Err(e),
            Err(_) => return Err(thread_gone(thread)),
        }
        Ok(Self {
            keys,
            tx: Some(tx),
            thread: Some(thread),
            subscribers: Vec::new(),
            counters,
            topics,
        })
    }

    /// Declares the Zenoh subscribers: from now on the other host's samples come in.
    /// Also listens for the other graph's end (`peer_domain`'s ended key).
    pub fn declare(
        &mut self,
        session: &zenoh::Session,
        peer_domain: &str,
    ) -> Result<(), BridgeError> {
        let Some(tx) = &self.tx else { return Ok(()) };
        for (index, key) in self.keys.iter().enumerate() {
            let (tx, counters) = (tx.clone(), self.counters.clone());
            let sub = session
                .declare_subscriber(key.clone())
                .callback(move |sample| {
                    let arrival = Arrival {
                        index,
                        payload: sample.payload().to_bytes().into_owned(),
                        attachment: sample.attachment().map(|a| a.to_bytes().into_owned()),
                    };
                    if tx.try_send(arrival).is_err() {
                        counters.queue_dropped.fetch_add(1, Ordering::Relaxed);
                    }
                })
                .wait()
                .map_err(|e| BridgeError::Zenoh(format!("{key}: subscriber: {e}")))?;
            self.subscribers.push(sub);
        }
        let counters = self.counters.clone();
        let ended = session
            .declare_subscriber(ended_key(peer_domain))
            .callback(move |_| counters.peer_ended.store(true, Ordering::Relaxed))
            .wait()
            .map_err(|e| {
                BridgeError::Zenoh(format!("{}: subscriber: {e}", ended_key(peer_domain)))
            })?;
        self.subscribers.push(ended);
        Ok(())
    }

    /// Fails if the import thread stopped (it only does on an iceoryx2 error).
    pub fn check(&mut self) -> Result<(), BridgeError> {
        if self.thread.as_ref().is_some_and(|t| t.is_finished()) {
            let thread = self.thread.take().expect("checked");
            return match thread.join() {
                Ok(Err(e)) => Err(e),
                _ => Err(BridgeError::Zenoh("the import thread stopped".into())),
            };
        }
        Ok(())
    }

    /// Stops the thread after the queued samples are published.
    pub fn stop(&mut self) -> Result<(), BridgeError> {
        self.subscribers.clear();
        self.tx = None;
        match self.thread.take().map(JoinHandle::join) {
            Some(Ok(r)) => r,
            Some(Err(_)) => Err(BridgeError::Zenoh("the import thread panicked".into())),
            None => Ok(()),
        }
    }

    /// Adds the imports' counters to `counters`.
    pub fn record(&self, counters: &mut std::collections::BTreeMap<String, u64>) {
        let c = &self.counters;
        for (i, t) in self.topics.iter().enumerate() {
            counters.insert(
                format!("imported.{t}"),
                c.imported[i].load(Ordering::Relaxed),
            );
            for (what, v) in [("refused", &c.refused[i]), ("link_gaps", &c.gaps[i])] {
                let v = v.load(Ordering::Relaxed);
                if v > 0 {
                    counters.insert(format!("{what}.{t}"), v);
                }
            }
        }
        let dropped = c.queue_dropped.load(Ordering::Relaxed);
        if dropped > 0 {
            counters.insert("import_queue_dropped".into(), dropped);
        }
    }
}

fn thread_gone(thread: JoinHandle<Result<(), BridgeError>>) -> BridgeError {
    match thread.join() {
        Ok(Err(e)) => e,
        _ => BridgeError::Zenoh("the import thread stopped before it started".into()),
    }
}

/// Where imported samples are published: the iceoryx2 node's name, the domain, and the
/// link node's index and incarnation, which imported headers name as their publisher.
struct Here<'a> {
    name: &'a str,
    domain: &'a str,
    publisher: (u32, u32),
}

/// Offsets of `source_node` and `incarnation` in a sample's header.
fn publisher_offsets() -> (usize, usize) {
    use reflex_runtime::message::Described;
    let fields = &reflex_runtime::samples::SampleHeader::message_type().fields;
    let at = |name: &str| {
        fields
            .iter()
            .find(|f| f.name == name)
            .map_or(0, |f| f.offset)
    };
    (at("source_node"), at("incarnation"))
}

/// Names the link node as the sample's publisher: on this host the remote learner is the
/// link, and the supervisor takes commands only from this graph's learners. Tick,
/// sequence and time stay the remote publisher's.
fn restamp(payload: &mut [u8], (node, incarnation): (u32, u32), offsets: (usize, usize)) {
    for (offset, value) in [(offsets.0, node), (offsets.1, incarnation)] {
        if let Some(slot) = payload.get_mut(offset..offset + 4) {
            slot.copy_from_slice(&value.to_ne_bytes());
        }
    }
}

/// Opens the local publishers, says so on `opened`, then publishes what arrives until
/// the bridge hangs up.
fn import_thread(
    here: Here<'_>,
    mut imported: Vec<Imported>,
    rx: &crossbeam_channel::Receiver<Arrival>,
    counters: &ImportCounters,
    opened: &crossbeam_channel::Sender<Result<(), BridgeError>>,
) -> Result<(), BridgeError> {
    let open = || -> Result<_, BridgeError> {
        let node = create_ipc_node(here.name)?;
        let mut publishers = Vec::new();
        for i in &imported {
            let (spec, ty) = (&i.topic.spec, &i.topic.message);
            publishers.push(RawPublisher::open(&node, here.domain, spec, ty)?);
        }
        Ok((node, publishers))
    };
    let offsets = publisher_offsets();
    let (_node, mut publishers) = match open() {
        Ok(p) => {
            let _ = opened.send(Ok(()));
            p
        }
        Err(e) => {
            let _ = opened.send(Err(e));
            return Ok(());
        }
    };
    for a in rx {
        let index = a.index;
        let i = &mut imported[index];
        let (sequence, payload) = match i.accept(a, &here, offsets, counters) {
            Ok(accepted) => accepted,
            Err(reason) => {
                if counters.refused[index].fetch_add(1, Ordering::Relaxed) == 0 {
                    reflex_runtime::log_line!("zenoh-bridge: {reason}");
                }
                continue;
            }
        };
        if let Some(want) = i.next_sequence {
            if sequence > want {
                counters.gaps[index].fetch_add(sequence - want, Ordering::Relaxed);
            }
        }
        i.next_sequence = Some(sequence + 1);
        publishers[index].publish(&payload)?;
        i.published += 1;
        counters.imported[index].fetch_add(1, Ordering::Relaxed);
        // A ROS sample's tick is this graph's own, not a tick from the other host.
        if let (Source::Reflex { .. }, Some(h)) = (&i.source, read_header(&payload)) {
            counters
                .newest_tick
                .fetch_max(h.tick + 1, Ordering::Relaxed);
        }
    }
    Ok(())
}

impl Imported {
    /// Checks a sample off the link and makes the bytes to publish here; returns them
    /// with the link's sequence number of the sample.
    fn accept(
        &self,
        mut a: Arrival,
        here: &Here<'_>,
        offsets: (usize, usize),
        counters: &ImportCounters,
    ) -> Result<(u64, Vec<u8>), String> {
        match &self.source {
            Source::Reflex { layout_hash } => {
                let att = Attachment::decode(&self.key, a.attachment.as_deref().unwrap_or(&[]))
                    .and_then(|att| {
                        att.check(
                            &self.key,
                            &self.topic.name,
                            a.payload.len(),
                            &self.topic.message,
                            *layout_hash,
                        )
                        .map(|()| att)
                    })
                    .map_err(|e| e.to_string())?;
                restamp(&mut a.payload, here.publisher, offsets);
                Ok((att.sequence, a.payload))
            }
            Source::Ros(message) => {
                let att = a
                    .attachment
                    .as_deref()
                    .and_then(RmwAttachment::decode)
                    .ok_or_else(|| {
                        format!(
                            "{}: a sample without rmw_zenoh's 33-byte attachment, dropped (as rmw_zenoh drops it)",
                            self.key
                        )
                    })?;
                let header = SampleHeader {
                    sequence: self.published,
                    tick: counters.ros_tick.load(Ordering::Relaxed),
                    timestamp_ns: monotonic_ns(),
                    source_node: here.publisher.0,
                    incarnation: here.publisher.1,
                };
                let bad = |e: reflex_runtime::message::cdr::CdrError| {
                    format!("{} -> {}: {e}", self.key, self.topic.name)
                };
                let bytes = match message {
                    RosMessage::LaserScan => {
                        let mut s = scan_from_cdr(&a.payload).map_err(bad)?;
                        s.header = header;
                        bytes_of(&s).to_vec()
                    }
                    RosMessage::Odometry => {
                        let mut o = odometry_from_cdr(&a.payload).map_err(bad)?;
                        o.header = header;
                        bytes_of(&o).to_vec()
                    }
                    RosMessage::Twist | RosMessage::TwistStamped => {
                        return Err(format!("{}: a twist is not read into a graph", self.key));
                    }
                };
                Ok((u64::try_from(att.sequence).unwrap_or(0), bytes))
            }
        }
    }
}
