//! Lossless topics with bounded patience: a publisher waits for a full subscriber queue,
//! but not for a subscriber that has stopped reading.
//!
//! A lossless topic (`graph/status`, `world/trials`, `safety/estop`) makes its publisher
//! retry while a subscriber's queue is full, so that the launcher and the recorder miss
//! nothing. Any process may subscribe, though, and iceoryx2 waits for each subscriber
//! alike: a `reflex topic echo world/trials` suspended with Ctrl-Z held the trailer loop
//! at 0 ticks/s once its 1 024-deep queue filled, for as long as it stayed suspended.
//!
//! So a publisher waits at most [`LOSSLESS_PATIENCE`] for one subscriber. A subscriber
//! whose queue stays full that long is *stalled*: the sample is dropped for it alone
//! (it sees the gap in the sequence numbers, and the run counts it as lost for that
//! subscriber), and further samples are dropped for it at once while its queue is still
//! full. When its queue has not been found full for [`LOSSLESS_PATIENCE`] after the last
//! drop, it is waited for again: a reader that catches up is lossless again. The
//! launcher reads its queues every 50 ms and the recorder every 2 ms, so neither is
//! ever near the bound.

use std::cell::RefCell;
use std::time::{Duration, Instant};

use iceoryx2::port::{BackpressureAction, BackpressureInfo};

/// The longest a lossless publisher waits for one subscriber's full queue.
pub const LOSSLESS_PATIENCE: Duration = Duration::from_secs(1);

/// The subscribers a publisher found stalled, and when it last dropped a sample for each.
#[derive(Debug, Default)]
pub struct StalledReaders {
    stalled: Vec<(u128, Instant)>,
}

impl StalledReaders {
    /// What to do about `receiver`'s full queue after waiting `waited` for it: retry, or
    /// drop the sample for it. `true` in the second place when this makes it stalled
    /// (not already so).
    pub fn action(
        &mut self,
        receiver: u128,
        waited: Duration,
        now: Instant,
    ) -> (BackpressureAction, bool) {
        if let Some((_, last_drop)) = self.stalled.iter_mut().find(|(r, _)| *r == receiver) {
            if now.duration_since(*last_drop) < LOSSLESS_PATIENCE {
                *last_drop = now;
                return (BackpressureAction::DiscardData, false);
            }
        }
        if waited < LOSSLESS_PATIENCE {
            return (BackpressureAction::Retry, false);
        }
        self.stalled.retain(|(r, _)| *r != receiver);
        self.stalled.push((receiver, now));
        (BackpressureAction::DiscardData, true)
    }
}

/// The backpressure handler of a lossless publisher on `topic`: [`StalledReaders`], and
/// a line in the node's log when a subscriber is found stalled.
pub fn handler(topic: String) -> impl Fn(&BackpressureInfo) -> BackpressureAction + Send {
    let readers = RefCell::new(StalledReaders::default());
    move |info: &BackpressureInfo| {
        let (action, newly) =
            readers
                .borrow_mut()
                .action(info.receiver_port_id, info.elapsed_time, Instant::now());
        if newly {
            crate::log_line!(
                "topic {topic}: a subscriber has read nothing for {LOSSLESS_PATIENCE:?} with its \
                 queue full; its samples are dropped while it stays so (it counts them lost)"
            );
        }
        action
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_full_queue_is_waited_for_up_to_the_patience_then_dropped_for_at_once() {
        let mut r = StalledReaders::default();
        let t0 = Instant::now();
        let ms = Duration::from_millis;
        // Waited for while under the patience.
        assert_eq!(r.action(7, ms(10), t0).0, BackpressureAction::Retry);
        assert_eq!(r.action(7, ms(999), t0).0, BackpressureAction::Retry);
        // At the patience it is stalled: dropped, and said once.
        assert_eq!(
            r.action(7, LOSSLESS_PATIENCE, t0 + ms(1000)),
            (BackpressureAction::DiscardData, true)
        );
        // Still full at the next samples: dropped at once, without waiting again.
        for i in 1..5 {
            let (a, newly) = r.action(7, Duration::ZERO, t0 + ms(1000 + 100 * i));
            assert_eq!((a, newly), (BackpressureAction::DiscardData, false));
        }
        // Another subscriber is waited for as before.
        assert_eq!(
            r.action(8, ms(10), t0 + ms(1500)).0,
            BackpressureAction::Retry
        );
        // Left alone for the patience after the last drop (it read, caught up and
        // filled again): waited for again.
        assert_eq!(
            r.action(7, ms(1), t0 + ms(3000)).0,
            BackpressureAction::Retry
        );
    }
}
