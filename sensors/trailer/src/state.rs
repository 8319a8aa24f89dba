//! The trailer world's state stream (`trailer/state`), declared once, and what the
//! framework's generic roles see of it: the supervisor's view, and the learners' task.

use reflex_actuators::supervisor::WorldView;
use reflex_actuators::supervisor_node::SupervisedState;
use reflex_learners::task::{MAX_TRIAL_INPUTS, TrialTask};
use reflex_message::{Message, SampleHeader};
use reflex_runtime::actuation::Actuation;
use reflex_runtime::samples::{Pose2, TrialOutcome};
use reflex_runtime::topic::Topic;
use reflex_runtime::topics;
use reflex_runtime::world::{WorldState, is_plausible, plausible};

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
    type Command = TrailerCommand;

    fn check(&self) -> Result<(), String> {
        if TrialOutcome::from_code(self.outcome).is_none() {
            return Err(format!("outcome code {}", self.outcome));
        }
        if !(1..=self.hitch_angles.len() as u32).contains(&self.trailer_count) {
            return Err(format!("trailer_count {}", self.trailer_count));
        }
        plausible("goal_angle", self.goal_angle)?;
        // The field is named only on failure: this runs on every tick of every reader.
        match self.hitch_angles.iter().position(|a| !is_plausible(*a)) {
            Some(i) => plausible(&format!("hitch_angles[{i}]"), self.hitch_angles[i]),
            None => Ok(()),
        }
    }
}

/// The rig's speed at full drive, m/s: what a learner's drive of ±1 asks for, and the
/// supervisor's default speed bound. It equals the world's pull-forward speed
/// ([`crate::TrailerConfig::pull_forward_speed_mps`]'s default), so backing and pulling
/// forward take the same time per metre.
pub const FULL_SPEED_MPS: f64 = 0.2;

/// The steering angle the supervisor bounds by default, degrees: Hougen's ±30°.
pub const MAX_STEERING_DEG: f64 = 30.0;

/// The rig's command for one tick: front-wheel angle and speed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message, Actuation)]
#[repr(C)]
#[message(type_name = "reflex::TrailerCommand")]
pub struct TrailerCommand {
    /// Common header; `tick` is the state tick this command answers.
    pub header: SampleHeader,
    /// Front-wheel steering angle, rad, positive to the left.
    #[control(unit = "rad", limit = MAX_STEERING_DEG.to_radians())]
    pub steering_angle: f64,
    /// Signed speed of the cab's rear axle, m/s; negative backs up.
    #[control(unit = "m/s", limit = FULL_SPEED_MPS, drive)]
    pub speed: f64,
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

    /// `u` is the wheel angle, rad; `drive` the fraction of [`FULL_SPEED_MPS`].
    fn command(&self, u: f64, drive: f64) -> TrailerCommand {
        TrailerCommand {
            steering_angle: u,
            speed: drive * FULL_SPEED_MPS,
            ..TrailerCommand::default()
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
