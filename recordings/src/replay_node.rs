//! The `replay` role: a recording standing in for the world simulation. It is the graph's
//! clock, publishing the recorded `trailer/state` and `world/trials` with their original
//! headers, so learners, supervisors and recorders run against recorded sensor data:
//!
//! - lockstep: the next recorded tick goes out once the actuation for the previous one is
//!   back, as with the simulation;
//! - realtime: one recorded tick per period at the graph's `rate_hz`; an actuation not back
//!   by the next tick is a deadline miss.
//!
//! The actuations do not steer the recorded rig, of course: it is open-loop data with a
//! closed-loop schedule. The graph's `trials` budget stops the replay early.

use std::path::PathBuf;
use std::time::Instant;

use iceoryx2::prelude::*;
use serde::Deserialize;

use reflex_runtime::clock::{ClockMode, TickTimer};
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{AppliedActuation, GraphControl, TrailerState, TrialResult};
use reflex_runtime::topic::{TopicPublisher, TopicSubscriber};
use reflex_runtime::topics;

use crate::replay::{read_recording, recording_path};

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "replay",
    summary: "a recording in place of the world simulation: its trailer/state and world/trials, on the graph's clock",
    publishes: &["trailer/state", "world/trials", "graph/status"],
    subscribes: &["actuator/applied", "graph/control"],
    clock: true,
    background: false,
    validate_params,
    run,
};

/// The role's params.
#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReplayConfig {
    /// A run directory or a `recording.mcap` (relative to where `reflex launch` runs).
    pub recording: Option<PathBuf>,
}

impl ReplayConfig {
    /// The recording named, or an error saying how to name one.
    fn recording(&self) -> Result<&PathBuf, String> {
        self.recording.as_ref().ok_or_else(|| {
            "recording: not set; name a run directory or a recording.mcap, e.g. --set replay.recording=runs/<run>".to_string()
        })
    }
}

/// One step of the replay: a recorded tick's state, and the trial result if the trial
/// ended on it.
#[derive(Debug, Clone, Copy)]
struct RecordedTick {
    state: TrailerState,
    trial: Option<TrialResult>,
}

fn load(config: &ReplayConfig) -> Result<Vec<RecordedTick>, String> {
    let path = recording_path(config.recording()?);
    let recording = read_recording(&path).map_err(|e| format!("recording: {e}"))?;
    let mut ticks: Vec<RecordedTick> = Vec::new();
    for d in recording.messages {
        if let Some(state) = d.get::<TrailerState>() {
            ticks.push(RecordedTick { state, trial: None });
        } else if let Some(t) = d.get::<TrialResult>() {
            // A trial result is published on its last tick, after that tick's state.
            match ticks.last_mut() {
                Some(last) if last.state.header.tick == t.header.tick => last.trial = Some(t),
                _ => {}
            }
        }
    }
    if ticks.is_empty() {
        return Err(format!(
            "recording: {} holds no trailer/state messages to replay",
            path.display()
        ));
    }
    Ok(ticks)
}

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let config: ReplayConfig = parse_params(params)?;
    let recording = config.recording()?;
    if !recording_path(recording).is_file() {
        return Err(format!(
            "recording: {} is neither a run directory with a recording.mcap nor an MCAP file",
            recording.display()
        ));
    }
    Ok(())
}

struct Replay {
    ticks: Vec<RecordedTick>,
    next: usize,
    state: TopicPublisher<TrailerState>,
    trials: TopicPublisher<TrialResult>,
    trials_done: u32,
    budget: Option<u32>,
}

impl Replay {
    /// Publishes the next recorded tick; returns its tick number, or `None` when the
    /// recording or the trial budget is spent.
    fn publish_next(&mut self, ctx: &mut NodeContext) -> Result<Option<u64>, BoxError> {
        if self.budget.is_some_and(|b| self.trials_done >= b) {
            return Ok(None);
        }
        let Some(t) = self.ticks.get(self.next).copied() else {
            return Ok(None);
        };
        self.next += 1;
        let tick = t.state.header.tick;
        self.state.publish_recorded(t.state)?;
        ctx.tick(tick);
        if let Some(result) = t.trial {
            self.trials.publish_recorded(result)?;
            self.trials_done += 1;
        }
        Ok(Some(tick))
    }
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let config: ReplayConfig = ctx.params()?;
    let ticks = load(&config)?;
    eprintln!(
        "{}: replaying {} ticks from {}",
        ctx.name(),
        ticks.len(),
        recording_path(config.recording()?).display()
    );
    let mut replay = Replay {
        ticks,
        next: 0,
        state: ctx.publisher(&topics::TRAILER_STATE)?,
        trials: ctx.publisher(&topics::WORLD_TRIALS)?,
        trials_done: 0,
        budget: ctx.graph.trials(),
    };
    let applied = ctx.subscriber(&topics::ACTUATOR_APPLIED)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    ctx.report_ready()?;

