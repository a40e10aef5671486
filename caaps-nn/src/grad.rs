//! Batched forward and backward passes of [`Mlp`]s, for training.
//!
//! Core's [`Mlp::forward`] evaluates one observation at a time (the hot path
//! of rollouts). Training needs the same network on a minibatch of rows and
//! the gradient of a loss with respect to every weight and bias. This module
//! does both with hand-written backpropagation over row-major batches:
//!
//! * forward, per layer: `Y = X W + b`, then the activation (the last layer
//!   is linear), where `X` is `rows x fan_in` and `W` is core's input-major
//!   `fan_in x fan_out` matrix;
//! * backward, given `dL/dY` of the output: `dW += X^T D`, `db += sum_r D_r`,
//!   `dX = D W^T`, then `D = dX * f'(X)` with `f'(h) = 1 - h^2` for tanh and
//!   `[h > 0]` for ReLU.
//!
//! All three products go through one kernel, [`gemm_acc`] (`C += A B`,
//! faer 0.24's sequential `matmul`). The `tanh` of the forward pass is
//! core's [`caaps_core::math::fast_tanh`], the same function the policies
//! use at run time, so training sees the network that is deployed.
//!
//! Why hand-written backpropagation over faer products: see the crate
//! docs; the benchmark that chose faer (`benches/grad.rs`) is in
//! docs/RESULTS.md, "PPO".

use caaps_core::math::fast_tanh;
use caaps_core::{Activation, Layer, Mlp};
use faer::linalg::matmul::matmul;
use faer::{Accum, MatMut, MatRef, Par};

/// `C += A B` for row-major `C` (`np x n`) and `B` (`nq x n`), where `A`
/// (`np x nq`) is the row-major slice `a` or, with `a_transposed`, the
/// transpose of the row-major `nq x np` slice `a`.
///
/// One kernel computes `X W` (`A = X`), `X^T D` (`A = X^T`, transposed)
/// and `D W^T` (with `W^T` materialised). It is faer's sequential
/// `matmul` (chosen by benchmark, see the crate docs), so the result does not
/// depend on the number of threads.
///
/// # Examples
///
/// ```
/// use caaps_nn::grad::gemm_acc;
///
/// // C (2 x 2) += A (2 x 3) B (3 x 2)
/// let a = [1.0f32, 2.0, 3.0, 4.0, 5.0, 6.0];
/// let b = [1.0f32, 0.0, 0.0, 1.0, 1.0, 1.0];
/// let mut c = [10.0f32; 4];
/// gemm_acc(&mut c, &a, false, 2, 3, &b, 2);
/// assert_eq!(c, [14.0, 15.0, 20.0, 21.0]); // 10 + A B: it accumulates
///
/// // The same A given as its transpose (a row-major 3 x 2 slice).
/// let a_t = [1.0f32, 4.0, 2.0, 5.0, 3.0, 6.0];
/// let mut d = [0.0f32; 4];
/// gemm_acc(&mut d, &a_t, true, 2, 3, &b, 2);
/// assert_eq!(d, [4.0, 5.0, 10.0, 11.0]);
/// ```
///
/// # Panics
///
/// If a slice does not match the shapes (`c.len() != np * n`,
/// `a.len() != np * nq` or `b.len() != nq * n`).
pub fn gemm_acc(
    c: &mut [f32],
    a: &[f32],
    a_transposed: bool,
    np: usize,
    nq: usize,
    b: &[f32],
    n: usize,
) {
    let lhs = if a_transposed {
        MatRef::from_row_major_slice(a, nq, np).transpose()
    } else {
        MatRef::from_row_major_slice(a, np, nq)
    };
    let rhs = MatRef::from_row_major_slice(b, nq, n);
    let dst = MatMut::from_row_major_slice_mut(c, np, n);
    matmul(dst, Accum::Add, lhs, rhs, 1.0f32, Par::Seq);
}

