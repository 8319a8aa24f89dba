//! The loops the framework owns: [`serve`] runs a [`LoopRole`], [`serve_clock`] a
//! [`ClockRole`]. A role never waits, drains wake-ups, counts ports or writes its stats
//! file; these do, the same way for every role.
//!
//! For a swappable role (a learner) the loop also owns the checkpoint policy, always off
//! the control loop:
//! - a hand-over checkpoint when the launcher asks this incarnation for one, written on
//!   a thread and reported as `CheckpointWritten` when done;
//! - periodic checkpoints when the role asks ([`Cx::request_checkpoint`]), through a
//!   background writer that keeps only the newest copy waiting;
//! - the final checkpoint when the node stops;
//! - all of them only while this process owns the node's checkpoint: it stops owning it
//!   the moment the launcher authorizes another incarnation, so a retiring learner never
//!   overwrites its successor's.
//!
//! The incoming side of a hot-swap shadows: it answers every tick (the supervisor ignores
//! it until it is authorized) and reports ready once it has handled [`SHADOW_TICKS`].

use std::path::{Path, PathBuf};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;

use crate::checkpoint::{CheckpointWriter, SavedState};
use crate::clock::{ClockMode, TickTimer};
use crate::doorbell::QueueLooks;
use crate::node::{NodeContext, NodeError, ipc_err, waitset};
use crate::ports::{Opened, Opening, PortSet};
use crate::recorder_pacing::{RecorderPacing, STOP_CATCH_UP};
use crate::role::{ClockRole, Cx, LoopRole, RoleError, RoleResult, Setup, parse_and_validate};
use crate::samples::{ControlCommand, GraphControl, LifecycleState, Stamped};
use crate::topic::TopicSubscriber;
use crate::topics;
use crate::wait::{Spun, WaitStrategy};

/// Ticks an incoming learner answers in shadow mode before it reports ready.
pub const SHADOW_TICKS: u64 = 10;

/// How often, at most, a node not woken by events looks for commands on `graph/control`,
/// between its wake-ups and while it waits. Looking on every wake-up cost a lockstep loop
/// about 4 % of its core (a queue check and its connection update, 4 times a tick), and a
/// spinning wait looks once a yield. A command waits about this long at most, plus the
/// node's turn it arrived in (a node asleep on its doorbell looks every
/// [`crate::doorbell::POLL`]: the launcher rings no doorbell).
pub const CONTROL_LOOK_EVERY: Duration = Duration::from_micros(250);

/// When to look at `graph/control` ([`CONTROL_LOOK_EVERY`]), on the clock of the node's
/// waits ([`crate::wait::looked_at`]).
struct ControlLooks {
    next: core::cell::Cell<Instant>,
    /// A wait ended because a command was there: read it on the next turn.
    seen: core::cell::Cell<bool>,
}

impl ControlLooks {
    fn new() -> Self {
        Self {
            next: core::cell::Cell::new(Instant::now()),
            seen: Default::default(),
        }
    }

    /// Whether this is a look's time, and if so, when the next one is.
    fn look_now(&self) -> bool {
        let now = crate::wait::looked_at();
        let due = now >= self.next.get();
        if due {
            self.next.set(now + CONTROL_LOOK_EVERY);
        }
        due
    }

    /// Whether `control` has commands to read now, looking at most every
    /// [`CONTROL_LOOK_EVERY`] unless a wait saw one.
    fn due(&mut self, control: &TopicSubscriber<GraphControl>) -> Result<bool, RoleError> {
        if self.seen.take() {
            return Ok(true);
        }
        Ok(self.look_now() && control.has_samples()?)
    }

    /// Whether `control` has a command, for a wait's readiness, looking as often as
    /// [`ControlLooks::due`] does (a spinning wait looks once a yield); remembered for
    /// `due`.
    fn waiting(&self, control: &TopicSubscriber<GraphControl>) -> bool {
        let there = self.look_now() && control.has_samples().unwrap_or(true);
        if there {
            self.seen.set(true);
        }
        there
    }
}

/// Where a node's checkpoint goes in a run directory.
pub fn checkpoint_path(run_dir: &Path, node: &str) -> PathBuf {
    run_dir.join("checkpoints").join(format!("{node}.json"))
}

