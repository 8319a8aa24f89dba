//! The `safety-supervisor` role, one for every world: the same loop over the world's
//! state stream and command type ([`SupervisedState`]); each world registers its variant.
//! For every world-state tick it publishes exactly one `actuator/command`, in the world's
//! command type: the learner's command for that tick, checked by the
//! [`SafetySupervisor`]'s rules, or the safe command if the learner's does not arrive
//! within the timeout. Every intervention goes out on `safety/events` first, so a reader
//! that sees a tick's command has its events already. It follows the
//! e-stop on `safety/estop`, and in realtime mode, if the sensor stream stops, it sends the
//! safe command on its own.

use std::marker::PhantomData;
use std::time::{Duration, Instant};

use reflex_runtime::actuation;
use reflex_runtime::clock::{ClockMode, monotonic_ns};
use reflex_runtime::message::Stamped;
use reflex_runtime::node::NodeError;
use reflex_runtime::ports::{Input, Output, PortSet};
use reflex_runtime::role::{Cx, LoopRole, Params, Role, RoleError, Setup};
use reflex_runtime::samples::{ControlCommand, EStop, EStopCommand, LifecycleState, SafetyEvent};
use reflex_runtime::topics;
use reflex_runtime::world::{Checked, WorldState};

use crate::supervisor::{Decision, SafetySupervisor, SupervisorConfig, WorldView};

/// The LiDAR returns the proximity rule looks at: within ±this of the heading, degrees.
/// Forward motion closes on what is ahead; a return abeam does not get nearer.
pub const PROXIMITY_SECTOR_DEG: f64 = 60.0;

/// A world state the supervisor can follow: what its rules see of it. A world crate
/// implements it and registers `SupervisorNode<ItsState>` for its world.
pub trait SupervisedState: WorldState {
    /// The rules' view of this state; the sensor age is filled in by the caller.
    fn view(&self) -> WorldView<'_>;
}

impl Params for SupervisorConfig {
    fn validate(&self) -> Result<(), String> {
        SupervisorConfig::validate(self)
    }
}

/// The supervisor's ports.
#[derive(Debug)]
pub struct SupervisorPorts<S: SupervisedState> {
    states: Input<S>,
    proposals: Input<S::Command>,
    estop: Input<EStop>,
    // Single-publisher topic: a second publisher (say, a learner that opens it) is refused.
    commands: Output<S::Command>,
    events: Output<SafetyEvent>,
}

/// A tick whose state has arrived and whose command has not gone out yet.
#[derive(Debug, Clone, Copy)]
struct Pending<S> {
    state: S,
    deadline: Instant,
}

fn world_view<S: SupervisedState>(s: &S, check_age: bool) -> WorldView<'_> {
    WorldView {
        sensor_age_ms: check_age
            .then(|| monotonic_ns().saturating_sub(s.header().timestamp_ns) as f64 * 1e-6),
        ..s.view()
    }
}

/// Where a run keeps a latched e-stop: present while engaged.
pub fn estop_latch_path(run_dir: &std::path::Path) -> std::path::PathBuf {
    run_dir.join("safety").join("estop-engaged")
}

/// The supervisor node over state stream `S`.
#[derive(Debug)]
pub struct SupervisorNode<S: SupervisedState> {
    supervisor: SafetySupervisor<S::Command>,
    timeout: Duration,
    stale_sensor: Option<Duration>,
    check_age: bool,
    latch: std::path::PathBuf,
    pending: Option<Pending<S>>,
    /// The graph's learner nodes: the only publishers whose commands count at all.
    learners: Vec<u32>,
    /// Learner authority: whose commands count, as (node index, incarnation). `None`
    /// until the launcher first authorizes one: any of the graph's learners' newest
    /// command counts.
    authority: Option<(u32, u32)>,
    stopping: bool,
    /// The newest command per publisher (node, incarnation), so that the command an
    /// incoming learner already sent for the pending tick counts the moment it is
    /// authorized: the switch costs no tick.
    newest: Vec<S::Command>,
    /// The last tick a state arrived for, and when: the sensor watchdog's reference.
    last_state: Option<(u64, Instant)>,
    _state: PhantomData<S>,
}

impl<S: SupervisedState> Role for SupervisorNode<S> {
    const NAME: &'static str = "safety-supervisor";
    const SUMMARY: &'static str = "the only publisher of actuator commands: clamps, rate-limits, rejects, times out and e-stops the learner";
    type Params = SupervisorConfig;
    type Ports = SupervisorPorts<S>;

