//! The trailer world's state stream (`trailer/state`), declared once, and what the
//! framework's generic roles see of it: the supervisor's view, and the learners' task.

use reflex_actuators::supervisor::WorldView;
use reflex_actuators::supervisor_node::SupervisedState;
use reflex_learners::task::{CommandedState, MAX_TRIAL_INPUTS, TrialTask};
use reflex_message::{Message, SampleHeader};
use reflex_runtime::samples::{Pose2, SteeringCommand, TrialOutcome};
use reflex_runtime::topic::Topic;
use reflex_runtime::topics;
use reflex_runtime::world::WorldState;

/// The trailer simulation's state at one tick (stream `trailer/state`).
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::TrailerState")]
pub struct TrailerState {
    /// Common header.
    pub header: SampleHeader,
    /// Trial number, starting at 1.
    pub trial: u32,
    /// Tick within the trial, starting at 0.
    pub trial_tick: u32,
    /// A [`TrialOutcome`] code; non-zero on the last tick of a trial.
    pub outcome: u32,
    /// Number of trailers (1, or 2 for the two-trailer case).
    pub trailer_count: u32,
    /// Angle from the (last) trailer's spine to the goal, rad, positive to the left.
    pub goal_angle: f64,
    /// Hitch angles, rad: `[cab–trailer 1, trailer 1–trailer 2]`; unused entries are 0.
    pub hitch_angles: [f64; 2],
    /// Cab pose: rear-axle midpoint (where the hitch sits) and heading.
    pub cab: Pose2,
    /// Trailer poses (rear bumper midpoint and heading); unused entries are zeroed.
    pub trailers: [Pose2; 2],
    /// Goal position, m.
    pub goal: [f64; 2],
}

/// Trailer simulation → learner, supervisor: the rig's state every tick.
pub const TRAILER_STATE: Topic<TrailerState> =
    Topic::new(topics::control_stream("trailer/state", 1));

impl WorldState for TrailerState {
    const TOPIC: Topic<Self> = TRAILER_STATE;
}

impl SupervisedState for TrailerState {
    fn view(&self) -> WorldView<'_> {
        let n = (self.trailer_count as usize).clamp(1, self.hitch_angles.len());
        WorldView {
            sensor_age_ms: None,
            hitch_angles: &self.hitch_angles[..n],
            nearest_obstacle_m: None,
        }
    }
}

/// The learner's command: [`SteeringCommand::steering`] is the front-wheel angle, rad.
impl CommandedState for TrailerState {
    type Command = SteeringCommand;
    const COMMAND: Topic<SteeringCommand> = topics::LEARNER_COMMAND;
}

/// Hougen's inputs: the goal angle and the hitch angles, one per trailer; the control is
/// the wheel angle.
impl TrialTask for TrailerState {
    fn inputs(&self) -> ([f64; MAX_TRIAL_INPUTS], usize) {
        let n = 1 + (self.trailer_count as usize).clamp(1, self.hitch_angles.len());
        (
            [self.goal_angle, self.hitch_angles[0], self.hitch_angles[1]],
            n,
        )
    }

    fn outcome(&self) -> Option<TrialOutcome> {
        TrialOutcome::from_code(self.outcome)
    }

    fn command(&self, u: f64, drive: f64) -> SteeringCommand {
        SteeringCommand {
            steering: u,
            throttle: drive,
            ..SteeringCommand::default()
        }
    }

    fn describe_inputs(&self) -> String {
        format!("{} trailer(s)", self.trailer_count)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_message::ZeroCopySend;

    #[test]
    fn the_layout_and_type_name_are_fixed() {
        // Part of the cross-language contract; a change here is breaking.
        assert_eq!(
            core::mem::size_of::<TrailerState>(),
            32 + 16 + 8 + 16 + 24 + 48 + 16
        );
        assert_eq!(core::mem::align_of::<TrailerState>(), 8);
        // SAFETY: reading the name is harmless.
        assert_eq!(
            unsafe { <TrailerState as ZeroCopySend>::type_name() },
            "reflex::TrailerState"
        );
    }
}