/// Parses the node's params and opens its ports on the graph's bindings.
fn open<R: crate::role::Role>(
    ctx: &NodeContext,
) -> Result<(R::Params, R::Ports, Opened), RoleError> {
    let params: R::Params =
        parse_and_validate(&ctx.spec.params()).map_err(|reason| NodeError::Params {
            node: ctx.name().to_string(),
            reason,
        })?;
    let bindings = ctx.spec.remap();
    let mut set = PortSet::opening(Opening {
        ipc: &ctx.ipc,
        domain: &ctx.domain,
        source_node: ctx.index,
        incarnation: ctx.incarnation,
        bindings: &bindings,
        topics: ctx.graph.topics(),
        listen: ctx.wait_strategy() == WaitStrategy::Events,
    });
    let ports = R::ports(&mut set)?;
    Ok((params, ports, set.into_opened()))
}

/// Waits on `ws` for up to `limit`; `Ok(false)` on a stop request.
fn wait(
    ctx: &NodeContext,
    ws: &WaitSet<ipc::Service>,
    limit: Option<Duration>,
) -> Result<bool, NodeError> {
    match crate::wait::wait_set_once(ws, limit, |_| CallbackProgression::Continue) {
        Ok(r) => Ok(!ctx.stop_requested(&r)),
        Err(e) => Err(ipc_err(e)),
    }
}

/// Waits for the next thing to do in the node's way ([`crate::wait`]): on `ws` for
/// events, else on the node's doorbell (spinning first for `spin`) until `ready`. Each
/// ends at `deadline`; `Ok(false)` on a stop request.
fn wait_next(
    ctx: &NodeContext,
    ws: &WaitSet<ipc::Service>,
    ready: impl FnMut() -> bool,
    deadline: Option<Instant>,
) -> Result<bool, NodeError> {
    let spun = match ctx.wait_strategy() {
        WaitStrategy::Events => {
            let limit = deadline.map(|d| d.saturating_duration_since(Instant::now()));
            return wait(ctx, ws, limit);
        }
        WaitStrategy::Futex => crate::doorbell::wait(ctx.index, ready, deadline),
        WaitStrategy::Spin => crate::doorbell::spin_then_sleep(ctx.index, ready, deadline),
    };
    Ok(spun != Spun::Terminated)
}

/// One learner process's place in its node's succession (restarts and hot-swaps).
#[derive(Debug)]
struct Succession {
    /// The incoming side of a swap, still shadowing.
    shadowing: bool,
    /// Whether the node's checkpoint is this process's to write.
    owns_checkpoint: bool,
    /// Handed over to another incarnation.
    superseded: bool,
}

impl Succession {
    fn of(ctx: &NodeContext) -> Self {
        let incoming = ctx.swap_checkpoint.is_some();
        Self {
            shadowing: incoming,
            owns_checkpoint: !incoming,
            superseded: false,
        }
    }

    /// Applies the launcher's commands; returns where to write a hand-over checkpoint if
    /// this incarnation was asked for one.
    fn apply(&mut self, ctx: &NodeContext, commands: &[GraphControl]) -> Option<PathBuf> {
        let mut handover = None;
        for c in commands.iter().filter(|c| c.target_node == ctx.index) {
            if c.command == ControlCommand::Checkpoint as u32
                && c.target_incarnation == ctx.incarnation
            {
                let dir = crate::swap::handover_dir(&ctx.run_dir, &ctx.domain);
                handover = Some(crate::swap::handover_checkpoint(
                    &dir,
                    ctx.name(),
                    ctx.incarnation,
                ));
            } else if c.command == ControlCommand::Authorize as u32 {
                if c.target_incarnation == ctx.incarnation {
                    self.owns_checkpoint = true;
                } else if !self.superseded {
                    self.superseded = true;
                    self.owns_checkpoint = false;
                    crate::log_line!(
                        "{}: incarnation {} hands over to incarnation {}",
                        ctx.name(),
                        ctx.incarnation,
                        c.target_incarnation
                    );
                }
            }
        }
        handover
    }
}

/// A hand-over checkpoint being written on its own thread.
type Handover = JoinHandle<Result<u32, String>>;

fn write_handover(name: &str, tick: u64, state: Box<dyn SavedState>, path: PathBuf) -> Handover {
    crate::log_line!("{name}: hand-over checkpoint requested at tick {tick}");
    let asked = Instant::now();
    std::thread::spawn(move || {
        crate::realtime::set_normal_for_this_thread();
        let saved = state
            .save_to(&path)
            .map(|()| state.trials())
            .map_err(|e| e.to_string());
        crate::log_line!(
            "hand-over checkpoint {} written in {:.1} ms",
            path.display(),
            asked.elapsed().as_secs_f64() * 1e3
        );
        saved
    })
}

