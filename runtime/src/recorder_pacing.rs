//! A lockstep clock holds its loop while the recorder is too far behind.
//!
//! The recorder reads its queues on a timer, [`RECORDER_BUFFER`] samples deep per topic. A
//! lockstep loop runs as fast as the CPU lets it, so on a loaded machine it can outrun the
//! recorder by more than a queue and the oldest samples are overwritten: the recording
//! would depend on the machine's load. The recorder publishes how far it has got
//! ([`RECORDER_PROGRESS`]); the clock checks every [`CHECK_EVERY`] ticks, and while it is
//! more than [`HOLD_LAG`] ticks ahead (half a queue), it waits for the recorder to catch
//! up. A recorder that keeps up costs one empty read every [`CHECK_EVERY`] ticks.
//!
//! When the run ends, the clock waits for the recorder to take the last tick before it
//! reports Done or exits ([`RecorderPacing::catch_up`]), so no node leaves while its
//! samples are still unread. A run that is stopped (Ctrl-C, `--duration`) waits at most
//! [`STOP_CATCH_UP`], within the launcher's stop timeout.
//!
//! Realtime never holds: its tick rate is the robot's, and the recorder counts what it
//! missed. A recorder that has said nothing for [`RECORDER_SILENT`] (it died, or was
//! never there) is not waited for again until it speaks.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;

use crate::node::{NodeContext, NodeError, ipc_err, waitset};
use crate::samples::{RecorderProgress, Stamped};
use crate::topic::{RECORDER_BUFFER, TopicSubscriber};
use crate::topics::RECORDER_PROGRESS;

/// How far ahead of the recorder a lockstep clock may run: half a recorder queue, so a
/// topic with one sample per tick never overflows while the recorder catches up.
pub const HOLD_LAG: u64 = (RECORDER_BUFFER / 2) as u64;

/// How often the clock looks at the recorder's progress, in ticks.
pub const CHECK_EVERY: u64 = 32;

/// A recorder silent this long is not waited for until it publishes again.
pub const RECORDER_SILENT: Duration = Duration::from_secs(2);

/// The longest a stopped clock waits for the recorder before it exits: under the
/// launcher's stop timeout, so the clock is never killed (and its stats lost) for it.
pub const STOP_CATCH_UP: Duration = Duration::from_secs(3);

// A second to spare: the clock still writes its stats and exits after the wait.
const _: () =
    assert!(STOP_CATCH_UP.as_millis() + 1000 <= crate::launcher::STOP_TIMEOUT.as_millis());

/// One wait for the recorder; short, so a stop request is seen promptly.
const WAIT_SLICE: Duration = Duration::from_millis(50);

/// The clock's view of the recorder's progress.
pub struct RecorderPacing {
    progress: TopicSubscriber<RecorderProgress>,
    /// The newest tick the recorder has drained.
    recorded: u64,
    /// Set once a hold outlasted [`RECORDER_SILENT`]; cleared by the next progress.
    silent: bool,
    /// Times the loop waited for the recorder, and for how long in all.
    holds: u64,
    held: Duration,
    /// How long the end of the run waited for the recorder.
    caught_up: Duration,
}

impl core::fmt::Debug for RecorderPacing {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("RecorderPacing")
            .field("recorded", &self.recorded)
            .field("holds", &self.holds)
            .field("held", &self.held)
            .field("caught_up", &self.caught_up)
            .finish()
    }
}

impl RecorderPacing {
    /// Subscribes to the recorder's progress in the node's domain.
    pub fn open(ctx: &NodeContext) -> Result<Self, NodeError> {
        let progress = TopicSubscriber::open(&ctx.ipc, &ctx.domain, &RECORDER_PROGRESS)?;
        Ok(Self {
            progress,
            recorded: 0,
            silent: false,
            holds: 0,
            held: Duration::ZERO,
            caught_up: Duration::ZERO,
        })
    }

    /// Reads the newest progress; `true` if the recorder moved on.
    fn read(&mut self) -> Result<bool, NodeError> {
        read_progress(&self.progress, &mut self.recorded, &mut self.silent)
    }

    /// Before `tick` is published: returns at once unless the recorder is more than
    /// [`HOLD_LAG`] ticks behind, else waits for it. `Ok(false)` on a stop request.
    pub fn hold(&mut self, ctx: &NodeContext, tick: u64) -> Result<bool, NodeError> {
        if !tick.is_multiple_of(CHECK_EVERY) {
            return Ok(true);
        }
        self.read()?;
        if self.silent || tick.saturating_sub(self.recorded) <= HOLD_LAG || self.no_recorder() {
            return Ok(true);
        }
        let started = Instant::now();
        let result = self.wait_until(ctx, tick.saturating_sub(HOLD_LAG / 2), Until::Stop);
        self.holds += 1;
        self.held += started.elapsed();
        result
    }

