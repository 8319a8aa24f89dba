//! The `hougen-learner` role: a [`HougenLearner`] as a graph node. On every `trailer/state`
//! it answers with a `learner/command` for the same tick; on a trial's last tick it learns
//! from the outcome and answers with a neutral command. When it stops it writes its
//! checkpoint to `<run dir>/checkpoints/<node>.json`, and every
//! [`CHECKPOINT_EVERY_TRIALS`] trials on the way, so a restarted learner (after a crash)
//! resumes from what it had learned instead of starting over.
//!
//! Params are either a fresh [`HougenConfig`] (every field optional), or
//! `checkpoint = "path"` to start from a saved learner, optionally with `learning = false`
//! to freeze it (what `reflex eval` does).

use std::path::{Path, PathBuf};

use iceoryx2::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use reflex_runtime::checkpoint::{self, CheckpointWriter};
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{
    LearnerPartition, LifecycleState, PARTITION_MAX_DIMS, PARTITION_MAX_UNITS, SteeringCommand,
    TrailerState, TrialOutcome,
};
use reflex_runtime::topics;

use crate::hougen::{HougenConfig, HougenLearner, TrailerLearner};
use crate::swap_role::SwapRole;

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "hougen-learner",
    summary: "Hougen's trailer-backing learners (fixed/learned partition, individual/cooperative)",
    publishes: &["learner/command", "learner/partition", "graph/status"],
    subscribes: &["trailer/state", "graph/control"],
    clock: false,
    background: false,
    validate_params,
    run,
};

/// Trials between the checkpoints a running learner writes.
pub const CHECKPOINT_EVERY_TRIALS: u32 = 25;

/// Where a learner node's checkpoint goes in a run directory.
pub fn checkpoint_path(run_dir: &Path, node: &str) -> PathBuf {
    run_dir.join("checkpoints").join(format!("{node}.json"))
}

/// Where the node's learner comes from.
#[derive(Debug, Clone, PartialEq)]
enum LearnerSource {
    Fresh(HougenConfig),
    Checkpoint {
        path: PathBuf,
        learning: Option<bool>,
    },
}

fn learner_source(params: &toml::Table) -> Result<LearnerSource, String> {
    let mut params = params.clone();
    match params.remove("checkpoint") {
        None => {
            let cfg: HougenConfig = parse_params(&params)?;
            cfg.validate()?;
            Ok(LearnerSource::Fresh(cfg))
        }
        Some(toml::Value::String(path)) => {
            let learning = match params.remove("learning") {
                None => None,
                Some(toml::Value::Boolean(b)) => Some(b),
                Some(v) => return Err(format!("learning = {v}: must be true or false")),
            };
            if let Some(key) = params.keys().next() {
                return Err(format!(
                    "{key}: cannot be combined with `checkpoint`; the checkpoint holds the learner's configuration (only `learning` may be set)"
                ));
            }
            Ok(LearnerSource::Checkpoint {
                path: PathBuf::from(path),
                learning,
            })
        }
        Some(v) => Err(format!("checkpoint = {v}: must be a path string")),
    }
}

fn load_checkpoint(path: &Path) -> Result<HougenLearner, String> {
    let mut learner: HougenLearner = checkpoint::load(path).map_err(|e| e.to_string())?;
    learner
        .validate()
        .map_err(|e| format!("checkpoint {}: {e}", path.display()))?;
    learner.start_fresh_trial();
    Ok(learner)
}

fn validate_params(params: &toml::Table) -> Result<(), String> {
    // A checkpoint is read here too, so a bad file stops the launch before any process
    // starts.
    if let LearnerSource::Checkpoint { path, .. } = learner_source(params)? {
        load_checkpoint(&path)?;
    }
    Ok(())
}

pub use crate::swap_role::SHADOW_TICKS;

