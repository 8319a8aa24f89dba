//! A node catches SIGTERM from its first step, whatever it waits with and whichever of its
//! threads the signal lands on. Its own test binary: the signal, once seen, stays seen for
//! the whole process.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use nix::sys::signal::{SigSet, Signal, kill};
use nix::unistd::{Pid, getpid, gettid};
use reflex_runtime::wait::{
    Spun, catch_termination, spin_until, termination_requested, wait_set_once,
};

/// Waits until thread `tid` of this process sleeps in `epoll_wait` (or, where the kernel
/// hides where a thread sleeps, sleeps at all), or fails the test after `limit`.
fn wait_until_in_epoll(tid: Pid, limit: Duration) {
    let deadline = Instant::now() + limit;
    let task = format!("/proc/self/task/{tid}");
    loop {
        let wchan = std::fs::read_to_string(format!("{task}/wchan")).unwrap_or_default();
        let stat = std::fs::read_to_string(format!("{task}/stat")).unwrap_or_default();
        // The state follows the command name's closing parenthesis.
        let sleeping = stat
            .rsplit_once(") ")
            .is_some_and(|(_, r)| r.starts_with('S'));
        let hidden = wchan.is_empty() || wchan == "0";
        if wchan == "do_epoll_wait" || (hidden && sleeping) {
            return;
        }
        assert!(
            Instant::now() < deadline,
            "the waiter never slept in epoll_wait"
        );
        std::thread::yield_now();
    }
}

#[test]
fn a_sigterm_taken_by_another_thread_ends_a_wait_set_wait_and_stays_seen() {
    catch_termination();
    assert!(!termination_requested());
    let waiter = gettid();
    // Started before this thread blocks the signal, so that it can take it (as a node's
    // stats-snapshot thread could): it raises SIGTERM once this thread sleeps.
    let signaller = std::thread::spawn(move || {
        wait_until_in_epoll(waiter, Duration::from_secs(30));
        // Without the handler this kills the test binary, and the test fails.
        kill(getpid(), Signal::SIGTERM).unwrap();
    });
    let mut blocked = SigSet::empty();
    blocked.add(Signal::SIGTERM);
    blocked.thread_block().unwrap();
    // This thread's epoll_wait is not interrupted: without a bounded sleep the wait would
    // last the whole interval and report it.
    let ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
    let _tick = ws.attach_interval(Duration::from_secs(60)).unwrap();
    let r = wait_set_once(&ws, None, |_| CallbackProgression::Continue).unwrap();
    signaller.join().unwrap();
    assert_eq!(r, WaitSetRunResult::TerminationRequest);
    // Latched: iceoryx2 forgets a signal once read, the node must not. A spin sees it, and
    // so does the next wait set wait (a clock's wait for the launcher's stop).
    assert!(termination_requested());
    let deadline = Instant::now() + Duration::from_secs(10);
    let spun = loop {
        match spin_until(|| false, Some(deadline)) {
            // A late yield on a loaded machine ends a spin early; the next looks again.
            Spun::Contested => continue,
            other => break other,
        }
    };
    assert_eq!(spun, Spun::Terminated);
    let r = wait_set_once(&ws, None, |_| CallbackProgression::Continue).unwrap();
    assert_eq!(r, WaitSetRunResult::TerminationRequest);
}
