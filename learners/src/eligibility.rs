//! Eligibility traces: which output units deserve credit or blame when a trial ends.

use serde::{Deserialize, Serialize};

/// One eligibility value per output unit. On firing a unit's value grows by `I`
/// (e ← e + I, the repeatability paper's eq. 4); every tick all values decay by δ
/// (e(t+1) = δ·e(t), eq. 5). Frequent and recent firing both earn eligibility.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EligibilityTrace {
    values: Vec<f64>,
    increment: f64,
    decay: f64,
}

impl EligibilityTrace {
    /// `units` zeroed traces with base eligibility `increment` (I) and decay `decay` (δ).
    pub fn new(units: usize, increment: f64, decay: f64) -> Self {
        Self {
            values: vec![0.0; units],
            increment,
            decay,
        }
    }

    /// One tick: decay every trace, then credit the unit that fired.
    pub fn fire(&mut self, unit: usize) {
        for e in &mut self.values {
            *e *= self.decay;
        }
        if let Some(e) = self.values.get_mut(unit) {
            *e += self.increment;
        }
    }

    /// Zeroes every trace (at the start of a trial).
    pub fn reset(&mut self) {
        self.values.iter_mut().for_each(|e| *e = 0.0);
    }

    /// The traces.
    pub fn values(&self) -> &[f64] {
        &self.values
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn accumulates_and_decays() {
        let mut t = EligibilityTrace::new(3, 1.0, 0.5);
        t.fire(0);
        t.fire(0);
        t.fire(2);
        assert_eq!(t.values(), &[0.75, 0.0, 1.0]);
        t.reset();
        assert_eq!(t.values(), &[0.0, 0.0, 0.0]);
    }
}
