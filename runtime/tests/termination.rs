//! A node catches SIGTERM from its first step, whatever it waits with. Its own test binary:
//! the signal, once seen, stays seen for the whole process.

use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, raise};
use reflex_runtime::wait::{Spun, catch_termination, spin_until, termination_requested};

#[test]
fn a_sigterm_after_catch_termination_is_seen_by_a_spin_and_does_not_kill() {
    catch_termination();
    assert!(!termination_requested());
    // Without the handler this kills the test binary, and the test fails.
    raise(Signal::SIGTERM).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    assert_eq!(spin_until(|| false, Some(deadline)), Spun::Terminated);
    // Latched: iceoryx2 forgets a signal once read, the node must not.
    assert!(termination_requested());
}
