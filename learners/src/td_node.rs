//! The `td-learner` role: a tabular Sarsa(λ) or Watkins Q(λ) learner
//! ([`TdControlLearner`]) as a graph node for the navigation world. On every `nav/state` it
//! learns on-line from the reward of the last action and answers with a `learner/command`
//! for the same tick: forward as throttle 1, a turn as ±`turn_deg` of steering. Once per
//! episode it publishes ε and the return on `learner/td`.
//!
//! Its Q table is checkpointed to `<run dir>/checkpoints/<node>.json` every
//! [`CHECKPOINT_EVERY_EPISODES`] episodes and at the end, through the same versioned
//! mechanism as every learner; a restarted learner resumes from it. `checkpoint = "path"`
//! starts from a saved table, `learning = false` freezes it (greedy, as `reflex eval` runs
//! it).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use reflex_runtime::checkpoint::{self, SavedState};
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Resume, Role, RoleError, Setup};
use reflex_runtime::samples::{NavState, SteeringCommand, TdLearnerStatus, TrialOutcome};
use reflex_runtime::topics;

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
    /// The turn actions' steering, degrees (the world's `turn_deg`).
    pub turn_deg: f64,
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
            turn_deg: 10.0,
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
        if !(self.turn_deg.is_finite() && self.turn_deg > 0.0) {
            return Err(format!(
                "turn_deg = {}: must be a positive number",
                self.turn_deg
            ));
        }
        if let Some(path) = &self.checkpoint {
            load(path)?;
        }
        Ok(())
    }
}

fn load(path: &Path) -> Result<TdControlState, String> {
    let state: TdControlState = checkpoint::load(path).map_err(|e| e.to_string())?;
    if state.q.states() != NAV_STATES || state.q.actions() != NAV_ACTIONS {
        return Err(format!(
            "checkpoint {}: a {}×{} table, the navigation world needs 81×3",
            path.display(),
            state.q.states(),
            state.q.actions()
        ));
    }
    Ok(state)
}

/// The navigation world's states (3⁴) and actions; the world's crate defines them, and a
/// unit test in `sensors` would catch a change, but this crate does not depend on it.
const NAV_STATES: usize = 81;
const NAV_ACTIONS: usize = 3;

fn build(setup: &Setup, cfg: &TdNodeConfig) -> Result<TdControlLearner, String> {
    let seed = setup.seed();
    let from = match setup.resume() {
        Resume::Handover(path) => Some((path, "taking over from")),
        Resume::Restart(path) => Some((path, "resuming from")),
        Resume::Fresh => cfg.checkpoint.clone().map(|p| (p, "starting from")),
    };
    match from {
        Some((path, how)) => {
            let state = load(&path)?;
            eprintln!(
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
            NAV_STATES,
            NAV_ACTIONS,
            seed,
        )),
    }
}

fn command(action: usize, turn_deg: f64) -> SteeringCommand {
    // The same mapping the world reads back (sensors' `nav_node::action_command`).
    let (steering, throttle) = match action {
        0 => (0.0, 1.0),
        1 => (turn_deg.to_radians(), 0.0),
        _ => (-turn_deg.to_radians(), 0.0),
    };
    SteeringCommand {
        steering,
        throttle,
        ..SteeringCommand::default()
    }
}

/// The td-learner node.
#[derive(Debug)]
pub struct TdNode {
    cfg: TdNodeConfig,
    learner: TdControlLearner,
    in_episode: bool,
}

/// Its ports.
#[derive(Debug)]
pub struct TdPorts {
    states: Input<NavState>,
    commands: Output<SteeringCommand>,
    status: Output<TdLearnerStatus>,
}

impl Role for TdNode {
    const NAME: &'static str = "td-learner";
    const SUMMARY: &'static str =
        "tabular Sarsa(λ) / Watkins Q(λ) for the navigation world (the navigation paper)";
    type Params = TdNodeConfig;
    type Ports = TdPorts;

    fn ports(p: &mut PortSet) -> Result<TdPorts, NodeError> {
        Ok(TdPorts {
            states: p.input("state", topics::NAV_STATE, "the world's state every tick")?,
            commands: p.output("command", topics::LEARNER_COMMAND, "one command per state")?,
            status: p.output(
                "status",
                topics::LEARNER_TD,
                "ε and the return, once per episode",
            )?,
        })
    }

    fn new(cfg: TdNodeConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        let learner = build(setup, &cfg).map_err(|e| format!("params: {e}"))?;
        Ok(Self {
            cfg,
            learner,
            in_episode: false,
        })
    }
}

impl TdNode {
    /// Learns from `s` and chooses the next action (`None` on a terminal tick).
    fn act(
        &mut self,
        s: &NavState,
        p: &mut TdPorts,
        cx: &mut Cx,
    ) -> Result<Option<usize>, RoleError> {
        let outcome = TrialOutcome::from_code(s.outcome).unwrap_or(TrialOutcome::Running);
        let state = (s.state as usize).min(NAV_STATES - 1);
        let learner = &mut self.learner;
        let action = if !self.cfg.learning {
            (!outcome.is_terminal()).then(|| learner.greedy(state))
        } else if s.step == 0 || !self.in_episode {
            self.in_episode = true;
            Some(learner.start_episode(state))
        } else {
            // Goal and collision are terminal (no value after them); a step limit is
            // not, the learner bootstraps from where the robot stopped.
            let terminal = matches!(outcome, TrialOutcome::Success | TrialOutcome::Failure);
            let next = learner.step(s.reward, (!terminal).then_some(state));
            if outcome.is_terminal() { None } else { next }
        };
        if outcome.is_terminal() && self.cfg.learning && self.in_episode {
            self.in_episode = false;
            learner.end_episode();
            let q_entries = learner.q().values().iter().filter(|v| **v != 0.0).count() as u32;
            let status = TdLearnerStatus {
                episodes: learner.episodes(),
                q_entries,
                epsilon: learner.epsilon(),
                last_return: s.episode_return,
                ..TdLearnerStatus::default()
            };
            p.status.publish(s.header.tick, status)?;
            if learner.episodes().is_multiple_of(CHECKPOINT_EVERY_EPISODES) {
                cx.request_checkpoint();
            }
        }
        Ok(action)
    }
}

impl LoopRole for TdNode {
    const SWAPPABLE: bool = true;

    fn on_wake(&mut self, p: &mut TdPorts, cx: &mut Cx) -> Result<(), RoleError> {
        for s in p.states.take()? {
            let action = self.act(&s, p, cx)?;
            let c = action.map_or_else(SteeringCommand::default, |a| command(a, self.cfg.turn_deg));
            p.commands.publish(s.header.tick, c)?;
            cx.tick(s.header.tick);
        }
        Ok(())
    }

    fn checkpoint(&self) -> Option<Box<dyn SavedState>> {
        // A frozen table has nothing new to write.
        self.cfg
            .learning
            .then(|| Box::new(self.learner.state()) as Box<dyn SavedState>)
    }

    fn finish(&mut self, _: &mut TdPorts, cx: &mut Cx) -> Result<(), RoleError> {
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