    if ctx.wait_for_start(&control)? {
        let started = Instant::now();
        let finished = match ctx.mode() {
            ClockMode::Lockstep => run_lockstep(&mut ctx, &mut replay, &applied, &control)?,
            ClockMode::Realtime => run_realtime(&mut ctx, &mut replay, &applied, &control)?,
        };
        let elapsed = started.elapsed().as_secs_f64();
        if elapsed > 0.0 {
            ctx.stats.loop_steps_per_s = ctx.stats.ticks_processed as f64 / elapsed;
        }
        if finished {
            ctx.report_done()?;
            ctx.wait_for_termination(&control)?;
        }
    }
    ctx.stats.record_publisher(&replay.state);
    ctx.stats.record_publisher(&replay.trials);
    ctx.stats.record_subscriber(&applied);
    // The launcher's last word (Stop) arrives as the run ends; it is read, not lost.
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&control);
    ctx.write_stats()?;
    Ok(())
}

/// Returns `true` when the recording (or the trial budget) is spent, `false` on a
/// termination request.
fn run_lockstep(
    ctx: &mut NodeContext,
    replay: &mut Replay,
    applied: &TopicSubscriber<AppliedActuation>,
    control: &TopicSubscriber<GraphControl>,
) -> Result<bool, BoxError> {
    let ws = waitset()?;
    let _guard = ws
        .attach_notification(applied.listener())
        .map_err(ipc_err)?;
    loop {
        // Commands meant for other nodes (hot-swap); read so they never pile up.
        control.drain(|_| {})?;
        let Some(tick) = replay.publish_next(ctx)? else {
            return Ok(true);
        };
        let mut answered = false;
        while !answered {
            applied.drain(|a| answered |= a.header.tick == tick)?;
            if answered {
                break;
            }
            match ws.wait_and_process_once(|_| CallbackProgression::Continue) {
                Ok(r) if ctx.stop_requested(&r) => {
                    return Ok(false);
                }
                Ok(_) => {}
                Err(e) => return Err(ipc_err(e).into()),
            }
        }
    }
}

fn run_realtime(
    ctx: &mut NodeContext,
    replay: &mut Replay,
    applied: &TopicSubscriber<AppliedActuation>,
    control: &TopicSubscriber<GraphControl>,
) -> Result<bool, BoxError> {
    let timer = TickTimer::new(ctx.graph.rate_hz())?;
    let ws = waitset()?;
    let timer_guard = ws.attach_notification(&timer).map_err(ipc_err)?;
    let _applied_guard = ws
        .attach_notification(applied.listener())
        .map_err(ipc_err)?;
    let Some(mut tick) = replay.publish_next(ctx)? else {
        return Ok(true);
    };
    let mut answered = false;
    loop {
        // Commands meant for other nodes (hot-swap); read so they never pile up.
        control.drain(|_| {})?;
        let mut fired = false;
        let result = ws.wait_and_process_once(|id| {
            if id.has_event_from(&timer_guard) {
                fired = true;
            }
            CallbackProgression::Continue
        });
        match result {
            Ok(r) if ctx.stop_requested(&r) => {
                return Ok(false);
            }
            Ok(_) => {}
            Err(e) => return Err(ipc_err(e).into()),
        }
        applied.drain(|a| answered |= a.header.tick == tick)?;
        if !fired {
            continue;
        }
        let expirations = timer.expirations()?;
        if expirations == 0 {
            continue;
        }
        ctx.stats.deadline_misses += expirations - 1 + u64::from(!answered);
        answered = false;
        let Some(next) = replay.publish_next(ctx)? else {
            return Ok(true);
        };
        tick = next;
    }
}
