//! [`SelectorFit`]: the gradient training of the learned checker selector
//! as a core [`Trainer`], run by core's [`caaps_core::Executor`] like every
//! other trainer of the workspace (observers, checkpoints and resume, the
//! stop flag, and a non-finite metric stopping the run as
//! [`caaps_core::CoreError::Diverged`]).
//!
//! One iteration is one full-batch epoch on a [`FitSet`]: forward pass,
//! softmax cross-entropy gradient, backpropagation (`caaps_nn::grad`), the
//! weight-decay term added to the weights' gradient (not the biases'), one
//! Adam step. The [`SelectorFitState`] is the flat parameters and Adam's
//! moments, so a run resumed from a checkpoint continues exactly.
//!
//! ```
//! use caaps_core::{Executor, MlpSelector};
//! use caaps_obks::config::GradientTrainConfig;
//! use caaps_obks::select::{FitSet, SelectorFit, accuracy, fit_normalizer};
//!
//! // One feature; class 1 above 0.5.
//! let x: Vec<Vec<f64>> = (0..40).map(|i| vec![i as f64 / 40.0]).collect();
//! let y: Vec<usize> = x.iter().map(|v| (v[0] > 0.5) as usize).collect();
//! let norm = fit_normalizer(&x);
//! let mut selector = MlpSelector::with_hidden(1, &[4], 2).with_norm(Some(norm.clone()));
//! let data = FitSet::new(&x, &y, 2, &norm)?;
//! let fit = SelectorFit::new(GradientTrainConfig::default(), &selector, 1);
//! let run = Executor::new(fit, 1).run(&data)?;
//! assert!(run.last_metrics.get("loss").unwrap() < 0.5);
//! run.state.apply_to(&mut selector)?;
//! assert!(accuracy(&selector, &x, &y) > 0.9);
//! # Ok::<(), caaps_obks::error::ObksError>(())
//! ```

use caaps_core::{CoreError, Metrics, Mlp, MlpSelector, RunningNorm, Trainer, rng::Rng};
use caaps_nn::grad::{self, MlpGrad, Tape};
use caaps_nn::{Adam, AdamConfig};
use serde::{Deserialize, Serialize};

use super::check_dataset;
use crate::config::GradientTrainConfig;
use crate::error::{ObksError, Result};

/// The stream of the initial weights: `derive_seed(seed, STREAM_INIT, 0)`.
use caaps_core::streams::ROVER_SELECTOR as STREAM_INIT;

/// A labelled training set for [`SelectorFit`]: the feature rows, already
/// normalised (`f32`, row-major), one label per row and, optionally, what
/// each class costs on each row ([`FitSet::with_costs`]).
#[derive(Clone, Debug, PartialEq)]
pub struct FitSet {
    inputs: Vec<f32>,
    dim: usize,
    labels: Vec<usize>,
    classes: usize,
    /// `rows x classes`, row-major: with them the fit minimises the
    /// expected cost of its pick instead of the labels' cross-entropy.
    costs: Option<Vec<f32>>,
}

impl FitSet {
    /// Rows `x` normalised by `norm`, labels `y` (each below `classes`).
    /// Every row must have the normaliser's width and finite entries.
    pub fn new(x: &[Vec<f64>], y: &[usize], classes: usize, norm: &RunningNorm) -> Result<Self> {
        let dim = check_dataset(x, y, classes)?;
        if norm.mean.len() != dim {
            return Err(ObksError::InvalidDataset(format!(
                "rows have {dim} features, the normaliser {}",
                norm.mean.len()
            )));
        }
        let mut inputs = vec![0.0f32; x.len() * dim];
        for (row, out) in x.iter().zip(inputs.chunks_exact_mut(dim)) {
            norm.apply(row, out);
        }
        Ok(FitSet {
            inputs,
            dim,
            labels: y.to_vec(),
            classes,
            costs: None,
        })
    }

