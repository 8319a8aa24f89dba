//! The `safety-supervisor` role. For every `trailer/state` tick it publishes exactly one
//! `actuator/command`: the learner's command for that tick, checked, or the neutral command
//! if the learner's does not arrive within the timeout.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use reflex_runtime::clock::ClockMode;
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{ActuatorCommand, SteeringCommand};
use reflex_runtime::topics;

use crate::supervisor::{SafetySupervisor, SupervisorConfig};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "safety-supervisor",
    summary: "the only publisher of actuator commands: clamps, rejects and times out the learner",
    publishes: &["actuator/command", "graph/status"],
    subscribes: &["trailer/state", "learner/command"],
    clock: false,
    background: false,
    validate_params,
    run,
};

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let cfg: SupervisorConfig = parse_params(params)?;
    cfg.validate()
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let config: SupervisorConfig = ctx.params()?;
    config.validate()?;
    let timeout = Duration::from_secs_f64(
        config.command_timeout_ms.unwrap_or(match ctx.mode() {
            ClockMode::Lockstep => 1000.0,
            ClockMode::Realtime => 500.0 / ctx.graph.rate_hz(),
        }) / 1000.0,
    );
    let mut supervisor = SafetySupervisor::new(&config);
    let states = ctx.subscriber(&topics::TRAILER_STATE)?;
    let proposals = ctx.subscriber(&topics::LEARNER_COMMAND)?;
    // Single-publisher service: a second publisher (say, a learner that opens it) is refused.
    let mut commands = ctx.publisher(&topics::ACTUATOR_COMMAND)?;
    ctx.report_ready()?;

    let ws = waitset()?;
    let _g1 = ws.attach_notification(states.listener()).map_err(ipc_err)?;
    let _g2 = ws
        .attach_notification(proposals.listener())
        .map_err(ipc_err)?;
    // The tick waiting for a learner command, and when we give up on it.
    let mut pending: Option<(u64, Instant)> = None;
    let mut latest: Option<SteeringCommand> = None;
    let mut result: RoleResult = Ok(());
    let mut send = |tick: u64, cmd: ActuatorCommand, ctx: &mut NodeContext| -> RoleResult {
        commands.publish(tick, cmd)?;
        ctx.stats.tick(tick);
        Ok(())
    };
    loop {
        let mut new_ticks: Vec<u64> = Vec::new();
        states.drain(|s| new_ticks.push(s.header.tick))?;
        proposals.drain(|c| {
            if latest.is_none_or(|l| c.header.tick >= l.header.tick) {
                latest = Some(*c);
            }
        })?;
        for tick in new_ticks {
            // A newer state supersedes a tick still waiting: that tick's command is stale.
            if let Some((old, _)) = pending.take() {
                if let Err(e) = send(old, supervisor.missing(), &mut ctx) {
                    result = Err(e);
                }
            }
            pending = Some((tick, Instant::now() + timeout));
        }
        if let (Some((tick, _)), Some(cmd)) = (pending, latest) {
            if cmd.header.tick == tick {
                let approved = supervisor.approve(&cmd);
                if let Err(e) = send(tick, approved, &mut ctx) {
                    result = Err(e);
                }
                pending = None;
            }
        }
        if let Some((tick, deadline)) = pending {
            if Instant::now() >= deadline {
                if let Err(e) = send(tick, supervisor.missing(), &mut ctx) {
                    result = Err(e);
                }
                pending = None;
            }
        }
        if result.is_err() {
            break;
        }
        let wait = match pending {
            Some((_, deadline)) => deadline.saturating_duration_since(Instant::now()),
            None => Duration::MAX,
        };
        match ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait) {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => {
                result = Err(ipc_err(e).into());
                break;
            }
        }
    }
    ctx.stats.record_subscriber(&states);
    ctx.stats.record_subscriber(&proposals);
    ctx.stats.record_publisher(&commands);
    for (rule, n) in supervisor.interventions() {
        ctx.stats
            .counters
            .insert(format!("interventions.{rule}"), n);
    }
    ctx.write_stats()?;
    result
}
