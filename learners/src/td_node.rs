//! The `td-learner` role: a tabular Sarsa(λ) or Watkins Q(λ) learner
//! ([`TdControlLearner`]) as a graph node, over any world that is a [`TabularTask`] (the
//! navigation world is). On every state it learns on-line from the reward of the last
//! action and answers with the world's command for the chosen action, for the same tick.
//! Once per episode it publishes ε and the return on `learner/td`.
//!
//! Its Q table is checkpointed to `<run dir>/checkpoints/<node>.json` every
//! [`CHECKPOINT_EVERY_EPISODES`] episodes and at the end, through the same versioned
//! mechanism as every learner; a restarted learner resumes from it. `checkpoint = "path"`
//! starts from a saved table, `learning = false` freezes it (greedy, as `reflex eval` runs
//! it).

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use reflex_runtime::actuation;
use reflex_runtime::checkpoint::{self, SavedState};
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Resume, Role, RoleError, Setup};
use reflex_runtime::world::Checked;

use crate::status::{LEARNER_TD, TdLearnerStatus};
use crate::task::TabularTask;

use crate::td_lambda::{
    Exploration, TdAlgorithm, TdControlConfig, TdControlLearner, TdControlState, TraceMode,
};

/// Episodes between the checkpoints a running learner writes.
pub const CHECKPOINT_EVERY_EPISODES: u32 = 25;

/// The node's parameters. Defaults: the navigation paper's Table 3 (α 0.1, γ 0.7,
/// ε 0.15, λ 0.8), Sarsa(λ), replacing traces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct TdNodeConfig {
    /// `sarsa-lambda` or `q-lambda` (what `--learner` sets).
    pub variant: TdAlgorithm,
    /// Step size α.
    pub alpha: f64,
    /// Discount γ.
    pub gamma: f64,
    /// Initial ε.
    pub epsilon: f64,
    /// Trace decay λ.
    pub lambda: f64,
    /// ε is multiplied by this after each episode.
    pub epsilon_decay: f64,
    /// `replacing` or `accumulating`.
    pub traces: TraceMode,
    /// `non-greedy` (the paper's wording) or `uniform`.
    pub exploration: Exploration,
    /// Start from this checkpoint (its table, ε and episode count) instead of zeros.
    pub checkpoint: Option<PathBuf>,
    /// `false` freezes the table: greedy actions, no updates.
    pub learning: bool,
}

impl Default for TdNodeConfig {
    fn default() -> Self {
        let c = TdControlConfig::default();
        Self {
            variant: c.algorithm,
            alpha: c.alpha,
            gamma: c.gamma,
            epsilon: c.epsilon,
            lambda: c.lambda,
            epsilon_decay: c.epsilon_decay,
            traces: c.traces,
            exploration: c.exploration,
            checkpoint: None,
            learning: true,
        }
    }
}

impl TdNodeConfig {
    /// The learner's configuration.
    pub fn control(&self) -> TdControlConfig {
        TdControlConfig {
            algorithm: self.variant,
            alpha: self.alpha,
            gamma: self.gamma,
            epsilon: self.epsilon,
            lambda: self.lambda,
            epsilon_decay: self.epsilon_decay,
            traces: self.traces,
            exploration: self.exploration,
        }
    }
}