    fn ports(p: &mut PortSet) -> Result<SupervisorPorts<S>, NodeError> {
        Ok(SupervisorPorts {
            states: p.input("state", S::TOPIC, "the world's state every tick")?,
            proposals: p.input(
                "proposals",
                actuation::proposed(),
                "the learner's proposed commands",
            )?,
            estop: p.input("estop", topics::SAFETY_ESTOP, "operators' e-stop")?,
            commands: p.output(
                "commands",
                actuation::approved(),
                "the approved command, one per tick",
            )?,
            events: p.output("events", topics::SAFETY_EVENTS, "every intervention")?,
        })
    }

    fn check_params(config: &SupervisorConfig) -> Result<(), String> {
        config.check_controls::<S::Command>()
    }

    fn new(mut config: SupervisorConfig, setup: &mut Setup) -> Result<Self, RoleError> {
        let period_ms = 1000.0 / setup.rate_hz();
        let realtime = setup.mode() == ClockMode::Realtime;
        if config.stale_sensor_ms.is_none() && realtime {
            config.stale_sensor_ms = Some(3.0 * period_ms);
        }
        let timeout = Duration::from_secs_f64(
            config
                .command_timeout_ms
                .unwrap_or(if realtime { period_ms / 2.0 } else { 1000.0 })
                / 1000.0,
        );
        let mut supervisor = SafetySupervisor::new(&config);
        // The latch outlives this process: a supervisor restarted during an e-stop comes
        // back engaged (the `reflex estop` that engaged it may be long gone).
        let latch = estop_latch_path(setup.run_dir());
        if latch.exists() {
            reflex_runtime::log_line!(
                "{}: e-stop still ENGAGED ({}); release it with `reflex estop --release`",
                setup.name(),
                latch.display()
            );
            supervisor.set_estop(true);
        }
        Ok(Self {
            supervisor,
            timeout,
            stale_sensor: config
                .stale_sensor_ms
                .filter(|_| realtime)
                .map(|ms| Duration::from_secs_f64(ms / 1000.0)),
            check_age: config.stale_sensor_ms.is_some(),
            latch,
            pending: None,
            learners: (0..setup.graph().nodes().len())
                .filter(|i| setup.graph().is_learner(*i))
                .map(|i| i as u32)
                .collect(),
            authority: None,
            stopping: false,
            newest: Vec::new(),
            last_state: None,
            _state: PhantomData,
        })
    }
}

impl<S: SupervisedState> SupervisorNode<S> {
    fn follow_estop(&mut self, estop: &Input<EStop>, name: &str) -> Result<(), RoleError> {
        for e in estop.take()? {
            let engage = e.engage == EStopCommand::Engage as u32;
            let reason = e.reason_text();
            if engage != self.supervisor.estop_engaged() {
                reflex_runtime::log_line!(
                    "{name}: e-stop {} ({reason})",
                    if engage { "ENGAGED" } else { "released" }
                );
                let persisted = if engage {
                    self.latch
                        .parent()
                        .map_or(Ok(()), std::fs::create_dir_all)
                        .and_then(|()| std::fs::write(&self.latch, reason.as_bytes()))
                } else {
                    std::fs::remove_file(&self.latch)
                };
                if let Err(e) = persisted {
                    // The in-memory latch still holds; only a restart would forget it.
                    reflex_runtime::log_line!(
                        "{name}: cannot update {}: {e}",
                        self.latch.display()
                    );
                }
            }
            self.supervisor.set_estop(engage);
        }
        Ok(())
    }

    /// Applies an `Authorize` from the launcher: the switch happens at a tick boundary,
    /// and the next command decided is the first under the new authority.
    fn follow_authority(&mut self, cx: &mut Cx) -> Result<(), RoleError> {
        let changed = cx
            .control()
            .iter()
            .rev()
            .find(|c| c.command == ControlCommand::Authorize as u32)
            .map(|c| (c.target_node, c.target_incarnation));
        if let Some(a) = changed.filter(|a| self.authority != Some(*a)) {
            self.authority = Some(a);
            let first = self.pending.map_or_else(
                || self.last_state.map_or(0, |(t, _)| t + 1),
                |p| p.state.header().tick,
            );
            reflex_runtime::log_line!(
                "{}: learner authority to node {} incarnation {} from tick {first}",
                cx.name(),
                a.0,
                a.1
            );
            cx.report(LifecycleState::Authorized, first)?;
        }
        Ok(())
    }

