//! The ports every world simulation has: its state stream, the trial results, and the
//! actuation that answers each tick. The framework's clock loop
//! ([`reflex_runtime::serve::serve_clock`]) drives a world through them.

use reflex_runtime::message::Message;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::samples::{AppliedActuation, TrialResult};
use reflex_runtime::topic::Topic;
use reflex_runtime::topics;

/// A world's ports, over its state type `S`.
#[derive(Debug)]
pub struct WorldPorts<S: Message> {
    /// The world's state, every tick.
    pub state: Output<S>,
    /// One result per finished trial.
    pub trials: Output<TrialResult>,
    /// What the actuators applied, answering each tick.
    pub applied: Input<AppliedActuation>,
}

impl<S: Message> WorldPorts<S> {
    /// Declares the ports, the state on `state` unless remapped.
    pub fn declare(p: &mut PortSet, state: Topic<S>) -> Result<Self, NodeError> {
        Ok(Self {
            state: p.output("state", state, "the world's state every tick")?,
            trials: p.output(
                "trials",
                topics::WORLD_TRIALS,
                "one result per finished trial",
            )?,
            applied: p.input(
                "applied",
                topics::ACTUATOR_APPLIED,
                "the actuation answering each tick",
            )?,
        })
    }
}
