//! The `turtlebot-sim` role: runs a [`TurtleWorld`] stage as the graph's clock, through the
//! shared [`world_clock`](crate::world_clock) loop. One tick is one 0.2 s agent step.
//!
//! The actuator path carries a differential drive's two velocities: the bridge's applied
//! `speed` is the forward speed, m/s, and its `steering` the yaw rate, rad/s. A learner
//! asks for the ROBOTIS constant 0.15 m/s with throttle 1 (the graph's bridge has
//! `max_speed_mps = 0.15`) and puts the action's yaw rate in `steering`; the supervisor's
//! proximity rule takes the throttle away, and the robot turns on the spot. Neutral holds
//! the robot still for the step.
//!
//! Every goal attempt is a trial on `world/trials`: it ends with the goal (success), a
//! collision (failure) or the episode's step limit (timeout).

use reflex_runtime::node::NodeContext;
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{AppliedActuation, TrialResult, TurtleState};
use reflex_runtime::topic::TopicPublisher;
use reflex_runtime::topics;

use crate::turtlebot::{TurtleConfig, TurtleEpisodes, TurtleOutcome, TurtleWorld};
use crate::world_clock::{ClockedWorld, run_clock};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "turtlebot-sim",
    summary: "the TurtleBot3 machine-learning stages 1-4 (24-beam LiDAR, differential drive); the graph's clock",
    publishes: &["turtlebot/state", "world/trials", "graph/status"],
    subscribes: &["actuator/applied", "graph/control"],
    clock: true,
    background: false,
    validate_params,
    run,
};

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let cfg: TurtleConfig = parse_params(params)?;
    cfg.validate().map_err(|e| e.to_string())
}

struct Sim {
    run: TurtleEpisodes,
    state: TopicPublisher<TurtleState>,
    trials: TopicPublisher<TrialResult>,
    budget: Option<u32>,
    trials_done: u32,
    successes: u32,
    sample: Box<TurtleState>,
}

impl ClockedWorld for Sim {
    fn start(&mut self) {
        // The world was built at its first episode's start.
    }

    fn publish(&mut self, ctx: &mut NodeContext, tick: u64) -> RoleResult {
        self.run.state(&mut self.sample);
        self.state.publish(tick, *self.sample)?;
        ctx.tick(tick);
        if let Some(ended) = self.run.ended_trial() {
            self.trials_done += 1;
            if ended.outcome == TurtleOutcome::Goal {
                self.successes += 1;
            }
            self.trials.publish(
                tick,
                TrialResult {
                    trial: ended.trial,
                    outcome: ended.outcome.as_trial().code(),
                    ticks: ended.steps,
                    successes: self.successes,
                    ..TrialResult::default()
                },
            )?;
        }
        Ok(())
    }

    fn budget_spent(&self) -> bool {
        self.run.ended_trial().is_some() && self.budget.is_some_and(|b| self.trials_done >= b)
    }

    fn advance(&mut self, applied: Option<&AppliedActuation>) {
        self.run.advance(applied.map(|a| (a.speed, a.steering)));
    }

    fn record_stats(&self, ctx: &mut NodeContext) {
        ctx.stats.record_publisher(&self.state);
        ctx.stats.record_publisher(&self.trials);
    }
}

fn run(ctx: NodeContext) -> RoleResult {
    let config: TurtleConfig = ctx.params()?;
    let world = TurtleWorld::new(config, ctx.seed())?;
    let mut sim = Sim {
        run: TurtleEpisodes::new(world),
        state: ctx.publisher(&topics::TURTLEBOT_STATE)?,
        trials: ctx.publisher(&topics::WORLD_TRIALS)?,
        budget: ctx.graph.trials(),
        trials_done: 0,
        successes: 0,
        sample: Box::default(),
    };
    run_clock(ctx, &mut sim)
}