fn build_learner(ctx: &NodeContext) -> Result<HougenLearner, String> {
    if let Some(path) = ctx
        .swap_checkpoint
        .as_ref()
        .filter(|p| !p.as_os_str().is_empty())
    {
        // The incoming side of a hot-swap: the outgoing learner's state.
        let learner = load_checkpoint(path)?;
        eprintln!(
            "{}: incarnation {}: taking over from {} at trial {}",
            ctx.name(),
            ctx.incarnation,
            path.display(),
            learner.trial()
        );
        return Ok(learner);
    }
    match learner_source(&ctx.spec.params())? {
        LearnerSource::Fresh(config) => {
            let own = checkpoint_path(&ctx.run_dir, ctx.name());
            if ctx.incarnation > 0 && ctx.swap_checkpoint.is_none() && own.is_file() {
                // A restart: carry on from the last checkpoint of this run.
                let learner = load_checkpoint(&own)?;
                eprintln!(
                    "{}: restart {}: resuming from {} at trial {}",
                    ctx.name(),
                    ctx.incarnation,
                    own.display(),
                    learner.trial()
                );
                return Ok(learner);
            }
            let mut rng = ChaCha8Rng::seed_from_u64(ctx.seed());
            Ok(HougenLearner::new(config, &mut rng))
        }
        LearnerSource::Checkpoint { path, learning } => {
            let mut learner = load_checkpoint(&path)?;
            if let Some(on) = learning {
                learner.set_learning(on);
            }
            Ok(learner)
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

fn run(mut ctx: NodeContext) -> RoleResult {
    let mut learner = build_learner(&ctx).map_err(|e| format!("params: {e}"))?;
    let throttle = learner.config().throttle;
    let inputs = learner.config().inputs;
    let states = ctx.subscriber(&topics::TRAILER_STATE)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    let mut commands = ctx.publisher(&topics::LEARNER_COMMAND)?;
    let mut partitions = ctx.publisher(&topics::LEARNER_PARTITION)?;
    // The incoming side of a hot-swap shadows: it answers every tick (the supervisor
    // ignores it until it is authorized) and reports ready once it keeps up.
    let mut role = SwapRole::of(&ctx);
    if !role.incoming() {
        partitions.publish(0, partition_sample(&learner))?;
        ctx.report_ready()?;
    }

    let ws = waitset()?;
    let _guard = ws.attach_notification(states.listener()).map_err(ipc_err)?;
    let _control_guard = ws
        .attach_notification(control.listener())
        .map_err(ipc_err)?;
    let mut error: Option<Box<dyn std::error::Error + Send + Sync>> = None;
    let mut checked_inputs = false;
    let mut checkpoints = CheckpointWriter::new(checkpoint_path(&ctx.run_dir, ctx.name()));
    let mut handover: Option<std::thread::JoinHandle<Result<u32, String>>> = None;
    loop {
        if let Some(path) = role.read_control(&ctx, &control)? {
            // Written off the loop; reported when done (below).
            let state = learner.clone();
            let asked = std::time::Instant::now();
            eprintln!(
                "{}: hand-over checkpoint requested at tick {}",
                ctx.name(),
                ctx.last_tick().unwrap_or(0)
            );
            handover = Some(std::thread::spawn(move || {
                reflex_runtime::realtime::set_normal_for_this_thread();
                let saved = checkpoint::save(&path, &state)
                    .map(|()| state.trial().saturating_sub(1))
                    .map_err(|e| e.to_string());
                eprintln!(
                    "hand-over checkpoint {} written in {:.1} ms",
                    path.display(),
                    asked.elapsed().as_secs_f64() * 1e3
                );
                saved
            }));
        }
        if handover.as_ref().is_some_and(|h| h.is_finished()) {
            if let Some(h) = handover.take() {
                match h.join() {
                    Ok(Ok(trials)) => {
                        ctx.report_state(LifecycleState::CheckpointWritten, u64::from(trials))?
                    }
                    Ok(Err(e)) => eprintln!("{}: hand-over checkpoint failed: {e}", ctx.name()),
                    Err(_) => eprintln!("{}: hand-over checkpoint writer panicked", ctx.name()),
                }
            }
        }
        let mut pending: Vec<TrailerState> = Vec::new();
        states.drain(|s| pending.push(*s))?;
        for s in pending {
            if !checked_inputs {
                let world_inputs = 1 + s.trailer_count as usize;
                if world_inputs != inputs {
                    error = Some(
                        format!(
                            "the world has {} trailer(s), so {world_inputs} inputs, but the learner takes {inputs}; set the learner's params.inputs = {world_inputs}",
                            s.trailer_count
                        )
                        .into(),
                    );
                    break;
                }
                checked_inputs = true;
            }
            let Some(outcome) = TrialOutcome::from_code(s.outcome) else {
                error = Some(
                    format!(
                        "trailer/state tick {} has unknown outcome code {}; not learning from it",
                        s.header.tick, s.outcome
                    )
                    .into(),
                );
                break;
            };
            let command = if outcome.is_terminal() {
                learner.end_trial(outcome);
                if let Err(e) = partitions.publish(s.header.tick, partition_sample(&learner)) {
                    error = Some(e.into());
                    break;
                }
                let learned = learner.trial() - 1;
                if learner.config().learning
                    && role.owns_checkpoint()
                    && learned > 0
                    && learned % CHECKPOINT_EVERY_TRIALS == 0
                {
                    if let Err(e) = checkpoints.submit(learner.clone()) {
                        error = Some(e.into());
                        break;
                    }
                }
                SteeringCommand::default()
            } else {
                let x = [s.goal_angle, s.hitch_angles[0], s.hitch_angles[1]];
                SteeringCommand {
                    steering: learner.act(&x[..inputs]),
                    throttle,
                    ..SteeringCommand::default()
                }
            };
            if let Err(e) = commands.publish(s.header.tick, command) {
                error = Some(e.into());
            }
            ctx.tick(s.header.tick);
            if role.answered() {
                partitions.publish(s.header.tick, partition_sample(&learner))?;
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
    // The learner is written even after an error: the trials it did learn are kept.
    ctx.stats
        .counters
        .insert("checkpoints_superseded".into(), checkpoints.superseded());
    let saved = if role.owns_checkpoint() {
        checkpoints.finish(&learner)
    } else {
        checkpoints.abandon();
        Ok(())
    };
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&states);
    ctx.stats.record_subscriber(&control);
    ctx.stats.record_publisher(&commands);
    ctx.stats.record_publisher(&partitions);
    ctx.stats
        .counters
        .insert("trials_learned".into(), (learner.trial() - 1) as u64);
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

    fn table(text: &str) -> toml::Table {
        toml::from_str(text).unwrap()
    }

    #[test]
    fn params_are_a_config_or_a_checkpoint() {
        assert!(matches!(
            learner_source(&table("variant = \"fixed-individual\"\nunits = 6")).unwrap(),
            LearnerSource::Fresh(c) if c.units == 6
        ));
        assert_eq!(
            learner_source(&table("checkpoint = \"a.json\"\nlearning = false")).unwrap(),
            LearnerSource::Checkpoint {
                path: "a.json".into(),
                learning: Some(false)
            }
        );
        let e = learner_source(&table("checkpoint = \"a.json\"\nunits = 6")).unwrap_err();
        assert!(e.starts_with("units: cannot be combined"), "{e}");
        let e = learner_source(&table("checkpoint = 3")).unwrap_err();
        assert!(e.contains("path string"), "{e}");
        let e = learner_source(&table("units = 99")).unwrap_err();
        assert!(e.starts_with("units = 99"), "{e}");
        let e = validate_params(&table("checkpoint = \"/nonexistent/learner.json\"")).unwrap_err();
        assert!(e.contains("/nonexistent/learner.json"), "{e}");
    }
}
