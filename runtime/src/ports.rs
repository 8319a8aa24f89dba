//! Typed ports: what a role reads and writes, declared once.
//!
//! A role declares its ports in one function over a [`PortSet`]:
//!
//! ```ignore
//! fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError> {
//!     Ok(LearnerPorts {
//!         state: p.input("state", TRAILER_STATE, "the world's state every tick")?,
//!         command: p.output("command", actuation::proposed(), "the proposed command")?,
//!     })
//! }
//! ```
//!
//! Before launch the launcher calls it with a describing set: nothing is opened, and the
//! declarations (name, direction, message type, default topic) are what the graph is
//! checked against and what `reflex roles` prints. In the node process the same function
//! opens the ports, each on its default topic or on the one the graph's `remap` binds it
//! to. The topics a role uses are therefore never written down a second time.

use std::collections::BTreeMap;
use std::rc::Rc;

use iceoryx2::port::listener::Listener;
use iceoryx2::prelude::*;
use reflex_message::{Message, MessageType};
use serde::{Deserialize, Serialize};

use crate::node::NodeError;
use crate::topic::{
    SequenceAccounting, Topic, TopicError, TopicPublisher, TopicSpec, TopicSubscriber, io_err,
};

/// Which way a port carries samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Direction {
    /// The role subscribes.
    Input,
    /// The role publishes.
    Output,
}

/// A port as the graph checker and the docs see it (and as an `exec` node describes its
/// own, in JSON).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PortDecl {
    /// The port's name, what `remap` keys are.
    pub name: String,
    /// Input or output.
    pub direction: Direction,
    /// The limits of the topic it binds to unless remapped (its name included); a remapped
    /// topic outside the catalogue takes these.
    pub spec: TopicSpec,
    /// The message type.
    pub message: MessageType,
    /// What the port is for.
    pub doc: String,
}

impl PortDecl {
    /// The topic it binds to unless remapped.
    pub fn default_topic(&self) -> &str {
        self.spec.name
    }

    /// The message type's name.
    pub fn type_name(&self) -> &str {
        &self.message.type_name
    }
}

/// What the framework keeps of each opened port: its statistics, and for an input the
/// listener that wakes the node.
enum PortStats {
    Input(String, Rc<core::cell::RefCell<SequenceAccounting>>),
    Output(String, Rc<core::cell::Cell<u64>>),
}

/// Where a [`PortSet`] opens its ports.
pub(crate) struct Opening<'a> {
    pub ipc: &'a Node<ipc::Service>,
    pub domain: &'a str,
    pub source_node: u32,
    pub incarnation: u32,
    /// Port name → topic name, from the graph's `remap`.
    pub bindings: &'a BTreeMap<String, String>,
    /// The graph's topic table: a remapped port takes its topic's limits from it.
    pub topics: &'a [crate::graph::GraphTopic],
    /// Whether inputs get event listeners: not for a node that spins on its queues
    /// ([`crate::wait`]), so its publishers have nobody to notify.
    pub listen: bool,
}

/// The ports a role declares; see the module docs.
pub struct PortSet<'a> {
    decls: Vec<PortDecl>,
    opening: Option<Opening<'a>>,
    listeners: Vec<Listener<ipc::Service>>,
    queues: Vec<Rc<dyn Queue>>,
    stats: Vec<PortStats>,
}

/// An input's sample queue, as a spinning node looks at it.
trait Queue {
    /// Whether a sample waits; an error counts as yes, so the read that follows reports it.
    fn has_samples(&self) -> bool;
}

impl<T: crate::samples::Stamped> Queue for TopicSubscriber<T> {
    fn has_samples(&self) -> bool {
        TopicSubscriber::has_samples(self).unwrap_or(true)
    }
}

impl core::fmt::Debug for PortSet<'_> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("PortSet")
            .field("ports", &self.decls.len())
            .field("open", &self.opening.is_some())
            .finish()
    }
}

