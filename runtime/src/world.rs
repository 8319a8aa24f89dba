//! What every world shares: its state stream and its command type ([`WorldState`], the
//! one place a world names the topic its state goes on and the command it takes) and the
//! ports of its simulation ([`WorldPorts`]): the state, the trial results, and the
//! command applied in answer to each tick. The
//! framework's clock loop ([`crate::serve::serve_clock`]) drives a world through them.
//!
//! A world itself is a crate of its own (reflex's are under `sensors/`); the supervisor,
//! the learners, the recorder and the replay are generic over its state through this
//! trait and the traits they define on top of it.

use crate::actuation::{self, Actuation};
use crate::message::Message;
use crate::node::NodeError;
use crate::ports::{Input, Output, PortSet};
use crate::samples::TrialResult;
use crate::topic::Topic;
use crate::topics;

/// A world's state sample, published every tick by its simulation.
pub trait WorldState: Message + Copy + Send + 'static {
    /// The stream it goes on unless remapped.
    const TOPIC: Topic<Self>;
    /// The command the world takes, on the actuation path's topics
    /// ([`crate::actuation`]).
    type Command: Actuation;
}

/// A world's ports, over its state type `S`.
#[derive(Debug)]
pub struct WorldPorts<S: WorldState> {
    /// The world's state, every tick.
    pub state: Output<S>,
    /// One result per finished trial.
    pub trials: Output<TrialResult>,
    /// The command the actuators applied, answering each tick.
    pub applied: Input<S::Command>,
}

impl<S: WorldState> WorldPorts<S> {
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
                actuation::applied::<S::Command>(),
                "the command applied in answer to each tick",
            )?,
        })
    }
}