/// Gradients of an [`Mlp`]'s weights and biases, shaped like its layers.
///
/// # Examples
///
/// The gradient of `L = sum of the outputs` of a linear network
/// `y = x W + b` over two rows is the sum of the rows for `W` and the
/// number of rows for `b`:
///
/// ```
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_nn::grad::{self, MlpGrad, Tape};
///
/// let net = Mlp::new(2, &[], 1, Activation::Tanh, Head::Linear);
/// let mut g = MlpGrad::zeros_like(&net);
/// assert_eq!(g.num_params(), net.num_params()); // 2 weights + 1 bias
///
/// let mut tape = Tape::new();
/// grad::forward(&net, &[1.0, 2.0, 3.0, 4.0], 2, &mut tape);
/// grad::backward(&net, &mut tape, &[1.0, 1.0], &mut g);
/// let mut flat = vec![0.0f32; g.num_params()];
/// g.write_flat(&mut flat);
/// assert_eq!(flat, [4.0, 6.0, 2.0]); // dL/dW = x_0 + x_1, dL/db = 2
///
/// // `backward` adds: zero the gradient between minibatches.
/// g.zero();
/// g.write_flat(&mut flat);
/// assert_eq!(flat, [0.0; 3]);
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct MlpGrad {
    /// One entry per layer, `w` input-major like [`Layer::w`].
    pub layers: Vec<Layer>,
}

impl MlpGrad {
    /// Zero gradients for `mlp` (see the type's example).
    pub fn zeros_like(mlp: &Mlp) -> Self {
        MlpGrad {
            layers: mlp
                .layers()
                .iter()
                .map(|l| Layer::zeros(l.fan_in, l.fan_out))
                .collect(),
        }
    }

    /// Sets every entry to zero (see the type's example).
    pub fn zero(&mut self) {
        for l in &mut self.layers {
            l.w.iter_mut().for_each(|x| *x = 0.0);
            l.b.iter_mut().for_each(|x| *x = 0.0);
        }
    }

    /// Number of entries (equal to [`Mlp::num_params`]; see the type's
    /// example).
    pub fn num_params(&self) -> usize {
        self.layers.iter().map(Layer::num_params).sum()
    }

    /// Writes the entries into `out` in the order of [`Mlp::params_flat`]
    /// (per layer: weights input-major, then biases); see the type's
    /// example.
    ///
    /// # Panics
    ///
    /// If `out` has fewer than [`MlpGrad::num_params`] entries.
    pub fn write_flat(&self, out: &mut [f32]) {
        let mut k = 0;
        for l in &self.layers {
            for v in l.w.iter().chain(&l.b) {
                out[k] = *v;
                k += 1;
            }
        }
    }
}

/// Copies the weights and biases of `mlp` into `out` (order of
/// [`Mlp::params_flat`], in `f32`).
///
/// # Examples
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_nn::grad;
///
/// let mut net = Mlp::new(3, &[4], 2, Activation::Tanh, Head::Linear);
/// net.init_normal(&mut rng(1));
/// let mut p = vec![0.0f32; net.num_params()];
/// grad::read_params(&net, &mut p);
/// let wide: Vec<f64> = p.iter().map(|x| *x as f64).collect();
/// assert_eq!(wide, net.params_flat()); // the same order as core's view
///
/// // A step on the flat vector, written back.
/// p.iter_mut().for_each(|x| *x = 0.5 * *x);
/// grad::write_params(&mut net, &p);
/// assert_eq!(net.layers()[0].w[0], p[0]);
/// ```
///
/// # Panics
///
/// If `out` has fewer than [`Mlp::num_params`] entries.
pub fn read_params(mlp: &Mlp, out: &mut [f32]) {
    let mut k = 0;
    for l in mlp.layers() {
        for v in l.w.iter().chain(&l.b) {
            out[k] = *v;
            k += 1;
        }
    }
}

/// Sets the weights and biases of `mlp` from `p` (order of
/// [`Mlp::params_flat`]); the inverse of [`read_params`], whose example
/// shows both.
///
/// # Panics
///
/// If `p` has fewer than [`Mlp::num_params`] entries.
pub fn write_params(mlp: &mut Mlp, p: &[f32]) {
    let mut k = 0;
    for l in mlp.layers_mut() {
        for v in l.w.iter_mut().chain(l.b.iter_mut()) {
            *v = p[k];
            k += 1;
        }
    }
}

/// The activations of a batch forward pass, kept for the backward pass,
/// and the scratch the backward pass needs. Reuse one per network: it
/// grows to the largest batch and then allocates nothing.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_nn::grad::{self, Tape};
///
/// let net = Mlp::new(2, &[3], 4, Activation::Tanh, Head::Linear);
/// let mut tape = Tape::new();
/// assert_eq!((tape.rows(), tape.output().len()), (0, 0));
/// grad::forward(&net, &[0.0; 5 * 2], 5, &mut tape);
/// // the last batch's outputs stay on the tape for `backward`
/// assert_eq!((tape.rows(), tape.output().len()), (5, 5 * 4));
/// ```
#[derive(Clone, Debug, Default)]
pub struct Tape {
    rows: usize,
    /// `acts[0]` is the input, `acts[k]` the output of layer `k - 1`.
    acts: Vec<Vec<f32>>,
    delta: Vec<f32>,
    delta_in: Vec<f32>,
    wt: Vec<f32>,
}

