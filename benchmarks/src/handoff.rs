//! The floor under a hop: two processes on one core passing a token through one shared
//! word, nothing else. What any shared-memory transport pays at least, measured in the
//! same run as the transports it is the baseline of.
//!
//! - `yield`: the waiter looks at the word and calls `sched_yield` until its turn;
//! - `futex`: the waiter sleeps in `FUTEX_WAIT` on the word, and the other side wakes it
//!   with `FUTEX_WAKE` after each hand-off.

use std::sync::atomic::{AtomicU32, Ordering};
use std::time::{Duration, Instant};

use serde::Serialize;

use crate::hop::{BenchError, quantile};

/// How the waiting side waits.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum HandoffWait {
    /// `sched_yield` between looks.
    Yield,
    /// `FUTEX_WAIT` / `FUTEX_WAKE`.
    Futex,
}

impl HandoffWait {
    /// The name in tables.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Yield => "yield",
            Self::Futex => "futex",
        }
    }
}

/// One hand-off measurement.
#[derive(Debug, Clone, Serialize)]
pub struct HandoffResult {
    /// How the waiter waited.
    pub wait: HandoffWait,
    /// Round trips timed.
    pub round_trips: usize,
    /// Median time of one hand-off (half a round trip), µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
}

/// The shared word: odd while the child holds the token, even while the parent does.
struct SharedWord {
    ptr: *mut AtomicU32,
}

impl SharedWord {
    fn map() -> Result<Self, BenchError> {
        // SAFETY: an anonymous shared mapping of one page, checked for failure; it is
        // unmapped in Drop and only ever used as an AtomicU32 (page-aligned, zeroed).
        let ptr = unsafe {
            libc::mmap(
                core::ptr::null_mut(),
                4096,
                libc::PROT_READ | libc::PROT_WRITE,
                libc::MAP_SHARED | libc::MAP_ANONYMOUS,
                -1,
                0,
            )
        };
        if ptr == libc::MAP_FAILED {
            return Err(BenchError::Io {
                what: "map a shared page".into(),
                source: std::io::Error::last_os_error(),
            });
        }
        Ok(Self { ptr: ptr.cast() })
    }

    fn word(&self) -> &AtomicU32 {
        // SAFETY: the mapping lives as long as self and holds a zeroed, aligned u32.
        unsafe { &*self.ptr }
    }
}

impl Drop for SharedWord {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, no longer referenced.
        unsafe { libc::munmap(self.ptr.cast(), 4096) };
    }
}

fn futex(word: &AtomicU32, op: libc::c_int, value: u32) {
    // SAFETY: FUTEX_WAIT/FUTEX_WAKE on a valid, aligned u32 in shared memory; no timeout.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            op,
            value,
            core::ptr::null::<libc::timespec>(),
        );
    }
}

/// Waits until the word reads `want`; gives up at `deadline` (checked now and then).
fn wait_for(word: &AtomicU32, want: u32, how: HandoffWait, deadline: Instant) -> bool {
    let mut looks = 0u32;
    loop {
        let v = word.load(Ordering::Acquire);
        if v == want {
            return true;
        }
        looks = looks.wrapping_add(1);
        if looks.is_multiple_of(1024) && Instant::now() > deadline {
            return false;
        }
        match how {
            HandoffWait::Yield => {
                let _ = nix::sched::sched_yield();
            }
            HandoffWait::Futex => futex(word, libc::FUTEX_WAIT, v),
        }
    }
}

fn hand_to(word: &AtomicU32, value: u32, how: HandoffWait) {
    word.store(value, Ordering::Release);
    if how == HandoffWait::Futex {
        futex(word, libc::FUTEX_WAKE, 1);
    }
}

/// Warm-up round trips before timing.
const WARMUP: u32 = 100;

/// Times `round_trips` token round trips between this process and a forked child on this
/// process's CPUs (the caller pins it to one core first). The child runs only atomics and
/// system calls, then `_exit`s, so forking a threaded process is safe here.
pub fn measure(how: HandoffWait, round_trips: usize) -> Result<HandoffResult, BenchError> {
    let shared = SharedWord::map()?;
    let word = shared.word();
    let total = WARMUP + round_trips as u32;
    let deadline = Instant::now() + Duration::from_secs(30);
    // SAFETY: see above; the child never returns into Rust code that could allocate.
    let child = unsafe { libc::fork() };
    if child < 0 {
        return Err(BenchError::Io {
            what: "fork the hand-off peer".into(),
            source: std::io::Error::last_os_error(),
        });
    }
    if child == 0 {
        let mut ok = true;
        for i in 0..total {
            ok = ok && wait_for(word, 2 * i + 1, how, deadline);
            hand_to(word, 2 * i + 2, how);
        }
        // SAFETY: ends the child without running the parent's destructors.
        unsafe { libc::_exit(i32::from(!ok)) };
    }
    let mut rtts = Vec::with_capacity(round_trips);
    let mut ok = true;
    for i in 0..total {
        let t = Instant::now();
        hand_to(word, 2 * i + 1, how);
        ok = ok && wait_for(word, 2 * i + 2, how, deadline);
        if i >= WARMUP {
            rtts.push(t.elapsed().as_secs_f64() * 0.5e6);
        }
    }
    let mut status = 0;
    // SAFETY: waits for the child forked above.
    unsafe { libc::waitpid(child, &mut status, 0) };
    if !ok || !libc::WIFEXITED(status) || libc::WEXITSTATUS(status) != 0 {
        return Err(BenchError::Timeout(Duration::from_secs(30)));
    }
    rtts.sort_by(f64::total_cmp);
    Ok(HandoffResult {
        wait: how,
        round_trips,
        p50_us: quantile(&rtts, 0.5),
        p99_us: quantile(&rtts, 0.99),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_hand_offs_complete_and_take_time() {
        for how in [HandoffWait::Yield, HandoffWait::Futex] {
            let r = measure(how, 200).expect("hand-off runs");
            assert_eq!(r.round_trips, 200);
            assert!(r.p50_us > 0.0 && r.p50_us <= r.p99_us, "{r:?}");
        }
    }
}
