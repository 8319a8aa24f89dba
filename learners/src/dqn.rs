//! Deep Q-learning (DQN) with experience replay and a target network, as the ROBOTIS
//! TurtleBot3 agent that both DQN papers trained: an MLP from the state to one Q-value per
//! action, ε-greedy acting with ε × 0.99 per episode, one gradient step on a uniformly
//! sampled batch per environment step, and Double DQN as an option.
//!
//! Loss, for a batch B of transitions (s, a, r, s', done):
//! `L = 1/|B| Σ (Q(s, a) − y)²`, `y = r + γ (1 − done) max_a' Q_target(s', a')`; with
//! `double`, `y = r + γ (1 − done) Q_target(s', argmax_a' Q(s', a'))`.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use reflex_runtime::checkpoint::Checkpointable;

use crate::mlp::{Activations, Mlp, MlpError};
use crate::n_step::NStepReturns;
use crate::optimizer::{Optimizer, OptimizerKind, PreparedStep};
use crate::replay::{Moment, ReplayBuffer};

/// The regression loss on the TD error.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum DqnLoss {
    /// Mean squared error, as ROBOTIS's Keras model (the default).
    #[default]
    Mse,
    /// Huber (δ = 1): the gradient of an error is clipped to ±1.
    Huber,
}

/// The DQN's parameters. Defaults: the and ROBOTIS's values where they agree.
/// Unknown keys are not rejected here, so that a node's params can flatten it in beside
/// their own; the `dqn-learner` role checks the keys.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default)]
pub struct DqnConfig {
    /// Double DQN targets (the online network picks a', the target network values it).
    pub double: bool,
    /// Hidden layer widths ([64, 64]).
    pub hidden: Vec<usize>,
    /// `adam` (default) or `rmsprop`.
    pub optimizer: OptimizerKind,
    /// Learning rate (2.5e-4).
    pub learning_rate: f32,
    /// Discount γ (0.99).
    pub gamma: f32,
    /// Batch size (64).
    pub batch_size: usize,
    /// Replay buffer capacity, transitions (100 000: ~22 MB for 26-wide states).
    pub replay_capacity: usize,
    /// Transitions collected before the first update (64, ROBOTIS's `train_start`).
    pub train_start: usize,
    /// Environment steps per gradient update (1).
    pub train_every: u32,
    /// Environment steps between target-network syncs (1000).
    pub target_update: u64,
    /// Initial ε (1.0).
    pub epsilon: f64,
    /// ε is multiplied by this after each episode (0.99).
    pub epsilon_decay: f64,
    /// ε never falls below this (0.05).
    pub epsilon_min: f64,
    /// `mse` (default) or `huber`.
    pub loss: DqnLoss,
    /// Clip the gradient's global L2 norm to this (unset: no clipping).
    pub grad_clip: Option<f32>,
    /// Rewards summed per stored transition before bootstrapping (1: one-step DQN, as
    /// ROBOTIS; n > 1: n-step returns).
    pub n_step: usize,
}

impl Default for DqnConfig {
    fn default() -> Self {
        Self {
            double: false,
            hidden: vec![64, 64],
            optimizer: OptimizerKind::Adam,
            learning_rate: 2.5e-4,
            gamma: 0.99,
            batch_size: 64,
            replay_capacity: 100_000,
            train_start: 64,
            train_every: 1,
            target_update: 1000,
            epsilon: 1.0,
            epsilon_decay: 0.99,
            epsilon_min: 0.05,
            loss: DqnLoss::Mse,
            grad_clip: None,
            n_step: 1,
        }
    }
}

/// Why a DQN cannot be built or restored.
#[derive(Debug, thiserror::Error)]
pub enum DqnError {
    /// A parameter out of range; the message names it.
    #[error("dqn: {0}")]
    Config(String),
    /// The network's shape.
    #[error("dqn: {0}")]
    Network(#[from] MlpError),
    /// A checkpoint for another problem size.
    #[error(
        "dqn checkpoint: a network for {found_inputs} inputs and {found_actions} actions; this world needs {inputs} and {actions}"
    )]
    Shape {
        /// Inputs in the checkpoint.
        found_inputs: usize,
        /// Actions in the checkpoint.
        found_actions: usize,
        /// Inputs needed.
        inputs: usize,
        /// Actions needed.
        actions: usize,
    },
}

