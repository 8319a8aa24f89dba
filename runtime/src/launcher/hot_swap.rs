//! A hot-swap in progress, as the launcher drives it: make-before-break, phase by phase
//! (hand-over checkpoint, shadow, switch of authority), each phase bounded, with rollback.

use std::path::Path;
use std::time::{Duration, Instant};

use super::process::{
    NodeProcess, Spawner, SwapSpawn, check_realtime_priority, describe, log_tail,
};
use crate::graph::Graph;
use crate::samples::{ControlCommand, GraphControl, LifecycleState, NodeStatus};
use crate::summary::SwapRecord;
use crate::swap::{PendingSwap, SwapCommand, SwapOutcome, SwapResult, SwapState};
use crate::topic::TopicPublisher;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum SwapPhase {
    /// Waiting for the outgoing learner's hand-over checkpoint.
    Checkpoint,
    /// The incoming learner is shadowing; waiting for its Ready.
    Shadow,
    /// Authority sent; waiting for the supervisor's acknowledgement.
    Switch,
}

impl SwapPhase {
    pub fn waiting_for(self) -> &'static str {
        match self {
            Self::Checkpoint => "the outgoing learner's hand-over checkpoint",
            Self::Shadow => "the incoming learner's Ready (it must keep up in shadow mode)",
            Self::Switch => "the supervisor's switch of authority",
        }
    }

    /// How long the phase may take.
    fn limit(self) -> Duration {
        match self {
            Self::Checkpoint => Duration::from_secs(5),
            Self::Shadow => Duration::from_secs(15),
            Self::Switch => Duration::from_secs(2),
        }
    }
}

/// A hot-swap in progress.
pub(super) struct ActiveSwap {
    pub node: usize,
    pub from: u32,
    pub to: u32,
    pub to_label: String,
    pub incoming: NodeProcess,
    pub spawn: SwapSpawn,
    pub phase: SwapPhase,
    pub phase_deadline: Instant,
    pub started: Instant,
    pub started_ns: u64,
    pub request: Option<PendingSwap>,
    pub missed: u64,
    pub fail: Option<String>,
    /// The node's realtime priority, checked when the incoming process is ready.
    pub priority: Option<u8>,
}

pub(super) fn swap_record(node: &str, a: &ActiveSwap, result: &SwapResult) -> SwapRecord {
    SwapRecord {
        node: node.to_string(),
        from: format!("{node}#{}", a.from),
        to: format!("{node}#{} ({})", a.to, a.to_label),
        outcome: result.outcome.as_str().into(),
        duration_ms: result.duration_ms,
        missed_ticks: result.missed_ticks,
        message: result.message.clone(),
    }
}

pub(super) fn authorize(node: usize, incarnation: u32) -> GraphControl {
    GraphControl {
        command: ControlCommand::Authorize as u32,
        target_node: node as u32,
        target_incarnation: incarnation,
        ..GraphControl::default()
    }
}

pub(super) fn refused(message: String) -> SwapResult {
    SwapResult {
        outcome: SwapOutcome::Refused,
        from_incarnation: 0,
        to_incarnation: 0,
        duration_ms: 0.0,
        missed_ticks: 0,
        message,
    }
}

pub(super) fn describe_incoming(cmd: &SwapCommand, _incarnation: u32) -> String {
    let what = match (&cmd.exec, &cmd.variant) {
        (Some((exe, _)), _) => format!("exec {exe}"),
        (None, Some(v)) => format!("variant {v}"),
        (None, None) => "same learner".to_string(),
    };
    let state = match &cmd.source {
        SwapState::Handover => "hand-over checkpoint".to_string(),
        SwapState::File(p) => format!("checkpoint {}", p.display()),
        SwapState::Fresh => "untrained".to_string(),
    };
    format!("{what}, {state}")
}

