//! Tabular TD(λ) control: Sarsa(λ) and Watkins Q(λ), on-line, with eligibility traces over
//! state–action pairs, as in the navigation paper (`sarsa-lambda-q-lambda-robot-navigation`)
//! and Sutton & Barto (1998), figures 7.11 and 7.14.
//!
//! The learner is generic over the number of states and actions, so the same code runs the
//! paper's 81-state navigation task and the textbook reference problems in the tests.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// Which TD control algorithm.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "kebab-case")]
pub enum TdAlgorithm {
    /// On-policy: the target uses the action actually taken next.
    SarsaLambda,
    /// Off-policy (Watkins): the target uses the greedy action, and the traces are cut
    /// after an exploratory action.
    QLambda,
}

impl TdAlgorithm {
    /// The name used in graph files and on the command line.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::SarsaLambda => "sarsa-lambda",
            Self::QLambda => "q-lambda",
        }
    }

    /// The name used in tables: `Sarsa(λ)` or `Q(λ)`.
    pub fn label(self) -> &'static str {
        match self {
            Self::SarsaLambda => "Sarsa(λ)",
            Self::QLambda => "Q(λ)",
        }
    }
}

impl core::str::FromStr for TdAlgorithm {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "sarsa-lambda" => Ok(Self::SarsaLambda),
            "q-lambda" => Ok(Self::QLambda),
            other => Err(format!(
                "unknown TD algorithm {other:?}; expected \"sarsa-lambda\" or \"q-lambda\""
            )),
        }
    }
}

/// How a visit changes the visited pair's trace.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum TraceMode {
    /// e(s,a) ← 1 and the other actions of s ← 0: the paper's eq. (1).
    #[default]
    Replacing,
    /// e(s,a) ← e(s,a) + 1.
    Accumulating,
}

/// What an exploratory step picks from.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum Exploration {
    /// Any action, uniformly (Sutton & Barto's ε-greedy): the greedy one keeps
    /// probability 1 − ε + ε/|A|.
    #[default]
    Uniform,
    /// One of the non-greedy actions, as the navigation paper words it: "a chance of
    /// probability ε for the agent to explore by randomly selecting one of the nongreedy
    /// actions".
    NonGreedy,
}

/// Parameters of a [`TdControlLearner`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TdControlConfig {
    /// Sarsa(λ) or Watkins Q(λ).
    pub algorithm: TdAlgorithm,
    /// Step size α.
    pub alpha: f64,
    /// Discount γ.
    pub gamma: f64,
    /// Initial exploration rate ε.
    pub epsilon: f64,
    /// Trace decay λ.
    pub lambda: f64,
    /// ε is multiplied by this after every episode (the paper: 0.99).
    pub epsilon_decay: f64,
    /// Replacing (the paper) or accumulating traces.
    pub traces: TraceMode,
    /// What an exploratory step picks from.
    pub exploration: Exploration,
}

impl Default for TdControlConfig {
    /// Table 3's parameters: α 0.1, γ 0.7, ε 0.15, λ 0.8, Sarsa(λ), replacing traces.
    fn default() -> Self {
        Self {
            algorithm: TdAlgorithm::SarsaLambda,
            alpha: 0.1,
            gamma: 0.7,
            epsilon: 0.15,
            lambda: 0.8,
            epsilon_decay: 0.99,
            traces: TraceMode::Replacing,
            exploration: Exploration::NonGreedy,
        }
    }
}

impl TdControlConfig {
    /// Checks every parameter's range; the error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let unit = |name: &str, v: f64| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("{name} = {v}: must be in [0, 1]"))
            }
        };
        if !(self.alpha > 0.0 && self.alpha <= 1.0) {
            return Err(format!("alpha = {}: must be in (0, 1]", self.alpha));
        }
        unit("gamma", self.gamma)?;
        unit("epsilon", self.epsilon)?;
        unit("lambda", self.lambda)?;
        unit("epsilon_decay", self.epsilon_decay)
    }
}

/// The action-value table Q(s, a), row-major by state.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct QTable {
    states: usize,
    actions: usize,
    values: Vec<f64>,
}