    /// The set with a cost per row and class (`costs[i][k]`: what picking
    /// class `k` costs on row `i`, finite and at least 0): the fit then
    /// minimises the mean over rows of the softmax-weighted cost, the
    /// expected cost of a pick drawn from the selector's softmax, rather
    /// than the cross-entropy of the labels. The labels stay what the
    /// `accuracy` metric is measured against.
    pub fn with_costs(mut self, costs: &[Vec<f64>]) -> Result<Self> {
        if costs.len() != self.rows() {
            return Err(ObksError::InvalidDataset(format!(
                "{} cost rows for {} feature rows",
                costs.len(),
                self.rows()
            )));
        }
        let mut flat = Vec::with_capacity(self.rows() * self.classes);
        for (i, row) in costs.iter().enumerate() {
            if row.len() != self.classes {
                return Err(ObksError::InvalidDataset(format!(
                    "cost row {i} has {} entries for {} classes",
                    row.len(),
                    self.classes
                )));
            }
            if let Some(v) = row.iter().find(|v| !(v.is_finite() && **v >= 0.0)) {
                return Err(ObksError::InvalidDataset(format!(
                    "cost row {i} has {v}: costs are finite and at least 0"
                )));
            }
            flat.extend(row.iter().map(|&v| v as f32));
        }
        self.costs = Some(flat);
        Ok(self)
    }

    /// Number of rows.
    pub fn rows(&self) -> usize {
        self.labels.len()
    }
    /// Features per row.
    pub fn dim(&self) -> usize {
        self.dim
    }
    /// Number of classes (the selector's candidates).
    pub fn classes(&self) -> usize {
        self.classes
    }
    /// The normalised rows (`rows x dim`, row-major).
    pub fn inputs(&self) -> &[f32] {
        &self.inputs
    }
    /// The labels.
    pub fn labels(&self) -> &[usize] {
        &self.labels
    }
    /// The costs per row and class (`rows x classes`, row-major), if set.
    pub fn costs(&self) -> Option<&[f32]> {
        self.costs.as_deref()
    }
}

/// What a [`SelectorFit`] run carries from epoch to epoch (and what its
/// checkpoints hold).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SelectorFitState {
    /// The selector's weights and biases (order of
    /// [`caaps_core::Mlp::params_flat`]).
    pub params: Vec<f32>,
    /// Adam's moments and step count.
    pub adam: Adam,
}

impl SelectorFitState {
    /// Writes the trained parameters into `selector` (of the shape the
    /// trainer was built for).
    pub fn apply_to(&self, selector: &mut MlpSelector) -> Result<()> {
        let n = selector.num_params();
        if self.params.len() != n {
            return Err(CoreError::Dimension {
                what: "selector-fit parameters".into(),
                expected: n,
                got: self.params.len(),
            }
            .into());
        }
        grad::write_params(selector.net_mut(), &self.params);
        Ok(())
    }
}

/// Full-batch softmax cross-entropy training of an [`MlpSelector`] with Adam
/// (trainer name `"selector-fit"`, one epoch per iteration,
/// [`GradientTrainConfig::epochs`] of them); on a [`FitSet`] with costs,
/// the expected cost under the softmax instead (`sum_k p_k c_k` per row,
/// whose gradient in score `j` is `p_j (c_j - sum_k p_k c_k)`). Metrics per
/// epoch, both of the parameters the epoch starts from: `loss` (the mean
/// cross-entropy or expected cost, without the weight penalty) and
/// `accuracy` (the fraction of rows whose highest score, ties to the lower
/// index, is the label).
///
/// The initial weights are normal with standard deviation `1 / sqrt(fan_in)`,
/// biases zero ([`caaps_core::Mlp::init_normal`]), drawn from the trainer's
/// own `seed` (`derive_seed(seed, 0x5E1, 0)`) rather than from the
/// executor's generator: the stream the selector has always been trained
/// from, so trained selectors stay the same.
#[derive(Clone, Debug)]
pub struct SelectorFit {
    cfg: GradientTrainConfig,
    seed: u64,
    /// The network the epochs run: the template's shape and normaliser,
    /// the state's parameters written in before each epoch.
    net: Mlp,
    /// Which flat entries are weights (decayed) rather than biases.
    is_weight: Vec<bool>,
    adam: AdamConfig,
    tape: Tape,
    grad: MlpGrad,
    flat: Vec<f32>,
    dout: Vec<f32>,
}