/// Reports a finished hand-over checkpoint.
fn finish_handover(
    ctx: &mut NodeContext,
    handover: &mut Option<Handover>,
) -> Result<(), RoleError> {
    if !handover.as_ref().is_some_and(|h| h.is_finished()) {
        return Ok(());
    }
    match handover.take().map(JoinHandle::join) {
        Some(Ok(Ok(trials))) => {
            ctx.report_state(LifecycleState::CheckpointWritten, u64::from(trials))?
        }
        Some(Ok(Err(e))) => crate::log_line!("{}: hand-over checkpoint failed: {e}", ctx.name()),
        Some(Err(_)) => crate::log_line!("{}: hand-over checkpoint writer panicked", ctx.name()),
        None => {}
    }
    Ok(())
}

/// Runs a loop role in this process until it is asked to stop or fails, then writes its
/// checkpoint (if it owns one) and statistics.
pub fn serve<R: LoopRole>(mut ctx: NodeContext) -> RoleResult {
    let (params, mut ports, opened) = open::<R>(&ctx)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    let mut role = R::new(params, &mut Setup { ctx: &ctx })?;
    // A role may set its own scheduling (the recorder's idle priority).
    ctx.stats.scheduling = crate::realtime::scheduling_of(0);
    let mut succession = Succession::of(&ctx);
    let mut stopping = false;
    if !succession.shadowing {
        role.on_ready(&mut ports, &mut cx(&mut ctx, &[], stopping))?;
        ctx.report_ready()?;
    }
    let events = ctx.wait_strategy() == WaitStrategy::Events;
    let ws = waitset()?;
    let mut guards = Vec::new();
    for l in opened.listeners() {
        guards.push(ws.attach_notification(l).map_err(ipc_err)?);
    }
    if events {
        guards.push(
            ws.attach_notification(control.listener())
                .map_err(ipc_err)?,
        );
    }
    let mut writer = R::SWAPPABLE.then(|| {
        CheckpointWriter::<Box<dyn SavedState>>::new(checkpoint_path(&ctx.run_dir, ctx.name()))
    });
    let mut handover: Option<Handover> = None;
    let mut result: RoleResult = Ok(());
    // Time in `prepare`, off the loop's path when the node has a core of its own.
    let mut preparing_for = Duration::ZERO;
    let mut looks = ControlLooks::new();
    let queues = QueueLooks::new(
        ctx.index,
        ctx.graph.announced_by_its_bell(ctx.index as usize),
    );
    loop {
        opened.consume_wakeups()?;
        let mut commands: Vec<GraphControl> = Vec::new();
        // Without events the control topic's wake-ups need no consuming, and an empty
        // queue costs no read of its listener's socket.
        if events || looks.due(&control)? {
            control.drain(|c| commands.push(*c))?;
        }
        stopping |= commands
            .iter()
            .any(|c| c.command == ControlCommand::Stop as u32);
        if R::SWAPPABLE {
            if let Some(path) = succession.apply(&ctx, &commands) {
                if let Some(state) = role.checkpoint() {
                    let tick = ctx.last_tick().unwrap_or(0);
                    handover = Some(write_handover(ctx.name(), tick, state, path));
                }
            }
            finish_handover(&mut ctx, &mut handover)?;
        }
        let mut c = cx(&mut ctx, &commands, stopping);
        if let Err(e) = role.on_wake(&mut ports, &mut c) {
            result = Err(e);
            break;
        }
        if R::PREPARES {
            let preparing = Instant::now();
            role.prepare();
            preparing_for += preparing.elapsed();
        }
        let wants_checkpoint = c.checkpoint_requested;
        ctx.snapshot_stats(|s| {
            opened.record(s);
            s.record_subscriber(&control);
        });
        if let (true, true, Some(w)) = (wants_checkpoint, succession.owns_checkpoint, &mut writer) {
            if let Some(state) = role.checkpoint() {
                // A checkpoint the disk cannot take (a full disk) costs that checkpoint,
                // never the control loop; the next is tried as usual, and the final one
                // at exit still fails the node if it cannot be written.
                if let Err(e) = w.submit(state) {
                    let failed = ctx
                        .stats
                        .counters
                        .entry("checkpoints_failed".into())
                        .or_insert(0);
                    *failed += 1;
                    if *failed == 1 {
                        crate::log_line!("{}: a checkpoint was not written: {e}", ctx.name());
                    }
                }
            }
        }
        if succession.shadowing && ctx.stats.ticks_processed >= SHADOW_TICKS {
            succession.shadowing = false;
            role.on_ready(&mut ports, &mut cx(&mut ctx, &[], stopping))?;
            ctx.report_ready()?;
        }
        // A hand-over being written is looked at again soon, so its report is not late.
        let soon = handover
            .as_ref()
            .map(|_| Instant::now() + Duration::from_millis(5));
        let deadline = match (role.deadline(), soon) {
            (Some(d), Some(s)) => Some(d.min(s)),
            (d, s) => d.or(s),
        };
        let ready = || queues.ready(|| opened.pending()) || looks.waiting(&control);
        match wait_next(&ctx, &ws, ready, deadline) {
            Ok(true) => {}
            Ok(false) => break,
            Err(e) => {
                result = Err(e.into());
                break;
            }
        }
    }
    drop(guards);
    ctx.leave_loop();
    if R::PREPARES {
        ctx.stats
            .counters
            .insert("prepare_us".into(), preparing_for.as_micros() as u64);
    }
    let mut c = cx(&mut ctx, &[], true);
    if let Err(e) = role.finish(&mut ports, &mut c) {
        result = result.and(Err(e));
    }
    // The state is written even after an error: what was learned is kept.
    let saved = match writer {
        Some(w) => {
            ctx.stats
                .counters
                .insert("checkpoints_superseded".into(), w.superseded());
            match (succession.owns_checkpoint, role.checkpoint()) {
                (true, Some(state)) => w.finish(&state).map_err(RoleError::from),
                _ => {
                    w.abandon();
                    Ok(())
                }
            }
        }
        None => Ok(()),
    };
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&control);
    opened.record(&mut ctx.stats);
    ctx.write_stats()?;
    result.and(saved)
}

