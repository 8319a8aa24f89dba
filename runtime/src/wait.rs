//! How a node waits for its next sample: on iceoryx2 events, on a futex doorbell, or
//! spinning on its sample queues.
//!
//! An event wait costs a hop the publisher's `notify` (a datagram to every listener's
//! Unix socket), then the receiver's epoll wake-up and socket read: on one core most of a
//! lockstep tick. A futex doorbell ([`crate::doorbell`]) costs a sleeping node's publisher
//! one `FUTEX_WAKE`. A spinning node looks for samples between `sched_yield`s (its
//! doorbell first, [`crate::doorbell::QueueLooks`]): on one
//! core the core goes to whichever process has work, and a sample is seen as soon as its
//! reader runs; on a core of its own, it is seen at once. Once it has been idle for
//! [`SPIN_FOR`] it sleeps on its doorbell, so a held graph (by the recorder, or a
//! learner's long update) does not burn a core; and once a yield gave its core to a peer
//! before its sample came, it sleeps on its doorbell too, which puts the core's rotation
//! of spinners in the graph's data-flow order ([`CoreTurns`]). `reflex bench loop`
//! measures all three.
//!
//! Lockstep spins by default. Realtime always waits on events: its clock waits on a timer,
//! which only a wait set can, and its nodes run at `SCHED_FIFO`, where a yield gives the
//! core only to tasks of the same priority, so a spinning node would starve the recorder.

use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::{WaitSetRunError, WaitSetRunResult};
use serde::{Deserialize, Serialize};

use crate::clock::ClockMode;

/// How a node waits for samples.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, schemars::JsonSchema)]
#[serde(rename_all = "lowercase")]
pub enum WaitStrategy {
    /// Sleep on iceoryx2 events (a WaitSet): no CPU while idle, an event per hop. What
    /// every reader and writer of the topics understands, and the only one that can also
    /// wait on a timer (realtime's clock).
    Events,
    /// Sleep on the node's futex doorbell, rung by the graph's publishers
    /// ([`crate::doorbell`]): a futex wake-up per hop. Lockstep only.
    Futex,
    /// Look for samples (the doorbell, then the queues) between `sched_yield`s for up to
    /// [`SPIN_FOR`], then sleep on
    /// the futex doorbell: no wake-up at all while the loop runs. Sleeps at once while the
    /// node's core is contested ([`Contention`]). Lockstep only, and its default.
    Spin,
}

impl WaitStrategy {
    /// The strategy of a mode whose graph and node say nothing.
    pub fn default_for(mode: ClockMode) -> Self {
        match mode {
            ClockMode::Lockstep => Self::Spin,
            ClockMode::Realtime => Self::Events,
        }
    }

    /// The name used in graph files.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Events => "events",
            Self::Futex => "futex",
            Self::Spin => "spin",
        }
    }
}

impl core::str::FromStr for WaitStrategy {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        crate::serde_name::parse(s)
    }
}

/// How long a spinning node yields before it sleeps on its doorbell: longer than a
/// lockstep tick and a learner's update, so a running loop never sleeps, and short enough
/// that a held loop (by the recorder, a slow learner) costs little CPU.
pub const SPIN_FOR: Duration = Duration::from_micros(500);

/// A yield that comes back this late gave the core to a process outside the loop for a
/// whole time slice (up to a scheduler tick, 4 ms on this project's VMs): a loop peer's
/// turn (a step, a learner's update) is far shorter. See [`Contention`].
pub const LATE_YIELD: Duration = Duration::from_micros(400);

/// The longest a node that found its core contested waits on its doorbell before it
/// tries a spin again.
pub const CONTESTED_BACKOFF_MAX: Duration = Duration::from_secs(1);

/// Whether spinning pays on this node's core, learnt from its own yields.
///
/// On a core shared with a process that always has work (another job, a build), each
/// yield hands that process a whole time slice, and a lockstep tick makes four: a loop that
/// spins there runs 10–100× slower than one that sleeps on futexes (`reflex bench loop`
/// measures it). So after a [`LATE_YIELD`] a spin stops (sleeping on the doorbell if its
/// sample is not there yet), and the node's next waits skip the spin for a back-off that
/// doubles, from 1 ms up to [`CONTESTED_BACKOFF_MAX`], while the core stays contested.
/// [`CLEAN_SPINS`] spins in a row without a late yield clear it: on a contested core only
/// some yields are late (the other process is not always picked), so one clean spin proves
/// nothing. Per thread: a node's loop waits on one thread.
#[derive(Debug, Clone, Copy)]
struct Contention {
    /// No spinning before this.
    until: Option<Instant>,
    backoff: Duration,
    /// Spins since the last late yield.
    clean: u32,
}

