//! The navigation world's state stream (`nav/state`), declared once, and what the
//! framework's generic roles see of it: the supervisor's view, and the tabular learners'
//! task.

use reflex_actuators::supervisor::WorldView;
use reflex_actuators::supervisor_node::SupervisedState;
use reflex_learners::task::{EpisodicTask, TabularTask};
use reflex_message::{Message, SampleHeader};
use reflex_runtime::actuation::Actuation;
use reflex_runtime::samples::TrialOutcome;
use reflex_runtime::topic::Topic;
use reflex_runtime::topics;
use reflex_runtime::world::{WorldState, plausible};

use crate::world::{NAV_STATES, NavAction};

/// The navigation robot's command for one step: one of the paper's three actions, as two
/// controls. Forward wins when both are set; neither (the safe command) holds the robot
/// still for the step.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message, Actuation)]
#[repr(C)]
#[message(type_name = "reflex::NavCommand")]
pub struct NavCommand {
    /// Common header; `tick` is the state tick this command answers.
    pub header: SampleHeader,
    /// Above 0: step ahead by the world's `step_mm`.
    #[control(unit = "1", limit = 1.0, drive)]
    pub forward: f64,
    /// Above 0: turn left (counter-clockwise) by the world's `turn_deg`; below 0: right.
    #[control(unit = "1", limit = 1.0)]
    pub turn: f64,
}

impl NavCommand {
    /// The command for `action`.
    pub fn of(action: NavAction) -> Self {
        let (forward, turn) = match action {
            NavAction::Forward => (1.0, 0.0),
            NavAction::Left => (0.0, 1.0),
            NavAction::Right => (0.0, -1.0),
        };
        Self {
            forward,
            turn,
            ..Self::default()
        }
    }

    /// The action this command stands for; `None` for neutral (hold still).
    pub fn action(&self) -> Option<NavAction> {
        if self.forward > 0.0 {
            Some(NavAction::Forward)
        } else if self.turn > 0.0 {
            Some(NavAction::Left)
        } else if self.turn < 0.0 {
            Some(NavAction::Right)
        } else {
            None
        }
    }
}

/// The navigation world's state at one tick (stream `nav/state`): the robot, the target,
/// the nearest obstacle in the sensing cone, the paper's discrete state, and what the last
/// action earned. Units: mm and degrees, as in the navigation paper.
#[derive(Debug, Clone, Copy, Default, PartialEq, Message)]
#[repr(C)]
#[message(type_name = "reflex::NavState")]
pub struct NavState {
    /// Common header.
    pub header: SampleHeader,
    /// Episode number, starting at 1.
    pub episode: u32,
    /// Actions taken in this episode (0 on its first tick).
    pub step: u32,
    /// A [`TrialOutcome`] code; non-zero on the last tick of an episode.
    pub outcome: u32,
    /// The discrete state, 0..81.
    pub state: u32,
    /// The action applied to reach this tick (0 forward, 1 left, 2 right, 3 none: the
    /// safe command held the robot still); 3 on an episode's first tick.
    pub applied_action: u32,
    /// 1 when an obstacle is within the sensing cone (then `d_obs_mm`, `theta_obs_deg` hold).
    pub obstacle_seen: u32,
    /// Robot position x, mm.
    pub x_mm: f64,
    /// Robot position y, mm.
    pub y_mm: f64,
    /// Robot heading, degrees counter-clockwise from +x.
    pub heading_deg: f64,
    /// Target position, mm.
    pub target: [f64; 2],
    /// Distance to the target, mm.
    pub d_tar_mm: f64,
    /// Bearing of the target from the heading, degrees, positive to the left.
    pub theta_tar_deg: f64,
    /// Gap to the nearest obstacle in the cone, mm.
    pub d_obs_mm: f64,
    /// Bearing of that obstacle, degrees.
    pub theta_obs_deg: f64,
    /// The reward the last action earned (0 on an episode's first tick).
    pub reward: f64,
    /// The episode's cumulative reward so far.
    pub episode_return: f64,
}

/// Navigation simulation → learner, supervisor: the robot's state every tick.
pub const NAV_STATE: Topic<NavState> = Topic::new(topics::control_stream("nav/state", 1));

impl WorldState for NavState {
    const TOPIC: Topic<Self> = NAV_STATE;
    type Command = NavCommand;

    fn check(&self) -> Result<(), String> {
        if TrialOutcome::from_code(self.outcome).is_none() {
            return Err(format!("outcome code {}", self.outcome));
        }
        if self.state as usize >= NAV_STATES {
            return Err(format!("state {} of {NAV_STATES}", self.state));
        }
        if self.applied_action as usize > NavAction::COUNT {
            return Err(format!("applied_action {}", self.applied_action));
        }
        for (field, v) in [
            ("x_mm", self.x_mm),
            ("y_mm", self.y_mm),
            ("heading_deg", self.heading_deg),
            ("target[0]", self.target[0]),
            ("target[1]", self.target[1]),
            ("d_tar_mm", self.d_tar_mm),
            ("theta_tar_deg", self.theta_tar_deg),
            ("d_obs_mm", self.d_obs_mm),
            ("theta_obs_deg", self.theta_obs_deg),
            ("reward", self.reward),
            ("episode_return", self.episode_return),
        ] {
            plausible(field, v)?;
        }
        Ok(())
    }
}

impl SupervisedState for NavState {
    fn view(&self) -> WorldView<'_> {
        WorldView {
            sensor_age_ms: None,
            hitch_angles: &[],
            nearest_obstacle_m: (self.obstacle_seen != 0).then_some(self.d_obs_mm / 1000.0),
        }
    }
}

impl EpisodicTask for NavState {
    fn step(&self) -> u32 {
        self.step
    }
    fn reward(&self) -> f64 {
        self.reward
    }
    fn episode_return(&self) -> f64 {
        self.episode_return
    }
    fn episode_over(&self) -> bool {
        TrialOutcome::from_code(self.outcome).is_some_and(TrialOutcome::is_terminal)
    }
    /// Goal and collision end the value chain; after the step limit the learner
    /// bootstraps from where the robot stopped.
    fn terminal(&self) -> bool {
        matches!(
            TrialOutcome::from_code(self.outcome),
            Some(TrialOutcome::Success | TrialOutcome::Failure)
        )
    }
    fn actions(&self) -> usize {
        NavAction::COUNT
    }
    fn command(&self, action: usize) -> NavCommand {
        NavCommand::of(NavAction::from_index(action).unwrap_or(NavAction::Forward))
    }
}

/// The paper's 3⁴ discrete states.
impl TabularTask for NavState {
    const STATES: usize = NAV_STATES;
    const ACTIONS: usize = NavAction::COUNT;
    fn index(&self) -> usize {
        self.state as usize
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_nan_reward_or_an_unknown_code_is_refused() {
        let s = NavState {
            state: 17,
            d_tar_mm: 9000.0,
            ..NavState::default()
        };
        assert_eq!(s.check(), Ok(()));
        // What the fuzz target found: a NaN reward went into Sarsa(λ)'s table.
        let mut nan = s;
        nan.reward = f64::NAN;
        assert!(nan.check().unwrap_err().contains("reward"));
        let mut far = s;
        far.d_obs_mm = 1e300;
        assert!(far.check().unwrap_err().contains("d_obs_mm"));
        let mut state = s;
        state.state = NAV_STATES as u32;
        assert!(state.check().unwrap_err().contains("state"));
        let mut outcome = s;
        outcome.outcome = 9;
        assert!(outcome.check().unwrap_err().contains("outcome"));
    }
}