/// Checks a swap request against the running graph and prepares its first step.
pub(super) fn begin_swap(
    cmd: &SwapCommand,
    graph: &Graph,
    procs: &[NodeProcess],
    next_incarnation: &[u32],
    run_dir: &Path,
) -> Result<ActiveSwap, String> {
    let learners: Vec<&str> = (0..procs.len())
        .filter(|&i| graph.is_learner(i))
        .map(|i| procs[i].name.as_str())
        .collect();
    let Some(i) = procs.iter().position(|p| p.name == cmd.node) else {
        return Err(format!(
            "no node {:?} in graph {:?}; its learners: {}",
            cmd.node,
            graph.name(),
            learners.join(", ")
        ));
    };
    if !graph.is_learner(i) {
        return Err(format!(
            "node {:?} is not a learner (it does not publish learner/command); learners: {}",
            cmd.node,
            learners.join(", ")
        ));
    }
    let p = &procs[i];
    if !p.is_running() || !p.ready {
        return Err(format!(
            "node {:?} is not running right now (restarting?); try again",
            cmd.node
        ));
    }
    let to = next_incarnation[i].max(p.incarnation) + 1;
    let mut spawn = SwapSpawn {
        exec: cmd.exec.clone(),
        ..SwapSpawn::default()
    };
    if let Some(variant) = &cmd.variant {
        if cmd.exec.is_some() {
            return Err("--learner and --exec exclude each other".into());
        }
        if cmd.source == SwapState::Handover {
            return Err(format!(
                "--learner {variant} starts another learner, which cannot take this one's hand-over state; add --no-checkpoint, or --checkpoint with a checkpoint of that variant"
            ));
        }
        let mut file = graph.file.clone();
        let node = &mut file.nodes[i];
        if node.role.is_none() {
            return Err(format!(
                "--learner needs a built-in learner role; node {:?} is an exec node (use --exec)",
                cmd.node
            ));
        }
        let mut params = node.params();
        params.insert("variant".into(), toml::Value::String(variant.clone()));
        node.params = Some(toml::Spanned::new(0..0, params));
        let path = run_dir.join(format!("graph.swap-{to}.json"));
        std::fs::write(&path, graph.with_file(file).image())
            .map_err(|e| format!("{}: {e}", path.display()))?;
        spawn.graph = Some(path);
    }
    let phase = match &cmd.source {
        SwapState::Handover => SwapPhase::Checkpoint,
        SwapState::File(path) => {
            if !path.is_file() {
                return Err(format!("--checkpoint {}: no such file", path.display()));
            }
            spawn.checkpoint = path.clone();
            SwapPhase::Shadow
        }
        SwapState::Fresh => SwapPhase::Shadow,
    };
    let now = Instant::now();
    Ok(ActiveSwap {
        node: i,
        from: p.incarnation,
        to,
        to_label: describe_incoming(cmd, to),
        incoming: {
            let role = if cmd.exec.is_some() {
                "exec"
            } else {
                p.role.as_str()
            };
            let log = run_dir.join("logs").join(format!("{}.{to}.log", p.name));
            let mut incoming = NodeProcess::new(&p.name, role, log, false);
            incoming.incarnation = to;
            incoming
        },
        spawn,
        phase,
        phase_deadline: now + phase.limit(),
        started: now,
        started_ns: crate::clock::monotonic_ns(),
        request: None,
        missed: 0,
        fail: None,
        priority: graph.realtime_priority(i),
    })
}