impl QTable {
    /// A table of zeros.
    pub fn zeros(states: usize, actions: usize) -> Self {
        Self {
            states,
            actions,
            values: vec![0.0; states * actions],
        }
    }

    /// Number of states.
    pub fn states(&self) -> usize {
        self.states
    }

    /// Number of actions.
    pub fn actions(&self) -> usize {
        self.actions
    }

    /// Q(s, a).
    pub fn get(&self, s: usize, a: usize) -> f64 {
        self.values[s * self.actions + a]
    }

    /// The values of state `s`, one per action.
    pub fn row(&self, s: usize) -> &[f64] {
        &self.values[s * self.actions..(s + 1) * self.actions]
    }

    /// Every value, row-major by state.
    pub fn values(&self) -> &[f64] {
        &self.values
    }

    /// The greedy action of `s`; ties go to the lowest index, so a frozen policy is
    /// deterministic.
    pub fn greedy(&self, s: usize) -> usize {
        let row = self.row(s);
        let mut best = 0;
        for (a, &v) in row.iter().enumerate() {
            if v > row[best] {
                best = a;
            }
        }
        best
    }

    /// A greedy action of `s`, ties broken by `rng` (as learning breaks them).
    pub fn greedy_random_ties(&self, s: usize, rng: &mut impl Rng) -> usize {
        let row = self.row(s);
        let best = self.max(s);
        let ties = row.iter().filter(|&&v| v == best).count();
        let k = rng.random_range(0..ties.max(1));
        row.iter()
            .enumerate()
            .filter(|(_, v)| **v == best)
            .nth(k)
            .map_or(0, |(a, _)| a)
    }

    /// max_a Q(s, a).
    pub fn max(&self, s: usize) -> f64 {
        self.row(s)
            .iter()
            .copied()
            .fold(f64::NEG_INFINITY, f64::max)
    }
}

/// Eligibility traces e(s, a) over state–action pairs. Only pairs visited since the last
/// reset are touched on decay, so a step costs the number of live traces, not |S|·|A|.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StateActionTrace {
    actions: usize,
    values: Vec<f64>,
    live: Vec<usize>,
}

/// Traces below this are dropped from the live set; they would change Q by less than
/// α·|δ|·1e-12.
const TRACE_FLOOR: f64 = 1e-12;

impl StateActionTrace {
    /// Zeroed traces for `states` × `actions` pairs.
    pub fn new(states: usize, actions: usize) -> Self {
        Self {
            actions,
            values: vec![0.0; states * actions],
            live: Vec::new(),
        }
    }

    /// Zeroes every trace.
    pub fn reset(&mut self) {
        for &i in &self.live {
            self.values[i] = 0.0;
        }
        self.live.clear();
    }

    /// Marks a visit of (s, a).
    pub fn visit(&mut self, s: usize, a: usize, mode: TraceMode) {
        let base = s * self.actions;
        if mode == TraceMode::Replacing {
            for other in 0..self.actions {
                self.values[base + other] = 0.0;
            }
        }
        let i = base + a;
        if self.values[i] == 0.0 && !self.live.contains(&i) {
            self.live.push(i);
        }
        self.values[i] = match mode {
            TraceMode::Replacing => 1.0,
            TraceMode::Accumulating => self.values[i] + 1.0,
        };
    }

    /// e ← factor · e for every pair.
    pub fn decay(&mut self, factor: f64) {
        let values = &mut self.values;
        self.live.retain(|&i| {
            values[i] *= factor;
            if values[i].abs() < TRACE_FLOOR {
                values[i] = 0.0;
                false
            } else {
                true
            }
        });
    }

    /// e(s, a).
    pub fn get(&self, s: usize, a: usize) -> f64 {
        self.values[s * self.actions + a]
    }

    /// Q ← Q + step · e, over the live pairs.
    fn apply(&self, q: &mut QTable, step: f64) {
        for &i in &self.live {
            q.values[i] += step * self.values[i];
        }
    }
}

/// The state a [`TdControlLearner`] checkpoints: the table, ε and the episode count.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TdControlState {
    /// The configuration it learned with.
    pub config: TdControlConfig,
    /// Q(s, a).
    pub q: QTable,
    /// The current ε (after the decays so far).
    pub epsilon: f64,
    /// Episodes finished.
    pub episodes: u32,
}

