//! What a learner needs of a world, as traits the world implements for its state type.
//! The learner nodes are generic over them, so a learner is not tied to a world: the DQN
//! runs on any [`FeatureTask`], the tabular learners on any [`TabularTask`], Hougen's
//! learner on any [`TrialTask`]; each world registers the variants it supports.
//!
//! Every learner answers each state with one command of its world's type
//! ([`WorldState::Command`]) on `learner/command`, so the meaning of a command's fields is
//! the world's to state (see its type's docs).

use reflex_runtime::samples::TrialOutcome;
use reflex_runtime::world::WorldState;

/// An episodic world with a discrete action set, as the action-value learners see it:
/// one state per step, the reward the last action earned, and how the episode stands.
pub trait EpisodicTask: WorldState {
    /// Steps taken in this episode (0 on its first state).
    fn step(&self) -> u32;
    /// The reward the last action earned (0 on an episode's first state).
    fn reward(&self) -> f64;
    /// The episode's cumulative reward so far.
    fn episode_return(&self) -> f64;
    /// Whether this is the episode's last state.
    fn episode_over(&self) -> bool;
    /// Whether the value chain ends here: no bootstrapping past this state (a collision,
    /// say), as opposed to a time limit, after which the learner bootstraps.
    fn terminal(&self) -> bool;
    /// The number of discrete actions.
    fn actions(&self) -> usize;
    /// The command that carries out `action` (< [`EpisodicTask::actions`]).
    fn command(&self, action: usize) -> Self::Command;
}

/// An [`EpisodicTask`] with a finite state set, for tabular learners.
pub trait TabularTask: EpisodicTask {
    /// The number of discrete states.
    const STATES: usize;
    /// The number of actions (what [`EpisodicTask::actions`] returns).
    const ACTIONS: usize;
    /// This state's index, `< STATES`.
    fn index(&self) -> usize;
}

/// How a [`FeatureTask`] makes its network inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FeatureOptions {
    /// Scale the inputs to about [−1, 1].
    pub normalize: bool,
    /// Append the change of each range reading since the last step.
    pub range_deltas: bool,
    /// Pool the range readings into this many sectors, each its nearest reading, instead
    /// of every reading (the task says what goes with them); `None`: every reading.
    pub range_sectors: Option<usize>,
}

/// An [`EpisodicTask`] observed as a vector of real inputs, for function approximators.
pub trait FeatureTask: EpisodicTask {
    /// The input width for this state under `o`, before range deltas.
    fn feature_width(&self, o: FeatureOptions) -> usize;
    /// Writes the inputs under `o` (without range deltas) to `out`.
    fn features(&self, o: FeatureOptions, out: &mut Vec<f32>);
    /// The range readings whose change [`FeatureOptions::range_deltas`] appends.
    fn ranges(&self) -> &[f32] {
        &[]
    }
    /// The scale deltas are divided by when normalizing.
    fn range_scale(&self) -> f32 {
        1.0
    }
    /// Goals reached in this episode, for the learner's status.
    fn goals(&self) -> u32 {
        0
    }
    /// What a mismatch between this state and a network says about the state (its
    /// sizes), for the error that names both.
    fn shape(&self) -> String {
        String::new()
    }
}

/// Most inputs a [`TrialTask`] gives (the partition message's capacity).
pub const MAX_TRIAL_INPUTS: usize = crate::status::PARTITION_MAX_DIMS;

/// A world in trials, each ending in an outcome, whose learner maps a few real inputs to
/// one continuous control (Hougen's trailer-backing learner).
pub trait TrialTask: WorldState {
    /// The learner's inputs now, and how many of them are in use (the world's count: a
    /// second trailer adds one).
    fn inputs(&self) -> ([f64; MAX_TRIAL_INPUTS], usize);
    /// How the trial stands; `None` for a code this build does not know.
    fn outcome(&self) -> Option<TrialOutcome>;
    /// The command for the learner's control `u` at the constant drive `drive`; the
    /// neutral command is [`Default`].
    fn command(&self, u: f64, drive: f64) -> Self::Command;
    /// Why the world has the number of inputs it has, for the error when the learner's
    /// differ ("2 trailers").
    fn describe_inputs(&self) -> String;
}
