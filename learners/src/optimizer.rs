//! Gradient-descent optimizers over a flat parameter vector: Adam and RMSprop, with
//! Keras's defaults (what the ROBOTIS DQN was trained with).

use serde::{Deserialize, Serialize};

/// Which optimizer.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize, schemars::JsonSchema,
)]
#[serde(rename_all = "kebab-case")]
pub enum OptimizerKind {
    /// Adam (β₁ 0.9, β₂ 0.999, ε 1e-7): the default.
    #[default]
    Adam,
    /// RMSprop (ρ 0.9, ε 1e-6): ROBOTIS's choice.
    Rmsprop,
}

impl std::str::FromStr for OptimizerKind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "adam" => Ok(Self::Adam),
            "rmsprop" => Ok(Self::Rmsprop),
            other => Err(format!(
                "unknown optimizer {other:?}; expected adam or rmsprop"
            )),
        }
    }
}

/// An optimizer's whole state (it goes into checkpoints).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Optimizer {
    /// Which one.
    pub kind: OptimizerKind,
    /// Learning rate.
    pub lr: f32,
    /// Steps taken.
    pub t: u64,
    /// Adam's first moment (empty for RMSprop).
    pub m: Vec<f32>,
    /// Second moment (Adam) or the squared-gradient average (RMSprop).
    pub v: Vec<f32>,
}

const ADAM_BETA1: f32 = 0.9;
const ADAM_BETA2: f32 = 0.999;
const ADAM_EPS: f32 = 1e-7;
const RMSPROP_RHO: f32 = 0.9;
const RMSPROP_EPS: f32 = 1e-6;

impl Optimizer {
    /// A fresh optimizer for `params` parameters.
    pub fn new(kind: OptimizerKind, lr: f32, params: usize) -> Self {
        Self {
            kind,
            lr,
            t: 0,
            m: if kind == OptimizerKind::Adam {
                vec![0.0; params]
            } else {
                Vec::new()
            },
            v: vec![0.0; params],
        }
    }

    /// Whether this state fits a network of `params` parameters.
    pub fn fits(&self, params: usize) -> bool {
        self.v.len() == params && (self.kind == OptimizerKind::Rmsprop || self.m.len() == params)
    }

    /// One descent step on `params` along `grad`.
    pub fn step(&mut self, params: &mut [f32], grad: &[f32]) {
        assert_eq!(params.len(), grad.len());
        assert!(
            self.fits(params.len()),
            "optimizer state sized for another network"
        );
        self.t += 1;
        match self.kind {
            OptimizerKind::Adam => {
                let t = self.t.min(i32::MAX as u64) as i32;
                let c1 = 1.0 - ADAM_BETA1.powi(t);
                let c2 = 1.0 - ADAM_BETA2.powi(t);
                // Keras's form: the bias corrections folded into the step size.
                let step = self.lr * c2.sqrt() / c1;
                for ((p, g), (m, v)) in params
                    .iter_mut()
                    .zip(grad)
                    .zip(self.m.iter_mut().zip(self.v.iter_mut()))
                {
                    *m = ADAM_BETA1 * *m + (1.0 - ADAM_BETA1) * g;
                    *v = ADAM_BETA2 * *v + (1.0 - ADAM_BETA2) * g * g;
                    *p -= step * *m / (v.sqrt() + ADAM_EPS);
                }
            }
            OptimizerKind::Rmsprop => {
                for ((p, g), v) in params.iter_mut().zip(grad).zip(self.v.iter_mut()) {
                    *v = RMSPROP_RHO * *v + (1.0 - RMSPROP_RHO) * g * g;
                    *p -= self.lr * g / (v.sqrt() + RMSPROP_EPS);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_steps_by_hand() {
        // Adam's first step moves each parameter by about lr against the gradient's sign.
        let mut o = Optimizer::new(OptimizerKind::Adam, 0.1, 2);
        let mut p = [1.0f32, -1.0];
        o.step(&mut p, &[2.0, -0.5]);
        assert!(
            (p[0] - 0.9).abs() < 1e-5 && (p[1] + 0.9).abs() < 1e-5,
            "{p:?}"
        );
        // RMSprop: v = 0.1 g², step = lr · g / (√v + ε) = lr / √0.1.
        let mut o = Optimizer::new(OptimizerKind::Rmsprop, 0.01, 1);
        let mut p = [0.0f32];
        o.step(&mut p, &[3.0]);
        let want = -0.01 * 3.0 / ((0.1f32 * 9.0).sqrt() + 1e-6);
        assert!((p[0] - want).abs() < 1e-6);
    }

    #[test]
    fn both_minimize_a_quadratic() {
        for kind in [OptimizerKind::Adam, OptimizerKind::Rmsprop] {
            let mut o = Optimizer::new(kind, 0.01, 1);
            let mut p = [5.0f32];
            for _ in 0..2000 {
                let g = [2.0 * (p[0] - 1.0)];
                o.step(&mut p, &g);
            }
            assert!((p[0] - 1.0).abs() < 0.05, "{kind:?}: {}", p[0]);
        }
        assert!("sgd".parse::<OptimizerKind>().is_err());
    }
}