fn cx<'a>(ctx: &'a mut NodeContext, control: &'a [GraphControl], stopping: bool) -> Cx<'a> {
    Cx {
        ctx,
        control,
        stopping,
        checkpoint_requested: false,
    }
}

/// Runs a clock role: waits for the launcher's start, then drives the ticks until the
/// budget is spent or the node is asked to stop.
pub fn serve_clock<R: ClockRole>(mut ctx: NodeContext) -> RoleResult {
    let (params, mut ports, opened) = open::<R>(&ctx)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    let mut world = R::new(params, &mut Setup { ctx: &ctx })?;
    let mut pacing = match ctx.mode() {
        ClockMode::Lockstep => Some(RecorderPacing::open(&ctx)?),
        ClockMode::Realtime => None,
    };
    ctx.report_ready()?;
    if ctx.wait_for_start(&control)? {
        world.start();
        let started = Instant::now();
        let finished = match pacing.as_mut() {
            Some(pacing) => lockstep(
                &mut ctx,
                &mut world,
                &mut ports,
                (&opened, &control),
                pacing,
            )?,
            None => realtime(&mut ctx, &mut world, &mut ports, &opened, &control)?,
        };
        let elapsed = started.elapsed().as_secs_f64();
        if elapsed > 0.0 {
            ctx.stats.loop_steps_per_s = ctx.stats.ticks_processed as f64 / elapsed;
        }
        if let Some(pacing) = pacing.as_mut() {
            // Not counted in the loop's rate: the loop is over. A stopped run waits too,
            // as the others have not been stopped yet, but only within the stop timeout.
            if let Some(last) = ctx.stats.last_tick {
                let limit = (!finished).then_some(STOP_CATCH_UP);
                pacing.catch_up(&ctx, last, limit)?;
            }
            pacing.record(&mut ctx.stats.counters);
        }
        if finished {
            ctx.report_done()?;
            ctx.wait_for_termination(&control)?;
        }
    }
    world.finish(&mut cx(&mut ctx, &[], true));
    // The launcher's last word (Stop) arrives as the run ends; it is read, not lost.
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&control);
    opened.record(&mut ctx.stats);
    ctx.write_stats()?;
    Ok(())
}

/// Publishes the loop's tick `tick` and counts it; returns the tick the state carries.
fn publish_tick<R: ClockRole>(
    ctx: &mut NodeContext,
    world: &mut R,
    ports: &mut R::Ports,
    (opened, control): (&Opened, &TopicSubscriber<GraphControl>),
    tick: u64,
) -> Result<u64, RoleError> {
    let published = world.publish(ports, tick)?;
    ctx.tick(published);
    ctx.snapshot_stats(|s| {
        opened.record(s);
        s.record_subscriber(control);
    });
    Ok(published)
}

