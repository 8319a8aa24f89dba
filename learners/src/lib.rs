//! Learners. Each is a plain library type that runs in-process; its `*_node` module makes
//! it a graph role, generic over what it observes and commands ([`task`]): a world crate
//! implements the task traits for its state and registers the variants it supports.
//! [`status`] holds the messages the learners publish about themselves.
//!
//! Hougen's trailer-backing family (see `../shared/papers/`) is built from parts, each its
//! own module: the input layer that maps the inputs to one cell ([`partition`]) and its
//! self-organizing update ([`som`]), per-cell eligibility traces ([`eligibility`]), and the
//! output network that learns each cell's response, individually or cooperatively
//! ([`output`]). [`hougen`] puts them together in four variants.
//!
//! The navigation paper's tabular Sarsa(λ)/Q(λ) is [`td_lambda`]. The TurtleBot3 DQN is
//! [`dqn`], over a hand-written [`mlp`], its [`optimizer`]s and a [`replay`] buffer.

pub mod chaos_node;
pub mod dqn;
pub mod dqn_node;
pub mod eligibility;
pub mod hougen;
pub mod hougen_node;
pub mod mlp;
pub mod n_step;
pub mod optimizer;
pub mod output;
pub mod partition;
pub mod replay;
pub mod som;
pub mod status;
pub mod task;
pub mod td_lambda;
pub mod td_node;

pub use chaos_node::ChaosNode;
pub use dqn::{DqnAgent, DqnConfig};
pub use dqn_node::{DqnLearner, DqnNode, DqnVariant};
pub use hougen::{HougenConfig, HougenLearner, HougenVariant, TrailerLearner};
pub use hougen_node::HougenNode;
pub use td_lambda::{TdAlgorithm, TdControlConfig, TdControlLearner};
pub use td_node::TdNode;
