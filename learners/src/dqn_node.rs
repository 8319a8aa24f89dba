//! The `dqn-learner` role: a [`DqnAgent`] as a graph node for the TurtleBot3 worlds. On
//! every `turtlebot/state` it stores the transition that led there, trains, and answers
//! with a `learner/command` for the same tick: throttle 1 (the constant forward speed) and
//! the chosen action's yaw rate as `steering`. Once per episode it publishes ε, the loss
//! and the mean max Q on `learner/dqn`.
//!
//! The network's input width and output count come from the first state (beams + goal
//! bearing and distance, + nearest range and index in stages 2–4; the world's actions), so
//! the graph file says them once, in the world's params. Weights go to
//! `<run dir>/checkpoints/<node>.json` every [`CHECKPOINT_EVERY_EPISODES`] episodes and at
//! the end through the versioned checkpoint mechanism; a restarted or hot-swapped learner
//! resumes from them (with an empty replay buffer). `checkpoint = "path"` starts from a
//! saved network, `learning = false` freezes it (greedy, as `reflex eval` runs it).

use std::path::{Path, PathBuf};

use iceoryx2::prelude::*;
use serde::{Deserialize, Serialize};

use reflex_runtime::checkpoint::{self, CheckpointWriter};
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{
    DqnLearnerStatus, LifecycleState, SteeringCommand, TrialOutcome, TurtleState,
};
use reflex_runtime::topics;

use crate::dqn::{DqnAgent, DqnConfig, DqnState, EpisodeStats};
use crate::swap_role::SwapRole;

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "dqn-learner",
    summary: "deep Q-learning (ROBOTIS's TurtleBot3 DQN: MLP, replay, target network; Double DQN optional)",
    publishes: &["learner/command", "learner/dqn", "graph/status"],
    subscribes: &["turtlebot/state", "graph/control"],
    clock: false,
    background: false,
    validate_params,
    run,
};

/// Episodes between the checkpoints a running learner writes.
pub const CHECKPOINT_EVERY_EPISODES: u32 = 25;

/// The DQN variants `--learner` names.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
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
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct DqnNodeConfig {
    /// `dqn` or `double-dqn` (what `--learner` sets; `double-dqn` sets `double`).
    pub variant: DqnVariant,
    /// The DQN's parameters.
    #[serde(flatten)]
    pub dqn: DqnConfig,
    /// Scale the inputs to about [−1, 1] (ranges and distances by the LiDAR's maximum,
    /// bearings by π, the nearest beam's index by the beam count). ROBOTIS fed raw values.
    pub normalize_inputs: bool,
    /// Append each beam's change since the last step (scaled like the ranges), so the
    /// network sees which way the cylinders move; off, as ROBOTIS's state. One scan is
    /// not Markov in stage 3, where the cylinders orbit faster than the robot drives.
    pub scan_deltas: bool,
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
    pub fn inputs(&self) -> Observation {
        Observation {
            normalize: self.normalize_inputs,
            scan_deltas: self.scan_deltas,
        }
    }

    fn validate(&self) -> Result<(), String> {
        self.agent_config().validate().map_err(|e| e.to_string())?;
        if let Some(path) = &self.checkpoint {
            checkpoint::load::<DqnState>(path).map_err(|e| e.to_string())?;
        }
        Ok(())
    }
}

/// The network input for a state: the scan, the goal's bearing and distance, and in
/// stages 2–4 the nearest return's range and beam index (ROBOTIS's 26 or 28 values).
pub fn observation(s: &TurtleState, normalize: bool, out: &mut Vec<f32>) {
    out.clear();
    let max = if normalize {
        s.range_max.max(1e-6)
    } else {
        1.0
    };
    out.extend(s.scan().iter().map(|r| r / max));
    let pi = if normalize { std::f32::consts::PI } else { 1.0 };
    out.push(s.goal_heading as f32 / pi);
    out.push(s.goal_distance as f32 / max);
    if s.stage >= 2 {
        out.push(s.nearest_range as f32 / max);
        let beams = if normalize {
            s.beam_count.max(1) as f32
        } else {
            1.0
        };
        out.push(s.nearest_index as f32 / beams);
    }
}