impl DqnConfig {
    /// Checks ranges; the error names the field.
    pub fn validate(&self) -> Result<(), DqnError> {
        let bad = |m: String| Err(DqnError::Config(m));
        if self.hidden.is_empty() || self.hidden.iter().any(|h| *h == 0 || *h > 4096) {
            return bad(format!(
                "hidden = {:?}: one or more widths in 1..=4096",
                self.hidden
            ));
        }
        if !(self.learning_rate.is_finite() && self.learning_rate > 0.0 && self.learning_rate < 1.0)
        {
            return bad(format!(
                "learning_rate = {}: must be in (0, 1)",
                self.learning_rate
            ));
        }
        if !(self.gamma.is_finite() && (0.0..=1.0).contains(&self.gamma)) {
            return bad(format!("gamma = {}: must be in [0, 1]", self.gamma));
        }
        if !(1..=65_536).contains(&self.batch_size) {
            return bad(format!(
                "batch_size = {}: must be in 1..=65536",
                self.batch_size
            ));
        }
        if !(1..=10_000_000).contains(&self.replay_capacity) {
            return bad(format!(
                "replay_capacity = {}: must be in 1..=10000000",
                self.replay_capacity
            ));
        }
        if self.train_every == 0 {
            return bad("train_every = 0: must be at least 1".into());
        }
        if self.target_update == 0 {
            return bad("target_update = 0: must be at least 1".into());
        }
        for (name, v) in [
            ("epsilon", self.epsilon),
            ("epsilon_decay", self.epsilon_decay),
            ("epsilon_min", self.epsilon_min),
        ] {
            if !(v.is_finite() && (0.0..=1.0).contains(&v)) {
                return bad(format!("{name} = {v}: must be in [0, 1]"));
            }
        }
        if !(1..=64).contains(&self.n_step) {
            return bad(format!("n_step = {}: must be in 1..=64", self.n_step));
        }
        if let Some(c) = self.grad_clip {
            if !(c.is_finite() && c > 0.0) {
                return bad(format!("grad_clip = {c}: must be a positive number"));
            }
        }
        Ok(())
    }
}

/// What one episode of training looked like.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct EpisodeStats {
    /// Mean loss over its updates (0 if none).
    pub loss: f64,
    /// Mean of max_a Q(s, a) over the states acted in.
    pub mean_max_q: f64,
    /// Updates in it.
    pub updates: u64,
}

/// A DQN's whole state, as checkpointed: both networks, the optimizer, ε and the counters.
/// The replay buffer is not kept (a restored learner refills it).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DqnState {
    /// Its configuration.
    pub config: DqnConfig,
    /// Layer sizes, input first.
    pub sizes: Vec<usize>,
    /// The online network's parameters.
    pub online: Vec<f32>,
    /// The target network's parameters.
    pub target: Vec<f32>,
    /// The optimizer.
    pub optimizer: Optimizer,
    /// ε now.
    pub epsilon: f64,
    /// Episodes finished.
    pub episodes: u32,
    /// Environment steps observed.
    pub steps: u64,
    /// Gradient updates.
    pub updates: u64,
}

impl Checkpointable for DqnState {
    const KIND: &'static str = "dqn";
    const VERSION: u32 = 1;
    fn trials_learned(&self) -> u32 {
        self.episodes
    }
}

/// The agent.
#[derive(Debug, Clone)]
pub struct DqnAgent {
    config: DqnConfig,
    online: Mlp,
    target: Mlp,
    optimizer: Optimizer,
    replay: ReplayBuffer,
    n_step: NStepReturns,
    rng: ChaCha8Rng,
    epsilon: f64,
    episodes: u32,
    steps: u64,
    updates: u64,
    /// Updates that [`DqnAgent::prepare_update`] had computed.
    prepared_updates: u64,
    scratch: Scratch,
    episode: EpisodeAccumulator,
}