/// Moves a swap on by what the statuses say; returns its result when it is over. A
/// process it ends (the outgoing learner, or a rolled-back incoming one) is asked to stop
/// and put in `retiring`, for the launcher to finish without blocking its loop.
pub(super) fn drive_swap(
    a: &mut ActiveSwap,
    statuses: &[NodeStatus],
    control: &mut TopicPublisher<GraphControl>,
    procs: &mut [NodeProcess],
    spawner: &Spawner,
    retiring: &mut Vec<NodeProcess>,
    handover_dir: &Path,
) -> Option<SwapResult> {
    let i = a.node;
    if let Some(why) = a.fail.take() {
        return Some(rollback(a, control, retiring, why));
    }
    if a.incoming.is_running() {
        if let Some(st) = a.incoming.reap() {
            let why = format!("the incoming learner ended with {}", describe(&st));
            return Some(rollback(a, control, retiring, why));
        }
    }
    let has = |state: LifecycleState, node: Option<usize>| {
        statuses
            .iter()
            .any(|s| s.state == state as u32 && node.is_none_or(|n| s.node_index as usize == n))
    };
    match a.phase {
        SwapPhase::Checkpoint if has(LifecycleState::CheckpointWritten, Some(i)) => {
            a.spawn.checkpoint =
                crate::swap::handover_checkpoint(handover_dir, &procs[i].name, a.from);
            if let Err(e) = spawner.spawn(i, &mut a.incoming, Some(&a.spawn)) {
                return Some(rollback(a, control, retiring, e.to_string()));
            }
            a.phase = SwapPhase::Shadow;
            a.phase_deadline = Instant::now() + a.phase.limit();
        }
        SwapPhase::Shadow if has(LifecycleState::Ready, Some(i)) => {
            check_realtime_priority(&a.incoming.name, a.incoming.pid, a.priority);
            if let Err(e) = control.publish(0, authorize(i, a.to)) {
                return Some(rollback(a, control, retiring, e.to_string()));
            }
            a.phase = SwapPhase::Switch;
            a.phase_deadline = Instant::now() + a.phase.limit();
        }
        SwapPhase::Switch if has(LifecycleState::Authorized, None) => {
            let first_tick = statuses
                .iter()
                .find(|s| s.state == LifecycleState::Authorized as u32)
                .map_or(0, |s| s.ticks_processed);
            let done = swap_result(
                a,
                SwapOutcome::Swapped,
                format!(
                    "incarnation {} has authority from tick {first_tick}; incarnation {} stopped",
                    a.to, a.from
                ),
            );
            // Make-before-break: only now is the outgoing process stopped.
            let restarts = procs[i].restarts;
            std::mem::swap(&mut procs[i], &mut a.incoming);
            procs[i].restarts = restarts;
            procs[i].ready = true;
            let mut outgoing = NodeProcess::new(
                &a.incoming.name,
                &a.incoming.role,
                a.incoming.log.clone(),
                false,
            );
            std::mem::swap(&mut outgoing, &mut a.incoming);
            outgoing.request_stop();
            retiring.push(outgoing);
            return Some(done);
        }
        _ => {}
    }
    if Instant::now() >= a.phase_deadline {
        let why = format!(
            "timed out after {:?} waiting for {}",
            a.phase.limit(),
            a.phase.waiting_for()
        );
        return Some(rollback(a, control, retiring, why));
    }
    None
}

/// The result of the swap `a` as it stands.
fn swap_result(a: &ActiveSwap, outcome: SwapOutcome, message: String) -> SwapResult {
    SwapResult {
        outcome,
        from_incarnation: a.from,
        to_incarnation: a.to,
        duration_ms: a.started.elapsed().as_secs_f64() * 1000.0,
        missed_ticks: a.missed,
        message,
    }
}

/// Gives up the swap `a`: the incoming process is asked to stop (and retired), the
/// authority stays with (or goes back to) the outgoing one.
fn rollback(
    a: &mut ActiveSwap,
    control: &mut TopicPublisher<GraphControl>,
    retiring: &mut Vec<NodeProcess>,
    why: String,
) -> SwapResult {
    let tail = log_tail(&a.incoming.log, 6);
    let log = a.incoming.log.clone();
    let mut gone = NodeProcess::new(&a.incoming.name, &a.incoming.role, log.clone(), false);
    std::mem::swap(&mut gone, &mut a.incoming);
    gone.request_stop();
    retiring.push(gone);
    if a.phase == SwapPhase::Switch {
        // The switch may have happened after all: give the authority back.
        let _ = control.publish(0, authorize(a.node, a.from));
    }
    let mut message = format!("{why}; incarnation {} keeps control", a.from);
    if !tail.trim().is_empty() {
        message.push_str(&format!("; last lines of {}:\n{tail}", log.display()));
    }
    swap_result(a, SwapOutcome::RolledBack, message)
}
