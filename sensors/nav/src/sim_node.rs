//! The `nav-sim` role: runs [`NavWorld`] as the graph's clock. One tick is one action.
//!
//! The actuator path carries the discrete action as a [`NavCommand`]; the applied one is
//! read back into an action here. Neutral (the supervisor's safe command, or the bridge's
//! watchdog) holds the robot still for the tick, which costs the paper's −2.

use reflex_runtime::actuation::Actuation;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, PortSet};
use reflex_runtime::role::{ClockRole, Params, Role, RoleError, Setup};
use reflex_runtime::samples::{TrialOutcome, TrialResult};
use reflex_runtime::world::{WorldPorts, WorldState};

use crate::state::{NavCommand, NavState};
use crate::world::{NavConfig, NavOutcome, NavWorld};

impl Params for NavConfig {
    fn validate(&self) -> Result<(), String> {
        self.resolve_obstacles()
            .map(|_| ())
            .map_err(|e| e.to_string())
    }
}

/// `applied_action` when the robot was held still.
pub const HELD: u32 = 3;

/// The nav-sim node.
#[derive(Debug)]
pub struct NavSim {
    world: NavWorld,
    successes: u32,
    budget: Option<u32>,
    last_reward: f64,
    episode_return: f64,
    last_action: u32,
    outcome: NavOutcome,
}

fn trial_outcome(o: NavOutcome) -> TrialOutcome {
    match o {
        NavOutcome::Running => TrialOutcome::Running,
        NavOutcome::Goal => TrialOutcome::Success,
        NavOutcome::Collision => TrialOutcome::Failure,
        NavOutcome::Timeout => TrialOutcome::Timeout,
    }
}

impl NavSim {
    fn sample(&self) -> NavState {
        let o = self.world.observe();
        let (x, y, heading) = self.world.pose();
        let target = self.world.config().target;
        NavState {
            episode: self.world.episode(),
            step: self.world.steps(),
            outcome: trial_outcome(self.outcome).code(),
            state: o.state as u32,
            applied_action: self.last_action,
            obstacle_seen: u32::from(o.d_obs.is_some()),
            x_mm: x,
            y_mm: y,
            heading_deg: heading,
            target,
            d_tar_mm: o.d_tar,
            theta_tar_deg: o.theta_tar,
            d_obs_mm: o.d_obs.unwrap_or(0.0),
            theta_obs_deg: o.theta_obs.unwrap_or(0.0),
            reward: self.last_reward,
            episode_return: self.episode_return,
            ..NavState::default()
        }
    }

    fn new_episode(&mut self) {
        self.world.reset();
        self.last_reward = 0.0;
        self.episode_return = 0.0;
        self.last_action = HELD;
        self.outcome = NavOutcome::Running;
    }
}

impl Role for NavSim {
    const NAME: &'static str = "nav-sim";
    const SUMMARY: &'static str =
        "navigation among obstacles (the navigation paper's simulator); the graph's clock";
    type Params = NavConfig;
    type Ports = WorldPorts<NavState>;

    fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError> {
        WorldPorts::declare(p, NavState::TOPIC)
    }

    fn new(config: NavConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        Ok(Self {
            world: NavWorld::new(config, setup.seed())?,
            successes: 0,
            budget: setup.trials(),
            last_reward: 0.0,
            episode_return: 0.0,
            last_action: HELD,
            outcome: NavOutcome::Running,
        })
    }
}

impl ClockRole for NavSim {
    type Actuation = NavCommand;

    fn actuation(p: &Self::Ports) -> &Input<NavCommand> {
        &p.applied
    }

    fn start(&mut self) {
        self.new_episode();
    }

    fn publish(&mut self, p: &mut Self::Ports, tick: u64) -> Result<u64, RoleError> {
        p.state.publish(tick, self.sample())?;
        if self.outcome.is_over() {
            if self.outcome == NavOutcome::Goal {
                self.successes += 1;
            }
            p.trials.publish(
                tick,
                TrialResult {
                    trial: self.world.episode(),
                    outcome: trial_outcome(self.outcome).code(),
                    ticks: self.world.steps() + 1,
                    successes: self.successes,
                    ..TrialResult::default()
                },
            )?;
        }
        Ok(tick)
    }

    fn budget_spent(&self) -> bool {
        self.outcome.is_over() && self.budget.is_some_and(|b| self.world.episode() >= b)
    }

    fn advance(&mut self, applied: Option<&NavCommand>) {
        if self.outcome.is_over() {
            self.new_episode();
            return;
        }
        // Whoever published it, the robot gets a command it can take.
        let applied = applied.map(Actuation::within_limits);
        let step = match applied.as_ref().and_then(NavCommand::action) {
            Some(action) => {
                self.last_action = action as u32;
                self.world.step(action)
            }
            None => {
                self.last_action = HELD;
                self.world.hold()
            }
        };
        self.last_reward = step.reward;
        self.episode_return += step.reward;
        self.outcome = step.outcome;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::world::NavAction;

    #[test]
    fn actions_survive_the_actuator_path() {
        for action in [NavAction::Forward, NavAction::Left, NavAction::Right] {
            let applied = reflex_actuators::bridge::apply(&NavCommand::of(action));
            assert_eq!(applied.action(), Some(action));
        }
        assert_eq!(NavCommand::default().action(), None);
    }
}
