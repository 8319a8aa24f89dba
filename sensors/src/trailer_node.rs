//! The `trailer-sim` role: runs [`TrailerWorld`] as the graph's clock.
//!
//! Lockstep: publish state N, wait for the actuation for tick N, step, publish N+1.
//! Realtime: a kernel timer starts each tick; an actuation that is not back by then is a
//! deadline miss and the rig coasts on the last applied actuation.

use std::time::Instant;

use iceoryx2::prelude::*;
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use reflex_runtime::clock::{ClockMode, TickTimer};
use reflex_runtime::node::{NodeContext, ipc_err, waitset};
use reflex_runtime::role::{RoleResult, RoleSpec, parse_params};
use reflex_runtime::samples::{AppliedActuation, GraphControl, TrialOutcome, TrialResult};
use reflex_runtime::topic::{TopicPublisher, TopicSubscriber};
use reflex_runtime::topics;

use crate::trailer::{TrailerConfig, TrailerWorld};

/// The role as graph files name it.
pub const ROLE: RoleSpec = RoleSpec {
    name: "trailer-sim",
    summary: "cab-and-trailer backing world; the graph's clock",
    publishes: &["trailer/state", "world/trials", "graph/status"],
    subscribes: &["actuator/applied", "graph/control"],
    clock: true,
    background: false,
    validate_params,
    run,
};

fn validate_params(params: &toml::Table) -> Result<(), String> {
    let cfg: TrailerConfig = parse_params(params)?;
    cfg.validate().map_err(|e| e.to_string())
}

struct Sim {
    world: TrailerWorld,
    rng: ChaCha8Rng,
    state: TopicPublisher<reflex_runtime::samples::TrailerState>,
    trials: TopicPublisher<TrialResult>,
    successes: u32,
    budget: Option<u32>,
}

impl Sim {
    /// Publishes the state for `tick`, and the trial result if the trial just ended.
    fn publish(&mut self, ctx: &mut NodeContext, tick: u64) -> RoleResult {
        self.state.publish(tick, self.world.to_sample())?;
        ctx.tick(tick);
        let outcome = self.world.outcome();
        if outcome.is_terminal() {
            if outcome == TrialOutcome::Success {
                self.successes += 1;
            }
            self.trials.publish(
                tick,
                TrialResult {
                    trial: self.world.trial(),
                    outcome: outcome.code(),
                    ticks: self.world.trial_tick() + 1,
                    successes: self.successes,
                    ..TrialResult::default()
                },
            )?;
        }
        Ok(())
    }

    fn budget_spent(&self) -> bool {
        self.world.outcome().is_terminal() && self.budget.is_some_and(|b| self.world.trial() >= b)
    }

    /// Moves to the next tick: a new trial after a terminal tick, otherwise one step.
    fn advance(&mut self, applied: Option<&AppliedActuation>) {
        if self.world.outcome().is_terminal() {
            self.world.start_trial(&mut self.rng);
        } else {
            let (steering, speed) = applied.map(|a| (a.steering, a.speed)).unwrap_or((0.0, 0.0));
            self.world.step(steering, speed);
        }
    }
}

fn run(mut ctx: NodeContext) -> RoleResult {
    let config: TrailerConfig = ctx.params()?;
    config.validate()?;
    let mut sim = Sim {
        world: TrailerWorld::new(config),
        rng: ChaCha8Rng::seed_from_u64(ctx.seed()),
        state: ctx.publisher(&topics::TRAILER_STATE)?,
        trials: ctx.publisher(&topics::WORLD_TRIALS)?,
        successes: 0,
        budget: ctx.graph.trials(),
    };
    let applied = ctx.subscriber(&topics::ACTUATOR_APPLIED)?;
    let control = ctx.subscriber(&topics::GRAPH_CONTROL)?;
    ctx.report_ready()?;

    if ctx.wait_for_start(&control)? {
        sim.world.start_trial(&mut sim.rng);
        let started = Instant::now();
        let finished = match ctx.mode() {
            ClockMode::Lockstep => run_lockstep(&mut ctx, &mut sim, &applied, &control)?,
            ClockMode::Realtime => run_realtime(&mut ctx, &mut sim, &applied, &control)?,
        };
        let elapsed = started.elapsed().as_secs_f64();
        if elapsed > 0.0 {
            ctx.stats.loop_steps_per_s = ctx.stats.ticks_processed as f64 / elapsed;
        }
        if finished {
            ctx.report_done()?;
            ctx.wait_for_termination(&control)?;
        }
    }
    ctx.stats.record_publisher(&sim.state);
    ctx.stats.record_publisher(&sim.trials);
    ctx.stats.record_subscriber(&applied);
    // The launcher's last word (Stop) arrives as the run ends; it is read, not lost.
    let _ = control.drain(|_| {});
    ctx.stats.record_subscriber(&control);
    ctx.write_stats()?;
    Ok(())
}