/// Spins in a row without a late yield that end a back-off for good.
pub const CLEAN_SPINS: u32 = 64;

thread_local! {
    static CONTENTION: core::cell::Cell<Contention> = const {
        core::cell::Cell::new(Contention { until: None, backoff: Duration::ZERO, clean: 0 })
    };
}

/// Late yields this process saw, each starting or lengthening a back-off ([`Contention`]).
static CONTESTED: AtomicU64 = AtomicU64::new(0);

/// Whether this thread's next wait should spin at all.
pub fn spin_pays(now: Instant) -> bool {
    CONTENTION.with(|c| c.get().until.is_none_or(|u| now >= u))
}

fn contested(now: Instant) {
    CONTESTED.fetch_add(1, Ordering::Relaxed);
    CONTENTION.with(|c| {
        let mut k = c.get();
        k.backoff = (k.backoff * 2).clamp(Duration::from_millis(1), CONTESTED_BACKOFF_MAX);
        k.until = Some(now + k.backoff);
        k.clean = 0;
        c.set(k);
    });
}

fn uncontested() {
    CONTENTION.with(|c| {
        let mut k = c.get();
        k.clean = k.clean.saturating_add(1);
        if k.clean >= CLEAN_SPINS {
            k.backoff = Duration::ZERO;
        }
        c.set(k);
    });
}

/// Adds `spins_contested` (late yields, each a back-off from spinning, [`Contention`]) and
/// `spins_out_of_turn` ([`Spun::OutOfTurn`]) to a node's counters, if there were any.
pub fn record(counters: &mut std::collections::BTreeMap<String, u64>) {
    for (name, n) in [
        ("spins_contested", &CONTESTED),
        ("spins_out_of_turn", &OUT_OF_TURN),
    ] {
        let n = n.load(Ordering::Relaxed);
        if n > 0 {
            counters.insert(name.into(), n);
        }
    }
}

/// The longest a spinning thread goes without looking for SIGINT/SIGTERM. Bounded in
/// time, not in idle looks: in a loop whose every wait is short (its peers answer within
/// a few yields) a count of idle looks would never run out, and the node would keep
/// ticking after the launcher's SIGTERM until it is SIGKILLed, without its stats.
pub const SPIN_SIGNAL_LOOK: Duration = Duration::from_millis(1);

thread_local! {
    /// When this thread's spin next looks for SIGINT/SIGTERM ([`SPIN_SIGNAL_LOOK`]).
    static NEXT_SIGNAL_LOOK: core::cell::Cell<Option<Instant>> = const { core::cell::Cell::new(None) };
}

/// Whether SIGINT or SIGTERM has come, asking iceoryx2 at most every [`SPIN_SIGNAL_LOOK`]
/// on this thread (its signal state sits behind a mutex).
fn termination_due(now: Instant) -> bool {
    if termination_latched() {
        return true;
    }
    let due = NEXT_SIGNAL_LOOK.with(|n| {
        let due = n.get().is_none_or(|t| now >= t);
        if due {
            n.set(Some(now + SPIN_SIGNAL_LOOK));
        }
        due
    });
    due && termination_requested()
}

/// Set once this process has seen SIGINT or SIGTERM: iceoryx2's handler forgets a signal
/// once it has been read, and the process must go on knowing.
static TERMINATION: AtomicBool = AtomicBool::new(false);

/// Whether SIGINT or SIGTERM has reached this process (iceoryx2's signal handler, which
/// every reflex node installs).
pub fn termination_requested() -> bool {
    if TERMINATION.load(Ordering::Relaxed) {
        return true;
    }
    let asked = iceoryx2_bb_posix::signal::SignalHandler::termination_requested();
    if asked {
        TERMINATION.store(true, Ordering::Relaxed);
    }
    asked
}

/// Whether this process is known to have seen SIGINT or SIGTERM, without asking iceoryx2
/// (whose signal state sits behind a mutex): for results that already asked it.
pub fn termination_latched() -> bool {
    TERMINATION.load(Ordering::Relaxed)
}

/// The longest a wait-set wait sleeps before it looks for SIGTERM/SIGINT again
/// ([`wait_set_once`]).
pub const SIGNAL_LOOK: Duration = Duration::from_millis(50);

