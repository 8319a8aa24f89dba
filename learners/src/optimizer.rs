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
        self.assert_fits(params.len());
        self.t += 1;
        match self.kind {
            OptimizerKind::Adam => {
                let size = adam_step_size(self.lr, self.t);
                for ((p, g), (m, v)) in params
                    .iter_mut()
                    .zip(grad)
                    .zip(self.m.iter_mut().zip(self.v.iter_mut()))
                {
                    let d;
                    (*m, *v, d) = adam(*m, *v, *g, size);
                    *p -= d;
                }
            }
            OptimizerKind::Rmsprop => {
                for ((p, g), v) in params.iter_mut().zip(grad).zip(self.v.iter_mut()) {
                    let d;
                    (*v, d) = rmsprop(*v, *g, self.lr);
                    *p -= d;
                }
            }
        }
    }

    /// Computes the next [`Optimizer::step`] along `grad` into `out` without taking it:
    /// the moments it leaves and each parameter's change. The change does not depend on
    /// the parameters, so it can be computed while they are still in use;
    /// [`Optimizer::commit`] then only subtracts it, the same step to the bit.
    pub fn prepare(&self, grad: &[f32], out: &mut PreparedStep) {
        self.assert_fits(grad.len());
        out.t = self.t + 1;
        // Sized first and written through zipped slices, so the loop vectorizes as
        // `step`'s does (pushing element by element made it 5x slower).
        out.v.resize(grad.len(), 0.0);
        out.delta.resize(grad.len(), 0.0);
        let outs = out.v.iter_mut().zip(out.delta.iter_mut());
        match self.kind {
            OptimizerKind::Adam => {
                let size = adam_step_size(self.lr, out.t);
                out.m.resize(grad.len(), 0.0);
                for ((g, (m, v)), (om, (ov, od))) in grad
                    .iter()
                    .zip(self.m.iter().zip(&self.v))
                    .zip(out.m.iter_mut().zip(outs))
                {
                    (*om, *ov, *od) = adam(*m, *v, *g, size);
                }
            }
            OptimizerKind::Rmsprop => {
                for ((g, v), (ov, od)) in grad.iter().zip(&self.v).zip(outs) {
                    (*ov, *od) = rmsprop(*v, *g, self.lr);
                }
            }
        }
    }

    /// Takes the step `prepared` holds, if it was prepared from this state (false, and
    /// nothing changes, if a step was taken since).
    pub fn commit(&mut self, params: &mut [f32], prepared: &mut PreparedStep) -> bool {
        if prepared.t != self.t + 1 || prepared.delta.len() != params.len() {
            return false;
        }
        for (p, d) in params.iter_mut().zip(&prepared.delta) {
            *p -= d;
        }
        std::mem::swap(&mut self.v, &mut prepared.v);
        if self.kind == OptimizerKind::Adam {
            std::mem::swap(&mut self.m, &mut prepared.m);
        }
        self.t += 1;
        true
    }

    fn assert_fits(&self, params: usize) {
        assert!(
            self.fits(params),
            "optimizer state sized for another network"
        );
    }
}

/// An [`Optimizer::prepare`]d step: the moments it leaves and the change to each parameter.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct PreparedStep {
    /// The optimizer's step count once it is taken.
    t: u64,
    m: Vec<f32>,
    v: Vec<f32>,
    delta: Vec<f32>,
}

/// Adam's step size at step `t`: Keras's form, the bias corrections folded into it.
fn adam_step_size(lr: f32, t: u64) -> f32 {
    let t = t.min(i32::MAX as u64) as i32;
    let c1 = 1.0 - ADAM_BETA1.powi(t);
    let c2 = 1.0 - ADAM_BETA2.powi(t);
    lr * c2.sqrt() / c1
}