/// The input width [`observation`] gives for a state.
pub fn observation_width(s: &TurtleState) -> usize {
    s.scan().len() + 2 + if s.stage >= 2 { 2 } else { 0 }
}

/// How a learner turns states into network inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Observation {
    /// See [`DqnNodeConfig::normalize_inputs`].
    pub normalize: bool,
    /// See [`DqnNodeConfig::scan_deltas`].
    pub scan_deltas: bool,
}

impl Observation {
    /// The input width for a state.
    pub fn width(&self, s: &TurtleState) -> usize {
        observation_width(s) + if self.scan_deltas { s.scan().len() } else { 0 }
    }

    /// The inputs for `s`, given the previous step's scan (`None` at an episode's start:
    /// no change).
    pub fn fill(&self, s: &TurtleState, previous: Option<&[f32]>, out: &mut Vec<f32>) {
        observation(s, self.normalize, out);
        if self.scan_deltas {
            let max = if self.normalize {
                s.range_max.max(1e-6)
            } else {
                1.0
            };
            let scan = s.scan();
            match previous.filter(|p| p.len() == scan.len()) {
                Some(p) => out.extend(scan.iter().zip(p).map(|(r, q)| (r - q) / max)),
                None => out.extend(std::iter::repeat_n(0.0, scan.len())),
            }
        }
    }
}

/// Whether a step's transition ends the value chain: only a collision does (ROBOTIS:
/// a goal respawns and the step limit is a time-out, both bootstrapped).
pub fn is_terminal(s: &TurtleState) -> bool {
    s.outcome == TrialOutcome::Failure.code()
}

/// The command for action `a` in a world with `s`'s action set.
pub fn command(s: &TurtleState, a: usize) -> SteeringCommand {
    SteeringCommand {
        steering: TurtleState::action_yaw_rate(
            a,
            s.action_count as usize,
            f64::from(s.max_angular_speed),
        ),
        throttle: 1.0,
        ..SteeringCommand::default()
    }
}

/// What a [`TurtleDqn`] made of one state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Decision {
    /// The action to take (`None` on an episode's last tick, or frozen and over).
    pub action: Option<usize>,
    /// The episode's statistics, on its last tick while learning.
    pub episode_end: Option<EpisodeStats>,
}

/// The learner's side of the TurtleBot3 loop, one state at a time, shared by the node and
/// by in-process training: the transition that led to each state is stored and trained on,
/// then the next action is chosen.
#[derive(Debug, Clone)]
pub struct TurtleDqn {
    agent: DqnAgent,
    inputs: Observation,
    learning: bool,
    pending: Option<(Vec<f32>, usize)>,
    x: Vec<f32>,
    previous_scan: Vec<f32>,
}

