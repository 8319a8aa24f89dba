//! Input partitions: which cell of the output network an input vector falls in.

use serde::{Deserialize, Serialize};

/// Maps an input vector to one cell index in `0..cells()`.
pub trait InputPartition {
    /// Number of cells.
    fn cells(&self) -> usize;
    /// Units per input dimension (the output network's grid shape).
    fn shape(&self) -> &[usize];
    /// The winning cell for `x`.
    fn classify(&self, x: &[f64]) -> usize;
}

/// One input dimension's range, split into `units` equal cells.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Axis {
    /// Lower bound of the expected input.
    pub min: f64,
    /// Upper bound of the expected input.
    pub max: f64,
    /// Units (cells) on this axis.
    pub units: usize,
}

/// Hougen's fixed input layer: one linear network of units per dimension, each unit's weight
/// the middle of its cell. The winner in a dimension is the unit with the smallest |w − x|,
/// the lowest index winning ties (the repeatability paper, eq. 2); the cell is the
/// row-major combination of the per-dimension winners.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FixedPartition {
    weights: Vec<Vec<f64>>,
    shape: Vec<usize>,
}

impl FixedPartition {
    /// A uniform partition of each axis.
    pub fn uniform(axes: &[Axis]) -> Self {
        let weights = axes
            .iter()
            .map(|a| {
                let w = (a.max - a.min) / a.units as f64;
                (0..a.units).map(|i| a.min + (i as f64 + 0.5) * w).collect()
            })
            .collect();
        Self {
            weights,
            shape: axes.iter().map(|a| a.units).collect(),
        }
    }

    /// The unit weights of dimension `d`.
    pub fn weights(&self, d: usize) -> &[f64] {
        &self.weights[d]
    }

    fn winner(weights: &[f64], x: f64) -> usize {
        let mut best = 0;
        let mut best_d = f64::INFINITY;
        for (i, w) in weights.iter().enumerate() {
            let d = (w - x).abs();
            // Strictly smaller: the lowest index keeps ties.
            if d < best_d {
                best = i;
                best_d = d;
            }
        }
        best
    }
}

impl InputPartition for FixedPartition {
    fn cells(&self) -> usize {
        self.shape.iter().product()
    }

    fn shape(&self) -> &[usize] {
        &self.shape
    }

    fn classify(&self, x: &[f64]) -> usize {
        let mut cell = 0;
        for (d, w) in self.weights.iter().enumerate() {
            let xi = x.get(d).copied().unwrap_or(0.0);
            // NaN inputs land in unit 0 rather than panicking.
            cell = cell * self.shape[d] + Self::winner(w, xi);
        }
        cell
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn grid() -> FixedPartition {
        FixedPartition::uniform(&[
            Axis {
                min: -90.0,
                max: 90.0,
                units: 6,
            },
            Axis {
                min: -90.0,
                max: 90.0,
                units: 6,
            },
        ])
    }

    #[test]
    fn weights_are_cell_midpoints() {
        let p = grid();
        assert_eq!(p.weights(0), &[-75.0, -45.0, -15.0, 15.0, 45.0, 75.0]);
        assert_eq!(p.cells(), 36);
    }

    #[test]
    fn classify_is_row_major_with_lowest_index_on_ties() {
        let p = grid();
        assert_eq!(p.classify(&[-89.0, -89.0]), 0);
        assert_eq!(p.classify(&[89.0, 89.0]), 35);
        assert_eq!(p.classify(&[-75.0, 75.0]), 5);
        // 0 is equidistant from -15 and 15: the lower unit (2) wins.
        assert_eq!(p.classify(&[0.0, 0.0]), 2 * 6 + 2);
        // Out of range inputs go to the edge units.
        assert_eq!(p.classify(&[500.0, -500.0]), 5 * 6);
    }
}
