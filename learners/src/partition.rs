//! The input layer: which cell of the output network an input vector falls in.
//!
//! Hougen's input layer is component-wise (the repeatability paper's Fig. 1): one linear
//! network of units per input dimension, each unit holding one weight. Each dimension's
//! winner is the unit with the smallest |w − x|, the lowest index winning ties (eq. 2), and
//! the winners index the output network row-major. A fixed layer has uniform weights at
//! the middle of each cell; a learned layer starts from random weights and self-organizes
//! (see [`crate::som`]).

use rand::Rng;
use serde::{Deserialize, Serialize};

/// One input dimension's expected range and its number of units.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    /// Lower bound of the expected input.
    pub min: f64,
    /// Upper bound of the expected input.
    pub max: f64,
    /// Units (cells) on this axis.
    pub units: usize,
}

/// The input layer: one linear network of unit weights per dimension.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InputLayer {
    weights: Vec<Vec<f64>>,
}

impl InputLayer {
    /// The fixed layer: each unit's weight is the middle of its cell of a uniform split.
    pub fn uniform(axes: &[Axis]) -> Self {
        let weights = axes
            .iter()
            .map(|a| {
                let w = (a.max - a.min) / a.units as f64;
                (0..a.units).map(|i| a.min + (i as f64 + 0.5) * w).collect()
            })
            .collect();
        Self { weights }
    }

    /// The learned layer's start: weights uniformly random within each axis' range
    /// (the repeatability paper, section 2.2), in ascending order per dimension when
    /// `sorted`.
    pub fn random(axes: &[Axis], sorted: bool, rng: &mut impl Rng) -> Self {
        let weights = axes
            .iter()
            .map(|a| {
                let mut w: Vec<f64> = (0..a.units)
                    .map(|_| rng.random_range(a.min..=a.max))
                    .collect();
                // Sorted, so the units' index order (the network's linear topology) starts
                // out matching their order in input space. Unsorted draws rarely untangle
                // under α(T) = 1/T within 500 trials, and cooperative smoothing between index
                // neighbours then mixes unrelated regions (README, "Choices the papers leave
                // open": 81.6% against 94.0% over the last 50 trials).
                if sorted {
                    w.sort_by(f64::total_cmp);
                }
                w
            })
            .collect();
        Self { weights }
    }

    /// Builds a layer from explicit weights, one vector per dimension.
    pub fn from_weights(weights: Vec<Vec<f64>>) -> Self {
        Self { weights }
    }

    /// Number of input dimensions.
    pub fn dims(&self) -> usize {
        self.weights.len()
    }

    /// Units per dimension: the output network's grid shape.
    pub fn shape(&self) -> Vec<usize> {
        self.weights.iter().map(Vec::len).collect()
    }

    /// Number of cells (output units).
    pub fn cells(&self) -> usize {
        self.weights.iter().map(Vec::len).product()
    }

    /// The unit weights of dimension `d`.
    pub fn weights(&self, d: usize) -> &[f64] {
        &self.weights[d]
    }

    /// Mutable unit weights of dimension `d` (for the self-organizing update).
    pub fn weights_mut(&mut self, d: usize) -> &mut [f64] {
        &mut self.weights[d]
    }

    /// The winning unit of dimension `d` for input `x`: smallest |w − x|, lowest index on
    /// ties. A NaN input selects unit 0 rather than panicking.
    pub fn winner(&self, d: usize, x: f64) -> usize {
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for (i, w) in self.weights[d].iter().enumerate() {
            let dist = (w - x).abs();
            // Strictly smaller: the lowest index keeps ties.
            if dist < best_d {
                best = i;
                best_d = dist;
            }
        }
        best
    }

    /// The winning cell for `x`, row-major over the per-dimension winners. Missing inputs
    /// count as 0.
    pub fn classify(&self, x: &[f64]) -> usize {
        let mut cell = 0;
        for d in 0..self.dims() {
            let xi = x.get(d).copied().unwrap_or(0.0);
            cell = cell * self.weights[d].len() + self.winner(d, xi);
        }
        cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    fn axes(units: usize) -> [Axis; 2] {
        let a = Axis {
            min: -90.0,
            max: 90.0,
            units,
        };
        [a.clone(), a]
    }

    #[test]
    fn uniform_weights_are_cell_midpoints() {
        let p = InputLayer::uniform(&axes(6));
        assert_eq!(p.weights(0), &[-75.0, -45.0, -15.0, 15.0, 45.0, 75.0]);
        assert_eq!(p.cells(), 36);
        assert_eq!(p.shape(), vec![6, 6]);
    }

    #[test]
    fn classify_is_row_major_with_lowest_index_on_ties() {
        let p = InputLayer::uniform(&axes(6));
        assert_eq!(p.classify(&[-89.0, -89.0]), 0);
        assert_eq!(p.classify(&[89.0, 89.0]), 35);
        assert_eq!(p.classify(&[-75.0, 75.0]), 5);
        // 0 is equidistant from -15 and 15: the lower unit (2) wins.
        assert_eq!(p.classify(&[0.0, 0.0]), 2 * 6 + 2);
        // Out of range inputs go to the edge units.
        assert_eq!(p.classify(&[500.0, -500.0]), 5 * 6);
        assert_eq!(p.classify(&[f64::NAN, 0.0]), 2);
    }

    #[test]
    fn random_weights_stay_in_range() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
        let p = InputLayer::random(&axes(8), true, &mut rng);
        for d in 0..2 {
            assert_eq!(p.weights(d).len(), 8);
            assert!(p.weights(d).iter().all(|w| (-90.0..=90.0).contains(w)));
        }
        assert_ne!(p.weights(0), p.weights(1));
        assert!(p.weights(0).windows(2).all(|w| w[0] <= w[1]));
    }
}