#[derive(Debug, Clone, Default)]
struct Scratch {
    /// One row's forward pass (acting).
    acts: Activations,
    batch: Batch,
    prepared: Option<PreparedUpdate>,
    d_out: Vec<f32>,
    grad: Vec<f32>,
    /// The optimizer's step along `grad`, computed ahead by [`DqnAgent::prepare_update`].
    step: PreparedStep,
}

/// A sampled batch on its way through a gradient step.
#[derive(Debug, Clone, Default)]
struct Batch {
    indices: Vec<usize>,
    states: Vec<f32>,
    nexts: Vec<f32>,
    actions: Vec<usize>,
    /// Each row's reward, discount and whether it ended its episode.
    returns: Vec<(f32, f32, bool)>,
    targets: Vec<f32>,
    /// The online network's pass over `states`, kept for the backward pass.
    acts: Activations,
    acts_next: Activations,
    acts_online_next: Activations,
}

/// The next gradient step up to the optimizer's step, taken before the transition it
/// follows is stored ([`DqnAgent::prepare_update`]); `scratch` holds its batch and gradient.
#[derive(Debug, Clone)]
struct PreparedUpdate {
    /// The random stream as the step must find it, and as the step leaves it.
    rng_before: ChaCha8Rng,
    rng_after: ChaCha8Rng,
    /// The replay buffer's push count the step must find: exactly one more transition.
    pushes: u64,
    /// The batch's loss; its gradient is in `scratch.grad`.
    loss: f64,
}

#[derive(Debug, Clone, Copy, Default)]
struct EpisodeAccumulator {
    loss_sum: f64,
    updates: u64,
    q_sum: f64,
    q_n: u64,
}

fn argmax(q: &[f32]) -> usize {
    // Ties go to the first: deterministic.
    let mut best = 0;
    for (i, v) in q.iter().enumerate() {
        if *v > q[best] {
            best = i;
        }
    }
    best
}

impl DqnAgent {
    /// A fresh agent for `inputs`-wide states and `actions` actions; weights and every
    /// random choice from `seed`.
    pub fn new(
        config: DqnConfig,
        inputs: usize,
        actions: usize,
        seed: u64,
    ) -> Result<Self, DqnError> {
        config.validate()?;
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut sizes = vec![inputs];
        sizes.extend(&config.hidden);
        sizes.push(actions);
        let online = Mlp::new(&sizes, &mut rng)?;
        let target = online.clone();
        let optimizer = Optimizer::new(
            config.optimizer,
            config.learning_rate,
            online.params().len(),
        );
        Ok(Self {
            replay: ReplayBuffer::new(inputs, config.replay_capacity),
            n_step: NStepReturns::new(config.n_step, config.gamma),
            epsilon: config.epsilon,
            config,
            online,
            target,
            optimizer,
            rng,
            episodes: 0,
            steps: 0,
            updates: 0,
            prepared_updates: 0,
            scratch: Scratch::default(),
            episode: EpisodeAccumulator::default(),
        })
    }

    /// An agent restored from a checkpoint, for `inputs` and `actions` (checked); the
    /// random stream restarts from `seed` and the episode count.
    pub fn from_state(
        state: DqnState,
        inputs: usize,
        actions: usize,
        seed: u64,
    ) -> Result<Self, DqnError> {
        state.config.validate()?;
        let (found_inputs, found_actions) = (
            state.sizes.first().copied().unwrap_or(0),
            state.sizes.last().copied().unwrap_or(0),
        );
        if (found_inputs, found_actions) != (inputs, actions) {
            return Err(DqnError::Shape {
                found_inputs,
                found_actions,
                inputs,
                actions,
            });
        }
        for (name, params) in [("online", &state.online), ("target", &state.target)] {
            if let Some(i) = params.iter().position(|v| !v.is_finite()) {
                return Err(DqnError::Config(format!(
                    "{name} network parameter {i} is {}",
                    params[i]
                )));
            }
        }
        if !(0.0..=1.0).contains(&state.epsilon) {
            return Err(DqnError::Config(format!(
                "epsilon = {}: must be in [0, 1]",
                state.epsilon
            )));
        }
        let online = Mlp::from_params(&state.sizes, state.online)?;
        let target = Mlp::from_params(&state.sizes, state.target)?;
        if !state.optimizer.fits(online.params().len()) {
            return Err(DqnError::Config(
                "optimizer state does not fit the network".into(),
            ));
        }
        Ok(Self {
            replay: ReplayBuffer::new(inputs, state.config.replay_capacity),
            n_step: NStepReturns::new(state.config.n_step, state.config.gamma),
            rng: ChaCha8Rng::seed_from_u64(seed ^ (u64::from(state.episodes) << 32)),
            epsilon: state.epsilon,
            config: state.config,
            online,
            target,
            optimizer: state.optimizer,
            episodes: state.episodes,
            steps: state.steps,
            updates: state.updates,
            prepared_updates: 0,
            scratch: Scratch::default(),
            episode: EpisodeAccumulator::default(),
        })
    }

