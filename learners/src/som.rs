//! Self-organizing (Kohonen) learning of the input partition.
//!
//! The inputs a trial saw are recorded and re-presented when the trial ends (the slides'
//! "input partitioning learning"). For each re-presented input x and each dimension, the
//! winner s and every unit u with |u − s| ≤ W(T) move toward it (the repeatability paper's
//! eq. 3, with the slides' weighting):
//!
//! ```text
//! w ← w + α(T) · γ · (x − w),   α(T) = 1/T,   γ = 1/t_final
//! ```
//!
//! γ weights every trial equally whatever its length. The neighbourhood width W(T) starts
//! large and shrinks with the trial number; the papers give no formula, so [`KohonenSchedule`]
//! uses the same hyperbolic shape as σ(T) and β(T): W(T) = ⌊W₀ / (1 + (T − 1)/τ)⌋.

use serde::{Deserialize, Serialize};

use crate::partition::InputLayer;

/// α(T) = 1/T: the gain of the partition update on trial T (from 1).
pub fn alpha(trial: u32) -> f64 {
    1.0 / trial.max(1) as f64
}

/// The neighbourhood-width schedule W(T) = ⌊W₀ / (1 + (T − 1)/τ)⌋.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct KohonenSchedule {
    /// W₀, the width on trial 1, in units.
    pub initial_width: f64,
    /// τ, trials over which the width halves the first time.
    pub width_decay_trials: f64,
}

impl KohonenSchedule {
    /// W(T), in units, for trial `trial` (from 1).
    pub fn width(&self, trial: u32) -> usize {
        let t = (trial.max(1) - 1) as f64;
        (self.initial_width / (1.0 + t / self.width_decay_trials)).floor() as usize
    }
}

/// Re-presents one trial's recorded inputs (`inputs` holds `dims` values per tick) to the
/// layer with gain `alpha` and neighbourhood width `width`. Non-finite inputs are skipped.
pub fn present_trial(layer: &mut InputLayer, inputs: &[f64], alpha: f64, width: usize) {
    let dims = layer.dims();
    if dims == 0 || inputs.len() < dims {
        return;
    }
    let steps = inputs.len() / dims;
    let gain = alpha / steps as f64;
    for x in inputs.chunks_exact(dims) {
        for (d, &xd) in x.iter().enumerate() {
            if !xd.is_finite() {
                continue;
            }
            kohonen_step(layer, d, xd, gain, width);
        }
    }
}

/// One Kohonen step in dimension `d`: the winner for `x` and its neighbours within `width`
/// move toward `x` by `gain` (eq. 3).
pub fn kohonen_step(layer: &mut InputLayer, d: usize, x: f64, gain: f64, width: usize) {
    let s = layer.winner(d, x);
    let w = layer.weights_mut(d);
    let lo = s.saturating_sub(width);
    let hi = s.saturating_add(width).min(w.len() - 1);
    for wu in &mut w[lo..=hi] {
        *wu += gain * (x - *wu);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_step_moves_the_winner_and_its_neighbours_only() {
        let mut layer = InputLayer::from_weights(vec![vec![0.0, 10.0, 20.0, 30.0, 40.0]]);
        // x = 18: winner is unit 2 (|20 − 18| = 2); width 1 covers units 1..=3.
        kohonen_step(&mut layer, 0, 18.0, 0.5, 1);
        assert_eq!(layer.weights(0), &[0.0, 14.0, 19.0, 24.0, 40.0]);
        // Width 0: the winner alone. x = 44 → unit 4 moves a quarter of the way.
        kohonen_step(&mut layer, 0, 44.0, 0.25, 0);
        assert_eq!(layer.weights(0), &[0.0, 14.0, 19.0, 24.0, 41.0]);
        // At the border the neighbourhood is cut, not wrapped.
        kohonen_step(&mut layer, 0, -4.0, 0.5, 2);
        assert_eq!(layer.weights(0), &[-2.0, 5.0, 7.5, 24.0, 41.0]);
    }

    #[test]
    fn a_trial_is_weighted_by_one_over_its_length() {
        // Two ticks of the same input with α = 1: each moves by α/2 of the remaining gap.
        let mut layer = InputLayer::from_weights(vec![vec![0.0], vec![100.0]]);
        present_trial(&mut layer, &[8.0, 60.0, 8.0, 60.0], 1.0, 0);
        assert_eq!(layer.weights(0), &[6.0]); // 0 → 4 → 6
        assert_eq!(layer.weights(1), &[70.0]); // 100 → 80 → 70
    }

    #[test]
    fn schedules() {
        assert_eq!(alpha(1), 1.0);
        assert_eq!(alpha(4), 0.25);
        let w = KohonenSchedule {
            initial_width: 4.0,
            width_decay_trials: 10.0,
        };
        assert_eq!(w.width(1), 4);
        assert_eq!(w.width(11), 2);
        assert_eq!(w.width(21), 1);
        assert_eq!(w.width(31), 1);
        assert_eq!(w.width(32), 0);
    }
}
