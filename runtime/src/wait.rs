//! How a node waits for its next sample: on iceoryx2 events, on a futex doorbell, or
//! spinning on its sample queues.
//!
//! An event wait costs a hop the publisher's `notify` (a datagram to every listener's
//! Unix socket), then the receiver's epoll wake-up and socket read: on one core most of a
//! lockstep tick. A futex doorbell ([`crate::doorbell`]) costs a sleeping node's publisher
//! one `FUTEX_WAKE`. A spinning node looks at its queues between `sched_yield`s: on one
//! core the core goes to whichever process has work, and a sample is seen as soon as its
//! reader runs; on a core of its own, it is seen at once. Once it has been idle for
//! [`SPIN_FOR`] it sleeps on its doorbell, so a held graph (by the recorder, or a
//! learner's long update) does not burn a core. `reflex bench loop` measures all three.
//!
//! Lockstep spins by default. Realtime always waits on events: its clock waits on a timer,
//! which only a wait set can, and its nodes run at `SCHED_FIFO`, where a yield gives the
//! core only to tasks of the same priority, so a spinning node would starve the recorder.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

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
    /// Poll the sample queues between `sched_yield`s for up to [`SPIN_FOR`], then sleep on
    /// the futex doorbell: no wake-up at all while the loop runs. Lockstep only, and its
    /// default.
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
        match s {
            "events" => Ok(Self::Events),
            "futex" => Ok(Self::Futex),
            "spin" => Ok(Self::Spin),
            other => Err(format!(
                "unknown wait strategy {other:?}; expected \"events\", \"futex\" or \"spin\""
            )),
        }
    }
}

/// How long a spinning node yields before it sleeps on its doorbell: longer than a
/// lockstep tick and a learner's update, so a running loop never sleeps, and short enough
/// that a held loop (by the recorder, a slow learner) costs little CPU.
pub const SPIN_FOR: Duration = Duration::from_micros(500);

/// Looks between two checks for SIGINT/SIGTERM while yielding.
const SIGNAL_EVERY: u32 = 64;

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

/// Installs iceoryx2's SIGINT/SIGTERM handler now. It is otherwise installed at the first
/// look at it: a wait set looks at every wait, but a spinning node looks only every
/// [`SIGNAL_EVERY`] idle looks, and a fast loop may never get there, so the launcher's
/// SIGTERM at the end of a run would kill the node before it writes its stats.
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
}

/// Polls `ready` until it holds, `deadline` passes or the process is asked to stop,
/// yielding the core between looks. [`crate::doorbell::spin_then_sleep`] bounds it.
pub fn spin_until(mut ready: impl FnMut() -> bool, deadline: Option<Instant>) -> Spun {
    let mut looks = 0u32;
    loop {
        // Yield before the first look: the sample this node waits for comes from another
        // process, which has not run yet; and an input the node leaves unread cannot make
        // the wait a hot loop that keeps the core from everyone else.
        let _ = nix::sched::sched_yield();
        if ready() {
            return Spun::Ready;
        }
        looks = looks.wrapping_add(1);
        if deadline.is_some_and(|d| Instant::now() >= d) {
            return Spun::Deadline;
        }
        if looks.is_multiple_of(SIGNAL_EVERY) && termination_requested() {
            return Spun::Terminated;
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
    }

    #[test]
    fn a_spin_sees_what_another_thread_does() {
        let flag = Arc::new(AtomicU64::new(0));
        let setter = {
            let flag = flag.clone();
            std::thread::spawn(move || flag.store(1, Ordering::Release))
        };
        let deadline = Instant::now() + Duration::from_secs(10);
        let r = spin_until(|| flag.load(Ordering::Acquire) == 1, Some(deadline));
        setter.join().unwrap();
        assert_eq!(r, Spun::Ready);
    }

    #[test]
    fn a_spin_ends_at_its_deadline() {
        let t = Instant::now();
        let r = spin_until(|| false, Some(t + SPIN_FOR));
        assert_eq!(r, Spun::Deadline);
        assert!(t.elapsed() >= SPIN_FOR);
    }
}