impl TdControlState {
    /// Checks that a loaded state is self-consistent: the configuration, a table with one
    /// finite value per state and action, and ε in [0, 1].
    pub fn validate(&self) -> Result<(), String> {
        self.config.validate().map_err(|e| format!("config: {e}"))?;
        let q = &self.q;
        if q.states.checked_mul(q.actions) != Some(q.values.len()) || q.actions == 0 {
            return Err(format!(
                "the table is {} × {} but holds {} values",
                q.states,
                q.actions,
                q.values.len()
            ));
        }
        if let Some(i) = q.values.iter().position(|v| !v.is_finite()) {
            return Err(format!("Q value {i} is {}", q.values[i]));
        }
        if !(0.0..=1.0).contains(&self.epsilon) {
            return Err(format!("epsilon = {}: must be in [0, 1]", self.epsilon));
        }
        Ok(())
    }
}

impl reflex_runtime::checkpoint::Checkpointable for TdControlState {
    const KIND: &'static str = "td-lambda";
    const VERSION: u32 = 1;
    fn trials_learned(&self) -> u32 {
        self.episodes
    }
}

/// Sarsa(λ) or Watkins Q(λ) with on-line updates.
///
/// Drive it with [`start_episode`](Self::start_episode), then [`step`](Self::step) once per
/// action taken, then [`end_episode`](Self::end_episode) however the episode ended (goal,
/// collision or step limit).
#[derive(Debug, Clone)]
pub struct TdControlLearner {
    config: TdControlConfig,
    q: QTable,
    traces: StateActionTrace,
    epsilon: f64,
    episodes: u32,
    rng: ChaCha8Rng,
    /// The pair awaiting its update: (s, a) taken, reward not yet seen.
    pending: Option<(usize, usize)>,
}

impl TdControlLearner {
    /// A learner with a zero table, exploring with randomness from `seed`.
    pub fn new(config: TdControlConfig, states: usize, actions: usize, seed: u64) -> Self {
        Self::from_table(config, QTable::zeros(states, actions), seed)
    }

    /// A learner starting from `q` (learned elsewhere), with ε back at its initial value.
    pub fn from_table(config: TdControlConfig, q: QTable, seed: u64) -> Self {
        Self {
            traces: StateActionTrace::new(q.states(), q.actions()),
            config,
            q,
            epsilon: config.epsilon,
            episodes: 0,
            rng: ChaCha8Rng::seed_from_u64(seed),
            pending: None,
        }
    }

    /// A learner resuming a checkpoint: same table, ε and episode count.
    pub fn from_state(state: TdControlState, seed: u64) -> Self {
        let mut learner = Self::from_table(state.config, state.q, seed);
        learner.epsilon = state.epsilon;
        learner.episodes = state.episodes;
        learner
    }

