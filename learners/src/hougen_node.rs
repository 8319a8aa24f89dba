//! The `hougen-learner` role: a [`HougenLearner`] as a graph node, over any world that is a
//! [`TrialTask`] (the trailer world is). On every state it answers with a command for the
//! same tick; on a trial's last tick it learns
//! from the outcome and answers with a neutral command. When it stops it writes its
//! checkpoint to `<run dir>/checkpoints/<node>.json`, and every
//! [`CHECKPOINT_EVERY_TRIALS`] trials on the way, so a restarted learner (after a crash)
//! resumes from what it had learned instead of starting over.
//!
//! Params are either a fresh [`HougenConfig`] (every field optional), or
//! `checkpoint = "path"` to start from a saved learner, optionally with `learning = false`
//! to freeze it (what `reflex eval` does).

use std::marker::PhantomData;
use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use serde::Deserialize;

use reflex_runtime::actuation;
use reflex_runtime::checkpoint::{self, SavedState};
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Resume, Role, RoleError, Setup, parse_params};
use reflex_runtime::world::Checked;

use crate::status::{LEARNER_PARTITION, LearnerPartition, PARTITION_MAX_DIMS, PARTITION_MAX_UNITS};
use crate::task::TrialTask;

use crate::hougen::{HougenConfig, HougenLearner, TrailerLearner};

/// Trials between the checkpoints a running learner writes.
pub const CHECKPOINT_EVERY_TRIALS: u32 = 25;

/// The node's parameters: a fresh [`HougenConfig`] (every field optional), or
/// `checkpoint = "path"` to start from a saved learner, then with only `learning`
/// (`false` freezes it, what `reflex eval` does).
#[derive(Debug, Clone, PartialEq, Deserialize, schemars::JsonSchema)]
pub struct HougenParams {
    /// Start from this checkpoint: its configuration and what it learned.
    #[serde(default)]
    pub checkpoint: Option<PathBuf>,
    /// The learner's configuration (with `checkpoint`: only `learning` applies).
    #[serde(flatten)]
    pub config: HougenConfig,
}

impl Params for HougenParams {
    fn check_keys(params: &toml::Table) -> Result<(), String> {
        let mut rest = params.clone();
        match rest.remove("checkpoint") {
            // Fresh: the config denies unknown keys itself.
            None => parse_params::<HougenConfig>(&rest).map(|_| ()),
            Some(toml::Value::String(_)) => {
                rest.remove("learning");
                match rest.keys().next() {
                    Some(key) => Err(format!(
                        "{key}: cannot be combined with `checkpoint`; the checkpoint holds the learner's configuration (only `learning` may be set)"
                    )),
                    None => Ok(()),
                }
            }
            Some(v) => Err(format!("checkpoint = {v}: must be a path string")),
        }
    }

    fn validate(&self) -> Result<(), String> {
        // A checkpoint is read here too, so a bad file stops the launch before any
        // process starts.
        match &self.checkpoint {
            Some(path) => load_checkpoint(path).map(|_| ()),
            None => self.config.validate(),
        }
    }
}

/// Reads a Hougen checkpoint as a learner would start from it: the file checked, then the
/// state's consistency; the error names the file.
pub fn load_checkpoint(path: &Path) -> Result<HougenLearner, String> {
    let mut learner: HougenLearner = checkpoint::load(path).map_err(|e| e.to_string())?;
    learner
        .validate()
        .map_err(|e| format!("checkpoint {}: {e}", path.display()))?;
    learner.start_fresh_trial();
    Ok(learner)
}

fn build_learner(setup: &Setup, params: &HougenParams) -> Result<HougenLearner, String> {
    let resume = setup.resume();
    // The incoming side of a hot-swap takes over the outgoing learner's state; a restart
    // carries on from the last checkpoint of this run (unless the graph names one).
    if let Some(path) = resume
        .path()
        .filter(|_| matches!(resume, Resume::Handover(_)) || params.checkpoint.is_none())
    {
        let learner = load_checkpoint(path)?;
        resume.announce(setup, &format!("at trial {}", learner.trial()));
        return Ok(learner);
    }
    match &params.checkpoint {
        Some(p) => {
            let mut learner = load_checkpoint(p)?;
            learner.set_learning(params.config.learning);
            Ok(learner)
        }
        None => {
            let mut rng = ChaCha8Rng::seed_from_u64(setup.seed());
            Ok(HougenLearner::new(params.config.clone(), &mut rng))
        }
    }
}

/// The learner's input partition as a `learner/partition` sample (header left to the
/// publisher). Config validation bounds inputs and units to the sample's capacity.
pub fn partition_sample(learner: &HougenLearner) -> LearnerPartition {
    let layer = learner.input_layer();
    let axes = learner.config().axes();
    let mut p = LearnerPartition {
        trial: learner.trial().saturating_sub(1),
        dims: layer.dims().min(PARTITION_MAX_DIMS) as u32,
        learned: u32::from(learner.config().variant.learned_partition()),
        ..LearnerPartition::default()
    };
    for d in 0..p.dims as usize {
        let w = layer.weights(d);
        let n = w.len().min(PARTITION_MAX_UNITS);
        p.units[d] = n as u32;
        p.weights[d][..n].copy_from_slice(&w[..n]);
        if let Some(a) = axes.get(d) {
            p.min[d] = a.min;
            p.max[d] = a.max;
        }
    }
    p
}

