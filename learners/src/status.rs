//! What the learners publish about themselves, besides their commands: one status message
//! per learner family, and the self-organizing learner's input partition. Each message is
//! declared once here, with its topic.

use reflex_message::{Message, SampleHeader};
use reflex_runtime::topic::{Topic, TopicSpec};
use reflex_runtime::topics::MAX_NODES;

/// A learner's report stream: two publishers (the hot-swap's old and new learner), history
/// 1 so a late viewer sees the newest, lossy so a slow reader never holds up a learner.
const fn learner_stream(name: &'static str, subscriber_buffer: usize) -> TopicSpec {
    TopicSpec {
        name,
        max_publishers: 2,
        max_subscribers: 8,
        subscriber_buffer,
        history: 1,
        lossless: false,
        max_nodes: MAX_NODES,
    }
}

/// A tabular learner's progress, once per episode (stream `learner/td`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TdLearnerStatus")]
pub struct TdLearnerStatus {
    /// Common header.
    pub header: SampleHeader,
    /// Episodes finished.
    pub episodes: u32,
    /// Visited (non-zero) Q entries.
    pub q_entries: u32,
    /// ε now.
    pub epsilon: f64,
    /// The cumulative reward of the episode just finished.
    pub last_return: f64,
}

/// A DQN learner's progress, once per episode (stream `learner/dqn`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::DqnLearnerStatus")]
pub struct DqnLearnerStatus {
    /// Common header.
    pub header: SampleHeader,
    /// Episodes finished.
    pub episodes: u32,
    /// Transitions in the replay buffer.
    pub replay_len: u32,
    /// Gradient updates so far.
    pub updates: u64,
    /// ε now.
    pub epsilon: f64,
    /// Mean training loss over the episode (0 before training starts).
    pub loss: f64,
    /// Mean of max_a Q(s, a) over the episode's states.
    pub mean_max_q: f64,
    /// The cumulative reward of the episode just finished.
    pub last_return: f64,
    /// Steps in the episode just finished.
    pub steps: u32,
    /// Goals reached in it.
    pub goals: u32,
}

/// Most input dimensions a [`LearnerPartition`] carries.
pub const PARTITION_MAX_DIMS: usize = 3;

/// Most units per input dimension a [`LearnerPartition`] carries.
pub const PARTITION_MAX_UNITS: usize = 32;

/// A learner's input partition (stream `learner/partition`): for each input dimension, the
/// weights of its units, whose nearest-unit regions are the cells. Published when the
/// learner starts and after every trial, so a viewer can watch the partition organize.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::LearnerPartition")]
pub struct LearnerPartition {
    /// Common header; `tick` is the tick it was taken after.
    pub header: SampleHeader,
    /// Trials learned when it was taken.
    pub trial: u32,
    /// Input dimensions in use, at most [`PARTITION_MAX_DIMS`].
    pub dims: u32,
    /// Units in use per dimension, each at most [`PARTITION_MAX_UNITS`].
    pub units: [u32; PARTITION_MAX_DIMS],
    /// 1 when the partition is learned (self-organizing), 0 when fixed.
    pub learned: u32,
    /// Expected input range per dimension, lower bound (rad).
    pub min: [f64; PARTITION_MAX_DIMS],
    /// Expected input range per dimension, upper bound (rad).
    pub max: [f64; PARTITION_MAX_DIMS],
    /// Unit weights per dimension in unit order (rad); entries past `units[d]` are 0.
    pub weights: [[f64; PARTITION_MAX_UNITS]; PARTITION_MAX_DIMS],
}

/// Tabular learner → recorder: ε and the last return, once per episode.
pub const LEARNER_TD: Topic<TdLearnerStatus> = Topic::new(learner_stream("learner/td", 256));

/// DQN learner → recorder: ε, loss and Q, once per episode. Two publishers for the
/// hot-swap.
pub const LEARNER_DQN: Topic<DqnLearnerStatus> = Topic::new(learner_stream("learner/dqn", 256));

/// Learner → recorder and tools: the input partition after each trial. Two publishers for
/// the hot-swap, like `learner/command`; lossy, so a slow reader never holds up a learner.
pub const LEARNER_PARTITION: Topic<LearnerPartition> =
    Topic::new(learner_stream("learner/partition", 64));
