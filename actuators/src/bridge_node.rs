//! The `actuator-bridge` role, one for every world: applies every approved command (the
//! world's command type) and reports what was applied, which the simulation reads as its
//! actuator input.
//!
//! Its watchdog is independent of the supervisor: with no command for `watchdog_ticks`
//! periods (realtime) or `watchdog_ms` (lockstep), it applies the neutral output on its
//! own, reports a `watchdog` event on `safety/events`, and repeats that every watchdog
//! period until commands come back. Time a lockstep clock spends holding the loop for the
//! recorder does not count: nothing moves then, and a trip would change a deterministic
//! run ([`reflex_runtime::doorbell::ClockHold`]).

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
    /// The last command's tick and when it came (or when the watchdog last fired, or
    /// last saw the clock hold). Unarmed until the first command: before the loop starts,
    /// silence is normal.
    last: Option<(u64, Instant)>,
    /// The clock's hold count at `last` ([`doorbell::clock_holds`]).
    holds_at_last: Option<u64>,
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
            holds_at_last: None,
            trips: 0,
            stopping: false,
            _world: PhantomData,
        })
    }
}

impl<S> BridgeNode<S> {
    /// Starts the watchdog's period at `tick`, now.
    fn arm(&mut self, tick: u64) {
        self.last = Some((tick, Instant::now()));
        self.holds_at_last = doorbell::clock_holds();
    }

    /// Whether the clock held the loop for the recorder since [`Self::arm`] (or holds it
    /// now: the count is odd while a hold lasts).
    fn clock_held_since_armed(&self) -> bool {
        doorbell::clock_holds().is_some_and(|h| h % 2 == 1 || Some(h) != self.holds_at_last)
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
            self.arm(tick);
        }
        if let Some((tick, at)) = self.last.filter(|_| !self.stopping) {
            if at.elapsed() >= self.watchdog && self.clock_held_since_armed() {
                // The loop was held, not abandoned: count the silence from now.
                self.arm(tick);
            } else if at.elapsed() >= self.watchdog {
                // The tick the simulation waits for next: lockstep moves on at neutral.
                let next = tick + 1;
                if self.trips == 0 {
                    reflex_runtime::log_line!(
                        "{}: watchdog: no command for {} ms after tick {tick}; neutral output",
                        cx.name(),
                        at.elapsed().as_millis()
                    );
                }
                self.trips += 1;
                p.applied.publish(next, bridge::neutral::<S::Command>())?;
                let event = SafetyEvent {
                    rule: SafetyRule::Watchdog.code(),
                    ..SafetyEvent::default()
                };
                p.events.publish(next, event)?;
                self.arm(next);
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