    /// The newest command of the learner in authority; commands from publishers that are
    /// not the graph's learners are dropped, counted, and reported once per publisher.
    fn latest(
        &mut self,
        proposals: &Input<S::Command>,
        events: &mut Output<SafetyEvent>,
        name: &str,
    ) -> Result<Option<S::Command>, RoleError> {
        let from = |x: &S::Command| (x.header().source_node, x.header().incarnation);
        for c in proposals.take()? {
            if !self.learners.contains(&c.header().source_node) {
                let (node, incarnation) = from(&c);
                if let Some(e) = self.supervisor.refuse_foreign((node, incarnation)) {
                    reflex_runtime::log_line!(
                        "{name}: dropping learner/command samples from node {node} incarnation {incarnation}: not a learner of this graph"
                    );
                    events.publish(c.header().tick, e)?;
                }
                continue;
            }
            match self.newest.iter_mut().find(|n| from(n) == from(&c)) {
                Some(n) if c.header().tick >= n.header().tick => *n = c,
                Some(_) => {}
                None => self.newest.push(c),
            }
        }
        // Publishers come and go with swaps and restarts; a handful is all there can be.
        if self.newest.len() > 8 {
            self.newest
                .sort_by_key(|n| std::cmp::Reverse(n.header().tick));
            self.newest.truncate(4);
        }
        let authority = self.authority;
        Ok(self
            .newest
            .iter()
            .filter(|c| authority.is_none_or(|a| from(c) == a))
            .max_by_key(|c| c.header().tick)
            .copied())
    }

    fn send(
        p: &mut SupervisorPorts<S>,
        tick: u64,
        d: Decision<S::Command>,
        cx: &mut Cx,
    ) -> Result<(), RoleError> {
        for e in d.events {
            p.events.publish(tick, e)?;
        }
        p.commands.publish(tick, d.command)?;
        cx.tick(tick);
        Ok(())
    }
}

impl<S: SupervisedState> LoopRole for SupervisorNode<S> {
    fn on_wake(&mut self, p: &mut SupervisorPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        self.follow_estop(&p.estop, cx.name())?;
        let new_states = p.states.take()?;
        self.stopping |= cx.stopping();
        self.follow_authority(cx)?;
        let latest = self.latest(&p.proposals, &mut p.events, cx.name())?;
        for state in new_states {
            let state = Checked::of(state, cx);
            // A newer state supersedes a tick still waiting: that tick's command is stale.
            if let Some(old) = self.pending.take() {
                let d = self
                    .supervisor
                    .decide(None, &world_view(&old.state, self.check_age));
                Self::send(p, old.state.header().tick, d, cx)?;
            }
            let state = match state {
                Checked::Sane(s) => s,
                // A state no rule can read: the safe command answers its tick at once.
                Checked::Insane(s) => {
                    let d = self.supervisor.decide(None, &WorldView::default());
                    Self::send(p, s.header().tick, d, cx)?;
                    continue;
                }
            };
            self.last_state = Some((state.header().tick, cx.woke_at()));
            self.pending = Some(Pending {
                state,
                deadline: cx.woke_at() + self.timeout,
            });
        }
        if let Some(pending) = self.pending {
            let answered = latest.filter(|c| c.header().tick == pending.state.header().tick);
            if answered.is_some() || cx.woke_at() >= pending.deadline {
                let view = world_view(&pending.state, self.check_age);
                let d = self.supervisor.decide(answered.as_ref(), &view);
                Self::send(p, pending.state.header().tick, d, cx)?;
                self.pending = None;
            }
        }
        // No sensor data for too long (realtime): hold the actuators at the safe command
        // rather than leave them at the last one.
        if let (Some(limit), Some((tick, at)), None) =
            (self.stale_sensor, self.last_state, self.pending)
        {
            // At the end of a run the simulation stops first; that silence is not a fault.
            let silence = cx.woke_at().saturating_duration_since(at);
            if silence >= limit && !self.stopping {
                let before = latest.filter(|c| c.header().tick > tick);
                let view = WorldView {
                    sensor_age_ms: Some(silence.as_secs_f64() * 1000.0),
                    ..WorldView::default()
                };
                let d = self.supervisor.decide(before.as_ref(), &view);
                debug_assert!(d.interventions() != 0);
                // Counted apart from the rule: these are commands no tick asked for.
                cx.add_to_counter("sensor_silence_commands", 1);
                Self::send(p, tick + 1, d, cx)?;
                self.last_state = Some((tick + 1, cx.woke_at()));
            }
        }
        Ok(())
    }

    fn deadline(&self) -> Option<Instant> {
        match (self.pending, self.stale_sensor, self.last_state) {
            (Some(p), _, _) => Some(p.deadline),
            (None, Some(limit), Some((_, at))) if !self.stopping => Some(at + limit),
            _ => None,
        }
    }

    fn finish(&mut self, _: &mut SupervisorPorts<S>, cx: &mut Cx) -> Result<(), RoleError> {
        for (rule, n) in self.supervisor.interventions() {
            cx.counter(format!("interventions.{rule}"), n);
        }
        Ok(())
    }
}
