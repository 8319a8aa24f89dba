//! The `turtlebot-sim` role: runs a [`TurtleWorld`] stage as the graph's clock. One tick is one 0.2 s agent step.
//!
//! The actuator path carries a differential drive's two velocities, a [`TurtleCommand`].
//! A learner asks for the ROBOTIS constant 0.15 m/s (the state's `linear_speed`) and the
//! action's yaw rate; the supervisor's proximity rule takes the forward speed away, and
//! the robot turns on the spot. Neutral holds the robot still for the step.
//!
//! Every goal attempt is a trial on `world/trials`: it ends with the goal (success), a
//! collision (failure) or the episode's step limit (timeout).

use reflex_runtime::actuation::Actuation;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, PortSet};
use reflex_runtime::role::{ClockRole, Params, Role, RoleError, Setup};
use reflex_runtime::world::{WorldPorts, WorldState};

use crate::state::{TurtleCommand, TurtleState};
use crate::world::{TrialTally, TurtleConfig, TurtleEpisodes, TurtleWorld};

impl Params for TurtleConfig {
    fn validate(&self) -> Result<(), String> {
        TurtleConfig::validate(self).map_err(|e| e.to_string())
    }
}

/// The turtlebot-sim node.
#[derive(Debug)]
pub struct TurtleSim {
    run: TurtleEpisodes,
    budget: Option<u32>,
    tally: TrialTally,
    sample: Box<TurtleState>,
}

impl Role for TurtleSim {
    const NAME: &'static str = "turtlebot-sim";
    const SUMMARY: &'static str = "the TurtleBot3 machine-learning stages 1-4 (24-beam LiDAR, differential drive); the graph's clock";
    type Params = TurtleConfig;
    type Ports = WorldPorts<TurtleState>;

    fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError> {
        WorldPorts::declare(p, TurtleState::TOPIC)
    }

    fn new(config: TurtleConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        Ok(Self {
            run: TurtleEpisodes::new(TurtleWorld::new(config, setup.seed())?),
            budget: setup.trials(),
            tally: TrialTally::default(),
            sample: Box::default(),
        })
    }
}

impl ClockRole for TurtleSim {
    type Actuation = TurtleCommand;

    fn actuation(p: &Self::Ports) -> &Input<TurtleCommand> {
        &p.applied
    }

    fn start(&mut self) {
        // The world was built at its first episode's start.
    }

    fn publish(&mut self, p: &mut Self::Ports, tick: u64) -> Result<u64, RoleError> {
        self.run.state(&mut self.sample);
        p.state.publish(tick, *self.sample)?;
        if let Some(ended) = self.run.ended_trial() {
            p.trials.publish(tick, self.tally.count(&ended))?;
        }
        Ok(tick)
    }

    fn budget_spent(&self) -> bool {
        self.run.ended_trial().is_some() && self.budget.is_some_and(|b| self.tally.done >= b)
    }

    fn advance(&mut self, applied: Option<&TurtleCommand>) {
        // Whoever published it, the robot gets a command it can take.
        self.run.advance(
            applied
                .map(Actuation::within_limits)
                .map(|a| (a.linear_velocity, a.angular_velocity)),
        );
    }
}
