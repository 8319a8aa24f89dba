//! A small multi-layer perceptron with hand-written back-propagation: ReLU hidden layers,
//! a linear output, f32, all parameters in one flat vector.
//!
//! Why hand-written (measured with `reflex bench dqn`, figures in the README): a DQN
//! update for the ROBOTIS 26 → 64 → 64 → 5 network is a handful of small matrix products,
//! where a general tensor library spends more time dispatching than multiplying. The
//! products go through [`matrixmultiply`]'s `sgemm` (the kernel under `ndarray`, with
//! run-time AVX/FMA selection and no threads), and the plain triple loop stays as
//! [`Gemm::Naive`] to check it against. The gradients are checked against finite
//! differences in the tests.

use rand::Rng;
use serde::{Deserialize, Serialize};

/// Which matrix-product kernel a network uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Gemm {
    /// `matrixmultiply::sgemm` (the default).
    #[default]
    Sgemm,
    /// The plain triple loop (the reference, and the benchmark's baseline).
    Naive,
}

/// `c = a·b + beta·c`, `c` an m×n row-major matrix, `a` m×k and `b` k×n given by their
/// row and column strides.
#[allow(clippy::too_many_arguments)]
fn gemm(
    kernel: Gemm,
    m: usize,
    k: usize,
    n: usize,
    a: (&[f32], usize, usize),
    b: (&[f32], usize, usize),
    beta: f32,
    c: &mut [f32],
) {
    let (a, rsa, csa) = a;
    let (b, rsb, csb) = b;
    if m == 0 || n == 0 {
        return;
    }
    // The bounds the raw-pointer kernel relies on.
    assert!(k == 0 || a.len() > (m - 1) * rsa + (k - 1) * csa);
    assert!(k == 0 || b.len() > (k - 1) * rsb + (n - 1) * csb);
    assert!(c.len() >= m * n);
    match kernel {
        Gemm::Sgemm => {
            // SAFETY: the asserts above keep every index the kernel forms, i·rs + j·cs,
            // inside `a`, `b` and `c`; `c` is borrowed mutably, so nothing aliases it.
            unsafe {
                matrixmultiply::sgemm(
                    m,
                    k,
                    n,
                    1.0,
                    a.as_ptr(),
                    rsa as isize,
                    csa as isize,
                    b.as_ptr(),
                    rsb as isize,
                    csb as isize,
                    beta,
                    c.as_mut_ptr(),
                    n as isize,
                    1,
                );
            }
        }
        Gemm::Naive => {
            // BLAS's rule: with beta 0, C is not read (it may hold anything).
            if beta == 0.0 {
                c[..m * n].fill(0.0);
            } else {
                for v in &mut c[..m * n] {
                    *v *= beta;
                }
            }
            for i in 0..m {
                let row = &mut c[i * n..(i + 1) * n];
                for p in 0..k {
                    let aip = a[i * rsa + p * csa];
                    for (j, out) in row.iter_mut().enumerate() {
                        *out += aip * b[p * rsb + j * csb];
                    }
                }
            }
        }
    }
}

/// One layer's place in the flat parameter vector: its weights (`inputs × outputs`,
/// row-major) then its biases.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
struct Layer {
    inputs: usize,
    outputs: usize,
    offset: usize,
}

impl Layer {
    fn weights(&self) -> std::ops::Range<usize> {
        self.offset..self.offset + self.inputs * self.outputs
    }

    fn biases(&self) -> std::ops::Range<usize> {
        let w = self.offset + self.inputs * self.outputs;
        w..w + self.outputs
    }
}

/// Why a network cannot be built from what was given.
#[derive(Debug, thiserror::Error, PartialEq, Eq)]
pub enum MlpError {
    /// Fewer than two layer sizes, or a zero size.
    #[error("network layer sizes {0:?}: need at least an input and an output size, none of them 0")]
    BadSizes(Vec<usize>),
    /// A parameter vector of the wrong length.
    #[error("network {sizes:?} has {expected} parameters, the vector given has {found}")]
    WrongLength {
        /// Layer sizes.
        sizes: Vec<usize>,
        /// Parameters the sizes need.
        expected: usize,
        /// Parameters given.
        found: usize,
    },
}

