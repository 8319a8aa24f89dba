//! The `actuator-bridge` role: applies every `actuator/command` and reports what was applied
//! on `actuator/applied`, which the simulation reads as its actuator input.

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::ActuatorCommand;
use reflex_runtime::topics;

use crate::bridge::{ActuatorBridge, BridgeConfig};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "actuator-bridge",
    summary: "applies approved actuator commands to the (simulated) vehicle",
    publishes: &["actuator/applied", "graph/status"],
    subscribes: &["actuator/command"],
    clock: false,
    background: false,
    validate_params,
    run,
};

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let cfg: BridgeConfig = parse_params(params)?;
    cfg.validate()
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let config: BridgeConfig = ctx.params()?;
    config.validate()?;
    let bridge = ActuatorBridge::new(&config);
    let commands = ctx.subscriber(&topics::ACTUATOR_COMMAND)?;
    let mut applied = ctx.publisher(&topics::ACTUATOR_APPLIED)?;
    ctx.report_ready()?;

    let ws = waitset()?;
    let _guard = ws
        .attach_notification(commands.listener())
        .map_err(ipc_err)?;
    let mut result: RoleResult = Ok(());
    'run: loop {
        let mut pending: Vec<ActuatorCommand> = Vec::new();
        commands.drain(|c| pending.push(*c))?;
        for c in pending {
            if let Err(e) = applied.publish(c.header.tick, bridge.apply(&c)) {
                result = Err(e.into());
                break 'run;
            }
            ctx.stats.tick(c.header.tick);
        }
        match ws.wait_and_process_once(|_| CallbackProgression::Continue) {
            Ok(WaitSetRunResult::TerminationRequest | WaitSetRunResult::Interrupt) => break,
            Ok(_) => {}
            Err(e) => {
                result = Err(ipc_err(e).into());
                break;
            }
        }
    }
    ctx.stats.record_subscriber(&commands);
    ctx.stats.record_publisher(&applied);
    ctx.write_stats()?;
    result
}
