//! The output network: one response weight per input cell, on a grid with the input
//! layer's shape.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::eligibility::EligibilityTrace;

/// Output weights v, one per cell, row-major over the grid `shape`. A positive weight
/// steers one way, the rest the other (bang-bang).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputNetwork {
    weights: Vec<f64>,
    shape: Vec<usize>,
}

impl OutputNetwork {
    /// Weights drawn uniformly from ±`scale`, never exactly zero (a zero weight has no sign
    /// for eq. 6 to preserve).
    pub fn random(shape: &[usize], scale: f64, rng: &mut impl Rng) -> Self {
        let cells = shape.iter().product();
        let weights = (0..cells)
            .map(|_| {
                let v: f64 = rng.random_range(-scale..=scale);
                if v == 0.0 { scale * 1e-6 } else { v }
            })
            .collect();
        Self {
            weights,
            shape: shape.to_vec(),
        }
    }

    /// A network with explicit weights (row-major over `shape`).
    ///
    /// # Panics
    /// If `weights.len()` is not the product of `shape`.
    pub fn from_weights(shape: &[usize], weights: Vec<f64>) -> Self {
        assert_eq!(weights.len(), shape.iter().product::<usize>());
        Self {
            weights,
            shape: shape.to_vec(),
        }
    }

    /// The weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The grid shape.
    pub fn shape(&self) -> &[usize] {
        &self.shape
    }

    /// The weight of `cell`.
    pub fn weight(&self, cell: usize) -> f64 {
        self.weights.get(cell).copied().unwrap_or(0.0)
    }

    /// Reinforcement, the repeatability paper's eq. 6, on every weight:
    /// v ← sign(v)·(|v| + e·σ(T)·f), f = +1 on success and −1 on failure. Failure pushes an
    /// eligible weight toward zero and, when its eligibility outweighs it, past zero to the
    /// other response; success pulls it further in the direction of its sign.
    pub fn reinforce(&mut self, trace: &EligibilityTrace, sigma: f64, f: f64) {
        for (v, e) in self.weights.iter_mut().zip(trace.values()) {
            let sign = if *v >= 0.0 { 1.0 } else { -1.0 };
            *v = sign * (v.abs() + e * sigma * f);
        }
    }

    /// Cooperative response learning, eq. 7: every weight is smoothed toward the mean of
    /// its neighbourhood, v_i ← (1 − β)·v_i + β·Σ_{n∈N_i} v_n / m. N_i holds the units within
    /// Chebyshev distance `width` of i (width 1 is the 8-connected neighbourhood in 2-D,
    /// 26-connected in 3-D), including i itself as eq. 1 defines it; m = |N_i|, so border
    /// and corner units average over fewer neighbours. All units update from the same old
    /// weights.
    pub fn smooth(&mut self, beta: f64, width: usize) {
        let old = self.weights.clone();
        let dims = self.shape.len();
        let mut coord = vec![0usize; dims];
        for (i, v) in self.weights.iter_mut().enumerate() {
            unravel(i, &self.shape, &mut coord);
            let (sum, m) = neighbourhood_sum(&old, &self.shape, &coord, width);
            *v = (1.0 - beta) * *v + beta * sum / m as f64;
        }
    }
}

/// Row-major index → grid coordinate.
fn unravel(mut i: usize, shape: &[usize], coord: &mut [usize]) {
    for d in (0..shape.len()).rev() {
        coord[d] = i % shape[d];
        i /= shape[d];
    }
}

