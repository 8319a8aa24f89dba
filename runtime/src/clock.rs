//! Clock modes and the realtime tick source.

use std::os::fd::{AsFd, AsRawFd};
use std::time::Duration;

use iceoryx2::prelude::{FileDescriptor, FileDescriptorBased, SynchronousMultiplexing};
use nix::sys::time::TimeSpec;
use nix::sys::timerfd::{ClockId, Expiration, TimerFd, TimerFlags, TimerSetTimeFlags};
use serde::{Deserialize, Serialize};

/// How the clock node paces ticks.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// Tick N+1 starts only after the actuator command for tick N has come back: as fast as
    /// the processes allow, and deterministic for a given seed. The training default.
    #[default]
    Lockstep,
    /// Ticks start at a fixed rate; a command that is not back by the next tick is a
    /// deadline miss.
    Realtime,
}

impl ClockMode {
    /// The name used in graph files and `summary.json`.
    pub fn as_str(self) -> &'static str {
        match self {
            Self::Lockstep => "lockstep",
            Self::Realtime => "realtime",
        }
    }
}

impl core::str::FromStr for ClockMode {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        crate::serde_name::parse(s)
    }
}

/// `CLOCK_MONOTONIC` now, in nanoseconds. The same clock in every process on the machine,
/// so timestamps from different nodes can be subtracted.
pub fn monotonic_ns() -> u64 {
    let ts = nix::time::clock_gettime(nix::time::ClockId::CLOCK_MONOTONIC)
        .expect("CLOCK_MONOTONIC is always available on Linux");
    ts.tv_sec() as u64 * 1_000_000_000 + ts.tv_nsec() as u64
}

/// Errors of the realtime timer.
#[derive(Debug, thiserror::Error)]
pub enum ClockError {
    /// The rate is not a positive finite number.
    #[error("invalid tick rate {0} Hz")]
    BadRate(f64),
    /// The kernel refused the timer.
    #[error("timerfd: {0}")]
    Timer(#[from] nix::Error),
}

/// A periodic kernel timer (`timerfd`, `CLOCK_MONOTONIC`) that a `WaitSet` can wait on.
///
/// The kernel keeps the period exact (no drift from wake-up latency) and counts the
/// expirations; more than one expiration per read means ticks were missed.
#[derive(Debug)]
pub struct TickTimer {
    timer: TimerFd,
    fd: FileDescriptor,
    period: Duration,
}

impl TickTimer {
    /// A timer firing at `rate_hz`, first after one period.
    pub fn new(rate_hz: f64) -> Result<Self, ClockError> {
        if !(rate_hz.is_finite() && rate_hz > 0.0) {
            return Err(ClockError::BadRate(rate_hz));
        }
        let period = Duration::from_secs_f64(1.0 / rate_hz);
        let timer = TimerFd::new(ClockId::CLOCK_MONOTONIC, TimerFlags::TFD_NONBLOCK)?;
        timer.set(
            Expiration::Interval(TimeSpec::from_duration(period)),
            TimerSetTimeFlags::empty(),
        )?;
        let raw = timer.as_fd().as_raw_fd();
        // Non-owning: `timer` owns and closes the descriptor.
        let fd = FileDescriptor::non_owning_new(raw).ok_or(ClockError::Timer(nix::Error::EBADF))?;
        Ok(Self { timer, fd, period })
    }

    /// The tick period.
    pub fn period(&self) -> Duration {
        self.period
    }

    /// Expirations since the last call (0 if none is pending). Call it when the `WaitSet`
    /// reports the timer; a value above 1 means `value - 1` ticks were missed.
    pub fn expirations(&self) -> Result<u64, ClockError> {
        let mut buf = [0u8; 8];
        match nix::unistd::read(self.timer.as_fd(), &mut buf) {
            Ok(8) => Ok(u64::from_ne_bytes(buf)),
            Ok(_) => Ok(0),
            Err(nix::Error::EAGAIN) => Ok(0),
            Err(e) => Err(ClockError::Timer(e)),
        }
    }
}

impl FileDescriptorBased for TickTimer {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.fd
    }
}

impl SynchronousMultiplexing for TickTimer {}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_parse_and_print() {
        assert_eq!("lockstep".parse::<ClockMode>(), Ok(ClockMode::Lockstep));
        assert_eq!("realtime".parse::<ClockMode>(), Ok(ClockMode::Realtime));
        assert!("fast".parse::<ClockMode>().unwrap_err().contains("fast"));
        // `as_str` spells serde's names (graph files), for every variant.
        for m in [ClockMode::Lockstep, ClockMode::Realtime] {
            assert_eq!(serde_json::to_value(m).unwrap(), m.as_str());
        }
    }

    #[test]
    fn timer_rejects_bad_rates() {
        assert!(matches!(TickTimer::new(0.0), Err(ClockError::BadRate(_))));
        assert!(matches!(
            TickTimer::new(f64::NAN),
            Err(ClockError::BadRate(_))
        ));
    }

    #[test]
    fn monotonic_clock_advances() {
        let a = monotonic_ns();
        let b = monotonic_ns();
        assert!(b >= a);
    }
}
