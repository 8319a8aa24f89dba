//! A bounded experience-replay buffer: the newest `capacity` transitions, overwritten
//! oldest first, sampled uniformly.

use rand::Rng;

/// One transition.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TransitionRef<'a> {
    /// The state acted in.
    pub state: &'a [f32],
    /// The action taken.
    pub action: usize,
    /// The reward.
    pub reward: f32,
    /// The state reached.
    pub next: &'a [f32],
    /// Whether `next` is terminal (no value after it).
    pub terminal: bool,
    /// What `next`'s value is multiplied by in the target: γ for a one-step transition,
    /// γⁿ for an n-step one.
    pub discount: f32,
}

/// Which state of a buffer an index counts in: as it is, or as it will be once one more
/// transition is pushed (a batch read before its newest transition arrives,
/// [`crate::dqn::DqnAgent::prepare_update`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Moment {
    /// The buffer as it is.
    Now,
    /// The buffer after one more push.
    AfterPush,
}

/// The buffer. Storage is allocated once, at `capacity`, so its memory is fixed.
#[derive(Debug, Clone)]
pub struct ReplayBuffer {
    width: usize,
    capacity: usize,
    len: usize,
    next_slot: usize,
    /// Transitions ever pushed.
    pushes: u64,
    states: Vec<f32>,
    nexts: Vec<f32>,
    actions: Vec<u32>,
    rewards: Vec<f32>,
    terminals: Vec<bool>,
    discounts: Vec<f32>,
}

impl ReplayBuffer {
    /// A buffer for `capacity` transitions of `width`-wide states.
    pub fn new(width: usize, capacity: usize) -> Self {
        let capacity = capacity.max(1);
        Self {
            width,
            capacity,
            len: 0,
            next_slot: 0,
            pushes: 0,
            states: vec![0.0; width * capacity],
            nexts: vec![0.0; width * capacity],
            actions: vec![0; capacity],
            rewards: vec![0.0; capacity],
            terminals: vec![false; capacity],
            discounts: vec![0.0; capacity],
        }
    }

    /// Transitions held.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether it holds none.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The most it holds.
    pub fn capacity(&self) -> usize {
        self.capacity
    }

    /// State width.
    pub fn width(&self) -> usize {
        self.width
    }

    /// Adds a transition, overwriting the oldest when full.
    pub fn push(&mut self, t: TransitionRef<'_>) {
        assert_eq!(t.state.len(), self.width);
        assert_eq!(t.next.len(), self.width);
        let i = self.next_slot;
        let w = self.width;
        self.states[i * w..(i + 1) * w].copy_from_slice(t.state);
        self.nexts[i * w..(i + 1) * w].copy_from_slice(t.next);
        self.actions[i] = t.action as u32;
        self.rewards[i] = t.reward;
        self.terminals[i] = t.terminal;
        self.discounts[i] = t.discount;
        self.next_slot = (i + 1) % self.capacity;
        self.len = (self.len + 1).min(self.capacity);
        self.pushes += 1;
    }

    /// Transitions ever pushed, overwritten ones included.
    pub fn pushes(&self) -> u64 {
        self.pushes
    }

    /// How many transitions the buffer holds at `m`.
    pub fn len_at(&self, m: Moment) -> usize {
        match m {
            Moment::Now => self.len,
            Moment::AfterPush => (self.len + 1).min(self.capacity),
        }
    }