/// Sum and count of `weights` over the box of half-width `width` around `centre`, clipped
/// to the grid.
fn neighbourhood_sum(
    weights: &[f64],
    shape: &[usize],
    centre: &[usize],
    width: usize,
) -> (f64, usize) {
    let dims = shape.len();
    let lo: Vec<usize> = (0..dims).map(|d| centre[d].saturating_sub(width)).collect();
    let hi: Vec<usize> = (0..dims)
        .map(|d| centre[d].saturating_add(width).min(shape[d] - 1))
        .collect();
    let mut at = lo.clone();
    let (mut sum, mut m) = (0.0, 0);
    loop {
        let index = at.iter().zip(shape).fold(0, |acc, (c, n)| acc * n + c);
        sum += weights[index];
        m += 1;
        // Odometer increment over the box.
        let mut d = dims;
        loop {
            if d == 0 {
                return (sum, m);
            }
            d -= 1;
            if at[d] < hi[d] {
                at[d] += 1;
                break;
            }
            at[d] = lo[d];
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failure_flips_a_strongly_eligible_weight_and_success_grows_it() {
        let mut net = OutputNetwork::from_weights(&[3], vec![0.5, -0.5, 0.2]);
        let mut trace = EligibilityTrace::new(3, 1.0, 1.0);
        trace.fire(0);
        net.reinforce(&trace, 1.0, -1.0);
        assert_eq!(net.weights(), &[-0.5, -0.5, 0.2]);
        net.reinforce(&trace, 0.5, 1.0);
        assert_eq!(net.weights(), &[-1.0, -0.5, 0.2]);
    }

    #[test]
    fn failure_shrinks_a_weight_by_its_eligibility_and_flips_it_past_zero() {
        let mut net = OutputNetwork::from_weights(&[2], vec![-0.8, 0.3]);
        let mut trace = EligibilityTrace::new(2, 1.0, 0.5);
        trace.fire(0); // e = [1, 0]
        trace.fire(1); // e = [0.5, 1]
        // σ = 0.5: v0 = −(0.8 − 0.25) = −0.55; v1 = +(0.3 − 0.5) = −0.2 (flipped).
        net.reinforce(&trace, 0.5, -1.0);
        let w = net.weights();
        assert!(
            (w[0] + 0.55).abs() < 1e-12 && (w[1] + 0.2).abs() < 1e-12,
            "{w:?}"
        );
    }

    #[test]
    fn smoothing_in_the_interior_a_border_and_a_corner() {
        // 3×3 grid, a single 9 in the centre.
        let mut net =
            OutputNetwork::from_weights(&[3, 3], vec![0., 0., 0., 0., 9., 0., 0., 0., 0.]);
        net.smooth(0.5, 1);
        let w = net.weights();
        // Centre: N = all 9 units, mean 1 → 0.5·9 + 0.5·1 = 5.
        assert_eq!(w[4], 5.0);
        // Corner (0,0): N = {(0,0),(0,1),(1,0),(1,1)}, m = 4, mean 9/4 → 0.5·0 + 0.5·2.25.
        assert_eq!(w[0], 1.125);
        // Border (0,1): N = 6 units, mean 1.5 → 0.75.
        assert_eq!(w[1], 0.75);
        assert_eq!(w[3], 0.75);
    }

    #[test]
    fn smoothing_corner_of_a_larger_grid_and_beta_limits() {
        // 4×4 with weights = index; corner 0 has neighbours {0, 1, 4, 5}: mean 2.5.
        let weights: Vec<f64> = (0..16).map(f64::from).collect();
        let mut net = OutputNetwork::from_weights(&[4, 4], weights.clone());
        net.smooth(1.0, 1);
        assert_eq!(net.weights()[0], 2.5);
        // Corner 15: {10, 11, 14, 15}: mean 12.5. Interior 5: 0,1,2,4,5,6,8,9,10: mean 5.
        assert_eq!(net.weights()[15], 12.5);
        assert_eq!(net.weights()[5], 5.0);
        let mut same = OutputNetwork::from_weights(&[4, 4], weights.clone());
        same.smooth(0.0, 1);
        assert_eq!(same.weights(), &weights[..]);
    }

    #[test]
    fn smoothing_in_three_dimensions_uses_26_neighbours() {
        let mut w = vec![0.0; 27];
        w[13] = 27.0; // the centre of a 3×3×3 grid
        let mut net = OutputNetwork::from_weights(&[3, 3, 3], w);
        net.smooth(1.0, 1);
        assert_eq!(net.weights()[13], 1.0); // 27 / 27
        assert_eq!(net.weights()[0], 27.0 / 8.0); // corner: a 2×2×2 box
    }
}
