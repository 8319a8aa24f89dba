//! Learners. Each is a plain library type that runs in-process; [`hougen_node`] adapts the
//! trailer learner to a process-graph node.
//!
//! Hougen's trailer-backing system (see `../shared/papers/`) is built from three parts, each
//! its own module so the later variants slot in: an input partition that maps the inputs to
//! one cell ([`partition`]), per-cell eligibility traces ([`eligibility`]) and the output
//! network that learns each cell's response ([`output`]). [`hougen`] puts them together.

pub mod eligibility;
pub mod hougen;
pub mod hougen_node;
pub mod output;
pub mod partition;

pub use hougen::{HougenConfig, HougenLearner, TrailerLearner};
pub use hougen_node::ROLE as HOUGEN_LEARNER_ROLE;