    /// Transition `i` (0 the oldest held) as [`ReplayBuffer::get`] will count it at `m`;
    /// `None` for the transition the push at [`Moment::AfterPush`] brings, which is not
    /// here yet.
    pub fn get_at(&self, m: Moment, i: usize) -> Option<TransitionRef<'_>> {
        let len = self.len_at(m);
        assert!(i < len);
        let slot = match m {
            Moment::Now if len < self.capacity => i,
            Moment::Now => (self.next_slot + i) % self.capacity,
            Moment::AfterPush if i == len - 1 => return None,
            Moment::AfterPush if self.len < self.capacity => i,
            // Full: the push overwrites the oldest, and every index moves up one slot.
            Moment::AfterPush => (self.next_slot + 1 + i) % self.capacity,
        };
        Some(self.at_slot(slot))
    }

    fn at_slot(&self, slot: usize) -> TransitionRef<'_> {
        let w = self.width;
        TransitionRef {
            state: &self.states[slot * w..(slot + 1) * w],
            action: self.actions[slot] as usize,
            reward: self.rewards[slot],
            next: &self.nexts[slot * w..(slot + 1) * w],
            terminal: self.terminals[slot],
            discount: self.discounts[slot],
        }
    }

    /// Transition `i` (0 is the oldest held).
    pub fn get(&self, i: usize) -> TransitionRef<'_> {
        self.get_at(Moment::Now, i)
            .expect("every index below len is held now")
    }

    /// `n` indices drawn uniformly, with replacement, into `out`.
    pub fn sample_indices(&self, n: usize, rng: &mut impl Rng, out: &mut Vec<usize>) {
        self.sample_indices_at(Moment::Now, n, rng, out);
    }

    /// [`ReplayBuffer::sample_indices`] from the buffer as it is at `m`.
    pub fn sample_indices_at(&self, m: Moment, n: usize, rng: &mut impl Rng, out: &mut Vec<usize>) {
        out.clear();
        let len = self.len_at(m);
        if len == 0 {
            return;
        }
        out.extend((0..n).map(|_| rng.random_range(0..len)));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn t(v: f32) -> ([f32; 2], [f32; 2]) {
        ([v, v], [v + 1.0, v + 1.0])
    }

    #[test]
    fn keeps_the_newest_and_samples_within_bounds() {
        let mut b = ReplayBuffer::new(2, 3);
        for v in 0..5 {
            let (s, n) = t(v as f32);
            b.push(TransitionRef {
                state: &s,
                action: v,
                reward: v as f32,
                next: &n,
                terminal: v == 4,
                discount: 0.9,
            });
        }
        assert_eq!(b.len(), 3);
        // Oldest held is transition 2.
        let got: Vec<usize> = (0..3).map(|i| b.get(i).action).collect();
        assert_eq!(got, [2, 3, 4]);
        assert!(b.get(2).terminal && b.get(2).next == [5.0, 5.0]);
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let mut idx = Vec::new();
        b.sample_indices(100, &mut rng, &mut idx);
        assert_eq!(idx.len(), 100);
        assert!(idx.iter().all(|i| *i < 3));
        for i in 0..3 {
            assert!(idx.contains(&i));
        }
    }

    #[test]
    fn after_a_push_indices_count_as_get_will_count_them() {
        for capacity in [3, 8] {
            let mut b = ReplayBuffer::new(2, capacity);
            for v in 0..7 {
                let ahead: Vec<Option<usize>> = (0..b.len_at(Moment::AfterPush))
                    .map(|i| b.get_at(Moment::AfterPush, i).map(|t| t.action))
                    .collect();
                let (s, n) = t(v as f32);
                let pushes = b.pushes();
                b.push(TransitionRef {
                    state: &s,
                    action: v,
                    reward: 0.0,
                    next: &n,
                    terminal: false,
                    discount: 0.9,
                });
                assert_eq!(b.pushes(), pushes + 1);
                let now: Vec<usize> = (0..b.len()).map(|i| b.get(i).action).collect();
                // The newest is the one not there before the push; the rest match.
                assert_eq!(ahead.last(), Some(&None));
                assert_eq!(
                    ahead[..ahead.len() - 1],
                    now[..now.len() - 1]
                        .iter()
                        .map(|a| Some(*a))
                        .collect::<Vec<_>>()[..]
                );
                assert_eq!(now.last(), Some(&v));
            }
        }
    }
}