/// Returns `true` when the trial budget was spent, `false` on a termination request.
fn run_lockstep(
    ctx: &mut NodeContext,
    sim: &mut Sim,
    applied: &TopicSubscriber<AppliedActuation>,
    control: &TopicSubscriber<GraphControl>,
) -> Result<bool, Box<dyn std::error::Error + Send + Sync>> {
    let ws = waitset()?;
    let _guard = ws
        .attach_notification(applied.listener())
        .map_err(ipc_err)?;
    let mut tick = 0u64;
    loop {
        // Commands meant for other nodes (hot-swap); read so they never pile up.
        control.drain(|_| {})?;
        sim.publish(ctx, tick)?;
        let mut answer = None;
        while answer.is_none() {
            applied.drain(|a| {
                if a.header.tick == tick {
                    answer = Some(*a);
                }
            })?;
            if answer.is_some() {
                break;
            }
            match ws.wait_and_process_once(|_| CallbackProgression::Continue) {
                Ok(r) if ctx.stop_requested(&r) => {
                    return Ok(false);
                }
                Ok(_) => {}
                Err(e) => return Err(ipc_err(e).into()),
            }
        }
        if sim.budget_spent() {
            return Ok(true);
        }
        sim.advance(answer.as_ref());
        tick += 1;
    }
}

/// Deadline misses described one by one in the node's log; the rest are only counted.
const MISSES_LOGGED: u64 = 20;

fn run_realtime(
    ctx: &mut NodeContext,
    sim: &mut Sim,
    applied: &TopicSubscriber<AppliedActuation>,
    control: &TopicSubscriber<GraphControl>,
) -> Result<bool, Box<dyn std::error::Error + Send + Sync>> {
    let timer = TickTimer::new(ctx.graph.rate_hz())?;
    let ws = waitset()?;
    let timer_guard = ws.attach_notification(&timer).map_err(ipc_err)?;
    let _applied_guard = ws
        .attach_notification(applied.listener())
        .map_err(ipc_err)?;
    let mut tick = 0u64;
    let mut answer: Option<AppliedActuation> = None;
    let mut last: Option<AppliedActuation> = None;
    sim.publish(ctx, tick)?;
    loop {
        // Commands meant for other nodes (hot-swap); read so they never pile up.
        control.drain(|_| {})?;
        let mut fired = false;
        let result = ws.wait_and_process_once(|id| {
            if id.has_event_from(&timer_guard) {
                fired = true;
            }
            CallbackProgression::Continue
        });
        match result {
            Ok(r) if ctx.stop_requested(&r) => {
                return Ok(false);
            }
            Ok(_) => {}
            Err(e) => return Err(ipc_err(e).into()),
        }
        applied.drain(|a| {
            if a.header.tick == tick {
                answer = Some(*a);
            }
            // The actuators hold whatever was applied last, whichever tick it answered:
            // the bridge's watchdog output (neutral, when commands stop) included.
            if last.is_none_or(|l| a.header.tick >= l.header.tick) {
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
            eprintln!(
                "{}: tick {tick}: deadline missed ({}){}",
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
        if sim.budget_spent() {
            return Ok(true);
        }
        sim.advance(answer.as_ref().or(last.as_ref()));
        answer = None;
        tick += 1;
        sim.publish(ctx, tick)?;
    }
}
