//! The floor under a hop: processes on one core passing a token through shared words,
//! nothing else: two (a hand-off) or a ring of as many as a lockstep loop has. What any shared-memory transport pays at least, measured in the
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

/// The order a ring's peers are forked in. On one core the scheduler's yield rotation
/// keeps the order in which the waiters first came, so it decides how many waiters a
/// yield passes before the one whose turn it is.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum ForkOrder {
    /// In the token's order: each yield goes to the next holder.
    Token,
    /// Against it, as a lockstep graph's nodes may come up.
    Reversed,
}

/// One hand-off measurement.
#[derive(Debug, Clone, Serialize)]
pub struct HandoffResult {
    /// How the waiters waited.
    pub wait: HandoffWait,
    /// Processes in the ring the token went round (2: a plain hand-off).
    pub processes: usize,
    /// The order the peers were forked in.
    pub fork_order: ForkOrder,
    /// Laps of the ring timed.
    pub round_trips: usize,
    /// Median time of one hand-off (a lap over the processes), µs.
    pub p50_us: f64,
    /// 99th percentile, µs.
    pub p99_us: f64,
}

/// Processes a ring may have: one 64-byte word each in one page.
const MAX_PROCESSES: usize = 4096 / 64;

/// One word per process, each on its own cache line: process `k`'s word holds the last
/// ticket handed to it; ticket `t` belongs to process `t % n`.
struct SharedWords {
    ptr: *mut u8,
}