impl Tape {
    /// An empty tape (see the type's example).
    pub fn new() -> Self {
        Self::default()
    }

    /// Rows of the last forward pass (see the type's example).
    pub fn rows(&self) -> usize {
        self.rows
    }

    /// The output of the last forward pass (`rows x out_dim`; see the
    /// type's example).
    pub fn output(&self) -> &[f32] {
        self.acts.last().map(Vec::as_slice).unwrap_or(&[])
    }
}

fn resize(v: &mut Vec<f32>, n: usize) {
    if v.len() != n {
        v.resize(n, 0.0);
    }
}

/// Forward pass of `mlp` on `rows` already normalised inputs `x`
/// (`rows x obs_dim`, row-major); returns the outputs (`rows x out_dim`)
/// and keeps the activations in `tape` for [`backward`].
///
/// # Examples
///
/// A batch gives, row by row, what core's one-observation
/// [`Mlp::forward_f32`] gives (the same `tanh`):
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, ForwardBuf, Head, Mlp};
/// use caaps_nn::grad::{self, Tape};
///
/// let mut net = Mlp::new(3, &[8, 8], 2, Activation::Tanh, Head::Linear);
/// net.init_normal(&mut rng(0));
/// let x = [0.1f32, -0.4, 0.9, 1.0, 0.0, -1.0];
/// let mut tape = Tape::new();
/// let y = grad::forward(&net, &x, 2, &mut tape).to_vec();
/// assert_eq!(y.len(), 2 * 2);
/// let mut out = [0.0f32; 2];
/// for (row, want) in x.chunks(3).zip(y.chunks(2)) {
///     net.forward_f32(row, &mut ForwardBuf::default(), &mut out);
///     assert!(out.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-5));
/// }
/// ```
///
/// # Panics
///
/// If `x.len() != rows * mlp.obs_dim()`.
pub fn forward<'t>(mlp: &Mlp, x: &[f32], rows: usize, tape: &'t mut Tape) -> &'t [f32] {
    let layers = mlp.layers();
    let n = layers.len();
    assert_eq!(x.len(), rows * mlp.obs_dim(), "input is not rows x obs_dim");
    tape.rows = rows;
    tape.acts.resize_with(n + 1, Vec::new);
    resize(&mut tape.acts[0], x.len());
    tape.acts[0].copy_from_slice(x);
    for (k, l) in layers.iter().enumerate() {
        let (done, rest) = tape.acts.split_at_mut(k + 1);
        let input = &done[k];
        let y = &mut rest[0];
        resize(y, rows * l.fan_out);
        for row in y.chunks_exact_mut(l.fan_out) {
            row.copy_from_slice(&l.b);
        }
        gemm_acc(y, input, false, rows, l.fan_in, &l.w, l.fan_out);
        if k + 1 < n {
            match mlp.activation() {
                Activation::Tanh => y.iter_mut().for_each(|v| *v = fast_tanh(*v)),
                Activation::Relu => y.iter_mut().for_each(|v| *v = v.max(0.0)),
            }
        }
    }
    tape.output()
}

