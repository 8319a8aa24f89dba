//! The `trailer-sim` role: runs [`TrailerWorld`] as the graph's clock, through the framework's clock loop.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use reflex_runtime::actuation::Actuation;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, PortSet};
use reflex_runtime::role::{ClockRole, Params, Role, RoleError, Setup};
use reflex_runtime::samples::{TrialOutcome, TrialResult};
use reflex_runtime::world::{WorldPorts, WorldState};

use crate::state::{TrailerCommand, TrailerState};
use crate::world::{TrailerConfig, TrailerWorld};

impl Params for TrailerConfig {
    fn validate(&self) -> Result<(), String> {
        TrailerConfig::validate(self).map_err(|e| e.to_string())
    }
}

/// The trailer-sim node.
#[derive(Debug)]
pub struct TrailerSim {
    world: TrailerWorld,
    rng: ChaCha8Rng,
    successes: u32,
    budget: Option<u32>,
}

impl Role for TrailerSim {
    const NAME: &'static str = "trailer-sim";
    const SUMMARY: &'static str = "cab-and-trailer backing world; the graph's clock";
    type Params = TrailerConfig;
    type Ports = WorldPorts<TrailerState>;

    fn ports(p: &mut PortSet) -> Result<Self::Ports, NodeError> {
        WorldPorts::declare(p, TrailerState::TOPIC)
    }

    fn new(config: TrailerConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        Ok(Self {
            world: TrailerWorld::new(config),
            rng: ChaCha8Rng::seed_from_u64(setup.seed()),
            successes: 0,
            budget: setup.trials(),
        })
    }
}

impl ClockRole for TrailerSim {
    type Actuation = TrailerCommand;

    fn actuation(p: &Self::Ports) -> &Input<TrailerCommand> {
        &p.applied
    }

    fn start(&mut self) {
        self.world.start_trial(&mut self.rng);
    }

    /// Publishes the state for `tick`, and the trial result if the trial just ended.
    fn publish(&mut self, p: &mut Self::Ports, tick: u64) -> Result<u64, RoleError> {
        p.state.publish(tick, self.world.to_sample())?;
        let outcome = self.world.outcome();
        if outcome.is_terminal() {
            if outcome == TrialOutcome::Success {
                self.successes += 1;
            }
            let result = TrialResult {
                trial: self.world.trial(),
                outcome: outcome.code(),
                ticks: self.world.trial_tick() + 1,
                successes: self.successes,
                ..TrialResult::default()
            };
            p.trials.publish(tick, result)?;
        }
        Ok(tick)
    }

    fn budget_spent(&self) -> bool {
        self.world.outcome().is_terminal() && self.budget.is_some_and(|b| self.world.trial() >= b)
    }

    /// Moves to the next tick: a new trial after a terminal tick, otherwise one step.
    fn advance(&mut self, applied: Option<&TrailerCommand>) {
        if self.world.outcome().is_terminal() {
            self.world.start_trial(&mut self.rng);
        } else {
            // Whoever published it, the rig gets a command it can take.
            let applied = applied.map(Actuation::within_limits);
            let (steering, speed) = applied.map_or((0.0, 0.0), |a| (a.steering_angle, a.speed));
            self.world.step(steering, speed);
        }
    }
}
