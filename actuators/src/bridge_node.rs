//! The `actuator-bridge` role: applies every approved command and reports what was applied,
//! which the simulation reads as its actuator input.
//!
//! Its watchdog is independent of the supervisor: with no command for `watchdog_ticks`
//! periods (realtime) or `watchdog_ms` (lockstep), it applies the neutral output on its
//! own, reports a `watchdog` event on `safety/events`, and repeats that every watchdog
//! period until commands come back.

use std::time::{Duration, Instant};

use reflex_runtime::clock::ClockMode;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Role, RoleError, Setup};
use reflex_runtime::samples::{ActuatorCommand, AppliedActuation, SafetyEvent, SafetyRule};
use reflex_runtime::topics;

use crate::bridge::{ActuatorBridge, BridgeConfig};

impl Params for BridgeConfig {
    fn validate(&self) -> Result<(), String> {
        BridgeConfig::validate(self)
    }
}

/// The bridge node.
#[derive(Debug)]
pub struct BridgeNode {
    bridge: ActuatorBridge,
    watchdog: Duration,
    /// The last command's tick and when it came (or when the watchdog last fired).
    /// Unarmed until the first command: before the loop starts, silence is normal.
    last: Option<(u64, Instant)>,
    trips: u64,
    stopping: bool,
}

/// The bridge's ports.
#[derive(Debug)]
pub struct BridgePorts {
    commands: Input<ActuatorCommand>,
    applied: Output<AppliedActuation>,
    events: Output<SafetyEvent>,
}

impl Role for BridgeNode {
    const NAME: &'static str = "actuator-bridge";
    const SUMMARY: &'static str = "applies approved actuator commands to the (simulated) vehicle; its own watchdog stops it when commands stop";
    type Params = BridgeConfig;
    type Ports = BridgePorts;

    fn ports(p: &mut PortSet) -> Result<BridgePorts, NodeError> {
        Ok(BridgePorts {
            commands: p.input(
                "commands",
                topics::ACTUATOR_COMMAND,
                "the supervisor's approved commands",
            )?,
            applied: p.output(
                "applied",
                topics::ACTUATOR_APPLIED,
                "what was applied, one per command (and per watchdog trip)",
            )?,
            events: p.output("events", topics::SAFETY_EVENTS, "watchdog trips")?,
        })
    }

    fn new(config: BridgeConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        let watchdog = match setup.mode() {
            ClockMode::Realtime => {
                Duration::from_secs_f64(f64::from(config.watchdog_ticks) / setup.rate_hz())
            }
            ClockMode::Lockstep => Duration::from_secs_f64(config.watchdog_ms / 1000.0),
        };
        Ok(Self {
            bridge: ActuatorBridge::new(&config),
            watchdog,
            last: None,
            trips: 0,
            stopping: false,
        })
    }
}

impl LoopRole for BridgeNode {
    fn on_wake(&mut self, p: &mut BridgePorts, cx: &mut Cx) -> Result<(), RoleError> {
        // At the end of a run the commands stop before the bridge does; not a fault.
        self.stopping = cx.stopping();
        for c in p.commands.take()? {
            p.applied.publish(c.header.tick, self.bridge.apply(&c))?;
            cx.tick(c.header.tick);
            self.last = Some((c.header.tick, Instant::now()));
        }
        if let Some((tick, at)) = self.last.filter(|_| !self.stopping) {
            if at.elapsed() >= self.watchdog {
                // The tick the simulation waits for next: lockstep moves on at neutral.
                let next = tick + 1;
                if self.trips == 0 {
                    eprintln!(
                        "{}: watchdog: no command for {} ms after tick {tick}; neutral output",
                        cx.name(),
                        at.elapsed().as_millis()
                    );
                }
                self.trips += 1;
                p.applied.publish(next, ActuatorBridge::neutral())?;
                let event = SafetyEvent {
                    rule: SafetyRule::Watchdog.code(),
                    ..SafetyEvent::default()
                };
                p.events.publish(next, event)?;
                self.last = Some((next, Instant::now()));
            }
        }
        Ok(())
    }

    fn deadline(&self) -> Option<Instant> {
        self.last
            .filter(|_| !self.stopping)
            .map(|(_, at)| at + self.watchdog)
    }

    fn finish(&mut self, _: &mut BridgePorts, cx: &mut Cx) -> Result<(), RoleError> {
        cx.counter("interventions.watchdog", self.trips);
        Ok(())
    }
}