/// One wait on a wait set, up to `timeout` (`None`: until something happens), that ends
/// with [`WaitSetRunResult::TerminationRequest`] once this process has seen SIGINT or
/// SIGTERM, however the signal came (another signal still ends it with `Interrupt`):
/// - iceoryx2 forgets a signal once it has been read, so a node that read it while
///   spinning would otherwise sleep here until it is SIGKILLed, without its stats;
/// - a signal to the process goes to any one of its threads, and when that is not the
///   waiting one (a library's thread), the wait is not interrupted: it sleeps at most
///   [`SIGNAL_LOOK`] at a time, and iceoryx2 looks for the signal before each slice.
pub fn wait_set_once<S: iceoryx2::service::Service>(
    ws: &WaitSet<S>,
    timeout: Option<Duration>,
    mut on_event: impl FnMut(WaitSetAttachmentId<S>) -> CallbackProgression,
) -> Result<WaitSetRunResult, WaitSetRunError> {
    let deadline = timeout.and_then(|t| Instant::now().checked_add(t));
    loop {
        if termination_latched() {
            return Ok(WaitSetRunResult::TerminationRequest);
        }
        let now = Instant::now();
        let slice = deadline.map_or(SIGNAL_LOOK, |d| {
            d.saturating_duration_since(now).min(SIGNAL_LOOK)
        });
        let mut fired = false;
        let r = ws.wait_and_process_once_with_timeout(
            |id| {
                fired = true;
                on_event(id)
            },
            slice,
        )?;
        // A SIGTERM on this very thread interrupts the wait before iceoryx2 looks.
        if r == WaitSetRunResult::TerminationRequest
            || (r == WaitSetRunResult::Interrupt && termination_requested())
        {
            TERMINATION.store(true, Ordering::Relaxed);
            return Ok(WaitSetRunResult::TerminationRequest);
        }
        let after = look_now();
        // A slice that passed with nothing to report is not the end of the wait.
        let slice_only =
            !fired && r == WaitSetRunResult::AllEventsHandled && deadline.is_none_or(|d| after < d);
        if !slice_only {
            return Ok(r);
        }
    }
}

/// Blocks SIGINT and SIGTERM in the calling thread, so that the process's signal goes to a
/// thread that waits for it: for a helper thread that runs all through a node's life (the
/// stats snapshots). Elsewhere [`wait_set_once`]'s slices bound what a stray signal costs.
pub fn leave_termination_to_other_threads() {
    use nix::sys::signal::{SigSet, Signal};
    let mut set = SigSet::empty();
    set.add(Signal::SIGINT);
    set.add(Signal::SIGTERM);
    let _ = set.thread_block();
}

/// Installs iceoryx2's SIGINT/SIGTERM handler now. It is otherwise installed at the first
/// look at it: a wait set looks at every wait, but a spinning node only every
/// [`SPIN_SIGNAL_LOOK`], and the launcher's SIGTERM at the end of a short run could come
/// first and kill the node before it writes its stats.
pub fn catch_termination() {
    let _ = termination_requested();
}

/// What ended a spin.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Spun {
    /// `ready` said yes.
    Ready,
    /// The deadline passed first.
    Deadline,
    /// SIGINT or SIGTERM.
    Terminated,
    /// A yield came back [`LATE_YIELD`] late without the sample: the core is contested,
    /// and the caller should sleep instead ([`Contention`]).
    Contested,
    /// Another of the graph's nodes had a turn on this core while this one yielded, and
    /// the sample is still not there ([`CoreTurns`]): the caller should sleep until its
    /// publisher wakes it.
    OutOfTurn,
}

/// Which of the graph's nodes last had each core, for a spinning node to learn whether a
/// yield gave its core to a peer.
///
/// On one core a yield hands the core to the next runnable process in a fixed rotation:
/// the scheduler keeps the order in which the spinners came, and yields do not change it.
/// When that order is not the graph's data flow, a node often gets its turn before its
/// sample, and a tick of the four-process trailer loop takes 8 or 12 context switches
/// instead of 4 (`perf record -e sched:sched_switch`, 2026-12-17). A node that got a turn
/// too early leaves the rotation: it sleeps on its doorbell, and its publisher's ring puts
/// it back right behind the publisher, where it stays. After a few such sleeps the order
/// is the data flow's, whatever it was.
pub trait CoreTurns {
    /// Marks this node as the last to begin a yield on its CPU; the CPU, if known.
    fn claim(&self) -> Option<usize>;
    /// Whether another node began a yield on `cpu` since this one's [`CoreTurns::claim`].
    fn taken(&self, cpu: usize) -> bool;
}

