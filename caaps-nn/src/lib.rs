//! # caaps-nn
//!
//! Training infrastructure for core's [`caaps_core::Mlp`]: the batched
//! forward pass with its tape and hand-written backpropagation ([`grad`]),
//! and Adam ([`adam`]). Every gradient trainer of the workspace uses it:
//! PPO, REINFORCE, the hybrid and DAgger distillation (caaps-pg), the
//! cascade's gates (caaps-cascade) and the rover's checker selector
//! (caaps-obks). It is a crate of its own, not a module of caaps-pg,
//! because it is not policy gradient: a crate that fits a network by
//! supervised learning should not depend on PPO; and not a module of
//! caaps-core, because it brings faer, which the vocabulary crate does not
//! need.
//!
//! ```
//! use caaps_core::{Activation, Head, Mlp};
//! use caaps_core::rng::rng;
//! use caaps_nn::{Adam, AdamConfig};
//! use caaps_nn::grad::{self, MlpGrad, Tape};
//!
//! // Fit y = x0 - x1 on four points with full-batch Adam.
//! let mut net = Mlp::new(2, &[8], 1, Activation::Tanh, Head::Linear);
//! net.init_orthogonal(1.0, &mut rng(0));
//! let x = [0.0f32, 0.0, 1.0, 0.0, 0.0, 1.0, 1.0, 1.0];
//! let y = [0.0f32, 1.0, -1.0, 0.0];
//! let n = net.num_params();
//! let (mut params, mut flat) = (vec![0.0f32; n], vec![0.0f32; n]);
//! grad::read_params(&net, &mut params);
//! let (mut tape, mut g, mut adam) = (Tape::new(), MlpGrad::zeros_like(&net), Adam::new(n));
//! let cfg = AdamConfig { lr: 0.05, ..AdamConfig::default() };
//! let mse = |net: &Mlp, tape: &mut Tape| {
//!     let out = grad::forward(net, &x, 4, tape);
//!     out.iter().zip(&y).map(|(o, t)| (o - t).powi(2)).sum::<f32>() / 4.0
//! };
//! let before = mse(&net, &mut tape);
//! for _ in 0..200 {
//!     let out = grad::forward(&net, &x, 4, &mut tape).to_vec();
//!     let dout: Vec<f32> = out.iter().zip(&y).map(|(o, t)| 2.0 * (o - t) / 4.0).collect();
//!     g.zero();
//!     grad::backward(&net, &mut tape, &dout, &mut g);
//!     g.write_flat(&mut flat);
//!     adam.step(&cfg, cfg.lr, &mut params, &flat);
//!     grad::write_params(&mut net, &params);
//! }
//! assert!(mse(&net, &mut tape) < before / 10.0);
//! ```
//!
//! ## Why hand-written backpropagation over faer products
//!
//! [`grad`] runs the candidate and selector MLPs on minibatches and
//! back-propagates by hand (`dW += X^T D`, `db += sum D`, `dX = D W^T`,
//! then `* (1 - h^2)`); the three products per layer go through faer
//! 0.24's sequential `matmul`. Every gradient is checked against central
//! finite differences in the tests: the MLP alone (tanh and ReLU) here,
//! the full PPO minibatch loss (clipped surrogate, clipped value loss,
//! entropy, Gaussian and categorical heads) and the REINFORCE loss through
//! the softmax with temperature in caaps-pg. An autodiff crate was not
//! needed: the nets are small dense stacks with two heads, and the
//! backward pass is 40 lines.
//!
//! `cargo bench -p caaps-nn --bench grad` decided the product kernel:
//! faer's small-matrix `matmul` beat a hand-written register tile on the
//! candidate shapes (docs/RESULTS.md, "PPO"), so the library uses it (with
//! `Par::Seq`: results do not depend on the number of threads).

pub mod adam;
pub mod grad;

pub use adam::{Adam, AdamConfig};
pub use grad::{MlpGrad, Tape};