/// Backward pass: given `dout = dL/d(output)` of the last [`forward`] on
/// `tape` (same network, `rows x out_dim`), **adds** `dL/dW` and `dL/db`
/// to `grad`.
///
/// # Examples
///
/// The gradient agrees with a finite difference of the loss
/// `L = sum_r y_r` of a tanh network:
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_nn::grad::{self, MlpGrad, Tape};
///
/// let mut net = Mlp::new(2, &[4], 1, Activation::Tanh, Head::Linear);
/// net.init_normal(&mut rng(3));
/// let x = [0.5f32, -0.2, 0.1, 0.8, -0.7, 0.3];
/// let loss = |net: &Mlp| grad::forward(net, &x, 3, &mut Tape::new()).iter().sum::<f32>();
///
/// let mut tape = Tape::new();
/// grad::forward(&net, &x, 3, &mut tape);
/// let mut g = MlpGrad::zeros_like(&net);
/// grad::backward(&net, &mut tape, &[1.0; 3], &mut g);
/// let mut flat = vec![0.0f32; g.num_params()];
/// g.write_flat(&mut flat);
///
/// // dL/dw for the first weight, by central differences
/// let mut p = vec![0.0f32; net.num_params()];
/// grad::read_params(&net, &mut p);
/// let eps = 1e-2;
/// let mut shifted = net.clone();
/// p[0] += eps;
/// grad::write_params(&mut shifted, &p);
/// let up = loss(&shifted);
/// p[0] -= 2.0 * eps;
/// grad::write_params(&mut shifted, &p);
/// let down = loss(&shifted);
/// assert!(((up - down) / (2.0 * eps) - flat[0]).abs() < 1e-2);
/// ```
///
/// # Panics
///
/// If `dout.len()` is not `rows * mlp.out_dim()` of the last forward
/// pass, or `grad` is not shaped like `mlp` ([`MlpGrad::zeros_like`]).
pub fn backward(mlp: &Mlp, tape: &mut Tape, dout: &[f32], grad: &mut MlpGrad) {
    let layers = mlp.layers();
    let rows = tape.rows;
    assert_eq!(
        dout.len(),
        rows * mlp.out_dim(),
        "dout is not rows x out_dim"
    );
    let Tape {
        acts,
        delta,
        delta_in,
        wt,
        ..
    } = tape;
    resize(delta, dout.len());
    delta.copy_from_slice(dout);
    for k in (0..layers.len()).rev() {
        let l = &layers[k];
        let g = &mut grad.layers[k];
        let input = &acts[k];
        for row in delta.chunks_exact(l.fan_out) {
            for (gb, d) in g.b.iter_mut().zip(row) {
                *gb += d;
            }
        }
        gemm_acc(&mut g.w, input, true, l.fan_in, rows, delta, l.fan_out);
        if k == 0 {
            break;
        }
        // W^T, fan_out x fan_in, so that D W^T is again C += A B.
        resize(wt, l.fan_in * l.fan_out);
        for i in 0..l.fan_in {
            for o in 0..l.fan_out {
                wt[o * l.fan_in + i] = l.w[i * l.fan_out + o];
            }
        }
        resize(delta_in, rows * l.fan_in);
        delta_in.iter_mut().for_each(|v| *v = 0.0);
        gemm_acc(delta_in, delta, false, rows, l.fan_out, wt, l.fan_in);
        match mlp.activation() {
            Activation::Tanh => {
                for (d, h) in delta_in.iter_mut().zip(input) {
                    *d *= 1.0 - h * h;
                }
            }
            Activation::Relu => {
                for (d, h) in delta_in.iter_mut().zip(input) {
                    if *h <= 0.0 {
                        *d = 0.0;
                    }
                }
            }
        }
        std::mem::swap(delta, delta_in);
    }
}

/// Euclidean norm of `g` (accumulated in `f64`).
///
/// # Examples
///
/// ```
/// assert_eq!(caaps_nn::grad::l2_norm(&[3.0, 4.0]), 5.0);
/// ```
pub fn l2_norm(g: &[f32]) -> f64 {
    g.iter()
        .map(|x| (*x as f64) * (*x as f64))
        .sum::<f64>()
        .sqrt()
}

/// Scales `g` so that its norm is at most `max_norm` (PyTorch's
/// `clip_grad_norm_`: factor `max_norm / (norm + 1e-6)` when the norm
/// exceeds it). Returns the norm before clipping.
///
/// # Examples
///
/// ```
/// use caaps_nn::grad::{clip_grad_norm, l2_norm};
///
/// let mut g = [3.0f32, 4.0];
/// assert_eq!(clip_grad_norm(&mut g, 0.5), 5.0); // the norm before
/// assert!((l2_norm(&g) - 0.5).abs() < 1e-6); // the norm after
/// let mut small = [0.1f32, 0.1];
/// clip_grad_norm(&mut small, 0.5);
/// assert_eq!(small, [0.1, 0.1]); // below the limit: unchanged
/// ```
pub fn clip_grad_norm(g: &mut [f32], max_norm: f64) -> f64 {
    let norm = l2_norm(g);
    if norm > max_norm {
        let s = (max_norm / (norm + 1e-6)) as f32;
        g.iter_mut().for_each(|x| *x *= s);
    }
    norm
}

