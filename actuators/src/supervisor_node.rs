//! The `safety-supervisor` role (trailer worlds) and `nav-safety-supervisor` (the
//! navigation world): the same loop over a different state stream ([`SupervisedState`]).
//! For every world-state tick it publishes exactly one
//! `actuator/command`: the learner's command for that tick, checked by the
//! [`SafetySupervisor`]'s rules, or the safe command if the learner's does not arrive
//! within the timeout. Every intervention also goes out on `safety/events`. It follows the
//! e-stop on `safety/estop`, and in realtime mode, if the sensor stream stops, it sends the
//! safe command on its own.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use reflex_runtime::clock::{ClockMode, monotonic_ns};
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{
    ControlCommand, EStopCommand, LifecycleState, NavState, Stamped, SteeringCommand, TrailerState,
    TurtleState,
};
use reflex_runtime::topic::TopicPublisher;
use reflex_runtime::topics;

use crate::supervisor::{Decision, SafetySupervisor, SupervisorConfig, WorldView};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "safety-supervisor",
    summary: "the only publisher of actuator commands: clamps, rate-limits, rejects, times out and e-stops the learner",
    publishes: &["actuator/command", "safety/events", "graph/status"],
    subscribes: &[
        "trailer/state",
        "learner/command",
        "safety/estop",
        "graph/control",
    ],
    clock: false,
    background: false,
    validate_params,
    run: run_for::<TrailerState>,
};

/// The same supervisor for the navigation world: it follows `nav/state`, and its
/// proximity rule sees the nearest obstacle in the sensing cone.
pub const NAV_ROLE: RoleSpec = RoleSpec {
    name: "nav-safety-supervisor",
    summary: "the navigation world's safety supervisor: the safety-supervisor's rules over nav/state, with the proximity stop",
    publishes: &["actuator/command", "safety/events", "graph/status"],
    subscribes: &[
        "nav/state",
        "learner/command",
        "safety/estop",
        "graph/control",
    ],
    clock: false,
    background: false,
    validate_params,
    run: run_for::<NavState>,
};

/// The same supervisor for the TurtleBot3 worlds: it follows `turtlebot/state`, and its
/// proximity rule sees the nearest LiDAR return within [`PROXIMITY_SECTOR_DEG`] of the
/// heading.
pub const TURTLEBOT_ROLE: RoleSpec = RoleSpec {
    name: "turtlebot-safety-supervisor",
    summary: "the TurtleBot3 worlds' safety supervisor: the safety-supervisor's rules over turtlebot/state, with the LiDAR proximity stop",
    publishes: &["actuator/command", "safety/events", "graph/status"],
    subscribes: &[
        "turtlebot/state",
        "learner/command",
        "safety/estop",
        "graph/control",
    ],
    clock: false,
    background: false,
    validate_params,
    run: run_for::<TurtleState>,
};

/// The LiDAR returns the proximity rule looks at: within ±this of the heading, degrees.
/// Forward motion closes on what is ahead; a return abeam does not get nearer.
pub const PROXIMITY_SECTOR_DEG: f64 = 60.0;

/// A world-state stream the supervisor can follow: its topic and what the rules see.
pub trait SupervisedState: Stamped {
    /// The stream.
    const TOPIC: reflex_runtime::topic::Topic<Self>;
    /// The rules' view of this state; the sensor age is filled in by the caller.
    fn view(&self) -> WorldView<'_>;
}

impl SupervisedState for TrailerState {
    const TOPIC: reflex_runtime::topic::Topic<Self> = topics::TRAILER_STATE;
    fn view(&self) -> WorldView<'_> {
        let n = (self.trailer_count as usize).clamp(1, self.hitch_angles.len());
        WorldView {
            sensor_age_ms: None,
            hitch_angles: &self.hitch_angles[..n],
            nearest_obstacle_m: None,
        }
    }
}

impl SupervisedState for NavState {
    const TOPIC: reflex_runtime::topic::Topic<Self> = topics::NAV_STATE;
    fn view(&self) -> WorldView<'_> {
        WorldView {
            sensor_age_ms: None,
            hitch_angles: &[],
            nearest_obstacle_m: (self.obstacle_seen != 0).then_some(self.d_obs_mm / 1000.0),
        }
    }
}

impl SupervisedState for TurtleState {
    const TOPIC: reflex_runtime::topic::Topic<Self> = topics::TURTLEBOT_STATE;
    fn view(&self) -> WorldView<'_> {
        WorldView {
            sensor_age_ms: None,
            hitch_angles: &[],
            nearest_obstacle_m: self.nearest_ahead(PROXIMITY_SECTOR_DEG.to_radians()),
        }
    }
}

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let cfg: SupervisorConfig = parse_params(params)?;
    cfg.validate()
}

