//! Realtime scheduling for control-loop processes: `SCHED_FIFO` and locked memory.
//!
//! On a shared machine a normal-priority loop process waits behind whatever else is
//! runnable, and a page fault on first touch costs tens of microseconds; at 1 kHz either is
//! a missed deadline. The launcher puts realtime-mode loop nodes under `SCHED_FIFO` (see
//! [`crate::graph::Graph::realtime_priority`]) and each such node locks its memory.

use std::io;

/// Puts process `pid` (0 = the caller) under `SCHED_FIFO` at `priority` (1–99).
///
/// Needs root or `CAP_SYS_NICE` (or an `RLIMIT_RTPRIO` of at least `priority`); the error
/// is then `EPERM`.
pub fn set_fifo(pid: u32, priority: u8) -> io::Result<()> {
    set_policy(pid as libc::pid_t, libc::SCHED_FIFO, i32::from(priority))
}

/// `sched_setscheduler(tid, policy, priority)`: on Linux `tid` 0 is the calling thread.
/// Allocates nothing, so it is async-signal-safe.
fn set_policy(tid: libc::pid_t, policy: libc::c_int, priority: i32) -> io::Result<()> {
    let param = libc::sched_param {
        sched_priority: priority,
    };
    // SAFETY: sched_setscheduler reads `param` and touches nothing else.
    if unsafe { libc::sched_setscheduler(tid, policy, &param) } == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

/// Sets `SCHED_FIFO` for the calling process; for `Command::pre_exec`, where only
/// async-signal-safe calls are allowed. Failure is ignored here: the launcher checks the
/// result afterwards with [`scheduling_of`] and reports it.
pub fn set_fifo_in_child(priority: u8) {
    let _ = set_policy(0, libc::SCHED_FIFO, i32::from(priority));
}

/// Puts the calling thread back under the normal scheduler: for helper threads of a
/// realtime node (disk writers) that must not compete with its loop.
pub fn set_normal_for_this_thread() {
    let _ = set_policy(0, libc::SCHED_OTHER, 0);
}

/// How a background process (the recorder) is scheduled, set for all its threads at once
/// ([`set_background_priority`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BackgroundPriority {
    /// `SCHED_IDLE`: CPU time no other task wants, and a waking loop node takes the core
    /// at once. So on a core it shares with loop nodes it never delays their step.
    Idle,
    /// The normal scheduler, for catching up when idle time was not enough.
    Normal,
}

/// Whether this process may leave `SCHED_IDLE` again once in it: that takes
/// `CAP_SYS_NICE` or an `RLIMIT_NICE` of 20, which root has. Tried on a thread of its own.
pub fn can_leave_idle() -> bool {
    // On a short-lived thread of its own, so the caller's scheduling is untouched.
    std::thread::spawn(|| {
        set_policy(0, libc::SCHED_IDLE, 0).is_ok() && set_policy(0, libc::SCHED_OTHER, 0).is_ok()
    })
    .join()
    .unwrap_or(false)
}

/// Puts every thread of this process (and, by inheritance, those they start later) under
/// `priority`. Errors if a thread refused; threads that ended meanwhile are skipped.
pub fn set_background_priority(priority: BackgroundPriority) -> io::Result<()> {
    let policy = match priority {
        BackgroundPriority::Idle => libc::SCHED_IDLE,
        BackgroundPriority::Normal => libc::SCHED_OTHER,
    };
    for task in std::fs::read_dir("/proc/self/task")? {
        let Some(tid) = task?
            .file_name()
            .to_str()
            .and_then(|t| t.parse::<libc::pid_t>().ok())
        else {
            continue;
        };
        match set_policy(tid, policy, 0) {
            Err(e) if e.raw_os_error() != Some(libc::ESRCH) => return Err(e),
            _ => {}
        }
    }
    Ok(())
}

/// How process `pid` (0 = the caller) is scheduled: `fifo:80`, `rr:10`, `idle` or `other`.
pub fn scheduling_of(pid: u32) -> String {
    let pid = pid as libc::pid_t;
    // SAFETY: both calls only read the kernel's view of `pid` into locals.
    let policy = unsafe { libc::sched_getscheduler(pid) };
    let mut param = libc::sched_param { sched_priority: 0 };
    let got = unsafe { libc::sched_getparam(pid, &mut param) };
    match policy {
        libc::SCHED_FIFO if got == 0 => format!("fifo:{}", param.sched_priority),
        libc::SCHED_RR if got == 0 => format!("rr:{}", param.sched_priority),
        libc::SCHED_IDLE => "idle".to_string(),
        -1 => "unknown".to_string(),
        _ => "other".to_string(),
    }
}

/// Locks every current and future page of the calling process into RAM, so the loop never
/// waits on a page fault (iceoryx2 segments mapped later are locked as they are mapped).
pub fn lock_memory() -> io::Result<()> {
    // SAFETY: mlockall takes flags only.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    if rc == 0 {
        Ok(())
    } else {
        Err(io::Error::last_os_error())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reports_the_callers_scheduling() {
        // Test threads run under the normal scheduler unless someone started cargo under chrt.
        let s = scheduling_of(0);
        assert!(
            s == "other" || s.starts_with("fifo:") || s.starts_with("rr:"),
            "{s}"
        );
    }

    #[test]
    fn bad_priority_is_an_error() {
        // 100 is above every policy's maximum, whatever the caller's privileges.
        assert!(set_fifo(0, 100).is_err());
    }
}