impl Params for TdNodeConfig {
    fn validate(&self) -> Result<(), String> {
        self.control().validate()?;
        // The table's dimensions are the world's: `TdNode::check_params`.
        if let Some(path) = &self.checkpoint {
            checkpoint::load::<TdControlState>(path).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// Reads a TD checkpoint for world `S`, as a learner would start from it: the file
/// checked, the table whole and finite, and its size the world's; the error names the file.
pub fn load_checkpoint<S: TabularTask>(path: &Path) -> Result<TdControlState, String> {
    let state: TdControlState = checkpoint::load(path).map_err(|e| e.to_string())?;
    state
        .validate()
        .map_err(|e| format!("checkpoint {}: {e}", path.display()))?;
    if state.q.states() != S::STATES || state.q.actions() != S::ACTIONS {
        return Err(format!(
            "checkpoint {}: a {}×{} table, the world needs {}×{}",
            path.display(),
            state.q.states(),
            state.q.actions(),
            S::STATES,
            S::ACTIONS
        ));
    }
    Ok(state)
}

fn build<S: TabularTask>(setup: &Setup, cfg: &TdNodeConfig) -> Result<TdControlLearner, String> {
    let seed = setup.seed();
    let from = match setup.resume() {
        Resume::Handover(path) => Some((path, "taking over from")),
        Resume::Restart(path) => Some((path, "resuming from")),
        Resume::Fresh => cfg.checkpoint.clone().map(|p| (p, "starting from")),
    };
    match from {
        Some((path, how)) => {
            let state = load_checkpoint::<S>(&path)?;
            reflex_runtime::log_line!(
                "{}: incarnation {}: {how} {} after {} episodes",
                setup.name(),
                setup.incarnation(),
                path.display(),
                state.episodes
            );
            Ok(TdControlLearner::from_state(state, seed))
        }
        None => Ok(TdControlLearner::new(
            cfg.control(),
            S::STATES,
            S::ACTIONS,
            seed,
        )),
    }
}

/// The td-learner node over world state `S`.
#[derive(Debug)]
pub struct TdNode<S> {
    cfg: TdNodeConfig,
    learner: TdControlLearner,
    in_episode: bool,
    _world: PhantomData<S>,
}

/// Its ports.
#[derive(Debug)]
pub struct TdPorts<S: TabularTask> {
    states: Input<S>,
    commands: Output<S::Command>,
    status: Output<TdLearnerStatus>,
}

impl<S: TabularTask> Role for TdNode<S> {
    const NAME: &'static str = "td-learner";
    const SUMMARY: &'static str =
        "tabular Sarsa(λ) / Watkins Q(λ) (the navigation paper), over any tabular world";
    type Params = TdNodeConfig;
    type Ports = TdPorts<S>;

    fn ports(p: &mut PortSet) -> Result<TdPorts<S>, NodeError> {
        Ok(TdPorts {
            states: p.input("state", S::TOPIC, "the world's state every tick")?,
            commands: p.output("command", actuation::proposed(), "one command per state")?,
            status: p.output("status", LEARNER_TD, "ε and the return, once per episode")?,
        })
    }

    /// A checkpoint's table must have the world's states and actions.
    fn check_params(cfg: &TdNodeConfig) -> Result<(), String> {
        cfg.checkpoint
            .as_deref()
            .map_or(Ok(()), |path| load_checkpoint::<S>(path).map(|_| ()))
    }

    fn new(cfg: TdNodeConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        let learner = build::<S>(setup, &cfg).map_err(|e| format!("params: {e}"))?;
        Ok(Self {
            cfg,
            learner,
            in_episode: false,
            _world: PhantomData,
        })
    }
}

impl<S: TabularTask> TdNode<S> {
    /// Learns from `s` and chooses the next action (`None` on an episode's last state).
    fn act(&mut self, s: &S, p: &mut TdPorts<S>, cx: &mut Cx) -> Result<Option<usize>, RoleError> {
        let over = s.episode_over();
        let state = s.index().min(S::STATES - 1);
        let learner = &mut self.learner;
        let action = if !self.cfg.learning {
            (!over).then(|| learner.greedy(state))
        } else if s.step() == 0 || !self.in_episode {
            self.in_episode = true;
            Some(learner.start_episode(state))
        } else {
            // A terminal state has no value after it; after a step limit the learner
            // bootstraps from where the robot stopped.
            let next = learner.step(s.reward(), (!s.terminal()).then_some(state));
            if over { None } else { next }
        };
        if over && self.cfg.learning && self.in_episode {
            self.in_episode = false;
            learner.end_episode();
            let q_entries = learner.q().values().iter().filter(|v| **v != 0.0).count() as u32;
            let status = TdLearnerStatus {
                episodes: learner.episodes(),
                q_entries,
                epsilon: learner.epsilon(),
                last_return: s.episode_return(),
                ..TdLearnerStatus::default()
            };
            p.status.publish(s.header().tick, status)?;
            if learner.episodes().is_multiple_of(CHECKPOINT_EVERY_EPISODES) {
                cx.request_checkpoint();
            }
        }
        Ok(action)
    }
}

impl<S: TabularTask> LoopRole for TdNode<S> {
    const SWAPPABLE: bool = true;

    fn on_wake(&mut self, p: &mut TdPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        for s in p.states.take()? {
            let s = Checked::of(s, cx);
            // An insane state: nothing learned from it, the neutral command answers it.
            let (s, action) = match s {
                Checked::Sane(s) => (s, self.act(&s, p, cx)?),
                Checked::Insane(s) => (s, None),
            };
            let c = action.map_or_else(S::Command::default, |a| s.command(a));
            p.commands.publish(s.header().tick, c)?;
            cx.tick(s.header().tick);
        }
        Ok(())
    }

    fn checkpoint(&self) -> Option<Box<dyn SavedState>> {
        // A frozen table has nothing new to write.
        self.cfg
            .learning
            .then(|| Box::new(self.learner.state()) as Box<dyn SavedState>)
    }

    fn finish(&mut self, _: &mut TdPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        cx.counter("episodes_learned", u64::from(self.learner.episodes()));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use reflex_runtime::role::{parse_and_validate, parse_params};

    fn validate_params(t: &toml::Table) -> Result<(), String> {
        parse_and_validate::<TdNodeConfig>(t).map(|_| ())
    }

    #[test]
    fn params_default_to_table_3_and_name_bad_fields() {
        let cfg: TdNodeConfig = parse_params(&toml::Table::new()).unwrap();
        assert_eq!(
            (cfg.alpha, cfg.gamma, cfg.epsilon, cfg.lambda),
            (0.1, 0.7, 0.15, 0.8)
        );
        let t: toml::Table = toml::from_str("variant = \"q-lambda\"\ngamma = 2.0").unwrap();
        let e = validate_params(&t).unwrap_err();
        assert!(e.contains("gamma"), "{e}");
        let t: toml::Table = toml::from_str("variant = \"sarsa\"").unwrap();
        assert!(validate_params(&t).unwrap_err().contains("variant"));
        let t: toml::Table = toml::from_str("checkpoint = \"/nonexistent/q.json\"").unwrap();
        assert!(
            validate_params(&t)
                .unwrap_err()
                .contains("/nonexistent/q.json")
        );
    }
}
