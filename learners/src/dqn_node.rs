//! The `dqn-learner` role: a [`DqnAgent`] as a graph node, over any world that is a
//! [`FeatureTask`] (the TurtleBot3 worlds are). On every state it stores the transition
//! that led there, trains, and answers with the world's command for the chosen action,
//! for the same tick. Once per episode it publishes ε, the loss and the mean max Q on
//! `learner/dqn`.
//!
//! The network's input width and output count come from the first state (the world's
//! features and actions), so the graph file says them once, in the world's params. Weights go to
//! `<run dir>/checkpoints/<node>.json` every [`CHECKPOINT_EVERY_EPISODES`] episodes and at
//! the end through the versioned checkpoint mechanism; a restarted or hot-swapped learner
//! resumes from them (with an empty replay buffer). `checkpoint = "path"` starts from a
//! saved network, `learning = false` freezes it (greedy, as `reflex eval` runs it).

use std::marker::PhantomData;
use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use reflex_runtime::actuation;
use reflex_runtime::checkpoint::{self, SavedState};
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Resume, Role, RoleError, Setup};
use reflex_runtime::world::{Checked, count_insane};

use crate::dqn::{DqnAgent, DqnConfig, DqnState, EpisodeStats};
use crate::status::{DqnLearnerStatus, LEARNER_DQN};
use crate::task::{FeatureOptions, FeatureTask};

/// Episodes between the checkpoints a running learner writes.
pub const CHECKPOINT_EVERY_EPISODES: u32 = 25;

/// The DQN variants `--learner` names.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum DqnVariant {
    /// Plain DQN targets.
    #[default]
    Dqn,
    /// Double DQN targets.
    DoubleDqn,
}

impl std::str::FromStr for DqnVariant {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "dqn" => Ok(Self::Dqn),
            "double-dqn" => Ok(Self::DoubleDqn),
            other => Err(format!(
                "unknown DQN variant {other:?}; expected dqn or double-dqn"
            )),
        }
    }
}

/// The node's parameters: the DQN's ([`DqnConfig`], flattened) plus the node's own. serde
/// cannot deny unknown fields through a flatten, so [`PARAM_KEYS`] does it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(default)]
pub struct DqnNodeConfig {
    /// `dqn` or `double-dqn` (what `--learner` sets; `double-dqn` sets `double`).
    pub variant: DqnVariant,
    /// The DQN's parameters.
    #[serde(flatten)]
    pub dqn: DqnConfig,
    /// Scale the inputs to about [−1, 1], as the world defines it (TurtleBot3: ranges and
    /// distances by the LiDAR's maximum, bearings by π, the nearest beam's index by the
    /// beam count). ROBOTIS fed raw values.
    pub normalize_inputs: bool,
    /// Append each range reading's change since the last step (TurtleBot3: each beam's,
    /// scaled like the ranges), so the network sees which way obstacles move; off, as
    /// ROBOTIS's state. One scan is not Markov in stage 3, where the cylinders orbit
    /// faster than the robot drives.
    pub scan_deltas: bool,
    /// The obstacle-avoidance paper's state: the scan pooled into this many sectors, each
    /// its nearest return (the paper: 8 "regions" of the 360° scan), then the goal's
    /// bearing and distance, and nothing else (TurtleBot3: no nearest-return pair). Unset:
    /// every beam, ROBOTIS's state.
    pub scan_sectors: Option<usize>,
    /// Start from this checkpoint instead of fresh weights.
    pub checkpoint: Option<PathBuf>,
    /// `false` freezes the network: greedy actions, no training.
    pub learning: bool,
}

impl Default for DqnNodeConfig {
    fn default() -> Self {
        Self {
            variant: DqnVariant::Dqn,
            dqn: DqnConfig::default(),
            normalize_inputs: true,
            scan_deltas: false,
            scan_sectors: None,
            checkpoint: None,
            learning: true,
        }
    }
}

impl DqnNodeConfig {
    /// The DQN's configuration with the variant applied.
    pub fn agent_config(&self) -> DqnConfig {
        DqnConfig {
            double: self.dqn.double || self.variant == DqnVariant::DoubleDqn,
            ..self.dqn.clone()
        }
    }

    /// How states become network inputs.
    pub fn inputs(&self) -> FeatureOptions {
        FeatureOptions {
            normalize: self.normalize_inputs,
            range_deltas: self.scan_deltas,
            range_sectors: self.scan_sectors,
        }
    }