/// A multi-layer perceptron.
#[derive(Debug, Clone, PartialEq)]
pub struct Mlp {
    sizes: Vec<usize>,
    layers: Vec<Layer>,
    params: Vec<f32>,
    kernel: Gemm,
}

/// Scratch space for a forward pass over a batch, kept for the backward pass.
#[derive(Debug, Clone, Default)]
pub struct Activations {
    batch: usize,
    /// `values[0]` the input, `values[l + 1]` layer `l`'s output (after ReLU when hidden).
    values: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_prev: Vec<f32>,
}

impl Activations {
    /// The outputs of the forward pass these hold (`batch × outputs`); empty before one.
    pub fn output(&self) -> &[f32] {
        self.values.last().map_or(&[], Vec::as_slice)
    }
}

impl Mlp {
    fn layout(sizes: &[usize]) -> Result<(Vec<Layer>, usize), MlpError> {
        if sizes.len() < 2 || sizes.contains(&0) {
            return Err(MlpError::BadSizes(sizes.to_vec()));
        }
        let mut offset = 0;
        let layers = sizes
            .windows(2)
            .map(|w| {
                let l = Layer {
                    inputs: w[0],
                    outputs: w[1],
                    offset,
                };
                offset += w[0] * w[1] + w[1];
                l
            })
            .collect();
        Ok((layers, offset))
    }

    /// A network with layer sizes `sizes` (input first), Glorot-uniform weights (Keras's
    /// default, which ROBOTIS's network used) and zero biases.
    pub fn new(sizes: &[usize], rng: &mut impl Rng) -> Result<Self, MlpError> {
        let (layers, count) = Self::layout(sizes)?;
        let mut params = vec![0.0; count];
        for l in &layers {
            let limit = (6.0 / (l.inputs + l.outputs) as f64).sqrt() as f32;
            for w in &mut params[l.weights()] {
                *w = rng.random_range(-limit..=limit);
            }
        }
        Ok(Self {
            sizes: sizes.to_vec(),
            layers,
            params,
            kernel: Gemm::default(),
        })
    }

    /// A network with the given parameters (from [`Mlp::params`]).
    pub fn from_params(sizes: &[usize], params: Vec<f32>) -> Result<Self, MlpError> {
        let (layers, count) = Self::layout(sizes)?;
        if params.len() != count {
            return Err(MlpError::WrongLength {
                sizes: sizes.to_vec(),
                expected: count,
                found: params.len(),
            });
        }
        Ok(Self {
            sizes: sizes.to_vec(),
            layers,
            params,
            kernel: Gemm::default(),
        })
    }

    /// Uses `kernel` for the matrix products.
    pub fn with_kernel(mut self, kernel: Gemm) -> Self {
        self.kernel = kernel;
        self
    }

    /// Layer sizes, input first.
    pub fn sizes(&self) -> &[usize] {
        &self.sizes
    }

    /// Input width.
    pub fn inputs(&self) -> usize {
        self.sizes[0]
    }

    /// Output width.
    pub fn outputs(&self) -> usize {
        self.sizes[self.sizes.len() - 1]
    }

    /// All parameters: per layer, its weights (`inputs × outputs`, row-major), then its
    /// biases.
    pub fn params(&self) -> &[f32] {
        &self.params
    }

    /// All parameters, mutable (the optimizer's view).
    pub fn params_mut(&mut self) -> &mut [f32] {
        &mut self.params
    }

    /// Copies another network's parameters (same sizes) into this one.
    pub fn copy_from(&mut self, other: &Mlp) {
        debug_assert_eq!(self.sizes, other.sizes);
        self.params.copy_from_slice(&other.params);
    }

