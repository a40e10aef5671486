//! Selectors: networks that score the candidates from the observation.
//!
//! The thesis selector is `obs -> Linear(4K) -> tanh -> Linear(K) -> argmax`
//! ([`MlpSelector::thesis`]; `docs/THESIS.md#selector-and-meta-policy`).
//! A [`Selector`] only produces the `K` scores; how they become a choice
//! (argmax, or softmax sampling for policy-gradient trainers) is the
//! [`SelectMode`] of the [`crate::MetaPolicy`].

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::mlp::{Activation, BatchBuf, ForwardBuf, Head, Mlp};
use crate::normalizer::RunningNorm;

/// How scores become a choice.
///
/// # Examples
///
/// ```
/// use caaps_core::SelectMode;
/// assert_eq!(SelectMode::default(), SelectMode::Argmax);
/// // As a config gives it; unknown fields are refused.
/// let m: SelectMode = serde_json::from_str(r#"{"kind": "softmax", "temperature": 0.5}"#).unwrap();
/// assert_eq!(m, SelectMode::Softmax { temperature: 0.5 });
/// assert!(serde_json::from_str::<SelectMode>(r#"{"kind": "softmax", "temp": 0.5}"#).is_err());
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize, Default)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum SelectMode {
    /// The highest score wins (the thesis; deterministic).
    #[default]
    Argmax,
    /// Sample from `softmax(scores / temperature)`.
    Softmax {
        /// Softmax temperature, positive.
        temperature: f64,
    },
}

/// Scores `K` candidates from an observation.
///
/// # Examples
///
/// A hand-written selector, the right one for
/// [`SignEnv`](crate::testing::SignEnv), scores every step of an episode:
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{ForwardBuf, MetaPolicy, PolicySet, RolloutSpec, SelectMode, Selector, run_episode};
/// use caaps_core::testing::{SignEnv, constant_policy};
/// #[derive(Clone)]
/// struct BySign; // candidate 0 (+1) exactly when x > 0
/// impl Selector for BySign {
///     fn obs_dim(&self) -> usize { 1 }
///     fn num_candidates(&self) -> usize { 2 }
///     fn flops(&self) -> u64 { 1 }
///     fn scores(&self, obs: &[f64], _: &mut ForwardBuf, s: &mut [f32]) {
///         s.copy_from_slice(&[obs[0] as f32, -obs[0] as f32]);
///     }
/// }
/// let (plus, minus) = (constant_policy(&[], 1.0), constant_policy(&[], -1.0));
/// let set = Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?);
/// let mut meta = MetaPolicy::new(BySign, set, vec![0.0, 0.0].into(), SelectMode::Argmax);
/// let ep = run_episode(&mut SignEnv::new(), &mut meta, 0, &RolloutSpec::default(), None)?;
/// assert_eq!(ep.task_return, 20.0); // every step rewarded
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub trait Selector: Send + Sync {
    /// Observation length it expects.
    fn obs_dim(&self) -> usize;
    /// Number of candidates `K`.
    fn num_candidates(&self) -> usize;
    /// FLOPs of one evaluation (thesis convention).
    fn flops(&self) -> u64;
    /// Writes the `K` scores for `obs` into `scores`.
    fn scores(&self, obs: &[f64], buf: &mut ForwardBuf, scores: &mut [f32]);
    /// Called by [`crate::MetaPolicy`] at the start of every episode. A
    /// stateful selector (a budget pacer, a recurrent selector) resets its
    /// state here; the default does nothing.
    fn begin_episode(&mut self) {}
    /// Called by [`crate::MetaPolicy`] after every step's choice with the
    /// candidate that acts and whether the selector ran this step (it does
    /// not while a minimum dwell holds the choice), so that a stateful
    /// selector can account for what was spent. The default does nothing.
    fn observe(&mut self, _chosen: usize, _ran: bool) {}
    /// Whether the selector keeps no per-episode state, so that one value
    /// may score the rows of many episodes at once ([`Selector::scores_batch`]
    /// in the batched rollouts of [`crate::vector`]). The default, `false`,
    /// is always safe: a selector that says `false` gets a copy of its own
    /// per episode there and is scored one row at a time. Say `true` only if
    /// [`Selector::begin_episode`] and [`Selector::observe`] change nothing.
    fn stateless(&self) -> bool {
        false
    }
    /// Writes the scores of a batch: `obs` is `n x obs_dim` and `scores`
    /// `n x K`, both row-major (`n = scores.len() / K`). Row `r` must be
    /// what [`Selector::scores`] writes for row `r`. Only called on a
    /// [`Selector::stateless`] selector. The default calls `scores` row by
    /// row.
    ///
    /// # Panics
    ///
    /// If `scores` is not a whole number of rows of `K`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{BatchBuf, ForwardBuf, MlpSelector, Selector, rng::rng};
    /// let mut net = MlpSelector::thesis(3, 4).net().clone();
    /// net.init_normal(&mut rng(5));
    /// let sel = MlpSelector::from_mlp(net)?;
    /// let obs: Vec<f64> = (0..6 * 3).map(|k| (k as f64 * 0.7).sin()).collect();
    /// let mut batch = vec![0.0f32; 6 * 4];
    /// sel.scores_batch(&obs, &mut BatchBuf::default(), &mut batch);
    /// let mut one = [0.0f32; 4];
    /// sel.scores(&obs[9..12], &mut ForwardBuf::default(), &mut one);
    /// assert_eq!(batch[12..16], one); // row 3
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    fn scores_batch(&self, obs: &[f64], _buf: &mut BatchBuf, scores: &mut [f32]) {
        let (d, k) = (self.obs_dim(), self.num_candidates());
        if k == 0 {
            return;
        }
        assert_eq!(scores.len() % k, 0, "scores_batch: scores is not n x K");
        let mut one = ForwardBuf::default();
        for (r, row) in scores.chunks_exact_mut(k).enumerate() {
            self.scores(&obs[r * d..(r + 1) * d], &mut one, row);
        }
    }
}

