//! n-step returns for replay: each stored transition carries the discounted sum of the
//! next n rewards and bootstraps from the state n steps on, so a reward reaches the value
//! of the state n steps before it in one update (Sutton & Barto §7.1; Rainbow's
//! "multi-step"). n = 1 is the plain one-step transition.

use std::collections::VecDeque;

use crate::replay::TransitionRef;

/// A step waiting for the rewards after it.
#[derive(Debug, Clone)]
struct Waiting {
    state: Vec<f32>,
    action: usize,
    reward: f32,
}

/// The last n steps of the current episode, turned into n-step transitions as they fill.
#[derive(Debug, Clone)]
pub struct NStepReturns {
    n: usize,
    gamma: f32,
    queue: VecDeque<Waiting>,
    last_next: Vec<f32>,
}

impl NStepReturns {
    /// Returns over `n` steps (at least 1), discounted by `gamma`.
    pub fn new(n: usize, gamma: f32) -> Self {
        Self {
            n: n.max(1),
            gamma,
            queue: VecDeque::new(),
            last_next: Vec::new(),
        }
    }

    /// Steps waiting for their n-th reward.
    pub fn waiting(&self) -> usize {
        self.queue.len()
    }

    /// Takes one step; `emit` receives each transition it completes: the oldest step once
    /// n rewards are in, or every waiting step when `terminal` ends the episode.
    pub fn push(
        &mut self,
        state: &[f32],
        action: usize,
        reward: f32,
        next: &[f32],
        terminal: bool,
        mut emit: impl FnMut(TransitionRef<'_>),
    ) {
        self.queue.push_back(Waiting {
            state: state.to_vec(),
            action,
            reward,
        });
        self.last_next.clear();
        self.last_next.extend_from_slice(next);
        if terminal {
            self.drain(true, &mut emit);
        } else if self.queue.len() >= self.n {
            self.emit_oldest(false, &mut emit);
        }
    }

    /// Ends an episode that did not end in a terminal state (a step limit): each waiting
    /// step bootstraps from the last state reached, over the rewards it has.
    pub fn end_episode(&mut self, mut emit: impl FnMut(TransitionRef<'_>)) {
        self.drain(false, &mut emit);
    }

    /// Forgets the waiting steps (a new episode without an end, as after a hand-over).
    pub fn clear(&mut self) {
        self.queue.clear();
    }

    fn drain(&mut self, terminal: bool, emit: &mut impl FnMut(TransitionRef<'_>)) {
        while !self.queue.is_empty() {
            self.emit_oldest(terminal, emit);
        }
    }

    fn emit_oldest(&mut self, terminal: bool, emit: &mut impl FnMut(TransitionRef<'_>)) {
        let (mut ret, mut discount) = (0.0f32, 1.0f32);
        for w in &self.queue {
            ret += discount * w.reward;
            discount *= self.gamma;
        }
        if let Some(first) = self.queue.pop_front() {
            emit(TransitionRef {
                state: &first.state,
                action: first.action,
                reward: ret,
                next: &self.last_next,
                terminal,
                discount,
            });
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Emitted transitions as (state, reward, discount, terminal).
    fn run(n: usize, steps: &[(f32, f32, bool)], end: bool) -> Vec<(f32, f32, f32, bool)> {
        let mut r = NStepReturns::new(n, 0.5);
        let mut out = Vec::new();
        let mut record = |t: TransitionRef<'_>| {
            out.push((t.state[0], t.reward, t.discount, t.terminal));
        };
        for &(s, reward, terminal) in steps {
            r.push(&[s], 0, reward, &[s + 1.0], terminal, &mut record);
        }
        if end {
            r.end_episode(&mut record);
        }
        out
    }

    #[test]
    fn one_step_is_the_plain_transition() {
        let out = run(1, &[(0.0, 1.0, false), (1.0, 2.0, true)], false);
        assert_eq!(out, [(0.0, 1.0, 0.5, false), (1.0, 2.0, 0.5, true)]);
    }

    #[test]
    fn three_steps_sum_their_rewards_and_bootstrap_three_on() {
        let steps = [
            (0.0, 1.0, false),
            (1.0, 2.0, false),
            (2.0, 4.0, false),
            (3.0, 8.0, false),
        ];
        let out = run(3, &steps, false);
        // 1 + 0.5·2 + 0.25·4 = 3, then 2 + 0.5·4 + 0.25·8 = 6; both bootstrap at 0.5³.
        assert_eq!(out, [(0.0, 3.0, 0.125, false), (1.0, 6.0, 0.125, false)]);
    }

    #[test]
    fn a_terminal_step_flushes_every_waiting_step_without_bootstrap() {
        let out = run(
            3,
            &[(0.0, 1.0, false), (1.0, 2.0, false), (2.0, -4.0, true)],
            false,
        );
        assert_eq!(
            out,
            [
                (0.0, 1.0, 0.125, true),
                (1.0, 0.0, 0.25, true),
                (2.0, -4.0, 0.5, true)
            ]
        );
    }

    #[test]
    fn a_step_limit_bootstraps_each_waiting_step_over_the_rewards_it_has() {
        let out = run(3, &[(0.0, 1.0, false), (1.0, 2.0, false)], true);
        assert_eq!(out, [(0.0, 2.0, 0.25, false), (1.0, 2.0, 0.5, false)]);
    }
}