/// No turn slots (a node started without the launcher's page): no [`Spun::OutOfTurn`].
#[derive(Debug, Clone, Copy)]
pub struct NoTurns;

impl CoreTurns for NoTurns {
    fn claim(&self) -> Option<usize> {
        None
    }
    fn taken(&self, _: usize) -> bool {
        false
    }
}

/// Spins that ended [`Spun::OutOfTurn`] in this process.
static OUT_OF_TURN: AtomicU64 = AtomicU64::new(0);

thread_local! {
    /// When this thread last looked for work ([`looked_at`]).
    static LOOKED: core::cell::Cell<Option<Instant>> = const { core::cell::Cell::new(None) };
}

/// When this thread last looked for work: the end of its last yield, sleep or wait, as
/// the wait read the clock anyway. What a node's periodic chores (heartbeats, stats
/// snapshots, looks at `graph/control`) and its roles' watchdogs measure against: early
/// by at most the node's turn since, and a read of the clock fewer each. A lockstep tick
/// read the clock about 30 times, 9 % of its CPU (`perf record`, 2026-12-18). The clock,
/// on a thread that has not waited yet. Only for a thread that waits between its turns
/// (a node's loop does, in [`crate::serve`]): on one that stopped waiting it stands still.
pub fn looked_at() -> Instant {
    LOOKED.with(|l| l.get()).unwrap_or_else(Instant::now)
}

/// Reads the clock and marks it as this thread's latest look for work ([`looked_at`]);
/// every wait does, at each look.
pub(crate) fn look_now() -> Instant {
    let now = Instant::now();
    LOOKED.with(|l| l.set(Some(now)));
    now
}

/// Polls `ready` until it holds, `deadline` passes, the core turns out to be contested
/// ([`Contention`]) or the process is asked to stop, yielding the core between looks.
/// [`crate::doorbell::spin_then_sleep`] bounds it.
pub fn spin_until(ready: impl FnMut() -> bool, deadline: Option<Instant>) -> Spun {
    spin_in_turn(ready, deadline, &NoTurns)
}

/// [`spin_until`], which also ends [`Spun::OutOfTurn`] when a yield gave the core to
/// another of the graph's nodes and `ready` still says no ([`CoreTurns`]).
pub fn spin_in_turn(
    ready: impl FnMut() -> bool,
    deadline: Option<Instant>,
    turns: &impl CoreTurns,
) -> Spun {
    spin_in_turn_since(Instant::now(), ready, deadline, turns)
}

