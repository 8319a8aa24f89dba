//! Learners. Each is a plain library type that runs in-process; [`hougen_node`] adapts the
//! trailer learners to a process-graph node.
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
pub mod optimizer;
pub mod output;
pub mod partition;
pub mod replay;
pub mod som;
pub mod swap_role;
pub mod td_lambda;
pub mod td_node;

pub use chaos_node::ROLE as CHAOS_LEARNER_ROLE;
pub use dqn::{DqnAgent, DqnConfig};
pub use dqn_node::{DqnVariant, ROLE as DQN_LEARNER_ROLE};
pub use hougen::{HougenConfig, HougenLearner, HougenVariant, TrailerLearner};
pub use hougen_node::ROLE as HOUGEN_LEARNER_ROLE;
pub use td_lambda::{TdAlgorithm, TdControlConfig, TdControlLearner};
pub use td_node::ROLE as TD_LEARNER_ROLE;
