//! The framework's topics: name, sample type, publisher and limits. A world's state stream
//! and a learner's status stream are declared in their own crates, on the same pattern.
//!
//! | topic | type | publisher | subscribers | rate |
//! |---|---|---|---|---|
//! | `graph/control` | [`GraphControl`] | launcher | every node | once per run |
//! | `graph/status` | [`NodeStatus`] | every node | launcher | on lifecycle changes |
//! | `world/trials` | [`TrialResult`] | world simulation | launcher | once per trial |
//! | `learner/command` | the world's command | learner | supervisor | every tick |
//! | `actuator/command` | the world's command | safety supervisor (only) | actuator bridge | every tick |
//! | `actuator/applied` | the world's command | actuator bridge | world simulation | every tick |
//! | `safety/events` | [`SafetyEvent`] | supervisor, bridge | recorder, tools | per intervention |
//! | `safety/estop` | [`EStop`] | operators (`reflex estop`) | supervisor | on demand |
//! | `recorder/progress` | [`RecorderProgress`] | recorder | lockstep clock | per recorder poll |
//!
//! The actuation path's three topics carry each world's own command type, so they are
//! declared with it, in [`crate::actuation`].
//!
//! The iceoryx2 service name is `reflex/<domain>/<topic>`; the domain defaults to the graph
//! name.

use crate::actuation;
use crate::samples::{EStop, GraphControl, NodeStatus, RecorderProgress, SafetyEvent, TrialResult};
use crate::topic::{Topic, TopicEntry, TopicSpec};

/// Processes that may open one topic: the four nodes, the launcher, a recorder and tools.
pub const MAX_NODES: usize = 16;

/// Launcher → nodes: start, hand-over checkpoints and learner authority. One publisher,
/// so a second launcher in the same domain is refused. History 1 lets a restarted node see
/// that the graph has started. Not lossless: the launcher must never block on a node that
/// does not read (every node is subscribed before `Start`, and the few commands of a swap
/// fit the buffer of a node that reads once per tick).
pub const GRAPH_CONTROL: Topic<GraphControl> = Topic::new(TopicSpec {
    name: "graph/control",
    max_publishers: 1,
    max_subscribers: 16,
    subscriber_buffer: 16,
    history: 1,
    lossless: false,
    max_nodes: MAX_NODES,
});

/// Nodes → launcher: ready / done reports. Lossless: a lost `Ready` would stall start-up.
pub const GRAPH_STATUS: Topic<NodeStatus> = Topic::new(TopicSpec {
    name: "graph/status",
    max_publishers: 16,
    max_subscribers: 4,
    subscriber_buffer: 64,
    history: 0,
    lossless: true,
    max_nodes: MAX_NODES,
});

/// World simulation → launcher: one result per finished trial. Lossless, since the run's
/// per-trial outcomes are built from it.
pub const WORLD_TRIALS: Topic<TrialResult> = Topic::new(TopicSpec {
    name: "world/trials",
    max_publishers: 1,
    max_subscribers: 8,
    subscriber_buffer: 1024,
    history: 0,
    lossless: true,
    max_nodes: MAX_NODES,
});

/// Per-tick control streams share these limits: one tick in flight in lockstep, a few in
/// realtime; lossy, because a control loop wants the newest sample, not a queue.
pub const CONTROL_BUFFER: usize = 16;

/// A per-tick control stream named `name` with `max_publishers` publishers: lossy, with
/// the [`CONTROL_BUFFER`]; what a world's state stream is (one publisher).
pub const fn control_stream(name: &'static str, max_publishers: usize) -> TopicSpec {
    TopicSpec {
        name,
        max_publishers,
        max_subscribers: 8,
        subscriber_buffer: CONTROL_BUFFER,
        history: 0,
        lossless: false,
        max_nodes: MAX_NODES,
    }
}

