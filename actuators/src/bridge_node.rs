//! The `actuator-bridge` role: applies every `actuator/command` and reports what was applied
//! on `actuator/applied`, which the simulation reads as its actuator input.
//!
//! Its watchdog is independent of the supervisor: with no command for `watchdog_ticks`
//! periods (realtime) or `watchdog_ms` (lockstep), it applies the neutral output on its
//! own, reports a `watchdog` event on `safety/events`, and repeats that every watchdog
//! period until commands come back.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use reflex_runtime::clock::ClockMode;
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{ActuatorCommand, ControlCommand, SafetyEvent, SafetyRule};
use reflex_runtime::topics;

use crate::bridge::{ActuatorBridge, BridgeConfig};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "actuator-bridge",
    summary: "applies approved actuator commands to the (simulated) vehicle; its own watchdog stops it when commands stop",
    publishes: &["actuator/applied", "safety/events", "graph/status"],
    subscribes: &["actuator/command", "graph/control"],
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
    let watchdog = match ctx.mode() {
        ClockMode::Realtime => {
            Duration::from_secs_f64(f64::from(config.watchdog_ticks) / ctx.graph.rate_hz())
        }
        ClockMode::Lockstep => Duration::from_secs_f64(config.watchdog_ms / 1000.0),
    };
    let bridge = ActuatorBridge::new(&config);
    let commands = ctx.subscriber(&topics::ACTUATOR_COMMAND)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    let mut applied = ctx.publisher(&topics::ACTUATOR_APPLIED)?;
    let mut events = ctx.publisher(&topics::SAFETY_EVENTS)?;
    ctx.report_ready()?;

    let ws = waitset()?;
    let _guard = ws
        .attach_notification(commands.listener())
        .map_err(ipc_err)?;
    let mut result: RoleResult = Ok(());
    // The last command's tick and when it came (or when the watchdog last fired). Unarmed
    // until the first command: before the loop starts, silence is normal.
    let mut last: Option<(u64, Instant)> = None;
    let mut trips = 0u64;
    let mut stopping = false;
    'run: loop {
        // At the end of a run the commands stop before the bridge does; not a fault.
        control.drain(|c| stopping |= c.command == ControlCommand::Stop as u32)?;

        let mut pending: Vec<ActuatorCommand> = Vec::new();
        commands.drain(|c| pending.push(*c))?;
        for c in pending {
            if let Err(e) = applied.publish(c.header.tick, bridge.apply(&c)) {
                result = Err(e.into());
                break 'run;
            }
            ctx.tick(c.header.tick);
            last = Some((c.header.tick, Instant::now()));
        }
        if let Some((tick, at)) = last.filter(|_| !stopping) {
            if at.elapsed() >= watchdog {
                // The tick the simulation waits for next: lockstep moves on at neutral.
                let next = tick + 1;
                if trips == 0 {
                    eprintln!(
                        "{}: watchdog: no command for {} ms after tick {tick}; neutral output",
                        ctx.name(),
                        at.elapsed().as_millis()
                    );
                }
                trips += 1;
                let sent = applied
                    .publish(next, ActuatorBridge::neutral())
                    .and_then(|_| {
                        events.publish(
                            next,
                            SafetyEvent {
                                rule: SafetyRule::Watchdog.code(),
                                ..SafetyEvent::default()
                            },
                        )
                    });
                if let Err(e) = sent {
                    result = Err(e.into());
                    break 'run;
                }
                last = Some((next, Instant::now()));
            }
        }
        let wait = last.filter(|_| !stopping).map_or(Duration::MAX, |(_, at)| {
            (at + watchdog).saturating_duration_since(Instant::now())
        });
        match ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait) {
            Ok(r) if ctx.stop_requested(&r) => break,
            Ok(_) => {}
            Err(e) => {
                result = Err(ipc_err(e).into());
                break;
            }
        }
    }
    ctx.stats.record_subscriber(&commands);
    // The launcher's last word (Stop) arrives as the run ends; it is read, not lost.
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&control);
    ctx.stats.record_publisher(&applied);
    ctx.stats.record_publisher(&events);
    ctx.stats
        .counters
        .insert("interventions.watchdog".into(), trips);
    ctx.write_stats()?;
    result
}