#[cfg(test)]
mod tests {
    use super::*;
    use caaps_core::Head;
    use caaps_core::rng::rng;
    use rand::RngExt;

    fn naive(
        a: &[f32],
        sp: usize,
        sq: usize,
        np: usize,
        nq: usize,
        b: &[f32],
        n: usize,
    ) -> Vec<f64> {
        let mut c = vec![0.0f64; np * n];
        for p in 0..np {
            for o in 0..n {
                for q in 0..nq {
                    c[p * n + o] += a[p * sp + q * sq] as f64 * b[q * n + o] as f64;
                }
            }
        }
        c
    }

    #[test]
    fn gemm_matches_naive_on_tiles_and_tails() {
        let mut r = rng(5);
        for &(np, nq, n) in &[
            (4, 3, 16),
            (9, 5, 37),
            (1, 1, 1),
            (13, 64, 64),
            (3, 250, 2),
            (8, 7, 15),
        ] {
            for transposed in [false, true] {
                let a: Vec<f32> = (0..np * nq).map(|_| r.random::<f32>() - 0.5).collect();
                let b: Vec<f32> = (0..nq * n).map(|_| r.random::<f32>() - 0.5).collect();
                let (sp, sq) = if transposed { (1, np) } else { (nq, 1) };
                let mut c = vec![1.0f32; np * n];
                gemm_acc(&mut c, &a, transposed, np, nq, &b, n);
                let want = naive(&a, sp, sq, np, nq, &b, n);
                for (x, w) in c.iter().zip(&want) {
                    assert!(
                        (*x as f64 - 1.0 - w).abs() < 1e-4,
                        "{np}x{nq}x{n}: {x} vs {w}"
                    );
                }
            }
        }
    }

    /// Finite-difference check of the backward pass for both activations.
    #[test]
    fn backward_matches_finite_differences() {
        for act in [Activation::Tanh, Activation::Relu] {
            let mut m = Mlp::new(3, &[7, 5], 2, act, Head::Linear);
            m.init_normal(&mut rng(11));
            for l in m.layers_mut() {
                l.b.iter_mut()
                    .enumerate()
                    .for_each(|(i, b)| *b = 0.1 * i as f32 - 0.2);
            }
            let rows = 6;
            let mut r = rng(12);
            let x: Vec<f32> = (0..rows * 3)
                .map(|_| 2.0 * r.random::<f32>() - 1.0)
                .collect();
            let c: Vec<f32> = (0..rows * 2).map(|_| r.random::<f32>() - 0.5).collect();
            let loss = |m: &Mlp| -> f64 {
                let mut t = Tape::new();
                let y = forward(m, &x, rows, &mut t);
                y.iter()
                    .zip(&c)
                    .map(|(a, b)| (*a as f64) * (*b as f64))
                    .sum()
            };
            let mut tape = Tape::new();
            forward(&m, &x, rows, &mut tape);
            let mut g = MlpGrad::zeros_like(&m);
            backward(&m, &mut tape, &c, &mut g);
            let mut flat_g = vec![0.0; g.num_params()];
            g.write_flat(&mut flat_g);
            let mut p = vec![0.0; m.num_params()];
            read_params(&m, &mut p);
            let eps = 1e-2f32;
            let mut worst = 0.0f64;
            for k in 0..p.len() {
                let mut mp = m.clone();
                let mut q = p.clone();
                q[k] += eps;
                write_params(&mut mp, &q);
                let lp = loss(&mp);
                q[k] -= 2.0 * eps;
                write_params(&mut mp, &q);
                let lm = loss(&mp);
                let fd = (lp - lm) / (2.0 * eps as f64);
                worst = worst.max((fd - flat_g[k] as f64).abs() / (1.0 + fd.abs()));
            }
            // ReLU kinks are not crossed at this eps for these inputs; tanh
            // is smooth. f32 forward noise / eps bounds the error at ~1e-4.
            assert!(worst < 2e-3, "{act:?}: worst relative error {worst}");
        }
    }

    #[test]
    fn clipping_scales_to_max_norm() {
        let mut g = vec![3.0f32, 4.0];
        let n = clip_grad_norm(&mut g, 0.5);
        assert!((n - 5.0).abs() < 1e-9);
        assert!((l2_norm(&g) - 0.5).abs() < 1e-6);
        let mut h = vec![0.1f32, 0.1];
        clip_grad_norm(&mut h, 0.5);
        assert_eq!(h, vec![0.1, 0.1]);
    }
}