/// [`spin_in_turn`] from `before`, the time its caller has just read.
pub(crate) fn spin_in_turn_since(
    mut before: Instant,
    mut ready: impl FnMut() -> bool,
    deadline: Option<Instant>,
    turns: &impl CoreTurns,
) -> Spun {
    loop {
        // Yield before the first look: the sample this node waits for comes from another
        // process, which has not run yet; and an input the node leaves unread cannot make
        // the wait a hot loop that keeps the core from everyone else.
        let claimed = turns.claim();
        let _ = nix::sched::sched_yield();
        let now = look_now();
        // Late even if the sample is there now: on a shared core the loop's other
        // processes run their turns in the same stolen time, so by the end of it the
        // sample usually is.
        let late = now - before >= LATE_YIELD;
        if late {
            contested(now);
        }
        // Before `ready`: a loop that never idles must still hear the launcher.
        if termination_due(now) {
            return Spun::Terminated;
        }
        if ready() {
            if !late {
                uncontested();
            }
            return Spun::Ready;
        }
        if late {
            return Spun::Contested;
        }
        if claimed.is_some_and(|cpu| turns.taken(cpu)) {
            OUT_OF_TURN.fetch_add(1, Ordering::Relaxed);
            return Spun::OutOfTurn;
        }
        before = now;
        if deadline.is_some_and(|d| now >= d) {
            uncontested();
            return Spun::Deadline;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::sync::Arc;
    use std::sync::atomic::AtomicU64;

    #[test]
    fn defaults_follow_the_mode() {
        assert_eq!(
            WaitStrategy::default_for(ClockMode::Lockstep),
            WaitStrategy::Spin
        );
        assert_eq!(
            WaitStrategy::default_for(ClockMode::Realtime),
            WaitStrategy::Events
        );
        assert!("busy".parse::<WaitStrategy>().unwrap_err().contains("busy"));
        // `as_str` spells serde's names (graph files), for every variant.
        for w in [
            WaitStrategy::Events,
            WaitStrategy::Futex,
            WaitStrategy::Spin,
        ] {
            assert_eq!(serde_json::to_value(w).unwrap(), w.as_str());
            assert_eq!(w.as_str().parse::<WaitStrategy>(), Ok(w));
        }
    }

    #[test]
    fn a_spin_sees_what_another_thread_does() {
        let flag = Arc::new(AtomicU64::new(0));
        let setter = {
            let flag = flag.clone();
            std::thread::spawn(move || flag.store(1, Ordering::Release))
        };
        let deadline = Instant::now() + Duration::from_secs(10);
        // On a loaded machine a yield may come back late before the setter has run.
        let r = loop {
            match spin_until(|| flag.load(Ordering::Acquire) == 1, Some(deadline)) {
                Spun::Contested => continue,
                other => break other,
            }
        };
        setter.join().unwrap();
        assert_eq!(r, Spun::Ready);
    }

    #[test]
    fn a_spin_gives_up_a_core_another_thread_keeps_busy_and_backs_off() {
        // This thread and a busy one on the same CPU: every yield hands the busy one a
        // whole slice.
        let cpu = *crate::node::usable_cpus().last().expect("a CPU");
        crate::node::pin_to_cpus(&[cpu]).unwrap();
        let stop = Arc::new(AtomicBool::new(false));
        let hog = {
            let stop = stop.clone();
            std::thread::spawn(move || {
                crate::node::pin_to_cpus(&[cpu]).unwrap();
                while !stop.load(Ordering::Relaxed) {
                    core::hint::spin_loop();
                }
            })
        };
        let deadline = Instant::now() + Duration::from_secs(10);
        let r = spin_until(|| false, Some(deadline));
        stop.store(true, Ordering::Relaxed);
        hog.join().unwrap();
        assert_eq!(r, Spun::Contested);
        assert!(!spin_pays(Instant::now()), "backs off");
        assert!(spin_pays(Instant::now() + CONTESTED_BACKOFF_MAX));
        // Clean spins in a row end it for good (a loaded machine may make a yield late
        // and start the count again).
        let forgotten = (0..100 * CLEAN_SPINS).any(|_| {
            assert_eq!(spin_until(|| true, None), Spun::Ready);
            CONTENTION.with(|c| c.get().backoff) == Duration::ZERO
        });
        assert!(forgotten);
    }

    /// Turn slots that say a peer always had the core meanwhile.
    struct PeerAlwaysRan;

    impl CoreTurns for PeerAlwaysRan {
        fn claim(&self) -> Option<usize> {
            Some(0)
        }
        fn taken(&self, cpu: usize) -> bool {
            cpu == 0
        }
    }

    #[test]
    fn a_spin_whose_core_went_to_a_peer_ends_out_of_turn_unless_its_sample_came() {
        let deadline = Instant::now() + Duration::from_secs(10);
        let peer = PeerAlwaysRan;
        let r = loop {
            match spin_in_turn(|| false, Some(deadline), &peer) {
                // A late yield on a loaded machine comes first.
                Spun::Contested => continue,
                other => break other,
            }
        };
        assert_eq!(r, Spun::OutOfTurn);
        assert!(OUT_OF_TURN.load(Ordering::Relaxed) >= 1);
        let mut counters = std::collections::BTreeMap::new();
        record(&mut counters);
        assert!(counters["spins_out_of_turn"] >= 1);
        // The sample is there: the turn was the node's own.
        assert_eq!(spin_in_turn(|| true, None, &peer), Spun::Ready);
        // Without turn slots a spin only ends at its deadline.
        let t = Instant::now();
        let r = loop {
            match spin_in_turn(|| false, Some(t + SPIN_FOR), &NoTurns) {
                Spun::Contested => continue,
                other => break other,
            }
        };
        assert_eq!(r, Spun::Deadline);
    }

    #[test]
    fn a_spin_ends_at_its_deadline() {
        let t = Instant::now();
        let r = loop {
            match spin_until(|| false, Some(t + SPIN_FOR)) {
                // A late yield on a loaded machine; the deadline still holds.
                Spun::Contested => continue,
                other => break other,
            }
        };
        assert_eq!(r, Spun::Deadline);
        assert!(t.elapsed() >= SPIN_FOR);
    }
}
