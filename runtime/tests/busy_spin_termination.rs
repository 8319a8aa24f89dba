//! A node whose every spin ends at the first look (its peers always answer at once) still
//! hears SIGTERM: the launcher's stop must not wait for an idle moment that never comes.
//! Its own test binary: the signal, once seen, stays seen for the whole process.

use std::time::{Duration, Instant};

use nix::sys::signal::{Signal, kill};
use nix::unistd::getpid;
use reflex_runtime::wait::{Spun, catch_termination, spin_until, termination_requested};

#[test]
fn a_spin_that_never_idles_still_ends_on_sigterm() {
    catch_termination();
    assert!(!termination_requested());
    // Without the handler this kills the test binary, and the test fails.
    kill(getpid(), Signal::SIGTERM).unwrap();
    let deadline = Instant::now() + Duration::from_secs(10);
    let mut ready_spins = 0u64;
    let spun = loop {
        assert!(
            Instant::now() < deadline,
            "{ready_spins} spins ended ready and none heard the SIGTERM"
        );
        match spin_until(|| true, None) {
            Spun::Ready | Spun::Contested => ready_spins += 1,
            other => break other,
        }
    };
    assert_eq!(spun, Spun::Terminated);
}