impl SelectorFit {
    /// A trainer of selectors shaped like `template` (its weights are not
    /// used), initial weights drawn from `seed`.
    pub fn new(cfg: GradientTrainConfig, template: &MlpSelector, seed: u64) -> Self {
        let net = template.net().clone();
        let np = net.num_params();
        let mut is_weight = Vec::with_capacity(np);
        for l in net.layers() {
            is_weight.extend(std::iter::repeat_n(true, l.w.len()));
            is_weight.extend(std::iter::repeat_n(false, l.b.len()));
        }
        let adam = AdamConfig {
            lr: cfg.lr,
            ..AdamConfig::default()
        };
        SelectorFit {
            cfg,
            seed,
            grad: MlpGrad::zeros_like(&net),
            flat: vec![0.0; np],
            net,
            is_weight,
            adam,
            tape: Tape::new(),
            dout: Vec::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> &GradientTrainConfig {
        &self.cfg
    }

    /// Whether `data` and `state` fit the network.
    fn check(&self, data: &FitSet, state: Option<&SelectorFitState>) -> caaps_core::Result<()> {
        let dim = CoreError::check_dim;
        dim("selector-fit features", self.net.obs_dim(), data.dim())?;
        dim("selector-fit classes", self.net.out_dim(), data.classes())?;
        if let Some(s) = state {
            dim("selector-fit parameters", self.flat.len(), s.params.len())?;
            dim("selector-fit Adam moments", self.flat.len(), s.adam.m.len())?;
            dim("selector-fit Adam moments", self.flat.len(), s.adam.v.len())?;
        }
        Ok(())
    }
}

impl Trainer for SelectorFit {
    type Problem = FitSet;
    type State = SelectorFitState;
    type Error = caaps_core::CoreError;

    fn name(&self) -> &'static str {
        "selector-fit"
    }

    /// The configuration (less `epochs`, which may be raised to extend a
    /// finished run: Adam has no schedule), the network's shape and the
    /// initial-weight seed.
    fn settings(&self) -> serde_json::Value {
        let cfg = GradientTrainConfig {
            epochs: 0,
            ..self.cfg.clone()
        };
        serde_json::json!({
            "config": cfg,
            "obs_dim": self.net.obs_dim(),
            "hidden": self.net.hidden(),
            "out_dim": self.net.out_dim(),
            "init_seed": self.seed,
        })
    }

    fn max_iters(&self) -> usize {
        self.cfg.epochs
    }

    fn init(&mut self, data: &FitSet, _rng: &mut Rng) -> caaps_core::Result<SelectorFitState> {
        self.check(data, None)?;
        let mut net = self.net.clone();
        net.init_normal(&mut caaps_core::rng::rng(caaps_core::derive_seed(
            self.seed,
            STREAM_INIT,
            0,
        )));
        let mut params = vec![0.0f32; net.num_params()];
        grad::read_params(&net, &mut params);
        Ok(SelectorFitState {
            adam: Adam::new(params.len()),
            params,
        })
    }

    fn next_iter(
        &mut self,
        data: &FitSet,
        state: &mut SelectorFitState,
        _rng: &mut Rng,
    ) -> caaps_core::Result<Metrics> {
        self.check(data, Some(&*state))?;
        let k = data.classes();
        let rows = data.rows();
        grad::write_params(&mut self.net, &state.params);
        self.dout.resize(rows * k, 0.0);
        let out = grad::forward(&self.net, data.inputs(), rows, &mut self.tape);
        let (mut loss, mut correct) = (0.0f64, 0usize);
        for (i, ((o, d), &label)) in out
            .chunks_exact(k)
            .zip(self.dout.chunks_exact_mut(k))
            .zip(data.labels())
            .enumerate()
        {
            let m = o.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            let z: f32 = o.iter().map(|v| (v - m).exp()).sum();
            if let Some(costs) = data.costs() {
                let c = &costs[i * k..(i + 1) * k];
                for (dj, oj) in d.iter_mut().zip(o) {
                    *dj = (oj - m).exp() / z;
                }
                let expected: f32 = d.iter().zip(c).map(|(p, c)| p * c).sum();
                for (dj, cj) in d.iter_mut().zip(c) {
                    *dj *= (cj - expected) / rows as f32;
                }
                loss += f64::from(expected);
            } else {
                for (j, (dj, oj)) in d.iter_mut().zip(o).enumerate() {
                    let p = (oj - m).exp() / z;
                    *dj = (p - (j == label) as u8 as f32) / rows as f32;
                }
                // -log softmax(o)[label], from the same shifted sum.
                loss += f64::from(z).ln() + f64::from(m) - f64::from(o[label]);
            }
            let mut best = 0;
            for (j, v) in o.iter().enumerate() {
                if *v > o[best] {
                    best = j;
                }
            }
            correct += (best == label) as usize;
        }
        self.grad.zero();
        grad::backward(&self.net, &mut self.tape, &self.dout, &mut self.grad);
        self.grad.write_flat(&mut self.flat);
        for ((f, p), w) in self.flat.iter_mut().zip(&state.params).zip(&self.is_weight) {
            if *w {
                *f += self.cfg.weight_decay as f32 * p;
            }
        }
        state
            .adam
            .step(&self.adam, self.cfg.lr, &mut state.params, &self.flat);
        Ok(Metrics::new()
            .with("loss", loss / rows as f64)
            .with("accuracy", correct as f64 / rows as f64))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use caaps_core::Executor;
    use caaps_core::trainer::read_checkpoint;

    /// A noisy two-feature split.
    fn data(n: usize) -> (Vec<Vec<f64>>, Vec<usize>) {
        let mut x = Vec::new();
        let mut y = Vec::new();
        for i in 0..n {
            let a = i as f64 / n as f64;
            let b = ((i * 7919) % 97) as f64 / 97.0;
            x.push(vec![3.0 * a - 1.0, 10.0 * b]);
            y.push((a + 0.2 * b > 0.55) as usize);
        }
        (x, y)
    }

    /// The hand loop `train_selector` ran before the trainer existed, kept
    /// verbatim as the reference the trainer must match bit for bit.
    fn reference_loop(
        x: &[Vec<f64>],
        y: &[usize],
        hidden: &[usize],
        g: &GradientTrainConfig,
        seed: u64,
    ) -> MlpSelector {
        let k = 2;
        let d = x[0].len();
        let norm = super::super::fit_normalizer(x);
        let mut sel = MlpSelector::with_hidden(d, hidden, k).with_norm(Some(norm.clone()));
        let net = sel.net_mut();
        net.init_normal(&mut caaps_core::rng::rng(caaps_core::derive_seed(
            seed,
            STREAM_INIT,
            0,
        )));
        let rows = x.len();
        let mut xn = vec![0.0f32; rows * d];
        for (row, out) in x.iter().zip(xn.chunks_exact_mut(d)) {
            norm.apply(row, out);
        }
        let np = net.num_params();
        let mut params = vec![0.0f32; np];
        grad::read_params(net, &mut params);
        let mut is_w = Vec::with_capacity(np);
        for l in net.layers() {
            is_w.extend(std::iter::repeat_n(true, l.w.len()));
            is_w.extend(std::iter::repeat_n(false, l.b.len()));
        }
        let mut adam = Adam::new(np);
        let acfg = AdamConfig {
            lr: g.lr,
            ..AdamConfig::default()
        };
        let mut tape = Tape::new();
        let mut gr = MlpGrad::zeros_like(net);
        let mut flat = vec![0.0f32; np];
        let mut dout = vec![0.0f32; rows * k];
        for _ in 0..g.epochs {
            let out = grad::forward(net, &xn, rows, &mut tape);
            for ((o, d), &label) in out.chunks_exact(k).zip(dout.chunks_exact_mut(k)).zip(y) {
                let m = o.iter().copied().fold(f32::NEG_INFINITY, f32::max);
                let z: f32 = o.iter().map(|v| (v - m).exp()).sum();
                for (j, (dj, oj)) in d.iter_mut().zip(o).enumerate() {
                    let p = (oj - m).exp() / z;
                    *dj = (p - (j == label) as u8 as f32) / rows as f32;
                }
            }
            gr.zero();
            grad::backward(net, &mut tape, &dout, &mut gr);
            gr.write_flat(&mut flat);
            for ((f, p), w) in flat.iter_mut().zip(&params).zip(&is_w) {
                if *w {
                    *f += g.weight_decay as f32 * p;
                }
            }
            adam.step(&acfg, g.lr, &mut params, &flat);
            grad::write_params(net, &params);
        }
        sel
    }

    fn setup(
        x: &[Vec<f64>],
        y: &[usize],
        hidden: &[usize],
        g: &GradientTrainConfig,
        seed: u64,
    ) -> (MlpSelector, SelectorFit, FitSet) {
        let norm = super::super::fit_normalizer(x);
        let sel = MlpSelector::with_hidden(x[0].len(), hidden, 2).with_norm(Some(norm.clone()));
        let data = FitSet::new(x, y, 2, &norm).unwrap();
        let fit = SelectorFit::new(g.clone(), &sel, seed);
        (sel, fit, data)
    }

    #[test]
    fn the_trainer_matches_the_hand_loop_bit_for_bit() {
        let (x, y) = data(60);
        for (hidden, g, seed) in [
            (vec![8], GradientTrainConfig::default(), 3),
            (
                vec![5, 3],
                GradientTrainConfig {
                    epochs: 50,
                    lr: 0.1,
                    weight_decay: 0.05,
                },
                11,
            ),
            (vec![], GradientTrainConfig::default(), 0),
        ] {
            let want = reference_loop(&x, &y, &hidden, &g, seed);
            let (mut sel, fit, data) = setup(&x, &y, &hidden, &g, seed);
            let run = Executor::new(fit, seed).run(&data).unwrap();
            assert_eq!(run.iters, g.epochs);
            run.state.apply_to(&mut sel).unwrap();
            let bits = |s: &MlpSelector| -> Vec<u64> {
                s.params_flat().iter().map(|v| v.to_bits()).collect()
            };
            assert_eq!(bits(&sel), bits(&want), "{hidden:?}");
            assert_eq!(sel, want);
        }
    }

    #[test]
    fn it_reports_loss_and_accuracy_and_learns() {
        let (x, y) = data(60);
        let (_, fit, data) = setup(&x, &y, &[8], &GradientTrainConfig::default(), 1);
        let first = Executor::new(fit.clone(), 1)
            .max_iters(1)
            .run(&data)
            .unwrap()
            .last_metrics;
        let last = Executor::new(fit, 1).run(&data).unwrap().last_metrics;
        let (l0, l1) = (first.get("loss").unwrap(), last.get("loss").unwrap());
        assert!(l0 > 0.3 && l1 < 0.5 * l0, "loss {l0} -> {l1}");
        assert!(last.get("accuracy").unwrap() > 0.9, "{last:?}");
    }

    #[test]
    fn a_resumed_run_continues_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let ck = dir.path().join("fit.json");
        let (x, y) = data(40);
        let g = GradientTrainConfig {
            epochs: 30,
            ..GradientTrainConfig::default()
        };
        let (_, fit, data) = setup(&x, &y, &[6], &g, 4);
        let full = Executor::new(fit.clone(), 4).run(&data).unwrap().state;
        let half = Executor::new(fit.clone(), 4)
            .max_iters(12)
            .checkpoint(&ck, 5)
            .run(&data)
            .unwrap();
        assert_eq!(half.iters, 12);
        let (next, saved): (usize, SelectorFitState) = read_checkpoint(&ck).unwrap();
        assert_eq!((next, saved.adam.t), (12, 12));
        let rest = Executor::new(fit, 4).checkpoint(&ck, 5).run(&data).unwrap();
        assert_eq!(rest.iters, 30);
        assert_eq!(rest.state, full);
        // Another configuration refuses the checkpoint.
        let (_, other, _) = setup(
            &x,
            &y,
            &[6],
            &GradientTrainConfig {
                lr: 0.5,
                ..g.clone()
            },
            4,
        );
        assert!(
            Executor::new(other, 4)
                .checkpoint(&ck, 5)
                .run(&data)
                .is_err()
        );
    }

    #[test]
    fn a_diverging_fit_stops_with_diverged() {
        let (x, y) = data(40);
        let g = GradientTrainConfig {
            epochs: 20,
            lr: 1e38,
            weight_decay: 0.0,
        };
        let (_, fit, data) = setup(&x, &y, &[8], &g, 2);
        let e = Executor::new(fit, 2).run(&data).unwrap_err();
        assert!(
            matches!(e, CoreError::Diverged { ref trainer, ref metric, .. }
                if trainer == "selector-fit" && metric == "loss"),
            "{e}"
        );
    }

    #[test]
    fn mismatched_data_is_an_error_not_a_panic() {
        let (x, y) = data(10);
        let (_, mut fit, _) = setup(&x, &y, &[4], &GradientTrainConfig::default(), 0);
        let narrow: Vec<Vec<f64>> = x.iter().map(|r| vec![r[0]]).collect();
        let other = FitSet::new(&narrow, &y, 2, &super::super::fit_normalizer(&narrow)).unwrap();
        let mut r = caaps_core::rng::rng(0);
        assert!(matches!(
            fit.init(&other, &mut r),
            Err(CoreError::Dimension { .. })
        ));
        assert!(matches!(
            FitSet::new(&x, &y, 2, &super::super::fit_normalizer(&narrow)),
            Err(ObksError::InvalidDataset(_))
        ));
    }
}