impl SharedWords {
    fn map() -> Result<Self, BenchError> {
        // SAFETY: an anonymous shared mapping of one page, checked for failure; it is
        // unmapped in Drop and only ever used as AtomicU32s (page-aligned, zeroed).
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

    fn word(&self, k: usize) -> &AtomicU32 {
        assert!(k < MAX_PROCESSES);
        // SAFETY: the mapping lives as long as self; offset k*64 < 4096 holds a zeroed,
        // aligned u32.
        unsafe { &*self.ptr.add(k * 64).cast::<AtomicU32>() }
    }
}

impl Drop for SharedWords {
    fn drop(&mut self) {
        // SAFETY: the mapping made in `map`, no longer referenced.
        unsafe { libc::munmap(self.ptr.cast(), 4096) };
    }
}

/// The longest a futex wait sleeps before it looks at the deadline again.
const FUTEX_NAP: libc::timespec = libc::timespec {
    tv_sec: 0,
    tv_nsec: 100_000_000,
};

fn futex(word: &AtomicU32, op: libc::c_int, value: u32) {
    // SAFETY: FUTEX_WAIT/FUTEX_WAKE on a valid, aligned u32 in shared memory; the timeout
    // (read by FUTEX_WAIT only) outlives the call.
    unsafe {
        libc::syscall(
            libc::SYS_futex,
            word.as_ptr(),
            op,
            value,
            &FUTEX_NAP as *const libc::timespec,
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
        // A futex wait ends at least every FUTEX_NAP, so each look can afford the clock.
        if (how == HandoffWait::Futex || looks.is_multiple_of(1024)) && Instant::now() > deadline {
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

fn hand_to(word: &AtomicU32, ticket: u32, how: HandoffWait) {
    word.store(ticket, Ordering::Release);
    if how == HandoffWait::Futex {
        futex(word, libc::FUTEX_WAKE, 1);
    }
}

/// Warm-up laps before timing.
const WARMUP: u32 = 100;

/// Times `round_trips` token round trips between this process and a forked child on this
/// process's CPUs (the caller pins it to one core first).
pub fn measure(how: HandoffWait, round_trips: usize) -> Result<HandoffResult, BenchError> {
    measure_ring(how, 2, round_trips)
}

/// Times `laps` laps of a token round a ring of `processes` (this one and forked
/// children), each waiting for its turn with `how`: the floor under a lockstep loop of
/// that many processes on one core, where a yield may also go to a process whose turn it
/// is not. The children run only atomics and system calls, then `_exit`, so forking a
/// threaded process is safe here.
pub fn measure_ring(
    how: HandoffWait,
    processes: usize,
    laps: usize,
) -> Result<HandoffResult, BenchError> {
    measure_ring_forked(how, processes, laps, ForkOrder::Token)
}

/// [`measure_ring`] with the peers forked in `order`.
pub fn measure_ring_forked(
    how: HandoffWait,
    processes: usize,
    laps: usize,
    order: ForkOrder,
) -> Result<HandoffResult, BenchError> {
    if !(2..=MAX_PROCESSES).contains(&processes) {
        return Err(BenchError::Argument(format!(
            "a hand-off ring needs 2 to {MAX_PROCESSES} processes, not {processes}"
        )));
    }
    let n = processes as u32;
    // Tickets are u32s, up to total * n.
    let total = u32::try_from(laps)
        .ok()
        .and_then(|l| l.checked_add(WARMUP))
        .filter(|t| t.checked_mul(n).is_some())
        .ok_or_else(|| {
            BenchError::Argument(format!("{laps} laps of {processes} processes is too many"))
        })?;
    let shared = SharedWords::map()?;
    let deadline = Instant::now() + Duration::from_secs(30);
    let mut children = Vec::new();
    let peers: Vec<u32> = match order {
        ForkOrder::Token => (1..n).collect(),
        ForkOrder::Reversed => (1..n).rev().collect(),
    };
    for k in peers {
        // SAFETY: see above; the child never returns into Rust code that could allocate.
        let child = unsafe { libc::fork() };
        if child < 0 {
            let source = std::io::Error::last_os_error();
            stop(&children);
            return Err(BenchError::Io {
                what: "fork a hand-off peer".into(),
                source,
            });
        }
        if child == 0 {
            let mut ok = true;
            for lap in 0..total {
                let ticket = lap * n + k;
                // A peer that gave up hands nothing on: the ring stops, it does not skip.
                ok = wait_for(shared.word(k as usize), ticket, how, deadline);
                if !ok {
                    break;
                }
                hand_to(shared.word(((k + 1) % n) as usize), ticket + 1, how);
            }
            // SAFETY: ends the child without running the parent's destructors.
            unsafe { libc::_exit(i32::from(!ok)) };
        }
        children.push(child);
    }
    let mut per_handoff = Vec::with_capacity(laps);
    let mut ok = true;
    for lap in 0..total {
        let t = Instant::now();
        hand_to(shared.word(1), lap * n + 1, how);
        ok = wait_for(shared.word(0), (lap + 1) * n, how, deadline);
        if !ok {
            break;
        }
        if lap >= WARMUP {
            per_handoff.push(t.elapsed().as_secs_f64() * 1e6 / f64::from(n));
        }
    }
    if !ok {
        stop(&children);
        return Err(BenchError::Timeout(Duration::from_secs(30)));
    }
    if !reap(&children) {
        return Err(BenchError::Timeout(Duration::from_secs(30)));
    }
    per_handoff.sort_by(f64::total_cmp);
    Ok(HandoffResult {
        wait: how,
        processes,
        fork_order: order,
        round_trips: laps,
        p50_us: quantile(&per_handoff, 0.5),
        p99_us: quantile(&per_handoff, 0.99),
    })
}

/// Kills and reaps the forked peers of a ring that failed.
fn stop(children: &[libc::pid_t]) {
    for &child in children {
        // SAFETY: a child forked by measure_ring, not yet reaped.
        unsafe { libc::kill(child, libc::SIGKILL) };
    }
    reap(children);
}

/// Waits for every forked peer; whether all exited cleanly.
fn reap(children: &[libc::pid_t]) -> bool {
    let mut clean = true;
    for &child in children {
        let mut status = 0;
        // SAFETY: waits for a child forked by measure_ring.
        unsafe { libc::waitpid(child, &mut status, 0) };
        clean &= libc::WIFEXITED(status) && libc::WEXITSTATUS(status) == 0;
    }
    clean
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

    #[test]
    fn a_ring_of_four_passes_every_ticket_and_refuses_one_process() {
        for how in [HandoffWait::Yield, HandoffWait::Futex] {
            let r = measure_ring(how, 4, 100).expect("ring runs");
            assert_eq!((r.processes, r.round_trips), (4, 100));
            assert!(r.p50_us > 0.0 && r.p50_us <= r.p99_us, "{r:?}");
        }
        let r = measure_ring_forked(HandoffWait::Yield, 4, 100, ForkOrder::Reversed).unwrap();
        assert_eq!((r.fork_order, r.round_trips), (ForkOrder::Reversed, 100));
        let e = measure_ring(HandoffWait::Yield, 1, 10).unwrap_err();
        assert!(e.to_string().contains("not 1"), "{e}");
        // More tickets than a u32 holds: refused before anything is forked.
        let e = measure_ring(HandoffWait::Yield, 4, usize::MAX).unwrap_err();
        assert!(e.to_string().contains("too many"), "{e}");
    }
}
