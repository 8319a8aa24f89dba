//! The output network: one response weight per input cell.

use rand::Rng;
use serde::{Deserialize, Serialize};

use crate::eligibility::EligibilityTrace;

/// Output weights v, one per cell. A positive weight steers one way, the rest the other
/// (bang-bang). Reinforcement (the repeatability paper's eq. 6):
/// v ← sign(v)·(|v| + e·σ(T)·f), with f = +1 on success and −1 on failure, so failure pushes
/// an eligible weight toward, and past, zero.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OutputNetwork {
    weights: Vec<f64>,
}

impl OutputNetwork {
    /// Weights drawn uniformly from ±`scale`, never exactly zero.
    pub fn random(cells: usize, scale: f64, rng: &mut impl Rng) -> Self {
        let weights = (0..cells)
            .map(|_| {
                let v: f64 = rng.random_range(-scale..=scale);
                if v == 0.0 { scale * 1e-6 } else { v }
            })
            .collect();
        Self { weights }
    }

    /// The weights.
    pub fn weights(&self) -> &[f64] {
        &self.weights
    }

    /// The weight of `cell`.
    pub fn weight(&self, cell: usize) -> f64 {
        self.weights.get(cell).copied().unwrap_or(0.0)
    }

    /// Applies eq. 6 to every weight with feedback `f` and scale `sigma`.
    pub fn reinforce(&mut self, trace: &EligibilityTrace, sigma: f64, f: f64) {
        for (v, e) in self.weights.iter_mut().zip(trace.values()) {
            let sign = if *v >= 0.0 { 1.0 } else { -1.0 };
            *v = sign * (v.abs() + e * sigma * f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failure_flips_a_strongly_eligible_weight_and_success_grows_it() {
        let mut net = OutputNetwork {
            weights: vec![0.5, -0.5, 0.2],
        };
        let mut trace = EligibilityTrace::new(3, 1.0, 1.0);
        trace.fire(0);
        net.reinforce(&trace, 1.0, -1.0);
        assert_eq!(net.weights(), &[-0.5, -0.5, 0.2]);
        net.reinforce(&trace, 0.5, 1.0);
        assert_eq!(net.weights(), &[-1.0, -0.5, 0.2]);
    }
}