impl TurtleDqn {
    /// Drives `agent`, whose input width is `inputs.width`; `learning = false` acts
    /// greedily and never trains.
    pub fn new(agent: DqnAgent, inputs: Observation, learning: bool) -> Self {
        Self {
            agent,
            inputs,
            learning,
            pending: None,
            x: Vec::new(),
            previous_scan: Vec::new(),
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

    /// Handles the state of one tick. Errors if the state does not fit the network.
    pub fn on_state(&mut self, s: &TurtleState) -> Result<Decision, String> {
        if self.inputs.width(s) != self.agent.inputs() {
            return Err(format!(
                "turtlebot/state gives {} inputs (beams {}, stage {}, scan_deltas {}), the network takes {}",
                self.inputs.width(s),
                s.beam_count,
                s.stage,
                self.inputs.scan_deltas,
                self.agent.inputs()
            ));
        }
        let previous = (s.step > 0).then_some(self.previous_scan.as_slice());
        self.inputs.fill(s, previous, &mut self.x);
        self.previous_scan.clear();
        self.previous_scan.extend_from_slice(s.scan());
        if s.step == 0 {
            // A new episode: the last one's final transition went in on its last tick.
            self.pending = None;
        }
        let over = s.episode_over != 0;
        if !self.learning {
            return Ok(Decision {
                action: (!over).then(|| self.agent.greedy(&self.x)),
                episode_end: None,
            });
        }
        if let Some((state, action)) = self.pending.take() {
            self.agent
                .observe(&state, action, s.reward, &self.x, is_terminal(s));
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

/// Where a learner node's checkpoint goes in a run directory.
pub fn checkpoint_path(run_dir: &Path, node: &str) -> PathBuf {
    run_dir.join("checkpoints").join(format!("{node}.json"))
}

/// Every key the role's params take.
pub const PARAM_KEYS: &[&str] = &[
    "variant",
    "normalize_inputs",
    "scan_deltas",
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
];

fn validate_params(params: &toml::Table) -> Result<(), String> {
    if let Some(k) = params.keys().find(|k| !PARAM_KEYS.contains(&k.as_str())) {
        return Err(format!(
            "unknown field `{k}`, expected one of {}",
            PARAM_KEYS.join(", ")
        ));
    }
    let cfg: DqnNodeConfig = parse_params(params)?;
    cfg.validate()
}

/// Where this incarnation's network comes from, decided before the first state arrives.
fn source(ctx: &NodeContext, cfg: &DqnNodeConfig) -> Option<(PathBuf, &'static str)> {
    let swap = ctx
        .swap_checkpoint
        .as_ref()
        .filter(|p| !p.as_os_str().is_empty());
    let own = checkpoint_path(&ctx.run_dir, ctx.name());
    if let Some(path) = swap {
        Some((path.clone(), "taking over from"))
    } else if ctx.incarnation > 0 && ctx.swap_checkpoint.is_none() && own.is_file() {
        Some((own, "resuming from"))
    } else {
        cfg.checkpoint.clone().map(|p| (p, "starting from"))
    }
}

fn build(ctx: &NodeContext, cfg: &DqnNodeConfig, first: &TurtleState) -> Result<DqnAgent, String> {
    let inputs = cfg.inputs().width(first);
    let actions = (first.action_count as usize).max(1);
    match source(ctx, cfg) {
        Some((path, how)) => {
            let state: DqnState = checkpoint::load(&path).map_err(|e| e.to_string())?;
            eprintln!(
                "{}: incarnation {}: {how} {} after {} episodes",
                ctx.name(),
                ctx.incarnation,
                path.display(),
                state.episodes
            );
            DqnAgent::from_state(state, inputs, actions, ctx.seed())
                .map_err(|e| format!("{}: {e}", path.display()))
        }
        None => DqnAgent::new(cfg.agent_config(), inputs, actions, ctx.seed())
            .map_err(|e| e.to_string()),
    }
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let cfg: DqnNodeConfig = ctx.params()?;
    cfg.validate().map_err(|e| format!("params: {e}"))?;
    let states = ctx.subscriber(&topics::TURTLEBOT_STATE)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    let mut commands = ctx.publisher(&topics::LEARNER_COMMAND)?;
    let mut status = ctx.publisher(&topics::LEARNER_DQN)?;
    let mut role = SwapRole::of(&ctx);
    if !role.incoming() {
        ctx.report_ready()?;
    }
    let ws = waitset()?;
    let _g1 = ws.attach_notification(states.listener()).map_err(ipc_err)?;
    let _g2 = ws
        .attach_notification(control.listener())
        .map_err(ipc_err)?;
    let mut checkpoints: CheckpointWriter<DqnState> =
        CheckpointWriter::new(checkpoint_path(&ctx.run_dir, ctx.name()));
    let mut learner: Option<TurtleDqn> = None;
    let mut error: Option<Box<dyn std::error::Error + Send + Sync>> = None;
    loop {
        if let Some(path) = role.read_control(&ctx, &control)? {
            let Some(l) = &learner else {
                return Err("asked for a hand-over checkpoint before the first state".into());
            };
            // About 25 k floats of JSON: a few ms, on tmpfs.
            checkpoint::save(&path, &l.agent().state())?;
            ctx.report_state(
                LifecycleState::CheckpointWritten,
                u64::from(l.agent().episodes()),
            )?;
        }
        let mut arrived: Vec<TurtleState> = Vec::new();
        states.drain(|s| arrived.push(*s))?;
        for s in arrived {
            if learner.is_none() {
                let agent = build(&ctx, &cfg, &s).map_err(|e| format!("params: {e}"))?;
                learner = Some(TurtleDqn::new(agent, cfg.inputs(), cfg.learning));
            }
            let Some(l) = learner.as_mut() else { continue };
            let decision = l.on_state(&s)?;
            if let Some(stats) = decision.episode_end {
                let a = l.agent();
                status.publish(
                    s.header.tick,
                    DqnLearnerStatus {
                        episodes: a.episodes(),
                        replay_len: a.replay_len() as u32,
                        updates: a.updates(),
                        epsilon: a.epsilon(),
                        loss: stats.loss,
                        mean_max_q: stats.mean_max_q,
                        last_return: s.episode_return,
                        steps: s.step,
                        goals: s.goals,
                        ..DqnLearnerStatus::default()
                    },
                )?;
                if role.owns_checkpoint() && a.episodes().is_multiple_of(CHECKPOINT_EVERY_EPISODES)
                {
                    checkpoints.submit(a.state())?;
                }
            }
            let c = decision
                .action
                .map_or_else(SteeringCommand::default, |act| command(&s, act));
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
    let saved = match (&learner, role.owns_checkpoint() && cfg.learning) {
        (Some(l), true) => checkpoints.finish(&l.agent().state()),
        _ => {
            checkpoints.abandon();
            Ok(())
        }
    };
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&states);
    ctx.stats.record_subscriber(&control);
    ctx.stats.record_publisher(&commands);
    ctx.stats.record_publisher(&status);
    if let Some(a) = learner.as_ref().map(TurtleDqn::agent) {
        ctx.stats
            .counters
            .insert("episodes_learned".into(), u64::from(a.episodes()));
        ctx.stats.counters.insert("updates".into(), a.updates());
    }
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

    #[test]
    fn observations_are_robotis_26_and_28_inputs() {
        let mut s = TurtleState {
            beam_count: 24,
            stage: 1,
            range_max: 3.5,
            goal_heading: std::f64::consts::FRAC_PI_2,
            goal_distance: 1.75,
            nearest_range: 0.35,
            nearest_index: 6,
            action_count: 5,
            max_angular_speed: 1.5,
            ..TurtleState::default()
        };
        s.ranges[..24].fill(3.5);
        let mut x = Vec::new();
        observation(&s, true, &mut x);
        assert_eq!(x.len(), 26);
        assert_eq!((x[0], x[24], x[25]), (1.0, 0.5, 0.5));
        s.stage = 2;
        observation(&s, false, &mut x);
        assert_eq!(x.len(), 28);
        assert_eq!((x[26], x[27]), (0.35, 6.0));
        // Scan deltas: one more input per beam, zero at an episode's start.
        let with = Observation {
            normalize: true,
            scan_deltas: true,
        };
        s.stage = 1;
        assert_eq!(with.width(&s), 50);
        with.fill(&s, None, &mut x);
        assert_eq!(x.len(), 50);
        assert!(x[26..].iter().all(|d| *d == 0.0));
        let mut before = vec![3.5f32; 24];
        before[0] = 1.75;
        with.fill(&s, Some(&before), &mut x);
        assert_eq!((x[26], x[27]), (0.5, 0.0));
        assert_eq!(command(&s, 0).steering, 1.5);
        assert_eq!(command(&s, 3).steering, -0.75);
        assert_eq!(command(&s, 2).throttle, 1.0);
    }
}
