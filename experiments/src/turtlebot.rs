//! The TurtleBot3 DQN loop in one process: the same world, learner, supervisor and bridge
//! types the `turtlebot-stage*` graphs run, called in the graph's order without IPC. Used
//! to tune and test the DQN quickly; the figures the README reports come from the graph
//! (`reflex launch turtlebot-stage1 --learner dqn`, then `reflex eval`).

use serde::Serialize;

use reflex_actuators::supervisor::WorldView;
use reflex_actuators::supervisor_node::PROXIMITY_SECTOR_DEG;
use reflex_actuators::{SafetySupervisor, SupervisorConfig, bridge};
use reflex_learners::dqn::DqnAgent;
use reflex_learners::dqn_node::{DqnLearner, DqnNodeConfig, input_width};
use reflex_learners::task::EpisodicTask;
use reflex_turtlebot::world::{TurtleConfig, TurtleEpisodes, TurtleOutcome, TurtleWorld};
use reflex_turtlebot::{TurtleCommand, TurtleState};

/// World + supervisor + bridge.
#[derive(Debug, Clone)]
pub struct TurtleLoop {
    run: TurtleEpisodes,
    supervisor: SafetySupervisor<TurtleCommand>,
    state: Box<TurtleState>,
}

/// The supervisor parameters the `turtlebot-stage*` graphs use: the burger's own velocity
/// bounds, and the proximity stop.
pub fn graph_supervisor(proximity_stop_m: Option<f64>) -> SupervisorConfig {
    SupervisorConfig {
        proximity_stop_m,
        ..SupervisorConfig::default()
    }
}

/// What a run of steps did.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize)]
pub struct LoopTally {
    /// Steps run.
    pub steps: u64,
    /// Episodes finished.
    pub episodes: u32,
    /// Goal attempts finished.
    pub trials: u32,
    /// Goals reached.
    pub goals: u32,
    /// Collisions.
    pub collisions: u32,
    /// Step limits hit.
    pub timeouts: u32,
    /// Commands the supervisor changed.
    pub interventions: u64,
}

impl LoopTally {
    /// Goals over goal attempts.
    pub fn success_rate(&self) -> f64 {
        if self.trials == 0 {
            0.0
        } else {
            f64::from(self.goals) / f64::from(self.trials)
        }
    }
}

impl TurtleLoop {
    /// A loop over a new world.
    pub fn new(
        world: TurtleConfig,
        world_seed: u64,
        supervisor: &SupervisorConfig,
    ) -> Result<Self, String> {
        let world = TurtleWorld::new(world, world_seed).map_err(|e| e.to_string())?;
        Ok(Self {
            run: TurtleEpisodes::new(world),
            supervisor: SafetySupervisor::new(supervisor),
            state: Box::default(),
        })
    }

    /// The state of this tick.
    pub fn state(&mut self) -> &TurtleState {
        self.run.state(&mut self.state);
        &self.state
    }

    /// Runs `steps` ticks (or until `trials` goal attempts end), each one asking `choose`
    /// for an action in the current state (`None`: neutral).
    pub fn run(
        &mut self,
        steps: u64,
        trials: Option<u32>,
        mut choose: impl FnMut(&TurtleState) -> Result<Option<usize>, String>,
    ) -> Result<LoopTally, String> {
        let mut tally = LoopTally::default();
        for _ in 0..steps {
            self.run.state(&mut self.state);
            let s = &*self.state;
            let action = choose(s)?;
            if let Some(t) = self.run.ended_trial() {
                tally.trials += 1;
                match t.outcome {
                    TurtleOutcome::Goal => tally.goals += 1,
                    TurtleOutcome::Collision => tally.collisions += 1,
                    TurtleOutcome::Timeout => tally.timeouts += 1,
                    TurtleOutcome::Running => {}
                }
            }
            if self.run.episode_over() {
                tally.episodes += 1;
            }
            let proposal = action.map_or_else(TurtleCommand::default, |a| s.command(a));
            let view = WorldView {
                nearest_obstacle_m: s.nearest_ahead(PROXIMITY_SECTOR_DEG.to_radians()),
                ..WorldView::default()
            };
            let d = self.supervisor.decide(Some(&proposal), &view);
            if d.interventions() != 0 {
                tally.interventions += 1;
            }
            let applied = bridge::apply(&d.command);
            tally.steps += 1;
            if trials.is_some_and(|n| tally.trials >= n) {
                break;
            }
            self.run
                .advance(Some((applied.linear_velocity, applied.angular_velocity)));
        }
        Ok(tally)
    }
}

/// Trains a fresh DQN for `steps` environment steps, or until `trials` goal attempts have
/// ended; returns the learner and the tally.
pub fn train(
    world: &TurtleConfig,
    learner: &DqnNodeConfig,
    supervisor: &SupervisorConfig,
    seed: u64,
    steps: u64,
    trials: Option<u32>,
) -> Result<(DqnLearner<TurtleState>, LoopTally), String> {
    let mut lp = TurtleLoop::new(world.clone(), seed, supervisor)?;
    let mut dqn = fresh_learner(&mut lp, learner, seed)?;
    // The node's calls in the node's order: `prepare` as its loop makes it after each wake.
    let tally = lp.run(steps, trials, |s| {
        let action = dqn.on_state(s)?.action;
        dqn.prepare();
        Ok(action)
    })?;
    Ok((dqn, tally))
}

/// A new learning DQN sized for `lp`'s states, its weights drawn from `seed + 1`.
pub fn fresh_learner(
    lp: &mut TurtleLoop,
    learner: &DqnNodeConfig,
    seed: u64,
) -> Result<DqnLearner<TurtleState>, String> {
    let first = *lp.state();
    let agent = DqnAgent::new(
        learner.agent_config(),
        input_width(&first, learner.inputs()),
        first.action_count as usize,
        seed.wrapping_add(1),
    )
    .map_err(|e| e.to_string())?;
    Ok(DqnLearner::new(agent, learner.inputs(), true))
}

/// Runs `episodes` one-goal episodes with `choose` picking actions (as `reflex eval`).
pub fn evaluate(
    world: &TurtleConfig,
    supervisor: &SupervisorConfig,
    seed: u64,
    episodes: u32,
    choose: impl FnMut(&TurtleState) -> Result<Option<usize>, String>,
) -> Result<LoopTally, String> {
    let world = TurtleConfig {
        goals_per_episode: Some(1),
        retry_goal_after_failure: false,
        ..world.clone()
    };
    let max = u64::from(episodes) * (u64::from(world.max_steps) + 2);
    let mut lp = TurtleLoop::new(world, seed, supervisor)?;
    lp.run(max, Some(episodes), choose)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn training_is_deterministic_for_a_seed() {
        let world = TurtleConfig::default();
        let learner = DqnNodeConfig::default();
        let sup = graph_supervisor(Some(0.16));
        let (a, ta) = train(&world, &learner, &sup, 3, 6000, None).unwrap();
        let (b, tb) = train(&world, &learner, &sup, 3, 6000, None).unwrap();
        assert_eq!(ta, tb);
        assert_eq!(a.agent().network().params(), b.agent().network().params());
        let (c, _) = train(&world, &learner, &sup, 4, 6000, None).unwrap();
        assert_ne!(a.agent().network().params(), c.agent().network().params());
    }
}