/// The topic a port binds to: its default, or the graph's remap with the limits `known`
/// gives for that name (a framework topic's, the graph table's), else the default's.
pub fn bound_spec(
    default: &TopicSpec,
    remapped: Option<&str>,
    known: impl Fn(&str) -> Option<TopicSpec>,
) -> TopicSpec {
    match remapped {
        None => *default,
        Some(name) if name == default.name => *default,
        Some(name) => match crate::topics::spec(name).copied().or_else(|| known(name)) {
            Some(spec) => spec,
            // Leaked once per remapped port, for the life of the process.
            None => TopicSpec {
                name: Box::leak(name.to_string().into_boxed_str()),
                ..*default
            },
        },
    }
}

impl<'a> PortSet<'a> {
    /// A set that only records declarations.
    pub fn describe() -> Self {
        Self {
            decls: Vec::new(),
            opening: None,
            listeners: Vec::new(),
            queues: Vec::new(),
            stats: Vec::new(),
        }
    }

    pub(crate) fn opening(opening: Opening<'a>) -> Self {
        Self {
            opening: Some(opening),
            ..Self::describe()
        }
    }

    fn declare<T: Message>(
        &mut self,
        name: &'static str,
        direction: Direction,
        default: &Topic<T>,
        doc: &'static str,
    ) -> Option<(TopicSpec, &Opening<'a>)> {
        self.decls.push(PortDecl {
            name: name.to_string(),
            direction,
            spec: default.spec,
            message: T::message_type().clone(),
            doc: doc.to_string(),
        });
        let o = self.opening.as_ref()?;
        let spec = bound_spec(
            &default.spec,
            o.bindings.get(name).map(String::as_str),
            |t| o.topics.iter().find(|g| g.name == t).map(|g| g.spec),
        );
        Some((spec, o))
    }

    /// An input port `name` of messages `T`, on `default` unless remapped.
    pub fn input<T: Message>(
        &mut self,
        name: &'static str,
        default: Topic<T>,
        doc: &'static str,
    ) -> Result<Input<T>, NodeError> {
        let Some((spec, o)) = self.declare(name, Direction::Input, &default, doc) else {
            return Ok(Input { sub: None });
        };
        let topic = Topic::<T>::new(spec);
        // No listener of its own: the framework's listener on the same event service wakes
        // the node, and consumes the wake-ups before the role reads.
        let sub = TopicSubscriber::open_polled(o.ipc, o.domain, &topic, spec.subscriber_buffer)?;
        if o.listen {
            let listener = sub
                .event_service()
                .listener_builder()
                .create()
                .map_err(|e| TopicError::Open {
                    topic: spec.name.to_string(),
                    what: "listener",
                    reason: format!("{e:?}"),
                })?;
            self.listeners.push(listener);
        }
        self.stats.push(PortStats::Input(
            spec.name.to_string(),
            sub.counters_handle(),
        ));
        let sub = Rc::new(sub);
        self.queues.push(sub.clone());
        Ok(Input { sub: Some(sub) })
    }

    /// An output port `name` of messages `T`, on `default` unless remapped.
    pub fn output<T: Message>(
        &mut self,
        name: &'static str,
        default: Topic<T>,
        doc: &'static str,
    ) -> Result<Output<T>, NodeError> {
        let Some((spec, o)) = self.declare(name, Direction::Output, &default, doc) else {
            return Ok(Output { publisher: None });
        };
        let topic = Topic::<T>::new(spec);
        let publisher = TopicPublisher::open(o.ipc, o.domain, &topic, o.source_node)?
            .with_incarnation(o.incarnation);
        self.stats.push(PortStats::Output(
            spec.name.to_string(),
            publisher.published_handle(),
        ));
        Ok(Output {
            publisher: Some(publisher),
        })
    }

    /// The declarations so far.
    pub fn decls(&self) -> &[PortDecl] {
        &self.decls
    }

    /// What the framework keeps once the ports are open.
    pub(crate) fn into_opened(self) -> Opened {
        Opened {
            listeners: self.listeners,
            queues: self.queues,
            stats: self.stats,
        }
    }
}

/// The framework's side of a node's opened ports: the listeners that wake it (one per
/// input) and every port's counters.
pub(crate) struct Opened {
    listeners: Vec<Listener<ipc::Service>>,
    queues: Vec<Rc<dyn Queue>>,
    stats: Vec<PortStats>,
}