/// Supervisor and bridge → recorder and tools: every intervention. At most one per rule per
/// tick, so the buffer rides out a flood from a broken learner; lossy, so no reader can
/// hold up the safety layer.
pub const SAFETY_EVENTS: Topic<SafetyEvent> = Topic::new(TopicSpec {
    name: "safety/events",
    max_publishers: 2,
    max_subscribers: 8,
    subscriber_buffer: 256,
    history: 0,
    lossless: false,
    max_nodes: MAX_NODES,
});

/// Operators → supervisor: engage or release the e-stop. History 1, so a supervisor that
/// (re)starts sees the latched state; lossless, so an e-stop is never dropped.
pub const SAFETY_ESTOP: Topic<EStop> = Topic::new(TopicSpec {
    name: "safety/estop",
    max_publishers: 4,
    max_subscribers: 8,
    subscriber_buffer: 8,
    history: 1,
    lossless: true,
    max_nodes: MAX_NODES,
});

/// Recorder → lockstep clock: how far the recorder has drained. History 1, so a clock that
/// (re)starts sees where the recorder is; lossy, since only the newest value matters, and
/// two publishers, for a restarted recorder overlapping the old one.
pub const RECORDER_PROGRESS: Topic<RecorderProgress> = Topic::new(TopicSpec {
    name: "recorder/progress",
    max_publishers: 2,
    max_subscribers: 4,
    subscriber_buffer: 4,
    history: 1,
    lossless: false,
    max_nodes: MAX_NODES,
});

/// The framework's own topics: the launcher's, the actuation path's and the safety
/// layer's. A world's and a learner's topics are declared by their crates and reach the
/// catalogue through the roles' ports ([`crate::catalogue`]).
pub const FRAMEWORK: &[TopicEntry] = &[
    GRAPH_CONTROL.entry(),
    GRAPH_STATUS.entry(),
    WORLD_TRIALS.entry(),
    SAFETY_EVENTS.entry(),
    SAFETY_ESTOP.entry(),
    RECORDER_PROGRESS.entry(),
];

/// The actuation path's topics, whose type is the world's.
pub static ACTUATION: [TopicSpec; 3] = [
    actuation::LEARNER_COMMAND,
    actuation::ACTUATOR_COMMAND,
    actuation::ACTUATOR_APPLIED,
];

/// Looks a framework topic (typed or the actuation path's) up by its relative name.
pub fn spec(name: &str) -> Option<&'static TopicSpec> {
    entry(name)
        .map(|e| &e.spec)
        .or_else(|| ACTUATION.iter().find(|s| s.name == name))
}

/// Looks a topic and its sample type up by its relative name.
pub fn entry(name: &str) -> Option<&'static TopicEntry> {
    FRAMEWORK.iter().find(|e| e.spec.name == name)
}

/// Every distinct message type of the catalogue's topics, in catalogue order.
pub fn message_types() -> Vec<&'static reflex_message::MessageType> {
    let mut out: Vec<&'static reflex_message::MessageType> = Vec::new();
    for e in FRAMEWORK {
        let t = e.message_type();
        if !out.iter().any(|o| o.type_name == t.type_name) {
            out.push(t);
        }
    }
    out
}

/// Topics the launcher itself publishes.
pub const LAUNCHER_PUBLISHES: &[&str] = &["graph/control"];
/// Topics operators' tools publish into a running graph (`reflex estop`); a node may
/// subscribe to them although no node publishes them.
pub const OPERATOR_PUBLISHES: &[&str] = &["safety/estop"];
/// Topics the launcher itself subscribes to.
pub const LAUNCHER_SUBSCRIBES: &[&str] = &["graph/status", "world/trials"];

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_message::cdr;

    #[test]
    fn every_type_encodes_the_same_directly_and_through_the_cdr_crate() {
        for ty in message_types() {
            let b = ty.example_bytes();
            let direct = cdr::encode(ty, &b).unwrap();
            assert_eq!(
                direct,
                cdr::encode_with_serde(ty, &b).unwrap(),
                "{}",
                ty.type_name
            );
            assert_eq!(cdr::decode(ty, &direct).unwrap(), b, "{}", ty.type_name);
        }
    }
}
