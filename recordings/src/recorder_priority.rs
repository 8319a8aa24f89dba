//! The recorder's CPU priority in lockstep: idle while it keeps up, normal while it
//! catches up.
//!
//! Where the recorder shares a core with loop nodes (on two CPUs, a learner on a core of its
//! own and everything else on the other), its drain timer cuts into a node's turn each
//! time it fires, and the step waits for the drain. Under `SCHED_IDLE` it runs on time no
//! loop node wants, and a waking node takes the core back at once: the stage 1 graph in
//! that layout (its shipped one until 2026-12-18) ran at 9 200–9 800 steps/s with a normal
//! or batch recorder, and at 10 400–11 300 with an idle one (BENCHMARKS.md, DQN). Idle time can run short (a busy machine, nodes
//! that spin), so a drain that finds a queue [`CATCH_UP_QUEUE`] deep, or a writer
//! [`CATCH_UP_BACKLOG`] messages behind, puts the recorder back under the normal scheduler
//! until its drains are small again. Nothing is lost either way: a lockstep clock holds
//! its loop while the recorder is far behind ([`reflex_runtime::recorder_pacing`]).
//!
//! Realtime keeps the normal scheduler: its clock never holds, so a starved recorder would
//! lose samples. So does a process that could not leave `SCHED_IDLE` again (no
//! `CAP_SYS_NICE`, an `RLIMIT_NICE` under 20).

use reflex_runtime::clock::ClockMode;
use reflex_runtime::realtime::{self, BackgroundPriority};
use reflex_runtime::topic::RECORDER_BUFFER;

/// Samples one drain takes from one topic that show the recorder is falling behind: an
/// eighth of its queue (a drain every 0.2 ms at 10 k ticks/s takes 2).
pub const CATCH_UP_QUEUE: usize = RECORDER_BUFFER / 8;

/// Drains whose topics all gave at most this many are caught up.
pub const KEPT_UP_QUEUE: usize = 16;

/// Messages waiting for the writer thread that show it is falling behind.
pub const CATCH_UP_BACKLOG: usize = 16_384;

/// A writer with at most this many waiting has caught up.
pub const KEPT_UP_BACKLOG: usize = 1_024;

/// Where the recorder's priority stands.
#[derive(Debug)]
pub struct RecorderPriority {
    /// `None`: the normal scheduler for good (realtime, or idle could not be left).
    now: Option<BackgroundPriority>,
    /// Times it went back to the normal scheduler to catch up.
    catch_ups: u64,
}

impl RecorderPriority {
    /// Puts every thread of the process under `SCHED_IDLE` in lockstep, where it can
    /// leave it again; otherwise leaves the normal scheduler.
    pub fn start(mode: ClockMode) -> Self {
        let idle = mode == ClockMode::Lockstep
            && realtime::can_leave_idle()
            && realtime::set_background_priority(BackgroundPriority::Idle).is_ok();
        Self {
            now: idle.then_some(BackgroundPriority::Idle),
            catch_ups: 0,
        }
    }

    /// After a drain: the most samples it took from one topic, and the messages waiting
    /// for the writer. Moves between idle and normal as they say.
    pub fn after_drain(&mut self, fullest: usize, backlog: usize) {
        let want = match self.now {
            None => return,
            Some(BackgroundPriority::Idle)
                if fullest >= CATCH_UP_QUEUE || backlog >= CATCH_UP_BACKLOG =>
            {
                BackgroundPriority::Normal
            }
            Some(BackgroundPriority::Normal)
                if fullest <= KEPT_UP_QUEUE && backlog <= KEPT_UP_BACKLOG =>
            {
                BackgroundPriority::Idle
            }
            Some(_) => return,
        };
        match realtime::set_background_priority(want) {
            Ok(()) => {
                self.catch_ups += u64::from(want == BackgroundPriority::Normal);
                self.now = Some(want);
            }
            // Refused after all: the normal scheduler, if that is where it is, for good.
            Err(_) => {
                let _ = realtime::set_background_priority(BackgroundPriority::Normal);
                self.now = None;
            }
        }
    }

    /// Back to the normal scheduler for good, for closing the files: a busy machine must
    /// not starve the end of a recording past the launcher's deadline.
    pub fn finish(&mut self) {
        if self.now.take() == Some(BackgroundPriority::Idle) {
            let _ = realtime::set_background_priority(BackgroundPriority::Normal);
        }
    }

    /// Whether it runs under `SCHED_IDLE` now.
    pub fn idle(&self) -> bool {
        self.now == Some(BackgroundPriority::Idle)
    }

    /// Times it went back to the normal scheduler to catch up.
    pub fn catch_ups(&self) -> u64 {
        self.catch_ups
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn all_threads_are(expected: &str) -> bool {
        std::fs::read_dir("/proc/self/task").unwrap().all(|t| {
            let tid: u32 = t.unwrap().file_name().to_str().unwrap().parse().unwrap();
            realtime::scheduling_of(tid) == expected
        })
    }

    #[test]
    fn idle_in_lockstep_normal_to_catch_up_and_idle_again() {
        // The priority is every thread's, this test binary's others included, for the
        // few calls below; it ends normal again.
        if !realtime::can_leave_idle() {
            eprintln!("skipped: this process cannot leave SCHED_IDLE (no CAP_SYS_NICE)");
            return;
        }
        let _worker = std::thread::spawn(std::thread::park);
        let mut p = RecorderPriority::start(ClockMode::Lockstep);
        assert!(p.idle() && realtime::scheduling_of(0) == "idle");
        p.after_drain(2, 10);
        assert!(p.idle(), "small drains stay idle");
        p.after_drain(CATCH_UP_QUEUE, 0);
        assert!(!p.idle() && p.catch_ups() == 1);
        assert!(all_threads_are("other"));
        p.after_drain(KEPT_UP_QUEUE + 1, 0);
        assert!(!p.idle(), "not caught up yet");
        p.after_drain(0, CATCH_UP_BACKLOG);
        assert!(!p.idle(), "the writer is still behind");
        p.after_drain(1, KEPT_UP_BACKLOG);
        assert!(p.idle());
        p.after_drain(0, CATCH_UP_BACKLOG);
        assert_eq!(p.catch_ups(), 2, "a writer behind is a catch-up too");
        p.after_drain(0, 0);
        assert!(p.idle());
        // Closing the files runs normal, and stays so.
        p.finish();
        assert!(!p.idle() && all_threads_are("other"));
        p.after_drain(0, 0);
        assert!(!p.idle());
        // Realtime never goes idle.
        let _ = realtime::set_background_priority(BackgroundPriority::Normal);
        let mut r = RecorderPriority::start(ClockMode::Realtime);
        r.after_drain(CATCH_UP_QUEUE, 0);
        r.after_drain(0, 0);
        assert!(!r.idle() && r.catch_ups() == 0 && all_threads_are("other"));
    }
}