impl Opened {
    /// The listeners that wake the node.
    pub(crate) fn listeners(&self) -> &[Listener<ipc::Service>] {
        &self.listeners
    }

    /// Whether a sample waits on any input: what a spinning node looks at.
    pub(crate) fn pending(&self) -> bool {
        self.queues.iter().any(|q| q.has_samples())
    }

    /// Consumes every pending wake-up, so that a sample published after this leaves its
    /// wake-up for the next wait.
    pub(crate) fn consume_wakeups(&self) -> Result<(), TopicError> {
        for l in &self.listeners {
            l.try_wait(|_| {})
                .map_err(|e| io_err("listener", "wait", e))?;
        }
        Ok(())
    }

    /// Copies every port's counters into the node's statistics.
    pub(crate) fn record(&self, stats: &mut crate::node::NodeStats) {
        for p in &self.stats {
            match p {
                PortStats::Input(topic, c) => {
                    let c = c.borrow().counters;
                    stats.received.insert(
                        topic.clone(),
                        crate::node::ReceivedStats {
                            received: c.received,
                            gaps: c.gaps,
                        },
                    );
                }
                PortStats::Output(topic, n) => {
                    stats.published.insert(topic.clone(), n.get());
                }
            }
        }
    }
}

/// What [`Input::take`] returns: the samples in arrival order, iterated by value (`for s
/// in input.take()? { .. }`) or looked at as a slice.
pub type Taken<T> = smallvec::SmallVec<[T; 1]>;

/// An input port: the samples of its topic, read when the node wakes.
pub struct Input<T: Message> {
    sub: Option<Rc<TopicSubscriber<T>>>,
}

impl<T: Message> core::fmt::Debug for Input<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Input").field("sub", &self.sub).finish()
    }
}

impl<T: Message> Input<T> {
    /// Hands every pending sample to `on_sample`, oldest first; returns how many.
    pub fn drain(&self, on_sample: impl FnMut(&T)) -> Result<usize, TopicError> {
        match &self.sub {
            Some(s) => s.drain(on_sample),
            None => Ok(0),
        }
    }

    /// Whether a sample waits (without taking it).
    pub fn pending(&self) -> bool {
        self.sub
            .as_ref()
            .is_some_and(|s| s.has_samples().unwrap_or(true))
    }

    /// Every pending sample, oldest first. One sample (a lockstep tick's) is held inline,
    /// more on the heap: a `Vec` cost the trailer loop an allocation per input per tick,
    /// about 1.5 % of its core (`perf record`, 2026-12-18). Each sample is copied out,
    /// and the inline one moves with the result: for large messages (a scan, an image)
    /// [`Input::drain`] reads them in place.
    pub fn take(&self) -> Result<Taken<T>, TopicError> {
        let mut out = Taken::new();
        self.drain(|s| out.push(*s))?;
        Ok(out)
    }

    /// The topic it is bound to (relative name).
    pub fn topic(&self) -> &str {
        self.sub.as_ref().map_or("", |s| s.topic())
    }
}

/// An output port.
pub struct Output<T: Message> {
    publisher: Option<TopicPublisher<T>>,
}

impl<T: Message> core::fmt::Debug for Output<T> {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("Output")
            .field("publisher", &self.publisher)
            .finish()
    }
}

impl<T: Message> Output<T> {
    /// Publishes `value` for `tick` (the header is filled in) and wakes the subscribers.
    pub fn publish(&mut self, tick: u64, value: T) -> Result<(), TopicError> {
        match &mut self.publisher {
            Some(p) => p.publish(tick, value).map(|_| ()),
            None => Ok(()),
        }
    }

    /// Publishes `value` with its header as it is (replay of a recording).
    pub fn publish_recorded(&mut self, value: T) -> Result<(), TopicError> {
        match &mut self.publisher {
            Some(p) => p.publish_recorded(value),
            None => Ok(()),
        }
    }

    /// The topic it is bound to (relative name).
    pub fn topic(&self) -> &str {
        self.publisher.as_ref().map_or("", |p| p.topic())
    }
}