    /// The forward pass over `batch` rows of `x` (`batch × inputs`, row-major); returns the
    /// outputs (`batch × outputs`) and keeps every layer's values in `acts` for
    /// [`Mlp::backward`].
    pub fn forward<'a>(&self, x: &[f32], batch: usize, acts: &'a mut Activations) -> &'a [f32] {
        assert_eq!(
            x.len(),
            batch * self.inputs(),
            "input is not batch × inputs"
        );
        acts.batch = batch;
        acts.values.resize(self.layers.len() + 1, Vec::new());
        acts.values[0].clear();
        acts.values[0].extend_from_slice(x);
        let last = self.layers.len() - 1;
        for (i, l) in self.layers.iter().enumerate() {
            let (before, after) = acts.values.split_at_mut(i + 1);
            let input = &before[i];
            let out = &mut after[0];
            // Overwritten whole (beta 0), so the last pass's values need no clearing.
            out.resize(batch * l.outputs, 0.0);
            gemm(
                self.kernel,
                batch,
                l.inputs,
                l.outputs,
                (input, l.inputs, 1),
                (&self.params[l.weights()], l.outputs, 1),
                0.0,
                out,
            );
            // The biases in the same pass as the ReLU. Product + bias is the sgemm
            // kernel's own single addition when it started from the biases (beta 1), so
            // the result is the same to the bit; copying the biases into each row first
            // was 64 small memmoves a layer (2-3 % of an update, BENCHMARKS.md, DQN).
            let b = &self.params[l.biases()];
            let relu = i < last;
            for row in out.chunks_exact_mut(l.outputs) {
                for (v, bias) in row.iter_mut().zip(b) {
                    let sum = *v + *bias;
                    *v = if relu { sum.max(0.0) } else { sum };
                }
            }
        }
        &acts.values[self.layers.len()]
    }

    /// The gradient of a loss with respect to every parameter, written into `grad` (same
    /// layout as [`Mlp::params`]), given the loss's gradient with respect to the outputs of
    /// the last [`Mlp::forward`] (`d_out`, `batch × outputs`).
    pub fn backward(&self, acts: &mut Activations, d_out: &[f32], grad: &mut [f32]) {
        let batch = acts.batch;
        assert_eq!(d_out.len(), batch * self.outputs());
        assert_eq!(grad.len(), self.params.len());
        acts.delta.clear();
        acts.delta.extend_from_slice(d_out);
        for i in (0..self.layers.len()).rev() {
            let l = self.layers[i];
            let input = &acts.values[i];
            // dW = inputᵀ · delta: input read transposed through its strides.
            gemm(
                self.kernel,
                l.inputs,
                batch,
                l.outputs,
                (input, 1, l.inputs),
                (&acts.delta, l.outputs, 1),
                0.0,
                &mut grad[l.weights()],
            );
            let db = &mut grad[l.biases()];
            db.fill(0.0);
            for row in acts.delta.chunks_exact(l.outputs) {
                for (g, d) in db.iter_mut().zip(row) {
                    *g += d;
                }
            }
            if i == 0 {
                break;
            }
            // delta_prev = delta · Wᵀ, masked by the ReLU of the layer below.
            acts.delta_prev.clear();
            acts.delta_prev.resize(batch * l.inputs, 0.0);
            gemm(
                self.kernel,
                batch,
                l.outputs,
                l.inputs,
                (&acts.delta, l.outputs, 1),
                (&self.params[l.weights()], 1, l.outputs),
                0.0,
                &mut acts.delta_prev,
            );
            for (d, a) in acts.delta_prev.iter_mut().zip(input) {
                if *a <= 0.0 {
                    *d = 0.0;
                }
            }
            std::mem::swap(&mut acts.delta, &mut acts.delta_prev);
        }
    }

    /// The outputs for one input row (no back-propagation needed).
    pub fn predict(&self, x: &[f32], acts: &mut Activations) -> Vec<f32> {
        self.forward(x, 1, acts).to_vec()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn both_kernels_compute_the_same_products() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let (m, k, n) = (7, 5, 3);
        let a: Vec<f32> = (0..m * k).map(|_| rng.random_range(-1.0..1.0)).collect();
        let b: Vec<f32> = (0..k * n).map(|_| rng.random_range(-1.0..1.0)).collect();
        for (rsa, csa) in [(k, 1), (1, m)] {
            let mut c1 = vec![0.5; m * n];
            let mut c2 = c1.clone();
            gemm(
                Gemm::Sgemm,
                m,
                k,
                n,
                (&a, rsa, csa),
                (&b, n, 1),
                1.0,
                &mut c1,
            );
            gemm(
                Gemm::Naive,
                m,
                k,
                n,
                (&a, rsa, csa),
                (&b, n, 1),
                1.0,
                &mut c2,
            );
            for (x, y) in c1.iter().zip(&c2) {
                assert!((x - y).abs() < 1e-5, "{x} vs {y}");
            }
        }
        // By hand: [1 2; 3 4] · [5; 6] = [17; 39].
        let mut c = vec![0.0; 2];
        gemm(
            Gemm::Naive,
            2,
            2,
            1,
            (&[1.0, 2.0, 3.0, 4.0], 2, 1),
            (&[5.0, 6.0], 1, 1),
            0.0,
            &mut c,
        );
        assert_eq!(c, [17.0, 39.0]);
    }

    #[test]
    fn forward_by_hand() {
        // 2 → 2 → 1: W1 = [[1, −1], [2, 0.5]] (inputs × outputs), b1 = [0, −1],
        // W2 = [[1], [−2]], b2 = [0.5].
        let net = Mlp::from_params(
            &[2, 2, 1],
            vec![1.0, -1.0, 2.0, 0.5, 0.0, -1.0, 1.0, -2.0, 0.5],
        )
        .unwrap();
        let mut acts = Activations::default();
        // x = [1, 1]: hidden = relu([3, −1.5]) = [3, 0]; out = 3 + 0.5.
        assert_eq!(net.predict(&[1.0, 1.0], &mut acts), [3.5]);
        // x = [−1, 2]: hidden = relu([−1 + 4, 1 + 1 − 1]) = [3, 1]; out = 3 − 2 + 0.5.
        assert_eq!(net.predict(&[-1.0, 2.0], &mut acts), [1.5]);
    }

    /// Loss = ½ Σ (out − target)², whose gradient with respect to the outputs is
    /// out − target.
    fn loss(net: &Mlp, x: &[f32], t: &[f32], batch: usize) -> f64 {
        let mut acts = Activations::default();
        let out = net.forward(x, batch, &mut acts);
        out.iter()
            .zip(t)
            .map(|(o, t)| 0.5 * f64::from(o - t).powi(2))
            .sum()
    }

    #[test]
    fn gradients_match_finite_differences() {
        for kernel in [Gemm::Sgemm, Gemm::Naive] {
            let mut rng = ChaCha8Rng::seed_from_u64(7);
            let sizes = [6, 8, 7, 3];
            let net = Mlp::new(&sizes, &mut rng).unwrap().with_kernel(kernel);
            let batch = 5;
            let x: Vec<f32> = (0..batch * 6)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let t: Vec<f32> = (0..batch * 3)
                .map(|_| rng.random_range(-1.0..1.0))
                .collect();
            let mut acts = Activations::default();
            let out = net.forward(&x, batch, &mut acts).to_vec();
            let d_out: Vec<f32> = out.iter().zip(&t).map(|(o, t)| o - t).collect();
            let mut grad = vec![0.0; net.params().len()];
            net.backward(&mut acts, &d_out, &mut grad);
            let h = 1e-3f32;
            let mut worst = 0.0f64;
            for (i, &g) in grad.iter().enumerate() {
                let mut plus = net.clone();
                plus.params_mut()[i] += h;
                let mut minus = net.clone();
                minus.params_mut()[i] -= h;
                let numeric = (loss(&plus, &x, &t, batch) - loss(&minus, &x, &t, batch))
                    / (2.0 * f64::from(h));
                let analytic = f64::from(g);
                let err = (numeric - analytic).abs() / (1e-3 + numeric.abs() + analytic.abs());
                worst = worst.max(err);
            }
            // Central differences in f32; h is small enough that no ReLU kink is crossed.
            assert!(
                worst < 1e-2,
                "{kernel:?}: worst relative gradient error {worst}"
            );
        }
    }

    #[test]
    fn bad_sizes_and_lengths_are_reported() {
        assert_eq!(
            Mlp::from_params(&[3], vec![]).unwrap_err(),
            MlpError::BadSizes(vec![3])
        );
        let e = Mlp::from_params(&[2, 1], vec![0.0; 2]).unwrap_err();
        assert!(e.to_string().contains("3 parameters"), "{e}");
    }
}
