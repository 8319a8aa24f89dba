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

    /// Whether a received sample can be acted on: its codes known, its counts within
    /// their arrays, its numbers finite where they must be. A sample of the right size can
    /// still hold anything (a buggy or foreign publisher); roles take their states through
    /// [`Checked::of`], which answers the ones this refuses safely.
    ///
    /// Every field a consumer computes with must be checked here: a state this passes
    /// must not be able to poison what a learner learns (`tests/fuzz/samples.rs`).
    fn check(&self) -> Result<(), String> {
        Ok(())
    }
}

/// The largest magnitude [`plausible`] lets through. No quantity a world reports
/// (millimetres, radians, rewards) comes near it; beyond it, a learner's sums over such
/// values (returns, squared distances, a network's activations in `f32`) overflow.
pub const MAX_MAGNITUDE: f64 = 1e9;

/// Whether `v` is finite and no larger than [`MAX_MAGNITUDE`]: the test of [`plausible`],
/// for a check that names the field only once it has found one that fails.
pub fn is_plausible(v: f64) -> bool {
    v.is_finite() && v.abs() <= MAX_MAGNITUDE
}

/// Finite and no larger than [`MAX_MAGNITUDE`], or the error naming `field`: a helper
/// for [`WorldState::check`].
pub fn plausible(field: &str, v: f64) -> Result<(), String> {
    if is_plausible(v) {
        Ok(())
    } else {
        Err(format!("{field} is {v}"))
    }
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

/// A received state, checked ([`WorldState::check`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Checked<S> {
    /// It can be acted on.
    Sane(S),
    /// It cannot; the role answers its tick safely.
    Insane(S),
}

impl<S: WorldState> Checked<S> {
    /// Checks `s`: a state the role cannot act on is counted in the node's
    /// `insane_inputs` counter, and the first of the run is described in its log. The role
    /// answers those (a learner with the world's neutral command, the supervisor with the
    /// safe one) and keeps running. One state at a time, so that a wake-up's states need
    /// no second collection.
    pub fn of(s: S, cx: &mut crate::role::Cx) -> Self {
        match s.check() {
            Ok(()) => Checked::Sane(s),
            Err(why) => {
                count_insane(&s, &why, cx);
                Checked::Insane(s)
            }
        }
    }
}

/// Counts `s` in the node's `insane_inputs`, and describes the run's first in its log:
/// for a state [`WorldState::check`] passes that a role still cannot act on (a learner's
/// network meeting a scan of another width mid-run).
pub fn count_insane<S: WorldState>(s: &S, why: &str, cx: &mut crate::role::Cx) {
    if cx.add_to_counter("insane_inputs", 1) == 1 {
        crate::log_line!(
            "{}: tick {}: a {} it cannot act on ({why}); answered safely, counted in insane_inputs",
            cx.name(),
            s.header().tick,
            S::TOPIC.name()
        );
    }
}
