//! A node catches SIGTERM from its first step, whatever it waits with. Its own test binary:
//! the signal, once seen, stays seen for the whole process.

use std::time::{Duration, Instant};

use iceoryx2::prelude::*;
use iceoryx2::waitset::WaitSetRunResult;
use nix::sys::signal::{Signal, raise};
use reflex_runtime::wait::{
    Spun, catch_termination, spin_until, termination_requested, wait_set_once,
};

#[test]
fn a_sigterm_seen_by_a_spin_still_ends_a_later_wait_set_wait() {
    catch_termination();
    assert!(!termination_requested());
    // Without the handler this kills the test binary, and the test fails.
    raise(Signal::SIGTERM).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    // A late yield on a loaded machine ends a spin early; the next one looks again.
    let spun = loop {
        match spin_until(|| false, Some(deadline)) {
            Spun::Contested => continue,
            other => break other,
        }
    };
    assert_eq!(spun, Spun::Terminated);
    // Latched: iceoryx2 forgets a signal once read, the node must not.
    assert!(termination_requested());
    // A wait set alone would not know any more: it would wait out its interval and
    // report the tick. This is the wait a clock makes for the launcher's stop.
    let ws = WaitSetBuilder::new().create::<ipc::Service>().unwrap();
    let _tick = ws.attach_interval(Duration::from_secs(30)).unwrap();
    let r = wait_set_once(&ws, None, |_| CallbackProgression::Continue).unwrap();
    assert_eq!(r, WaitSetRunResult::TerminationRequest);
}
