//! The trailer control loop in one process: the same world, learner, supervisor and bridge
//! types the process graph runs, called in the graph's order without IPC.
//!
//! Per tick, as in the lockstep graph: the world's state goes to the learner, its proposal
//! through [`SafetySupervisor::decide`] and [`bridge::apply`], and the applied command
//! steps the world. On a trial's last tick the learner learns and the world
//! starts the next trial from its own random stream. With the graph's node seeds
//! ([`reflex_runtime::node::node_seed`]) the outcomes equal a lockstep graph run's.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use reflex_actuators::supervisor::WorldView;
use reflex_actuators::{SafetySupervisor, SupervisorConfig, bridge};
use reflex_learners::TrailerLearner;
use reflex_runtime::samples::TrialOutcome;
use reflex_trailer::state::{FULL_SPEED_MPS, TrailerCommand};
use reflex_trailer::world::{TrailerConfig, TrailerWorld};

/// One finished trial.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TrialRecord {
    /// Trial number in its run, from 1.
    pub trial: u32,
    /// How it ended.
    pub outcome: TrialOutcome,
    /// Ticks it lasted.
    pub ticks: u32,
    /// Initial goal angle, rad.
    pub start_goal_angle: f64,
    /// Initial (first) hitch angle, rad.
    pub start_hitch_angle: f64,
}

impl TrialRecord {
    /// Whether the rig reached the goal.
    pub fn success(&self) -> bool {
        self.outcome == TrialOutcome::Success
    }
}

/// World + supervisor + bridge, with the world's random stream.
#[derive(Debug, Clone)]
pub struct TrailerLoop {
    world: TrailerWorld,
    supervisor: SafetySupervisor<TrailerCommand>,
    rng: ChaCha8Rng,
    throttle: f64,
}

impl TrailerLoop {
    /// A loop over `world` whose starts come from `world_seed`, driving at `throttle`
    /// (the learner's drive, a fraction of full speed) through the default supervisor.
    pub fn new(world: TrailerConfig, world_seed: u64, throttle: f64) -> Self {
        Self {
            world: TrailerWorld::new(world),
            supervisor: SafetySupervisor::new(&SupervisorConfig::default()),
            rng: ChaCha8Rng::seed_from_u64(world_seed),
            throttle,
        }
    }

    /// The world (for drawing or inspecting the rig).
    pub fn world(&self) -> &TrailerWorld {
        &self.world
    }

    /// Starts the next trial from the world's start distribution.
    pub fn start(&mut self) {
        self.world.start_trial(&mut self.rng);
    }

    /// Runs the started trial to its end with `learner` and lets the learner learn from
    /// it. `on_tick` sees the world after every tick (for drawing trajectories).
    pub fn finish(
        &mut self,
        learner: &mut dyn TrailerLearner,
        mut on_tick: impl FnMut(&TrailerWorld),
    ) -> TrialRecord {
        let [start_goal_angle, start_hitch_angle, _] = self.world.inputs();
        let inputs_len = self.world.config().input_count();
        while !self.world.outcome().is_terminal() {
            let inputs = self.world.inputs();
            let steering = learner.act(&inputs[..inputs_len]);
            let view = WorldView {
                hitch_angles: &inputs[1..inputs_len],
                ..WorldView::default()
            };
            let approved = self.supervisor.decide(
                Some(&TrailerCommand {
                    steering_angle: steering,
                    speed: self.throttle * FULL_SPEED_MPS,
                    ..TrailerCommand::default()
                }),
                &view,
            );
            let applied = bridge::apply(&approved.command);
            self.world.step(applied.steering_angle, applied.speed);
            on_tick(&self.world);
        }
        let outcome = self.world.outcome();
        learner.end_trial(outcome);
        TrialRecord {
            trial: self.world.trial(),
            outcome,
            ticks: self.world.trial_tick() + 1,
            start_goal_angle,
            start_hitch_angle,
        }
    }

    /// Starts and finishes one trial.
    pub fn run_trial(&mut self, learner: &mut dyn TrailerLearner) -> TrialRecord {
        self.start();
        self.finish(learner, |_| {})
    }

    /// Pull-forward starts that fell back to a uniform draw so far.
    pub fn pull_forward_fallbacks(&self) -> u32 {
        self.world.pull_forward_fallbacks()
    }
}
