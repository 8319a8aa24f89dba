//! The spare publisher slots of the learner command topic, held by the launcher.
//!
//! `learner/command` admits one publisher more than the graph's learners, so that an
//! incoming learner can run beside the outgoing one during a hot-swap. Left open, any
//! process of the same user could take that slot and flood the supervisor's buffer with
//! commands that evict the learner's own. The launcher takes the spare slots before the
//! nodes start, gives them up only while a swap or a learner's restart needs them, and
//! takes them back once every learner is in place.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use crate::actuation::LEARNER_COMMAND;
use crate::graph::{Graph, GraphTopic};
use crate::raw_topic::RawPublisher;

/// How often the launcher tries to take back a slot that is still in use (an outgoing
/// learner that has not yet closed its port).
const RETRY: Duration = Duration::from_millis(100);

/// The spare slots: how many there are, and the publishers that hold them.
pub(super) struct SpareSlots {
    topic: Option<GraphTopic>,
    spare: usize,
    held: Vec<RawPublisher>,
    last_try: Option<Instant>,
}

impl SpareSlots {
    /// The spare slots of `graph`'s learner command topic (none if it has none).
    pub(super) fn of(graph: &Graph) -> Self {
        let topic = graph
            .topics()
            .iter()
            .find(|t| t.name == LEARNER_COMMAND.name)
            .cloned();
        let spare = topic.as_ref().map_or(0, |t| {
            t.spec.max_publishers.saturating_sub(t.publishers.len())
        });
        Self {
            topic,
            spare,
            held: Vec::new(),
            last_try: None,
        }
    }

    /// Takes every spare slot it can; the ones still in use are tried again later.
    pub(super) fn take(&mut self, ipc: &Node<ipc::Service>, domain: &str) {
        let Some(t) = &self.topic else {
            return;
        };
        if self.held.len() >= self.spare || self.last_try.is_some_and(|at| at.elapsed() < RETRY) {
            return;
        }
        self.last_try = Some(Instant::now());
        while self.held.len() < self.spare {
            match RawPublisher::open(ipc, domain, &t.spec, &t.message) {
                Ok(p) => self.held.push(p),
                Err(_) => break,
            }
        }
    }

    /// Gives the slots up, for an incoming or restarted learner.
    pub(super) fn release(&mut self) {
        self.held.clear();
        self.last_try = None;
    }
}