type BoxError = Box<dyn std::error::Error + Send + Sync>;

/// The supervisor's output ports.
struct Outputs {
    commands: TopicPublisher<reflex_runtime::samples::ActuatorCommand>,
    events: TopicPublisher<reflex_runtime::samples::SafetyEvent>,
}

impl Outputs {
    fn send(&mut self, tick: u64, d: Decision, ctx: &mut NodeContext) -> Result<(), BoxError> {
        self.commands.publish(tick, d.command)?;
        for e in d.events {
            self.events.publish(tick, e)?;
        }
        ctx.tick(tick);
        Ok(())
    }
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
pub fn estop_latch_path(ctx: &NodeContext) -> std::path::PathBuf {
    ctx.run_dir.join("safety").join("estop-engaged")
}

fn run_for<S: SupervisedState>(mut ctx: NodeContext) -> RoleResult {
    let mut config: SupervisorConfig = ctx.params()?;
    config.validate()?;
    let period_ms = 1000.0 / ctx.graph.rate_hz();
    let realtime = ctx.mode() == ClockMode::Realtime;
    if config.stale_sensor_ms.is_none() && realtime {
        config.stale_sensor_ms = Some(3.0 * period_ms);
    }
    let timeout = Duration::from_secs_f64(
        config
            .command_timeout_ms
            .unwrap_or(if realtime { period_ms / 2.0 } else { 1000.0 })
            / 1000.0,
    );
    let stale_sensor = config
        .stale_sensor_ms
        .filter(|_| realtime)
        .map(|ms| Duration::from_secs_f64(ms / 1000.0));
    let check_age = config.stale_sensor_ms.is_some();
    let mut supervisor = SafetySupervisor::new(&config);
    // The latch outlives this process: a supervisor restarted during an e-stop comes back
    // engaged (the `reflex estop` that engaged it may be long gone).
    let latch = estop_latch_path(&ctx);
    if latch.exists() {
        eprintln!(
            "{}: e-stop still ENGAGED ({}); release it with `reflex estop --release`",
            ctx.name(),
            latch.display()
        );
        supervisor.set_estop(true);
    }
    let states = ctx.subscriber(&S::TOPIC)?;
    let proposals = ctx.subscriber(&topics::LEARNER_COMMAND)?;
    let estop = ctx.subscriber(&topics::SAFETY_ESTOP)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    // Single-publisher service: a second publisher (say, a learner that opens it) is refused.
    let mut out = Outputs {
        commands: ctx.publisher(&topics::ACTUATOR_COMMAND)?,
        events: ctx.publisher(&topics::SAFETY_EVENTS)?,
    };
    ctx.report_ready()?;

    let ws = waitset()?;
    let _g1 = ws.attach_notification(states.listener()).map_err(ipc_err)?;
    let _g2 = ws
        .attach_notification(proposals.listener())
        .map_err(ipc_err)?;
    let _g3 = ws.attach_notification(estop.listener()).map_err(ipc_err)?;
    let _g4 = ws
        .attach_notification(control.listener())
        .map_err(ipc_err)?;
    let mut pending: Option<Pending<S>> = None;
    // Learner authority: whose commands count, as (node index, incarnation). `None` until
    // the launcher first authorizes one: any learner's newest command counts.
    let mut authority: Option<(u32, u32)> = None;
    let mut authority_changed: Option<(u32, u32)> = None;
    let mut stopping = false;
    // The newest command per publisher (node, incarnation), so that the command an
    // incoming learner already sent for the pending tick counts the moment it is
    // authorized: the switch costs no tick.
    let mut newest: Vec<SteeringCommand> = Vec::new();
    // The last tick a state arrived for, and when: the sensor watchdog's reference.
    let mut last_state: Option<(u64, Instant)> = None;
    let mut result: RoleResult = Ok(());
    'run: loop {
        let mut switches: Vec<(bool, String)> = Vec::new();
        estop
            .drain(|e| switches.push((e.engage == EStopCommand::Engage as u32, e.reason_text())))?;
        for (engage, reason) in switches {
            if engage != supervisor.estop_engaged() {
                eprintln!(
                    "{}: e-stop {} ({reason})",
                    ctx.name(),
                    if engage { "ENGAGED" } else { "released" }
                );
                let persisted = if engage {
                    latch
                        .parent()
                        .map_or(Ok(()), std::fs::create_dir_all)
                        .and_then(|()| std::fs::write(&latch, reason.as_bytes()))
                } else {
                    std::fs::remove_file(&latch)
                };
                if let Err(e) = persisted {
                    // The in-memory latch still holds; only a restart would forget it.
                    eprintln!("{}: cannot update {}: {e}", ctx.name(), latch.display());
                }
            }
            supervisor.set_estop(engage);
        }
        let mut new_states: Vec<S> = Vec::new();
        states.drain(|s| new_states.push(*s))?;
        control.drain(|c| {
            if c.command == ControlCommand::Authorize as u32 {
                authority_changed = Some((c.target_node, c.target_incarnation));
            }
            if c.command == ControlCommand::Stop as u32 {
                stopping = true;
            }
        })?;
        if let Some(a) = authority_changed.take() {
            if authority != Some(a) {
                authority = Some(a);
                // The switch happens at a tick boundary: the next command decided is the
                // first under the new authority.
                let first = pending.map_or_else(
                    || last_state.map_or(0, |(t, _)| t + 1),
                    |p| p.state.header().tick,
                );
                eprintln!(
                    "{}: learner authority to node {} incarnation {} from tick {first}",
                    ctx.name(),
                    a.0,
                    a.1
                );
                if let Err(e) = ctx.report_state(LifecycleState::Authorized, first) {
                    result = Err(e.into());
                    break 'run;
                }
            }
        }
        proposals.drain(|c| {
            let from = |x: &SteeringCommand| (x.header.source_node, x.header.incarnation);
            match newest.iter_mut().find(|n| from(n) == from(c)) {
                Some(n) if c.header.tick >= n.header.tick => *n = *c,
                Some(_) => {}
                None => newest.push(*c),
            }
        })?;
        // Publishers come and go with swaps and restarts; a handful is all there can be.
        if newest.len() > 8 {
            newest.sort_by_key(|n| std::cmp::Reverse(n.header.tick));
            newest.truncate(4);
        }
        let latest: Option<SteeringCommand> = newest
            .iter()
            .filter(|c| authority.is_none_or(|a| (c.header.source_node, c.header.incarnation) == a))
            .max_by_key(|c| c.header.tick)
            .copied();
        for state in new_states {
            // A newer state supersedes a tick still waiting: that tick's command is stale.
            if let Some(p) = pending.take() {
                let d = supervisor.decide(None, &world_view(&p.state, check_age));
                if let Err(e) = out.send(p.state.header().tick, d, &mut ctx) {
                    result = Err(e);
                    break 'run;
                }
            }
            last_state = Some((state.header().tick, Instant::now()));
            pending = Some(Pending {
                state,
                deadline: Instant::now() + timeout,
            });
        }
        if let Some(p) = pending {
            let answered = latest.filter(|c| c.header.tick == p.state.header().tick);
            if answered.is_some() || Instant::now() >= p.deadline {
                let d = supervisor.decide(answered.as_ref(), &world_view(&p.state, check_age));
                if let Err(e) = out.send(p.state.header().tick, d, &mut ctx) {
                    result = Err(e);
                    break 'run;
                }
                pending = None;
            }
        }
        // No sensor data for too long (realtime): hold the actuators at the safe command
        // rather than leave them at the last one.
        if let (Some(limit), Some((tick, at)), None) = (stale_sensor, last_state, pending) {
            // At the end of a run the simulation stops first; that silence is not a fault.
            if at.elapsed() >= limit && !stopping {
                let before = latest.filter(|c| c.header.tick > tick);
                let view = WorldView {
                    sensor_age_ms: Some(at.elapsed().as_secs_f64() * 1000.0),
                    ..WorldView::default()
                };
                let d = supervisor.decide(before.as_ref(), &view);
                debug_assert!(d.command.interventions != 0);
                if let Err(e) = out.send(tick + 1, d, &mut ctx) {
                    result = Err(e);
                    break 'run;
                }
                last_state = Some((tick + 1, Instant::now()));
            }
        }
        let now = Instant::now();
        let wait = match (pending, stale_sensor, last_state) {
            (Some(p), _, _) => p.deadline.saturating_duration_since(now),
            (None, Some(limit), Some((_, at))) if !stopping => {
                (at + limit).saturating_duration_since(now)
            }
            _ => Duration::MAX,
        };
        match ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait) {
            Ok(r) if ctx.stop_requested(&r) => break,
            Ok(_) => {}
            Err(e) => {
                result = Err(ipc_err(e).into());
                break;
            }
        }
    }
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&states);
    ctx.stats.record_subscriber(&control);
    ctx.stats.record_subscriber(&proposals);
    ctx.stats.record_subscriber(&estop);
    ctx.stats.record_publisher(&out.commands);
    ctx.stats.record_publisher(&out.events);
    for (rule, n) in supervisor.interventions() {
        ctx.stats
            .counters
            .insert(format!("interventions.{rule}"), n);
    }
    ctx.write_stats()?;
    result
}