    /// What a checkpoint keeps.
    pub fn state(&self) -> TdControlState {
        TdControlState {
            config: self.config,
            q: self.q.clone(),
            epsilon: self.epsilon,
            episodes: self.episodes,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &TdControlConfig {
        &self.config
    }

    /// Q(s, a).
    pub fn q(&self) -> &QTable {
        &self.q
    }

    /// The current ε.
    pub fn epsilon(&self) -> f64 {
        self.epsilon
    }

    /// Episodes finished.
    pub fn episodes(&self) -> u32 {
        self.episodes
    }

    /// The eligibility traces (for tests and views).
    pub fn traces(&self) -> &StateActionTrace {
        &self.traces
    }

    /// ε-greedy choice in `s`.
    fn choose(&mut self, s: usize) -> usize {
        let actions = self.q.actions();
        // Ties among the best are broken at random while learning, so an untrained
        // table does not always turn the same way.
        let greedy = self.q.greedy_random_ties(s, &mut self.rng);
        if actions < 2 || self.rng.random::<f64>() >= self.epsilon {
            return greedy;
        }
        match self.config.exploration {
            Exploration::Uniform => self.rng.random_range(0..actions),
            Exploration::NonGreedy => {
                let a = self.rng.random_range(0..actions - 1);
                if a >= greedy { a + 1 } else { a }
            }
        }
    }

    /// Begins an episode in state `s`: clears the traces and returns the first action.
    pub fn start_episode(&mut self, s: usize) -> usize {
        self.traces.reset();
        let a = self.choose(s);
        self.pending = Some((s, a));
        a
    }

    /// The reward `reward` followed the last action; the world is now in `next`, or the
    /// episode is over (`None`: goal or collision, whose value is 0). Updates Q and returns
    /// the next action, if any.
    ///
    /// A step limit is not terminal: pass the state reached, then call
    /// [`end_episode`](Self::end_episode).
    pub fn step(&mut self, reward: f64, next: Option<usize>) -> Option<usize> {
        let (s, a) = self.pending.take()?;
        let c = self.config;
        let q_sa = self.q.get(s, a);
        let (delta, next_action, keep_traces) = match next {
            None => (reward - q_sa, None, false),
            Some(s2) => {
                let a2 = self.choose(s2);
                match c.algorithm {
                    TdAlgorithm::SarsaLambda => {
                        (reward + c.gamma * self.q.get(s2, a2) - q_sa, Some(a2), true)
                    }
                    TdAlgorithm::QLambda => {
                        // a* = argmax; when a2 ties for the max it is greedy, so the
                        // traces survive (Sutton & Barto, fig. 7.14).
                        let max = self.q.max(s2);
                        let greedy = self.q.get(s2, a2) == max;
                        (reward + c.gamma * max - q_sa, Some(a2), greedy)
                    }
                }
            }
        };
        self.traces.visit(s, a, c.traces);
        self.traces.apply(&mut self.q, c.alpha * delta);
        if keep_traces {
            self.traces.decay(c.gamma * c.lambda);
        } else {
            self.traces.reset();
        }
        if let (Some(s2), Some(a2)) = (next, next_action) {
            self.pending = Some((s2, a2));
        }
        next_action
    }

    /// Ends the episode however it ended: ε decays, the episode counts.
    pub fn end_episode(&mut self) {
        self.pending = None;
        self.traces.reset();
        self.epsilon *= self.config.epsilon_decay;
        self.episodes += 1;
    }

    /// The greedy action in `s` (frozen policy, no exploration, no learning).
    pub fn greedy(&self, s: usize) -> usize {
        self.q.greedy(s)
    }
}

/// On-line TD(λ) prediction of state values with accumulating traces (Sutton & Barto,
/// fig. 7.7): the trace machinery's reference, checked on the 19-state random walk.
#[derive(Debug, Clone, PartialEq)]
pub struct TdPrediction {
    values: Vec<f64>,
    traces: Vec<f64>,
    alpha: f64,
    gamma: f64,
    lambda: f64,
}

impl TdPrediction {
    /// Values start at `initial` for `states` states.
    pub fn new(states: usize, initial: f64, alpha: f64, gamma: f64, lambda: f64) -> Self {
        Self {
            values: vec![initial; states],
            traces: vec![0.0; states],
            alpha,
            gamma,
            lambda,
        }
    }

    /// Clears the traces at the start of an episode.
    pub fn start_episode(&mut self) {
        self.traces.iter_mut().for_each(|e| *e = 0.0);
    }

    /// One transition s → next with `reward`; `next` is `None` when the episode ends.
    pub fn step(&mut self, s: usize, reward: f64, next: Option<usize>) {
        let v_next = next.map_or(0.0, |n| self.values[n]);
        let delta = reward + self.gamma * v_next - self.values[s];
        self.traces[s] += 1.0;
        let decay = self.gamma * self.lambda;
        for (v, e) in self.values.iter_mut().zip(self.traces.iter_mut()) {
            *v += self.alpha * delta * *e;
            *e *= decay;
        }
    }

    /// The value estimates.
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn ties_go_to_the_lowest_index_or_at_random_among_the_best_only() {
        let mut q = QTable::zeros(1, 3);
        q.values = vec![-1.0, 3.0, 3.0];
        assert_eq!(q.greedy(0), 1);
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let mut seen = [0; 3];
        for _ in 0..200 {
            seen[q.greedy_random_ties(0, &mut rng)] += 1;
        }
        assert_eq!(seen[0], 0);
        assert!(seen[1] > 50 && seen[2] > 50, "{seen:?}");
    }

    fn config(algorithm: TdAlgorithm) -> TdControlConfig {
        TdControlConfig {
            algorithm,
            alpha: 0.5,
            gamma: 0.9,
            epsilon: 0.0,
            lambda: 0.5,
            epsilon_decay: 0.99,
            traces: TraceMode::Replacing,
            exploration: Exploration::Uniform,
        }
    }

    #[test]
    fn replacing_traces_clear_the_other_actions_of_the_state() {
        let mut t = StateActionTrace::new(2, 3);
        t.visit(0, 1, TraceMode::Replacing);
        t.decay(0.5);
        t.visit(0, 2, TraceMode::Replacing);
        assert_eq!((t.get(0, 1), t.get(0, 2)), (0.0, 1.0));
        t.visit(0, 2, TraceMode::Accumulating);
        assert_eq!(t.get(0, 2), 2.0);
        t.reset();
        assert_eq!(t.get(0, 2), 0.0);
    }

    #[test]
    fn a_terminal_reward_flows_back_along_the_trace() {
        // A chain 0 → 1 → goal, one action: Sarsa(λ) credits state 0 by αδγλ at once.
        let mut l = TdControlLearner::new(config(TdAlgorithm::SarsaLambda), 2, 1, 1);
        assert_eq!(l.start_episode(0), 0);
        assert_eq!(l.step(0.0, Some(1)), Some(0));
        assert_eq!(l.step(10.0, None), None);
        l.end_episode();
        assert!((l.q().get(1, 0) - 5.0).abs() < 1e-12);
        assert!((l.q().get(0, 0) - 0.5 * 10.0 * 0.45).abs() < 1e-12);
        assert!((l.epsilon() - 0.0).abs() < 1e-12);
        assert_eq!(l.episodes(), 1);
    }

    #[test]
    fn watkins_cuts_the_trace_after_an_exploratory_action() {
        let mut c = config(TdAlgorithm::QLambda);
        c.epsilon = 1.0;
        c.exploration = Exploration::NonGreedy;
        let mut q = QTable::zeros(2, 2);
        q.values[2] = 1.0; // state 1 prefers action 0, so every choice there explores
        let mut l = TdControlLearner::from_table(c, q, 3);
        l.start_episode(0);
        let a = l.step(0.0, Some(1)).unwrap();
        assert_eq!(a, 1, "non-greedy exploration picks the other action");
        assert_eq!(l.traces().get(0, 0) + l.traces().get(0, 1), 0.0);
    }

    #[test]
    fn non_greedy_exploration_never_picks_the_greedy_action() {
        let mut c = config(TdAlgorithm::SarsaLambda);
        c.epsilon = 1.0;
        c.exploration = Exploration::NonGreedy;
        let mut q = QTable::zeros(1, 3);
        q.values[1] = 1.0;
        let mut l = TdControlLearner::from_table(c, q, 7);
        for _ in 0..200 {
            assert_ne!(l.choose(0), 1);
        }
    }

    #[test]
    fn validation_names_the_field() {
        let mut c = TdControlConfig {
            gamma: 1.5,
            ..TdControlConfig::default()
        };
        assert!(c.validate().unwrap_err().contains("gamma"));
        c.gamma = 0.5;
        c.alpha = 0.0;
        assert!(c.validate().unwrap_err().contains("alpha"));
        assert!("sarsa".parse::<TdAlgorithm>().is_err());
        assert_eq!("q-lambda".parse::<TdAlgorithm>(), Ok(TdAlgorithm::QLambda));
    }

    #[test]
    fn a_checkpoint_round_trips_the_table_and_epsilon() {
        let mut l = TdControlLearner::new(TdControlConfig::default(), 81, 3, 1);
        l.start_episode(5);
        l.step(-2.0, Some(6));
        l.step(100.0, None);
        l.end_episode();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("q.json");
        reflex_runtime::checkpoint::save(&path, &l.state()).unwrap();
        let back: TdControlState = reflex_runtime::checkpoint::load(&path).unwrap();
        assert_eq!(back, l.state());
    }
}