/// One parameter's Adam update: the new moments and the change to subtract. The one
/// definition behind both [`Optimizer::step`] and [`Optimizer::prepare`].
#[inline(always)]
fn adam(m: f32, v: f32, g: f32, size: f32) -> (f32, f32, f32) {
    let m = flushed(ADAM_BETA1 * m + (1.0 - ADAM_BETA1) * g);
    let v = flushed(ADAM_BETA2 * v + (1.0 - ADAM_BETA2) * g * g);
    (m, v, size * m / (v.sqrt() + ADAM_EPS))
}

/// One parameter's RMSprop update: the new average and the change to subtract.
#[inline(always)]
fn rmsprop(v: f32, g: f32, lr: f32) -> (f32, f32) {
    let v = flushed(RMSPROP_RHO * v + (1.0 - RMSPROP_RHO) * g * g);
    (v, lr * g / (v.sqrt() + RMSPROP_EPS))
}

/// `x`, or 0 where it is subnormal (under `f32::MIN_POSITIVE`, about 1.2e-38).
///
/// Where a weight's gradient is 0 (a dead ReLU's), its moments decay by β per step into
/// the subnormal range, and never leave it: rounded to nearest, 0.9 times a few of the
/// smallest subnormals is the same number again. x86 CPUs compute with subnormals through
/// microcode assists, up to about 100× slower: with 547 of the DQN's 6 213 first moments
/// subnormal, Adam's step was 44 % of the learner's time on an Intel Xeon. Flushed here,
/// a decaying moment becomes 0 as it would enter that range. This is what a CPU's flush-to-zero mode does to the result (deep-learning
/// libraries offer it, PyTorch's `set_flush_denormal`), without changing the thread's
/// floating-point mode, which Rust code may not do.
#[inline(always)]
fn flushed(x: f32) -> f32 {
    if x.abs() < f32::MIN_POSITIVE { 0.0 } else { x }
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

    #[test]
    fn moments_of_a_weight_whose_gradient_stopped_reach_zero_without_going_subnormal() {
        // A dead ReLU's weight: one gradient, then zeros. Unflushed, the moments would
        // decay into the subnormal range and stay there (0.9 × 1 ulp rounds to 1 ulp).
        // Prepared and taken directly, the steps stay the same to the bit.
        for kind in [OptimizerKind::Adam, OptimizerKind::Rmsprop] {
            let mut o = Optimizer::new(kind, 0.01, 1);
            let mut p = [0.5f32];
            o.step(&mut p, &[1e-3]);
            let (mut direct, mut q) = (o.clone(), p);
            let mut prepared = PreparedStep::default();
            for _ in 0..100_000 {
                o.prepare(&[0.0], &mut prepared);
                assert!(o.commit(&mut p, &mut prepared));
                direct.step(&mut q, &[0.0]);
                assert!(o.m.iter().chain(&o.v).all(|x| !x.is_subnormal()), "{o:?}");
            }
            assert!(o.m.iter().chain(&o.v).all(|&x| x == 0.0), "{kind:?}: {o:?}");
            assert_eq!((&o, p), (&direct, q), "{kind:?}");
        }
    }

    #[test]
    fn a_prepared_step_is_the_same_step_to_the_bit() {
        for kind in [OptimizerKind::Adam, OptimizerKind::Rmsprop] {
            let mut stepped = Optimizer::new(kind, 0.01, 3);
            let mut prepared = stepped.clone();
            let (mut p1, mut p2) = ([0.5f32, -2.0, 3.0], [0.5f32, -2.0, 3.0]);
            let mut ahead = PreparedStep::default();
            for i in 0..50 {
                let g = [p1[0].sin(), 0.1 * i as f32, -p1[2]];
                stepped.step(&mut p1, &g);
                prepared.prepare(&g, &mut ahead);
                assert!(prepared.commit(&mut p2, &mut ahead));
                assert_eq!(p1, p2, "{kind:?} at step {i}");
                assert_eq!(stepped, prepared, "{kind:?} at step {i}");
                // Prepared for a step that is now taken: refused, nothing changes.
                assert!(!prepared.commit(&mut p2, &mut ahead));
                assert_eq!(p1, p2);
            }
        }
    }
}