    /// Uses `kernel` for both networks' matrix products (benchmarks compare them).
    pub fn with_kernel(mut self, kernel: crate::mlp::Gemm) -> Self {
        self.online = self.online.with_kernel(kernel);
        self.target = self.target.with_kernel(kernel);
        self
    }

    /// The checkpointable state.
    pub fn state(&self) -> DqnState {
        DqnState {
            config: self.config.clone(),
            sizes: self.online.sizes().to_vec(),
            online: self.online.params().to_vec(),
            target: self.target.params().to_vec(),
            optimizer: self.optimizer.clone(),
            epsilon: self.epsilon,
            episodes: self.episodes,
            steps: self.steps,
            updates: self.updates,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &DqnConfig {
        &self.config
    }

    /// State width.
    pub fn inputs(&self) -> usize {
        self.online.inputs()
    }

    /// Number of actions.
    pub fn actions(&self) -> usize {
        self.online.outputs()
    }

    /// The online network.
    pub fn network(&self) -> &Mlp {
        &self.online
    }

    /// ε now.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// Episodes finished.
    pub fn episodes(&self) -> u32 {
        self.episodes
    }

    /// Gradient updates so far.
    pub fn updates(&self) -> u64 {
        self.updates
    }

    /// Updates that [`DqnAgent::prepare_update`] had computed before their
    /// transition came.
    pub fn prepared_updates(&self) -> u64 {
        self.prepared_updates
    }

    /// Transitions in the replay buffer.
    pub fn replay_len(&self) -> usize {
        self.replay.len()
    }

    /// Q(state, ·) from the online network.
    pub fn q_values(&mut self, state: &[f32]) -> Vec<f32> {
        self.online.predict(state, &mut self.scratch.acts)
    }

    /// The greedy action (ties to the lowest index).
    pub fn greedy(&mut self, state: &[f32]) -> usize {
        let q = self.online.forward(state, 1, &mut self.scratch.acts);
        argmax(q)
    }

    /// An ε-greedy action; the state's max Q goes into the episode's statistics.
    pub fn act(&mut self, state: &[f32]) -> usize {
        let q = self.online.forward(state, 1, &mut self.scratch.acts);
        let best = argmax(q);
        self.episode.q_sum += f64::from(q[best]);
        self.episode.q_n += 1;
        if self.rng.random::<f64>() < self.epsilon {
            self.rng.random_range(0..self.actions())
        } else {
            best
        }
    }

    /// Stores a transition and, on the configured schedule, takes a gradient step and
    /// syncs the target network. Returns the update's loss if one was taken.
    pub fn observe(
        &mut self,
        state: &[f32],
        action: usize,
        reward: f64,
        next: &[f32],
        terminal: bool,
    ) -> Option<f64> {
        let prepared = self.scratch.prepared.take();
        let action = action.min(self.actions() - 1);
        let replay = &mut self.replay;
        self.n_step
            .push(state, action, reward as f32, next, terminal, |t| {
                replay.push(t)
            });
        self.steps += 1;
        let mut loss = None;
        if self.update_due(self.replay.len(), self.steps) {
            loss = Some(match prepared {
                Some(p) if p.pushes == self.replay.pushes() && p.rng_before == self.rng => {
                    self.rng = p.rng_after;
                    self.prepared_updates += 1;
                    self.apply_prepared(p.loss)
                }
                _ => self.train_batch(),
            });
        }
        if self.steps.is_multiple_of(self.config.target_update) {
            self.target.copy_from(&self.online);
        }
        loss
    }

    fn update_due(&self, replay_len: usize, steps: u64) -> bool {
        replay_len >= self.config.train_start.max(1)
            && steps.is_multiple_of(u64::from(self.config.train_every))
    }

    /// Does the part of the next [`DqnAgent::observe`]'s gradient step that its
    /// transition cannot change: draws the batch, reading the replay buffer as it will be
    /// once that transition is in, and computes the loss and its gradient. `observe` then
    /// only takes the optimizer's step. Call it after [`DqnAgent::act`], while the world
    /// steps: a learner on a core of its own then takes most of each update off the loop's
    /// path. The step is the same to the bit as without it (same batch, same networks, same
    /// random stream). When anything it assumed has changed by then (a draw from the random
    /// stream, more or fewer than one stored transition), or the batch holds the new
    /// transition itself, `observe` does the whole step instead. The optimizer's step is
    /// computed here too, so `observe` only subtracts it. The networks do not change
    /// until `observe`, so acting, checkpoints and a transition that never comes see them
    /// as they were.
    pub fn prepare_update(&mut self) {
        self.scratch.prepared = None;
        let after = Moment::AfterPush;
        if !self.update_due(self.replay.len_at(after), self.steps + 1) {
            return;
        }
        let rng_before = self.rng.clone();
        let mut rng = self.rng.clone();
        if self.forward_batch(after, &mut rng) {
            let loss = self.batch_gradient();
            self.optimizer
                .prepare(&self.scratch.grad, &mut self.scratch.step);
            self.scratch.prepared = Some(PreparedUpdate {
                rng_before,
                rng_after: rng,
                pushes: self.replay.pushes() + 1,
                loss,
            });
        }
    }

    /// One gradient step on a sampled batch; returns its loss.
    pub fn train_batch(&mut self) -> f64 {
        let mut rng = self.rng.clone();
        let drawn = self.forward_batch(Moment::Now, &mut rng);
        debug_assert!(drawn, "every transition is in the buffer now");
        self.rng = rng;
        let loss = self.batch_gradient();
        self.apply_gradient(loss)
    }

    /// Draws a batch from the buffer as it is at `m` and runs its forward passes into
    /// `scratch.batch`: the targets, then the online pass that the backward pass needs.
    /// False if the batch holds the transition the push at `m` brings, not there yet.
    fn forward_batch(&mut self, m: Moment, rng: &mut ChaCha8Rng) -> bool {
        let n = self.config.batch_size;
        let k = self.actions();
        let b = &mut self.scratch.batch;
        self.replay.sample_indices_at(m, n, rng, &mut b.indices);
        b.states.clear();
        b.nexts.clear();
        b.actions.clear();
        b.returns.clear();
        for &i in &b.indices {
            let Some(t) = self.replay.get_at(m, i) else {
                return false;
            };
            b.states.extend_from_slice(t.state);
            b.nexts.extend_from_slice(t.next);
            b.actions.push(t.action);
            b.returns.push((t.reward, t.discount, t.terminal));
        }
        let next_q = self.target.forward(&b.nexts, n, &mut b.acts_next);
        let online_next = self
            .config
            .double
            .then(|| self.online.forward(&b.nexts, n, &mut b.acts_online_next));
        b.targets.clear();
        for (row, &(reward, discount, terminal)) in b.returns.iter().enumerate() {
            let next_row = &next_q[row * k..(row + 1) * k];
            let v = match online_next {
                _ if terminal => 0.0,
                Some(o) => next_row[argmax(&o[row * k..(row + 1) * k])],
                None => next_row.iter().copied().fold(f32::NEG_INFINITY, f32::max),
            };
            b.targets.push(reward + discount * v);
        }
        self.online.forward(&b.states, n, &mut b.acts);
        true
    }

    /// The loss of `scratch.batch`, whose forward passes are done, and its gradient into
    /// `scratch.grad` (clipped if configured). The networks are left as they are.
    fn batch_gradient(&mut self) -> f64 {
        let n = self.config.batch_size;
        let k = self.actions();
        let s = &mut self.scratch;
        let q = s.batch.acts.output();
        s.d_out.clear();
        s.d_out.resize(n * k, 0.0);
        let mut loss = 0.0f64;
        for (row, (&a, &y)) in s.batch.actions.iter().zip(&s.batch.targets).enumerate() {
            let err = q[row * k + a] - y;
            loss += f64::from(err) * f64::from(err);
            let g = match self.config.loss {
                DqnLoss::Mse => 2.0 * err,
                DqnLoss::Huber => 2.0 * err.clamp(-1.0, 1.0),
            };
            s.d_out[row * k + a] = g / n as f32;
        }
        s.grad.resize(self.online.params().len(), 0.0);
        self.online
            .backward(&mut s.batch.acts, &s.d_out, &mut s.grad);
        if let Some(clip) = self.config.grad_clip {
            let norm = s
                .grad
                .iter()
                .map(|g| f64::from(*g).powi(2))
                .sum::<f64>()
                .sqrt() as f32;
            if norm > clip {
                let scale = clip / norm;
                for g in &mut s.grad {
                    *g *= scale;
                }
            }
        }
        loss / n as f64
    }

    /// The optimizer's step with `scratch.grad`, the gradient of a batch whose loss was
    /// `loss`. Returns the loss.
    fn apply_gradient(&mut self, loss: f64) -> f64 {
        self.optimizer
            .step(self.online.params_mut(), &self.scratch.grad);
        self.count_update(loss)
    }

    /// [`DqnAgent::apply_gradient`] with the optimizer's step already computed.
    fn apply_prepared(&mut self, loss: f64) -> f64 {
        let params = self.online.params_mut();
        if !self.optimizer.commit(params, &mut self.scratch.step) {
            // Not prepared from this optimizer state: the gradient still is.
            return self.apply_gradient(loss);
        }
        self.count_update(loss)
    }

    fn count_update(&mut self, loss: f64) -> f64 {
        self.updates += 1;
        self.episode.loss_sum += loss;
        self.episode.updates += 1;
        loss
    }

    /// Starts an episode: steps still waiting for n-step rewards from an episode whose end
    /// was never seen are dropped, so no transition spans two episodes.
    pub fn start_episode(&mut self) {
        self.n_step.clear();
    }

    /// Ends an episode: steps waiting for n-step rewards are stored, bootstrapping from
    /// the last state; ε decays, and the episode's statistics are returned and reset.
    pub fn end_episode(&mut self) -> EpisodeStats {
        let replay = &mut self.replay;
        self.n_step.end_episode(|t| replay.push(t));
        self.episodes += 1;
        self.epsilon = (self.epsilon * self.config.epsilon_decay).max(self.config.epsilon_min);
        let e = std::mem::take(&mut self.episode);
        EpisodeStats {
            loss: if e.updates > 0 {
                e.loss_sum / e.updates as f64
            } else {
                0.0
            },
            mean_max_q: if e.q_n > 0 {
                e.q_sum / e.q_n as f64
            } else {
                0.0
            },
            updates: e.updates,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A corridor of `n` cells, one-hot states: action 1 moves right, 0 left; the right
    /// end pays 1 and ends the episode. Q* (γ = 0.9) for "right" at distance d from the
    /// end is 0.9^(d−1).
    fn corridor_run(double: bool, n_step: usize) -> DqnAgent {
        corridor_run_with(double, n_step, false, 100_000)
    }

    /// A corridor run; `prepare` calls [`DqnAgent::prepare_update`] after each action,
    /// as the node does.
    fn corridor_run_with(double: bool, n_step: usize, prepare: bool, replay: usize) -> DqnAgent {
        let n = 5;
        let one_hot = |i: usize| {
            let mut v = vec![0.0f32; n];
            v[i] = 1.0;
            v
        };
        let cfg = DqnConfig {
            double,
            hidden: vec![16],
            gamma: 0.9,
            learning_rate: 1e-2,
            batch_size: 32,
            target_update: 50,
            epsilon_decay: 0.9,
            n_step,
            replay_capacity: replay,
            ..DqnConfig::default()
        };
        let mut agent = DqnAgent::new(cfg, n, 2, 3).unwrap();
        for _ in 0..150 {
            let mut pos = 0usize;
            for _ in 0..30 {
                let s = one_hot(pos);
                let a = agent.act(&s);
                if prepare {
                    agent.prepare_update();
                }
                let next = if a == 1 {
                    pos + 1
                } else {
                    pos.saturating_sub(1)
                };
                let done = next == n - 1;
                agent.observe(&s, a, if done { 1.0 } else { 0.0 }, &one_hot(next), done);
                pos = next;
                if done {
                    break;
                }
            }
            agent.end_episode();
        }
        agent
    }

    #[test]
    fn a_prepared_update_is_the_same_update_to_the_bit() {
        // One-step, Double and 3-step DQN; a buffer that never fills and one that wraps
        // (its indices move with every push).
        for (double, n_step) in [(false, 1), (true, 1), (false, 3)] {
            for replay in [100_000, 300] {
                let plain = corridor_run_with(double, n_step, false, replay);
                let prepared = corridor_run_with(double, n_step, true, replay);
                let (a, b) = (plain.state(), prepared.state());
                let bits = |v: &[f32]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
                let case = format!("double {double}, n_step {n_step}, replay {replay}");
                assert_eq!(bits(&a.online), bits(&b.online), "{case}");
                assert_eq!(bits(&a.target), bits(&b.target), "{case}");
                assert_eq!(
                    (a.updates, a.steps, a.epsilon),
                    (b.updates, b.steps, b.epsilon)
                );
                // The prepared path did most of the work (a test of the plain path alone
                // would pass too); with n-step returns, fewer: an episode's first steps
                // store nothing and its last stores several.
                assert_eq!(plain.prepared_updates(), 0);
                let share = if n_step == 1 { 8 } else { 2 };
                assert!(
                    prepared.prepared_updates() * 10 > prepared.updates() * share,
                    "{case}: {} of {} updates prepared",
                    prepared.prepared_updates(),
                    prepared.updates()
                );
            }
        }
    }

    #[test]
    fn learns_the_values_of_a_corridor() {
        // One-step DQN, Double DQN and 3-step returns find the same values.
        for (double, n_step) in [(false, 1), (true, 1), (false, 3)] {
            let mut agent = corridor_run(double, n_step);
            for d in 1..5usize {
                let mut s = vec![0.0f32; 5];
                s[4 - d] = 1.0;
                let q = agent.q_values(&s);
                let want = 0.9f32.powi(d as i32 - 1);
                assert!(
                    (q[1] - want).abs() < 0.1,
                    "double {double}, n {n_step}: d {d}: {q:?} want {want}"
                );
                assert_eq!(agent.greedy(&s), 1);
            }
        }
    }

    #[test]
    fn checkpoints_round_trip_and_check_the_shape() {
        let agent = corridor_run(false, 1);
        let state = agent.state();
        let json = serde_json::to_string(&state).unwrap();
        let back: DqnState = serde_json::from_str(&json).unwrap();
        assert_eq!(back, state);
        let mut restored = DqnAgent::from_state(back.clone(), 5, 2, 1).unwrap();
        let mut original = agent;
        let s = [0.0, 0.0, 1.0, 0.0, 0.0];
        assert_eq!(restored.q_values(&s), original.q_values(&s));
        let e = DqnAgent::from_state(back, 26, 5, 1).unwrap_err();
        assert!(e.to_string().contains("26"), "{e}");
    }

    #[test]
    fn epsilon_decays_per_episode_to_its_floor_and_bad_config_is_named() {
        let mut agent = DqnAgent::new(DqnConfig::default(), 3, 2, 1).unwrap();
        agent.end_episode();
        assert!((agent.epsilon() - 0.99).abs() < 1e-12);
        for _ in 0..1000 {
            agent.end_episode();
        }
        assert_eq!(agent.epsilon(), 0.05);
        let e = DqnAgent::new(
            DqnConfig {
                gamma: 1.5,
                ..DqnConfig::default()
            },
            3,
            2,
            1,
        )
        .unwrap_err();
        assert!(e.to_string().contains("gamma"), "{e}");
    }
}