    fn validate(&self) -> Result<(), String> {
        self.agent_config().validate().map_err(|e| e.to_string())?;
        if let Some(n) = self.scan_sectors
            && !(1..=360).contains(&n)
        {
            return Err(format!("scan_sectors = {n}: must be in 1..=360"));
        }
        if let Some(path) = &self.checkpoint {
            checkpoint::load::<DqnState>(path).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// The input width for `s` under `o`: its features, and its ranges again with deltas.
pub fn input_width<S: FeatureTask>(s: &S, o: FeatureOptions) -> usize {
    s.feature_width(o) + if o.range_deltas { s.ranges().len() } else { 0 }
}

/// The inputs for `s` under `o`, given the previous step's ranges (`None` at an episode's
/// start: no change).
pub fn fill_inputs<S: FeatureTask>(
    s: &S,
    o: FeatureOptions,
    previous: Option<&[f32]>,
    out: &mut Vec<f32>,
) {
    out.clear();
    s.features(o, out);
    if o.range_deltas {
        let scale = if o.normalize { s.range_scale() } else { 1.0 };
        let ranges = s.ranges();
        match previous.filter(|p| p.len() == ranges.len()) {
            Some(p) => out.extend(ranges.iter().zip(p).map(|(r, q)| (r - q) / scale)),
            None => out.extend(std::iter::repeat_n(0.0, ranges.len())),
        }
    }
}

/// What a [`DqnLearner`] made of one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The action to take (`None` on an episode's last tick, or frozen and over).
    pub action: Option<usize>,
    /// The episode's statistics, on its last tick while learning.
    pub episode_end: Option<EpisodeStats>,
}

/// The learner's side of the loop, one state at a time, shared by the node and by
/// in-process training: the transition that led to each state is stored and trained on,
/// then the next action is chosen.
#[derive(Debug, Clone)]
pub struct DqnLearner<S> {
    agent: DqnAgent,
    inputs: FeatureOptions,
    learning: bool,
    pending: Option<(Vec<f32>, usize)>,
    x: Vec<f32>,
    previous_ranges: Vec<f32>,
    _world: PhantomData<S>,
}

impl<S: FeatureTask> DqnLearner<S> {
    /// Drives `agent`, whose input width is `inputs.width`; `learning = false` acts
    /// greedily and never trains.
    pub fn new(agent: DqnAgent, inputs: FeatureOptions, learning: bool) -> Self {
        Self {
            agent,
            inputs,
            learning,
            pending: None,
            x: Vec::new(),
            previous_ranges: Vec::new(),
            _world: PhantomData,
        }
    }

    /// A frozen copy (greedy, no training), as `reflex eval` runs it.
    pub fn frozen(&self) -> Self {
        Self::new(self.agent.clone(), self.inputs, false)
    }

    /// The agent.
    pub fn agent(&self) -> &DqnAgent {
        &self.agent
    }

    /// Handles the state of one tick. Errors if the state does not fit the network (its
    /// inputs or its actions).
    pub fn on_state(&mut self, s: &S) -> Result<Decision, String> {
        let width = input_width(s, self.inputs);
        if s.actions() != self.agent.actions() {
            return Err(format!(
                "the world's state has {} actions ({}), the network {}",
                s.actions(),
                s.shape(),
                self.agent.actions()
            ));
        }
        if width != self.agent.inputs() {
            return Err(format!(
                "the world's state gives {width} inputs ({}, scan_deltas {}), the network takes {}",
                s.shape(),
                self.inputs.range_deltas,
                self.agent.inputs()
            ));
        }
        let previous = (s.step() > 0).then_some(self.previous_ranges.as_slice());
        fill_inputs(s, self.inputs, previous, &mut self.x);
        self.previous_ranges.clear();
        self.previous_ranges.extend_from_slice(s.ranges());
        if s.step() == 0 {
            // A new episode: the last one's final transition went in on its last tick.
            self.pending = None;
            self.agent.start_episode();
        }
        let over = s.episode_over();
        if !self.learning {
            return Ok(Decision {
                action: (!over).then(|| self.agent.greedy(&self.x)),
                episode_end: None,
            });
        }
        if let Some((state, action)) = self.pending.take() {
            self.agent
                .observe(&state, action, s.reward(), &self.x, s.terminal());
        }
        if over {
            return Ok(Decision {
                action: None,
                episode_end: Some(self.agent.end_episode()),
            });
        }
        let action = self.agent.act(&self.x);
        self.pending = Some((self.x.clone(), action));
        Ok(Decision {
            action: Some(action),
            episode_end: None,
        })
    }
}

impl<S> DqnLearner<S> {
    /// Work the next state cannot change, for the wait before it: the gradient step it
    /// brings, all but the optimizer's step ([`DqnAgent::prepare_update`]). Nothing while
    /// no action is waiting for its transition (an episode's end, frozen).
    pub fn prepare(&mut self) {
        if self.learning && self.pending.is_some() {
            self.agent.prepare_update();
        }
    }
}

/// Every key the role's params take.
pub const PARAM_KEYS: &[&str] = &[
    "variant",
    "normalize_inputs",
    "scan_deltas",
    "scan_sectors",
    "checkpoint",
    "learning",
    "double",
    "hidden",
    "optimizer",
    "learning_rate",
    "gamma",
    "batch_size",
    "replay_capacity",
    "train_start",
    "train_every",
    "target_update",
    "epsilon",
    "epsilon_decay",
    "epsilon_min",
    "loss",
    "grad_clip",
    "n_step",
];

impl Params for DqnNodeConfig {
    fn check_keys(params: &toml::Table) -> Result<(), String> {
        match params.keys().find(|k| !PARAM_KEYS.contains(&k.as_str())) {
            Some(k) => Err(format!(
                "unknown field `{k}`, expected one of {}",
                PARAM_KEYS.join(", ")
            )),
            None => Ok(()),
        }
    }

    fn validate(&self) -> Result<(), String> {
        DqnNodeConfig::validate(self)
    }
}

/// Where this incarnation's network comes from, decided before the first state arrives.
fn source(setup: &Setup, cfg: &DqnNodeConfig) -> Option<(PathBuf, &'static str)> {
    match setup.resume() {
        Resume::Handover(path) => Some((path, "taking over from")),
        Resume::Restart(path) => Some((path, "resuming from")),
        Resume::Fresh => cfg.checkpoint.clone().map(|p| (p, "starting from")),
    }
}

/// The dqn-learner node. Its network is built on the first state, whose beam count and
/// actions give the input width and output count.
#[derive(Debug)]
pub struct DqnNode<S> {
    cfg: DqnNodeConfig,
    /// Where the network comes from, and this process's name, incarnation and seed.
    source: Option<(PathBuf, &'static str)>,
    name: String,
    incarnation: u32,
    seed: u64,
    learner: Option<DqnLearner<S>>,
}

/// Its ports.
#[derive(Debug)]
pub struct DqnPorts<S: FeatureTask> {
    states: Input<S>,
    commands: Output<S::Command>,
    status: Output<DqnLearnerStatus>,
}

impl<S: FeatureTask> Role for DqnNode<S> {
    const NAME: &'static str = "dqn-learner";
    const SUMMARY: &'static str = "deep Q-learning (ROBOTIS's TurtleBot3 DQN: MLP, replay, target network; Double DQN optional), over any feature world";
    type Params = DqnNodeConfig;
    type Ports = DqnPorts<S>;

    fn ports(p: &mut PortSet) -> Result<DqnPorts<S>, NodeError> {
        Ok(DqnPorts {
            states: p.input("state", S::TOPIC, "the world's state every step")?,
            commands: p.output("command", actuation::proposed(), "one command per state")?,
            status: p.output(
                "status",
                LEARNER_DQN,
                "ε, loss and mean max Q, once per episode",
            )?,
        })
    }

    fn new(cfg: DqnNodeConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        Ok(Self {
            source: source(setup, &cfg),
            cfg,
            name: setup.name().to_string(),
            incarnation: setup.incarnation(),
            seed: setup.seed(),
            learner: None,
        })
    }
}

impl<S: FeatureTask> DqnNode<S> {
    fn build(&self, first: &S) -> Result<DqnAgent, String> {
        let inputs = input_width(first, self.cfg.inputs());
        let actions = first.actions().max(1);
        match &self.source {
            Some((path, how)) => {
                let state: DqnState = checkpoint::load(path).map_err(|e| e.to_string())?;
                reflex_runtime::log_line!(
                    "{}: incarnation {}: {how} {} after {} episodes",
                    self.name,
                    self.incarnation,
                    path.display(),
                    state.episodes
                );
                DqnAgent::from_state(state, inputs, actions, self.seed)
                    .map_err(|e| format!("{}: {e}", path.display()))
            }
            None => DqnAgent::new(self.cfg.agent_config(), inputs, actions, self.seed)
                .map_err(|e| e.to_string()),
        }
    }

    fn status(a: &DqnAgent, stats: &EpisodeStats, s: &S) -> DqnLearnerStatus {
        DqnLearnerStatus {
            episodes: a.episodes(),
            replay_len: a.replay_len() as u32,
            updates: a.updates(),
            epsilon: a.epsilon(),
            loss: stats.loss,
            mean_max_q: stats.mean_max_q,
            last_return: s.episode_return(),
            steps: s.step(),
            goals: s.goals(),
            ..DqnLearnerStatus::default()
        }
    }
}

impl<S: FeatureTask> LoopRole for DqnNode<S> {
    const SWAPPABLE: bool = true;

    fn on_wake(&mut self, p: &mut DqnPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        for s in p.states.take()? {
            let s = Checked::of(s, cx);
            let s = match s {
                Checked::Sane(s) => s,
                // Nothing learned from it; the neutral command answers its tick.
                Checked::Insane(s) => {
                    p.commands.publish(s.header().tick, S::Command::default())?;
                    cx.tick(s.header().tick);
                    continue;
                }
            };
            let first = self.learner.is_none();
            if first {
                let agent = self.build(&s).map_err(|e| format!("params: {e}"))?;
                self.learner = Some(DqnLearner::new(agent, self.cfg.inputs(), self.cfg.learning));
            }
            let Some(l) = self.learner.as_mut() else {
                continue;
            };
            let decision = match l.on_state(&s) {
                Ok(d) => d,
                // The first state sizes the network: a mismatch there is the graph's error.
                Err(e) if first => return Err(e.into()),
                // Later, one state of another shape is a bad sample, not a reason to stop.
                Err(e) => {
                    count_insane(&s, &e, cx);
                    Decision {
                        action: None,
                        episode_end: None,
                    }
                }
            };
            if let Some(stats) = decision.episode_end {
                let a = l.agent();
                p.status
                    .publish(s.header().tick, Self::status(a, &stats, &s))?;
                if a.episodes().is_multiple_of(CHECKPOINT_EVERY_EPISODES) {
                    cx.request_checkpoint();
                }
            }
            let c = decision
                .action
                .map_or_else(S::Command::default, |act| s.command(act));
            p.commands.publish(s.header().tick, c)?;
            cx.tick(s.header().tick);
        }
        Ok(())
    }

    const PREPARES: bool = true;

    fn prepare(&mut self) {
        if let Some(l) = self.learner.as_mut() {
            l.prepare();
        }
    }

    fn checkpoint(&self) -> Option<Box<dyn SavedState>> {
        let l = self.learner.as_ref().filter(|_| self.cfg.learning)?;
        Some(Box::new(l.agent().state()))
    }

    fn finish(&mut self, _: &mut DqnPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        if let Some(a) = self.learner.as_ref().map(DqnLearner::agent) {
            cx.counter("episodes_learned", u64::from(a.episodes()));
            cx.counter("updates", a.updates());
            cx.counter("updates_prepared", a.prepared_updates());
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_runtime::role::{parse_and_validate, parse_params};

    fn validate_params(t: &toml::Table) -> Result<(), String> {
        parse_and_validate::<DqnNodeConfig>(t).map(|_| ())
    }

    #[test]
    fn params_default_to_the_issue_values_and_name_bad_fields() {
        let cfg: DqnNodeConfig = parse_params(&toml::Table::new()).unwrap();
        assert_eq!(cfg.dqn.learning_rate, 2.5e-4);
        assert_eq!((cfg.dqn.gamma, cfg.dqn.batch_size), (0.99, 64));
        assert_eq!(cfg.dqn.hidden, [64, 64]);
        let t: toml::Table = toml::from_str("variant = \"double-dqn\"\nbatch_size = 0").unwrap();
        assert!(validate_params(&t).unwrap_err().contains("batch_size"));
        let t: toml::Table = toml::from_str("variant = \"double-dqn\"").unwrap();
        let cfg: DqnNodeConfig = parse_params(&t).unwrap();
        assert!(cfg.agent_config().double);
        let t: toml::Table = toml::from_str("variant = \"ddqn\"").unwrap();
        assert!(validate_params(&t).unwrap_err().contains("variant"));
        let t: toml::Table = toml::from_str("learnig_rate = 0.1").unwrap();
        assert!(validate_params(&t).unwrap_err().contains("learnig_rate"));
        // The key list is exactly what the config serializes (every option set).
        let full = DqnNodeConfig {
            checkpoint: Some("c.json".into()),
            scan_sectors: Some(8),
            dqn: DqnConfig {
                grad_clip: Some(1.0),
                ..DqnConfig::default()
            },
            ..DqnNodeConfig::default()
        };
        let table = toml::Table::try_from(&full).unwrap();
        let mut keys: Vec<&str> = table.keys().map(String::as_str).collect();
        let mut want = PARAM_KEYS.to_vec();
        keys.sort_unstable();
        want.sort_unstable();
        assert_eq!(keys, want);
        let t: toml::Table = toml::from_str("checkpoint = \"/nonexistent/dqn.json\"").unwrap();
        assert!(
            validate_params(&t)
                .unwrap_err()
                .contains("/nonexistent/dqn.json")
        );
    }
}