    /// At the end of the run, after the loop closed on `last_tick`: waits until the
    /// recorder has taken `last_tick` off its queues; at most `limit` in all, if given
    /// (a stopped run: [`STOP_CATCH_UP`]).
    ///
    /// Without it the run could end (and its nodes exit) before a recorder starved of CPU
    /// (it runs at `SCHED_IDLE`) had read their topics at all. A publisher that leaves
    /// takes its queued samples with it from a subscriber that never connected to it, so
    /// whole topics were missing from the recording of a short run on a loaded machine.
    /// Once the recorder has read `last_tick` it has connected to every publisher, and
    /// what is still queued stays readable after the publishers go. A recorder that does
    /// not move for [`RECORDER_SILENT`] is not waited for any longer (it is said in the
    /// log), and one that was silent before is given that long once more.
    pub fn catch_up(
        &mut self,
        ctx: &NodeContext,
        last_tick: u64,
        limit: Option<Duration>,
    ) -> Result<(), NodeError> {
        self.read()?;
        if self.recorded >= last_tick || self.no_recorder() {
            return Ok(());
        }
        let started = Instant::now();
        let until = limit.map_or(Until::Silent, |l| Until::Deadline(started + l));
        self.wait_until(ctx, last_tick, until)?;
        self.caught_up += started.elapsed();
        Ok(())
    }

    /// No recorder in the graph: nobody to wait for.
    fn no_recorder(&self) -> bool {
        self.progress.publisher_count() == 0
    }

    /// Waits until the recorder has taken `tick` off its queues, or has not moved for
    /// [`RECORDER_SILENT`] (then it is `silent`), or what `until` also ends the wait at:
    /// `Ok(false)` on a stop request in a hold. A stop request during the end's wait
    /// bounds it as a stopped run's ([`STOP_CATCH_UP`]).
    fn wait_until(
        &mut self,
        ctx: &NodeContext,
        tick: u64,
        mut until: Until,
    ) -> Result<bool, NodeError> {
        let mut last_move = Instant::now();
        // Watchdogs elsewhere in the graph do not count the time this takes.
        let hold = crate::doorbell::ClockHold::begin();
        // Made per wait, which is rare: a waitset of its own, so the loop's own is never
        // woken by the recorder.
        let ws = waitset()?;
        let _guard = ws
            .attach_notification(self.progress.listener())
            .map_err(ipc_err)?;
        loop {
            if self.recorded >= tick {
                return Ok(true);
            }
            if last_move.elapsed() >= RECORDER_SILENT {
                self.silent = true;
                let then = match until {
                    Until::Stop => "the loop goes on without waiting for it",
                    _ => "the run ends without it; what it has not read may be missing",
                };
                crate::log_line!(
                    "{}: the recorder has not moved for {:?} (at tick {}, waiting for \
                     {tick}); {then}",
                    ctx.name(),
                    RECORDER_SILENT,
                    self.recorded
                );
                return Ok(true);
            }
            if let Until::Deadline(d) = until
                && Instant::now() >= d
            {
                crate::log_line!(
                    "{}: stopping without the recorder's last {} ticks (it had reached tick \
                     {}); their samples may be missing from the recording",
                    ctx.name(),
                    tick - self.recorded,
                    self.recorded
                );
                return Ok(true);
            }
            if let Some(h) = &hold {
                h.refresh();
            }
            if self.wait_slice(ctx, &ws, until)? {
                match until {
                    Until::Stop => return Ok(false),
                    Until::Silent => until = Until::Deadline(Instant::now() + STOP_CATCH_UP),
                    Until::Deadline(_) => {}
                }
            }
            if read_progress(&self.progress, &mut self.recorded, &mut self.silent)? {
                last_move = Instant::now();
            }
        }
    }

    /// One slice of [`RecorderPacing::wait_until`], woken early by the recorder's
    /// progress; `true` if a stop was requested. Once stopping, the slice sleeps on the
    /// wait set itself: [`crate::wait::wait_set_once`] would return at once for the
    /// stop already seen, and a clock spinning on a shared core would starve the recorder
    /// (`SCHED_IDLE`) it waits for.
    fn wait_slice(
        &self,
        ctx: &NodeContext,
        ws: &WaitSet<ipc::Service>,
        until: Until,
    ) -> Result<bool, NodeError> {
        let r = match until {
            Until::Deadline(d) => {
                let left = d.saturating_duration_since(Instant::now()).min(WAIT_SLICE);
                ws.wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, left)
            }
            _ => {
                crate::wait::wait_set_once(ws, Some(WAIT_SLICE), |_| CallbackProgression::Continue)
            }
        }
        .map_err(ipc_err)?;
        Ok(ctx.stop_requested(&r))
    }

    /// Adds `recorder_holds`, `recorder_hold_ms` (the loop's waits) and
    /// `recorder_catch_up_ms` (the end's) to the node's counters.
    pub fn record(&self, counters: &mut std::collections::BTreeMap<String, u64>) {
        counters.insert("recorder_holds".into(), self.holds);
        counters.insert("recorder_hold_ms".into(), self.held.as_millis() as u64);
        counters.insert(
            "recorder_catch_up_ms".into(),
            self.caught_up.as_millis() as u64,
        );
    }
}

/// What else ends a wait for the recorder, besides its reaching the tick or its silence.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Until {
    /// Nothing: the end of a run whose budget was spent (until a stop is requested).
    Silent,
    /// A stop request: a hold in the loop.
    Stop,
    /// This moment: the end of a stopped run.
    Deadline(Instant),
}

/// Takes the newest progress off `sub` into `recorded`; `true` if the recorder moved on.
fn read_progress(
    sub: &TopicSubscriber<RecorderProgress>,
    recorded: &mut u64,
    silent: &mut bool,
) -> Result<bool, NodeError> {
    let mut newest = None;
    sub.drain(|p: &RecorderProgress| newest = Some(p.header().tick))?;
    let moved = newest.is_some_and(|t| t > *recorded);
    if let Some(t) = newest {
        *recorded = (*recorded).max(t);
        *silent = false;
    }
    Ok(moved)
}