/// The thesis selector: a one-hidden-layer tanh MLP.
///
/// # Examples
///
/// ```
/// use caaps_core::{ForwardBuf, MlpSelector, Selector};
/// let mut sel = MlpSelector::thesis(3, 2); // 3 -> 8 tanh -> 2 scores
/// assert_eq!(sel.net().hidden(), [8]);
/// assert_eq!(sel.flops(), 2 * (3 * 8 + 8 * 2));
/// // The output biases are the last two parameters: favour candidate 1.
/// let mut p = sel.params_flat();
/// *p.last_mut().unwrap() = 1.0;
/// sel.set_params_flat(&p)?;
/// let mut scores = [0.0f32; 2];
/// sel.scores(&[0.1, 0.2, 0.3], &mut ForwardBuf::default(), &mut scores);
/// assert_eq!(scores, [0.0, 1.0]); // zero weights elsewhere
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct MlpSelector {
    net: Mlp,
}

impl MlpSelector {
    /// The thesis architecture for `obs_dim` observations and `k`
    /// candidates: hidden width `4 k`. Weights start at zero.
    pub fn thesis(obs_dim: usize, k: usize) -> Self {
        Self::with_hidden(obs_dim, &[4 * k], k)
    }

    /// A selector with the given hidden widths (empty: linear scores).
    pub fn with_hidden(obs_dim: usize, hidden: &[usize], k: usize) -> Self {
        MlpSelector {
            net: Mlp::new(obs_dim, hidden, k, Activation::Tanh, Head::Linear),
        }
    }

    /// Wraps a network whose output width is the number of candidates.
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] if the network's head is not [`Head::Linear`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, Head, Mlp, MlpSelector, Selector};
    /// let scores = Mlp::new(4, &[12], 3, Activation::Tanh, Head::Linear);
    /// assert_eq!(MlpSelector::from_mlp(scores)?.num_candidates(), 3);
    /// let policy = Mlp::new(4, &[12], 3, Activation::Tanh, Head::Gaussian);
    /// assert!(MlpSelector::from_mlp(policy).is_err());
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn from_mlp(net: Mlp) -> Result<Self> {
        if net.head() != Head::Linear {
            return Err(CoreError::config(
                "selector.head",
                "a selector network has a linear head (its outputs are scores)",
            ));
        }
        Ok(MlpSelector { net })
    }

    /// Uses `norm` (for example the largest candidate's observation
    /// statistics) on the selector's input.
    pub fn with_norm(mut self, norm: Option<RunningNorm>) -> Self {
        self.net.norm = norm;
        self
    }

    /// The underlying network.
    pub fn net(&self) -> &Mlp {
        &self.net
    }
    /// The underlying network, mutably (for gradient trainers).
    pub fn net_mut(&mut self) -> &mut Mlp {
        &mut self.net
    }
    /// Number of trainable parameters.
    pub fn num_params(&self) -> usize {
        self.net.num_params()
    }
    /// Flat parameters (see [`Mlp::params_flat`]).
    pub fn params_flat(&self) -> Vec<f64> {
        self.net.params_flat()
    }
    /// Sets the flat parameters.
    ///
    /// # Errors
    ///
    /// [`CoreError::Dimension`] if `p` is not [`MlpSelector::num_params`]
    /// long.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::MlpSelector;
    /// let mut sel = MlpSelector::with_hidden(2, &[], 3); // linear scores
    /// assert_eq!(sel.num_params(), 2 * 3 + 3);
    /// sel.set_params_flat(&[0.5; 9])?;
    /// assert_eq!(sel.params_flat(), [0.5; 9]);
    /// assert!(sel.set_params_flat(&[0.5; 8]).is_err());
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn set_params_flat(&mut self, p: &[f64]) -> Result<()> {
        self.net.set_params_flat(p)
    }
}

impl Selector for MlpSelector {
    fn obs_dim(&self) -> usize {
        self.net.obs_dim()
    }
    fn num_candidates(&self) -> usize {
        self.net.out_dim()
    }
    fn flops(&self) -> u64 {
        self.net.flops()
    }
    #[inline]
    fn scores(&self, obs: &[f64], buf: &mut ForwardBuf, scores: &mut [f32]) {
        self.net.forward(obs, buf, scores)
    }
    fn stateless(&self) -> bool {
        true
    }
    fn scores_batch(&self, obs: &[f64], buf: &mut BatchBuf, scores: &mut [f32]) {
        self.net.forward_batch(obs, buf, scores)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_selector_flops() {
        // Thesis Table B.2 (docs/THESIS.md#table-b2): 44 observations,
        // 3 candidates -> 1128 FLOPs.
        assert_eq!(MlpSelector::thesis(44, 3).flops(), 1128);
        assert_eq!(
            MlpSelector::thesis(3, 4).num_params(),
            3 * 16 + 16 + 16 * 4 + 4
        );
    }
}
