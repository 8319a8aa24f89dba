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

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

use reflex_runtime::checkpoint::{self, CheckpointWriter};
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{
    LifecycleState, NavState, SteeringCommand, TdLearnerStatus, TrialOutcome,
};
use reflex_runtime::topics;

use crate::swap_role::SwapRole;
use crate::td_lambda::{
    Exploration, TdAlgorithm, TdControlConfig, TdControlLearner, TdControlState, TraceMode,
};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "td-learner",
    summary: "tabular Sarsa(λ) / Watkins Q(λ) for the navigation world (the navigation paper)",
    publishes: &["learner/command", "learner/td", "graph/status"],
    subscribes: &["nav/state", "graph/control"],
    clock: false,
    background: false,
    validate_params,
    run,
};

/// Episodes between the checkpoints a running learner writes.
pub const CHECKPOINT_EVERY_EPISODES: u32 = 25;

/// The node's parameters. Defaults: the navigation paper's Table 3 (α 0.1, γ 0.7,
/// ε 0.15, λ 0.8), Sarsa(λ), replacing traces.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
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

/// Where a learner node's checkpoint goes in a run directory.
pub fn checkpoint_path(run_dir: &Path, node: &str) -> PathBuf {
    run_dir.join("checkpoints").join(format!("{node}.json"))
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

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let cfg: TdNodeConfig = parse_params(params)?;
    cfg.validate()
}

fn build(ctx: &NodeContext, cfg: &TdNodeConfig) -> Result<TdControlLearner, String> {
    let seed = ctx.seed();
    let swap = ctx
        .swap_checkpoint
        .as_ref()
        .filter(|p| !p.as_os_str().is_empty());
    let own = checkpoint_path(&ctx.run_dir, ctx.name());
    let from = if let Some(path) = swap {
        Some((path.clone(), "taking over from"))
    } else if ctx.incarnation > 0 && ctx.swap_checkpoint.is_none() && own.is_file() {
        Some((own, "resuming from"))
    } else {
        cfg.checkpoint.clone().map(|p| (p, "starting from"))
    };
    match from {
        Some((path, how)) => {
            let state = load(&path)?;
            eprintln!(
                "{}: incarnation {}: {how} {} after {} episodes",
                ctx.name(),
                ctx.incarnation,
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

fn run(mut ctx: NodeContext) -> RoleResult {
    let cfg: TdNodeConfig = ctx.params()?;
    cfg.validate().map_err(|e| format!("params: {e}"))?;
    let mut learner = build(&ctx, &cfg).map_err(|e| format!("params: {e}"))?;
    let states = ctx.subscriber(&topics::NAV_STATE)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    let mut commands = ctx.publisher(&topics::LEARNER_COMMAND)?;
    let mut status = ctx.publisher(&topics::LEARNER_TD)?;
    let mut role = SwapRole::of(&ctx);
    if !role.incoming() {
        ctx.report_ready()?;
    }
    let ws = waitset()?;
    let _g1 = ws.attach_notification(states.listener()).map_err(ipc_err)?;
    let _g2 = ws
        .attach_notification(control.listener())
        .map_err(ipc_err)?;
    let mut checkpoints = CheckpointWriter::new(checkpoint_path(&ctx.run_dir, ctx.name()));
    let mut in_episode = false;
    let mut error: Option<Box<dyn std::error::Error + Send + Sync>> = None;
    loop {
        if let Some(path) = role.read_control(&ctx, &control)? {
            // A 81×3 table: small enough to write in the loop.
            checkpoint::save(&path, &learner.state())?;
            ctx.report_state(
                LifecycleState::CheckpointWritten,
                u64::from(learner.episodes()),
            )?;
        }
        let mut pending: Vec<NavState> = Vec::new();
        states.drain(|s| pending.push(*s))?;
        for s in pending {
            let outcome = TrialOutcome::from_code(s.outcome).unwrap_or(TrialOutcome::Running);
            let state = (s.state as usize).min(NAV_STATES - 1);
            let action = if !cfg.learning {
                (!outcome.is_terminal()).then(|| learner.greedy(state))
            } else if s.step == 0 || !in_episode {
                in_episode = true;
                Some(learner.start_episode(state))
            } else {
                // Goal and collision are terminal (no value after them); a step limit is
                // not, the learner bootstraps from where the robot stopped.
                let terminal = matches!(outcome, TrialOutcome::Success | TrialOutcome::Failure);
                let next = learner.step(s.reward, (!terminal).then_some(state));
                if outcome.is_terminal() { None } else { next }
            };
            if outcome.is_terminal() && cfg.learning && in_episode {
                in_episode = false;
                learner.end_episode();
                let q_entries = learner.q().values().iter().filter(|v| **v != 0.0).count() as u32;
                status.publish(
                    s.header.tick,
                    TdLearnerStatus {
                        episodes: learner.episodes(),
                        q_entries,
                        epsilon: learner.epsilon(),
                        last_return: s.episode_return,
                        ..TdLearnerStatus::default()
                    },
                )?;
                if role.owns_checkpoint()
                    && learner.episodes().is_multiple_of(CHECKPOINT_EVERY_EPISODES)
                {
                    checkpoints.submit(learner.state())?;
                }
            }
            let c = action.map_or_else(SteeringCommand::default, |a| command(a, cfg.turn_deg));
            if let Err(e) = commands.publish(s.header.tick, c) {
                error = Some(e.into());
            }
            ctx.tick(s.header.tick);
            if role.answered() {
                ctx.report_ready()?;
            }
        }
        if error.is_some() {
            break;
        }
        match ws.wait_and_process_once(|_| CallbackProgression::Continue) {
            Ok(r) if ctx.stop_requested(&r) => break,
            Ok(_) => {}
            Err(e) => {
                error = Some(ipc_err(e).into());
                break;
            }
        }
    }
    ctx.leave_loop();
    let saved = if role.owns_checkpoint() && cfg.learning {
        checkpoints.finish(&learner.state())
    } else {
        checkpoints.abandon();
        Ok(())
    };
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&states);
    ctx.stats.record_subscriber(&control);
    ctx.stats.record_publisher(&commands);
    ctx.stats.record_publisher(&status);
    ctx.stats
        .counters
        .insert("episodes_learned".into(), u64::from(learner.episodes()));
    ctx.write_stats()?;
    if let Some(e) = error {
        return Err(e);
    }
    saved?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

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
