//! The `actuator-bridge` role, one for every world: applies every approved command (the
//! world's command type) and reports what was applied, which the simulation reads as its
//! actuator input.
//!
//! Its watchdog is independent of the supervisor: with no command for `watchdog_ticks`
//! periods (realtime) or `watchdog_ms` (lockstep), it applies the neutral output on its
//! own, reports a `watchdog` event on `safety/events`, and repeats that every watchdog
//! period until commands come back. In lockstep the silence counts from the end of the
//! clock's last hold for the recorder, if that came later than the last command: nothing
//! moves during a hold, and a trip would change a deterministic run
//! ([`reflex_runtime::doorbell::ClockHold`]).

use std::marker::PhantomData;
use std::time::{Duration, Instant};

use reflex_runtime::actuation;
use reflex_runtime::clock::ClockMode;
use reflex_runtime::doorbell;
use reflex_runtime::message::Stamped;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Role, RoleError, Setup};
use reflex_runtime::samples::{SafetyEvent, SafetyRule};
use reflex_runtime::topics;
use reflex_runtime::world::WorldState;

use crate::bridge::{self, BridgeConfig};

impl Params for BridgeConfig {
    fn validate(&self) -> Result<(), String> {
        BridgeConfig::validate(self)
    }
}

/// The bridge node of the world whose state is `S`.
#[derive(Debug)]
pub struct BridgeNode<S> {
    watchdog: Duration,
    /// The last command's tick and when the silence since began: when the command came,
    /// when the watchdog last fired, or when the lockstep clock last held the loop. Unarmed
    /// until the first command: before the loop starts, silence is normal.
    last: Option<(u64, Instant)>,
    /// Lockstep: the clock's holds for the recorder do not count as silence.
    lockstep: bool,
    trips: u64,
    stopping: bool,
    _world: PhantomData<S>,
}

/// The bridge's ports.
#[derive(Debug)]
pub struct BridgePorts<S: WorldState> {
    commands: Input<S::Command>,
    applied: Output<S::Command>,
    events: Output<SafetyEvent>,
}

impl<S: WorldState> Role for BridgeNode<S> {
    const NAME: &'static str = "actuator-bridge";
    const SUMMARY: &'static str = "applies approved actuator commands to the (simulated) vehicle; its own watchdog stops it when commands stop";
    type Params = BridgeConfig;
    type Ports = BridgePorts<S>;

    fn ports(p: &mut PortSet) -> Result<BridgePorts<S>, NodeError> {
        Ok(BridgePorts {
            commands: p.input(
                "commands",
                actuation::approved(),
                "the supervisor's approved commands",
            )?,
            applied: p.output(
                "applied",
                actuation::applied(),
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
            watchdog,
            last: None,
            lockstep: setup.mode() == ClockMode::Lockstep,
            trips: 0,
            stopping: false,
            _world: PhantomData,
        })
    }
}

impl<S: WorldState> BridgeNode<S> {
    /// The watchdog fires after `silence` since the command of `tick`: neutral output for
    /// the tick the simulation waits for next (lockstep moves on at neutral), and an event.
    fn trip(
        &mut self,
        tick: u64,
        silence: Duration,
        p: &mut BridgePorts<S>,
        cx: &mut Cx,
    ) -> Result<(), RoleError> {
        let next = tick + 1;
        if self.trips == 0 {
            reflex_runtime::log_line!(
                "{}: watchdog: no command for {} ms after tick {tick}; neutral output",
                cx.name(),
                silence.as_millis()
            );
        }
        self.trips += 1;
        p.applied.publish(next, bridge::neutral::<S::Command>())?;
        let event = SafetyEvent {
            rule: SafetyRule::Watchdog.code(),
            ..SafetyEvent::default()
        };
        p.events.publish(next, event)?;
        self.last = Some((next, cx.woke_at()));
        Ok(())
    }

    /// Of a `silence` since the last command, the part since the lockstep clock last held
    /// the loop for the recorder ([`doorbell::ClockHold`]): all of it in realtime, or
    /// without the launcher's page.
    fn unheld(&self, silence: Duration) -> Duration {
        let held = doorbell::clock_last_held_ns().filter(|&ns| self.lockstep && ns > 0);
        held.map_or(silence, |ns| {
            let since_hold = reflex_runtime::clock::monotonic_ns().saturating_sub(ns);
            silence.min(Duration::from_nanos(since_hold))
        })
    }
}

impl<S: WorldState> LoopRole for BridgeNode<S> {
    fn on_wake(&mut self, p: &mut BridgePorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        // At the end of a run the commands stop before the bridge does; not a fault.
        self.stopping = cx.stopping();
        for c in p.commands.take()? {
            let tick = c.header().tick;
            p.applied.publish(tick, bridge::apply(&c))?;
            cx.tick(tick);
            self.last = Some((tick, cx.woke_at()));
        }
        if let Some((tick, at)) = self.last.filter(|_| !self.stopping) {
            let silence = cx.woke_at().saturating_duration_since(at);
            if silence >= self.watchdog {
                let unheld = self.unheld(silence);
                if unheld < self.watchdog {
                    // The loop was held, not abandoned: the silence counts from the hold's end.
                    self.last = Some((tick, cx.woke_at() - unheld));
                } else {
                    self.trip(tick, silence, p, cx)?;
                }
            }
        }
        Ok(())
    }

    fn deadline(&self) -> Option<Instant> {
        self.last
            .filter(|_| !self.stopping)
            .map(|(_, at)| at + self.watchdog)
    }

    fn finish(&mut self, _: &mut BridgePorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        cx.counter("interventions.watchdog", self.trips);
        Ok(())
    }
}
