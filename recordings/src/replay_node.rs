//! The `replay` role: a recording standing in for the world simulation, for any world
//! state `S` (a world registers `ReplayNode<ItsState>`). It is the graph's clock,
//! publishing the recorded state stream and `world/trials` with their original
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

use serde::Deserialize;

use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, PortSet};
use reflex_runtime::role::{ClockRole, Params, Role, RoleError, Setup};
use reflex_runtime::samples::TrialResult;
use reflex_runtime::world::{WorldPorts, WorldState};

use crate::replay::{read_recording, recording_path};

/// The role's params.
#[derive(Debug, Clone, Deserialize, schemars::JsonSchema)]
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
struct RecordedTick<S> {
    state: S,
    trial: Option<TrialResult>,
}

fn load<S: WorldState>(config: &ReplayConfig) -> Result<Vec<RecordedTick<S>>, String> {
    let path = recording_path(config.recording()?);
    let recording = read_recording(&path).map_err(|e| format!("recording: {e}"))?;
    let mut ticks: Vec<RecordedTick<S>> = Vec::new();
    for d in recording.messages {
        if let Some(state) = d.get::<S>() {
            ticks.push(RecordedTick { state, trial: None });
        } else if let Some(t) = d.get::<TrialResult>() {
            // A trial result is published on its last tick, after that tick's state.
            match ticks.last_mut() {
                Some(last) if last.state.header().tick == t.header.tick => last.trial = Some(t),
                _ => {}
            }
        }
    }
    if ticks.is_empty() {
        return Err(format!(
            "recording: {} holds no {} messages to replay",
            path.display(),
            S::TOPIC.name()
        ));
    }
    Ok(ticks)
}

impl Params for ReplayConfig {
    fn validate(&self) -> Result<(), String> {
        let recording = self.recording()?;
        if !recording_path(recording).is_file() {
            return Err(format!(
                "recording: {} is neither a run directory with a recording.mcap nor an MCAP file",
                recording.display()
            ));
        }
        Ok(())
    }
}

/// The replay node.
#[derive(Debug)]
pub struct ReplayNode<S> {
    ticks: Vec<RecordedTick<S>>,
    next: usize,
    trials_done: u32,
    budget: Option<u32>,
}

impl<S: WorldState + core::fmt::Debug> Role for ReplayNode<S> {
    const NAME: &'static str = "replay";
    const SUMMARY: &'static str = "a recording in place of the world simulation: its state stream and world/trials, on the graph's clock";
    type Params = ReplayConfig;
    type Ports = WorldPorts<S>;

    fn ports(p: &mut PortSet) -> Result<WorldPorts<S>, NodeError> {
        WorldPorts::declare(p, S::TOPIC)
    }

    fn new(config: ReplayConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        let ticks = load::<S>(&config)?;
        reflex_runtime::log_line!(
            "{}: replaying {} ticks from {}",
            setup.name(),
            ticks.len(),
            recording_path(config.recording()?).display()
        );
        Ok(Self {
            ticks,
            next: 0,
            trials_done: 0,
            budget: setup.trials(),
        })
    }
}

impl<S: WorldState + core::fmt::Debug> ClockRole for ReplayNode<S> {
    type Actuation = S::Command;

    fn actuation(p: &WorldPorts<S>) -> &Input<S::Command> {
        &p.applied
    }

    fn start(&mut self) {}

    /// Publishes the next recorded tick, headers unchanged.
    fn publish(&mut self, p: &mut WorldPorts<S>, _tick: u64) -> Result<u64, RoleError> {
        let Some(t) = self.ticks.get(self.next).copied() else {
            return Err("the replay ran past its recording".into());
        };
        self.next += 1;
        p.state.publish_recorded(t.state)?;
        if let Some(result) = t.trial {
            p.trials.publish_recorded(result)?;
            self.trials_done += 1;
        }
        Ok(t.state.header().tick)
    }

    /// The recording, or the graph's trial budget, is spent.
    fn budget_spent(&self) -> bool {
        self.next >= self.ticks.len() || self.budget.is_some_and(|b| self.trials_done >= b)
    }

    /// The actuations do not steer a recorded rig: the next tick is the next recorded one.
    fn advance(&mut self, _: Option<&S::Command>) {}
}