/// The hougen-learner node over world state `S`.
#[derive(Debug)]
pub struct HougenNode<S> {
    learner: HougenLearner,
    checked_inputs: bool,
    _world: PhantomData<S>,
}

/// Its ports.
#[derive(Debug)]
pub struct HougenPorts<S: TrialTask> {
    states: Input<S>,
    commands: Output<S::Command>,
    partitions: Output<LearnerPartition>,
}

impl<S: TrialTask> Role for HougenNode<S> {
    const NAME: &'static str = "hougen-learner";
    const SUMMARY: &'static str =
        "Hougen's trailer-backing learners (fixed/learned partition, individual/cooperative)";
    type Params = HougenParams;
    type Ports = HougenPorts<S>;

    fn ports(p: &mut PortSet) -> Result<HougenPorts<S>, NodeError> {
        Ok(HougenPorts {
            states: p.input("state", S::TOPIC, "the world's state every tick")?,
            commands: p.output("command", actuation::proposed(), "one command per state")?,
            partitions: p.output(
                "partition",
                LEARNER_PARTITION,
                "the input partition, at the start and after every trial",
            )?,
        })
    }

    fn new(params: HougenParams, setup: &mut Setup) -> Result<Self, RoleError> {
        let learner = build_learner(setup, &params).map_err(|e| format!("params: {e}"))?;
        Ok(Self {
            learner,
            checked_inputs: false,
            _world: PhantomData,
        })
    }
}

impl<S: TrialTask> HougenNode<S> {
    /// The world must have as many inputs as the learner takes.
    fn check_inputs(&mut self, s: &S) -> Result<(), RoleError> {
        if self.checked_inputs {
            return Ok(());
        }
        let inputs = self.learner.config().inputs;
        let (_, world_inputs) = s.inputs();
        if world_inputs != inputs {
            return Err(format!(
                "the world has {}, so {world_inputs} inputs, but the learner takes {inputs}; set the learner's params.inputs = {world_inputs}",
                s.describe_inputs()
            )
            .into());
        }
        self.checked_inputs = true;
        Ok(())
    }

    /// The command for `s`; on a trial's last tick, learns and publishes the partition.
    fn answer(
        &mut self,
        s: &S,
        p: &mut HougenPorts<S>,
        cx: &mut Cx,
    ) -> Result<S::Command, RoleError> {
        let Some(outcome) = s.outcome() else {
            return Err(format!(
                "{} tick {} has an unknown outcome code; not learning from it",
                p.states.topic(),
                s.header().tick
            )
            .into());
        };
        if !outcome.is_terminal() {
            let (x, _) = s.inputs();
            let inputs = self.learner.config().inputs.min(x.len());
            let u = self.learner.act(&x[..inputs]);
            return Ok(s.command(u, self.learner.config().throttle));
        }
        self.learner.end_trial(outcome);
        p.partitions
            .publish(s.header().tick, partition_sample(&self.learner))?;
        let learned = self.learner.trial() - 1;
        if self.learner.config().learning
            && learned > 0
            && learned.is_multiple_of(CHECKPOINT_EVERY_TRIALS)
        {
            cx.request_checkpoint();
        }
        Ok(S::Command::default())
    }
}

impl<S: TrialTask> LoopRole for HougenNode<S> {
    const SWAPPABLE: bool = true;

    fn on_ready(&mut self, p: &mut HougenPorts<S>, _: &mut Cx) -> Result<(), RoleError> {
        p.partitions.publish(0, partition_sample(&self.learner))?;
        Ok(())
    }

    fn on_wake(&mut self, p: &mut HougenPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        for s in p.states.take()? {
            let s = Checked::of(s, cx);
            let (s, command) = match s {
                Checked::Sane(s) => {
                    self.check_inputs(&s)?;
                    (s, self.answer(&s, p, cx)?)
                }
                // Nothing learned from it; the neutral command answers its tick.
                Checked::Insane(s) => (s, S::Command::default()),
            };
            p.commands.publish(s.header().tick, command)?;
            cx.tick(s.header().tick);
        }
        Ok(())
    }

    fn checkpoint(&self) -> Option<Box<dyn SavedState>> {
        // The learner is written even when frozen: the run's checkpoint is its state.
        Some(Box::new(self.learner.clone()))
    }

    fn finish(&mut self, _: &mut HougenPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        cx.counter("trials_learned", u64::from(self.learner.trial() - 1));
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn table(text: &str) -> toml::Table {
        toml::from_str(text).unwrap()
    }

    fn params(text: &str) -> Result<HougenParams, String> {
        reflex_runtime::role::parse_and_validate(&table(text))
    }

    #[test]
    fn params_are_a_config_or_a_checkpoint() {
        let p = params("variant = \"fixed-individual\"\nunits = 6").unwrap();
        assert_eq!((p.config.units, p.checkpoint), (6, None));
        let e = params("checkpoint = \"a.json\"\nunits = 6").unwrap_err();
        assert!(e.starts_with("units: cannot be combined"), "{e}");
        let e = params("checkpoint = 3").unwrap_err();
        assert!(e.contains("path string"), "{e}");
        let e = params("units = 99").unwrap_err();
        assert!(e.starts_with("units = 99"), "{e}");
        let e = params("unit = 9").unwrap_err();
        assert!(e.contains("unit"), "{e}");
        let e = params("checkpoint = \"/nonexistent/learner.json\"\nlearning = false").unwrap_err();
        assert!(e.contains("/nonexistent/learner.json"), "{e}");
    }
}