/// Returns `true` when the budget was spent, `false` on a stop request.
fn lockstep<R: ClockRole>(
    ctx: &mut NodeContext,
    world: &mut R,
    ports: &mut R::Ports,
    (opened, control): (&Opened, &TopicSubscriber<GraphControl>),
    pacing: &mut RecorderPacing,
) -> Result<bool, RoleError> {
    let ws = waitset()?;
    let mut guards = Vec::new();
    for l in opened.listeners() {
        guards.push(ws.attach_notification(l).map_err(ipc_err)?);
    }
    let mut tick = 0u64;
    let mut looks = ControlLooks::new();
    let queues = QueueLooks::new(
        ctx.index,
        ctx.graph.announced_by_its_bell(ctx.index as usize),
    );
    loop {
        // Commands meant for other nodes (hot-swap); read so they never pile up.
        if looks.due(control)? {
            control.drain(|_| {})?;
        }
        if !pacing.hold(ctx, tick)? {
            return Ok(false);
        }
        let published = publish_tick(ctx, world, ports, (opened, control), tick)?;
        let mut answer = None;
        // An answer already there would have rung: a quiet bell spares the read.
        let mut look = !queues.quiet();
        loop {
            opened.consume_wakeups()?;
            if look {
                R::actuation(ports).drain(|a| {
                    if a.header().tick == published {
                        answer = Some(*a);
                    }
                })?;
            }
            if answer.is_some() {
                break;
            }
            let ready = || queues.ready(|| R::actuation(ports).pending());
            if !wait_next(ctx, &ws, ready, None)? {
                return Ok(false);
            }
            look = true;
        }
        if world.budget_spent() {
            return Ok(true);
        }
        world.advance(answer.as_ref());
        tick += 1;
    }
}

/// Deadline misses described one by one in the node's log; the rest are only counted.
const MISSES_LOGGED: u64 = 20;

fn realtime<R: ClockRole>(
    ctx: &mut NodeContext,
    world: &mut R,
    ports: &mut R::Ports,
    opened: &Opened,
    control: &TopicSubscriber<GraphControl>,
) -> Result<bool, RoleError> {
    let timer = TickTimer::new(ctx.graph.rate_hz())?;
    let ws = waitset()?;
    let timer_guard = ws.attach_notification(&timer).map_err(ipc_err)?;
    let mut guards = Vec::new();
    for l in opened.listeners() {
        guards.push(ws.attach_notification(l).map_err(ipc_err)?);
    }
    let mut tick = 0u64;
    let mut answer: Option<R::Actuation> = None;
    let mut last: Option<R::Actuation> = None;
    let mut published = publish_tick(ctx, world, ports, (opened, control), tick)?;
    loop {
        control.drain(|_| {})?;
        let mut fired = false;
        let result = crate::wait::wait_set_once(&ws, None, |id| {
            if id.has_event_from(&timer_guard) {
                fired = true;
            }
            CallbackProgression::Continue
        });
        match result {
            Ok(r) if ctx.stop_requested(&r) => return Ok(false),
            Ok(WaitSetRunResult::Interrupt | _) => {}
            Err(e) => return Err(ipc_err(e).into()),
        }
        opened.consume_wakeups()?;
        R::actuation(ports).drain(|a| {
            if a.header().tick == published {
                answer = Some(*a);
            }
            // The actuators hold whatever was applied last, whichever tick it answered:
            // the bridge's watchdog output (neutral, when commands stop) included.
            if last.is_none_or(|l| a.header().tick >= l.header().tick) {
                last = Some(*a);
            }
        })?;
        if !fired {
            continue;
        }
        let expirations = timer.expirations()?;
        if expirations == 0 {
            continue;
        }
        // Expirations beyond the first are whole periods the loop slept through.
        let missed = expirations - 1 + u64::from(answer.is_none());
        if missed > 0 && ctx.stats.deadline_misses < MISSES_LOGGED {
            crate::log_line!(
                "{}: tick {published}: deadline missed ({}){}",
                ctx.name(),
                if answer.is_none() {
                    "actuation not back in time"
                } else {
                    "the clock node itself woke late"
                },
                if expirations > 1 {
                    format!(", {} period(s) slept through", expirations - 1)
                } else {
                    String::new()
                }
            );
        }
        ctx.stats.deadline_misses += missed;
        if world.budget_spent() {
            return Ok(true);
        }
        world.advance(answer.as_ref().or(last.as_ref()));
        answer = None;
        tick += 1;
        published = publish_tick(ctx, world, ports, (opened, control), tick)?;
    }
}
