//! The budget-conditioned selector: [`BudgetSelector`] (the network on the
//! observation and the budget feature, the learned price of compute and
//! its pacing within the episode, all described in the
//! [module docs](crate::budget), and its flat parameters: the network's,
//! then the two price parameters) and its [`Selector`] impl.

use std::cell::RefCell;

use caaps_core::{Activation, ForwardBuf, Head, Mlp, RunningNorm, Selector};
use serde::{Deserialize, Serialize};

use crate::error::{CascadeError, Result};

thread_local! {
    static INPUT: RefCell<Vec<f64>> = const { RefCell::new(Vec::new()) };
}

/// A selector whose input is the observation and the requested budget.
///
/// # Examples
///
/// ```
/// use caaps_cascade::BudgetSelector;
/// use caaps_core::{ForwardBuf, Selector};
///
/// // One observation, two candidates of 10% and 100% of the largest's
/// // FLOPs, trained over the budgets [0.2, 0.6].
/// let mut s = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.6, None);
/// assert_eq!((s.obs_dim(), s.num_candidates()), (1, 2));
/// assert!((s.budget() - 0.4).abs() < 1e-12); // the middle of the range
///
/// // Zero weights: the scores are minus the price (1) times the FLOPs fractions.
/// let mut scores = [0.0f32; 2];
/// s.scores(&[0.5], &mut ForwardBuf::default(), &mut scores);
/// assert_eq!(scores, [-0.1, -1.0]);
///
/// // The price is learnt as a function of the budget: exp(theta_a + theta_c x_b).
/// let mut p = s.params_flat(); // the network's, then theta_a, theta_c
/// *p.last_mut().unwrap() = -1.0; // theta_c < 0: a larger budget, a lower price
/// s.set_params_flat(&p)?;
/// s.set_budget(0.6)?; // x_b = 1
/// assert!((s.price() - (-1.0f64).exp()).abs() < 1e-9);
/// assert!(s.set_budget(0.7).is_err()); // the selector does not extrapolate
/// # Ok::<(), caaps_cascade::CascadeError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BudgetSelector {
    net: Mlp,
    /// `f_k`: each candidate's FLOPs over the largest candidate's.
    flops_frac: Vec<f64>,
    /// `(theta_a, theta_c)` of the price `mu(b) = exp(theta_a + theta_c x_b)`.
    price: [f64; 2],
    budget_min: f64,
    budget_max: f64,
    budget: f64,
    /// Pacing: `(gain kappa, horizon H)` of the feedback on the price.
    pacing: [f64; 2],
    /// What one run of the selector costs, as a fraction of the largest
    /// candidate's FLOPs (0 when the selector is not charged).
    pub(crate) selector_frac: f64,
    /// Pacing state: the fractions spent so far in this episode.
    spent: f64,
    /// Pacing state: steps so far in this episode.
    steps: f64,
}

impl BudgetSelector {
    /// A selector for `obs_dim` observations and `k` candidates with the
    /// given hidden widths, trained over `[budget_min, budget_max]`; its
    /// input normaliser is `norm` on the observation (if given) and the
    /// identity on the budget feature. Weights start at zero; the budget
    /// starts at the middle of the range.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::BudgetSelector;
    /// use caaps_core::Selector;
    ///
    /// let s = BudgetSelector::new(3, &[8], vec![0.2, 1.0], 0.1, 0.9, None);
    /// assert_eq!(s.net().obs_dim(), 3 + 1); // the observation, then the budget feature
    /// assert_eq!(s.obs_dim(), 3); // what the meta-policy gives it
    /// assert_eq!(s.num_params(), s.net().num_params() + 2); // and the price
    /// assert_eq!(s.range(), (0.1, 0.9));
    /// ```
    pub fn new(
        obs_dim: usize,
        hidden: &[usize],
        flops_frac: Vec<f64>,
        budget_min: f64,
        budget_max: f64,
        norm: Option<&RunningNorm>,
    ) -> Self {
        let k = flops_frac.len();
        let mut net = Mlp::new(obs_dim + 1, hidden, k, Activation::Tanh, Head::Linear);
        net.norm = norm.map(|n| {
            let mut mean = n.mean.clone();
            let mut var = n.var.clone();
            mean.push(0.0);
            var.push(1.0);
            let mut r = RunningNorm::from_stats(mean, var, n.count);
            r.clip = n.clip;
            r.eps = n.eps;
            r
        });
        Self::assemble(net, flops_frac, [0.0, 0.0], budget_min, budget_max)
    }

    /// The selector at the middle of its range, pacing off, state cleared.
    fn assemble(
        net: Mlp,
        flops_frac: Vec<f64>,
        price: [f64; 2],
        budget_min: f64,
        budget_max: f64,
    ) -> Self {
        BudgetSelector {
            net,
            flops_frac,
            price,
            budget_min,
            budget_max,
            budget: 0.5 * (budget_min + budget_max),
            pacing: [0.0, 1.0],
            selector_frac: 0.0,
            spent: 0.0,
            steps: 0.0,
        }
    }

    /// Turns on pacing with gain `kappa` over a horizon of `horizon` steps
    /// ([module docs](crate::budget); `kappa = 0`: a fixed price per budget),
    /// charging `selector_frac` (the selector's FLOPs over the largest
    /// candidate's) for every step the selector runs.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Config`]: field `pacing_gain` for a negative or
    /// non-finite `kappa`, field `pacing_horizon` for a `horizon` that is
    /// not positive and finite.
    ///
    /// # Examples
    ///
    /// A network that prefers the dear candidate everywhere spends it at
    /// every step under a fixed price; with pacing, the price rises while
    /// the episode overspends, and the average spend settles on the budget.
    ///
    /// ```
    /// use caaps_cascade::{BudgetSelector, CascadeError};
    /// use caaps_core::{ForwardBuf, Selector};
    ///
    /// let base = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.8, None);
    /// let mut p = vec![0.0; base.num_params()];
    /// p[5] = 1.0; // the bias of the dear candidate's score (weights 0..4, biases 4..6)
    ///
    /// // Average FLOPs fraction spent over a 400-step episode at budget `b`.
    /// let spend = |s: &mut BudgetSelector, b: f64| -> Result<f64, CascadeError> {
    ///     s.set_budget(b)?;
    ///     s.begin_episode();
    ///     let (mut spent, mut scores) = (0.0, [0.0f32; 2]);
    ///     for _ in 0..400 {
    ///         s.scores(&[0.0], &mut ForwardBuf::default(), &mut scores);
    ///         let k = usize::from(scores[1] > scores[0]);
    ///         spent += s.flops_frac()[k];
    ///         s.observe(k, true);
    ///     }
    ///     Ok(spent / 400.0)
    /// };
    ///
    /// let mut fixed = base.clone();
    /// fixed.set_params_flat(&p)?;
    /// assert_eq!(spend(&mut fixed, 0.3)?, 1.0);
    ///
    /// let mut paced = base.with_pacing(1.0, 10.0, 0.0)?;
    /// paced.set_params_flat(&p)?;
    /// for b in [0.3, 0.5, 0.7] {
    ///     let c = spend(&mut paced, b)?;
    ///     assert!((c - b).abs() / b < 0.05, "budget {b}: spent {c}");
    /// }
    /// assert_eq!(paced.pacing(), [1.0, 10.0]);
    ///
    /// let bad =
    ///     BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.8, None).with_pacing(1.0, 0.0, 0.0);
    /// assert_eq!(bad.unwrap_err().field(), Some("pacing_horizon"));
    /// # Ok::<(), CascadeError>(())
    /// ```
    pub fn with_pacing(mut self, kappa: f64, horizon: f64, selector_frac: f64) -> Result<Self> {
        caaps_core::config::non_negative("pacing_gain", kappa)?;
        caaps_core::config::positive("pacing_horizon", horizon)?;
        self.pacing = [kappa, horizon];
        self.selector_frac = selector_frac;
        Ok(self)
    }

    /// The pacing `(gain, horizon)` (see [`BudgetSelector::with_pacing`]'s
    /// example).
    pub fn pacing(&self) -> [f64; 2] {
        self.pacing
    }

    /// The spending error of the episode so far in steps of the budget,
    /// `E_t = (S_t - b t) / b`: positive when the selector has spent more
    /// than `b` per step on average.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::BudgetSelector;
    /// use caaps_core::Selector;
    ///
    /// let mut s = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.8, None).with_budget(0.5)?;
    /// s.observe(1, true); // the dear candidate, twice: 2 spent where 2 x 0.5 was asked
    /// s.observe(1, true);
    /// assert_eq!(s.overspend(), 2.0); // (2 - 1) / 0.5: two steps of budget too many
    /// s.begin_episode();
    /// assert_eq!(s.overspend(), 0.0);
    /// # Ok::<(), caaps_cascade::CascadeError>(())
    /// ```
    pub fn overspend(&self) -> f64 {
        (self.spent - self.budget * self.steps) / self.budget
    }

    /// Wraps a network of input `obs_dim + 1` (the last input is the budget
    /// feature) trained over `[budget_min, budget_max]`, with the price
    /// parameters `price` and the candidates' FLOPs fractions.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Core`] with [`caaps_core::CoreError::Config`] for a
    /// network whose head is not linear or with no observation input besides
    /// the budget, and with [`caaps_core::CoreError::Dimension`] for
    /// `flops_frac` of another length than the network's outputs.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::BudgetSelector;
    /// use caaps_core::{Activation, Head, Mlp};
    ///
    /// let net = Mlp::new(2, &[], 2, Activation::Tanh, Head::Linear);
    /// let s = BudgetSelector::from_parts(net.clone(), vec![0.1, 1.0], [0.5, -1.0], 0.2, 0.8)?;
    /// assert_eq!(s.price_params(), [0.5, -1.0]);
    /// assert!(BudgetSelector::from_parts(net, vec![1.0], [0.0, 0.0], 0.2, 0.8).is_err());
    /// let gaussian = Mlp::new(2, &[], 2, Activation::Tanh, Head::Gaussian);
    /// assert!(
    ///     BudgetSelector::from_parts(gaussian, vec![0.1, 1.0], [0.0, 0.0], 0.2, 0.8).is_err()
    /// );
    /// # Ok::<(), caaps_cascade::CascadeError>(())
    /// ```
    pub fn from_parts(
        net: Mlp,
        flops_frac: Vec<f64>,
        price: [f64; 2],
        budget_min: f64,
        budget_max: f64,
    ) -> Result<Self> {
        if net.head() != Head::Linear || net.obs_dim() < 2 {
            return Err(caaps_core::CoreError::config(
                "selector",
                "a budget selector has a linear head and at least one observation input besides the budget",
            )
            .into());
        }
        if flops_frac.len() != net.out_dim() {
            return Err(caaps_core::CoreError::Dimension {
                what: "candidate FLOPs fractions of the budget selector".into(),
                expected: net.out_dim(),
                got: flops_frac.len(),
            }
            .into());
        }
        Ok(Self::assemble(
            net, flops_frac, price, budget_min, budget_max,
        ))
    }

    /// The trained range (see [`BudgetSelector::new`]'s example).
    pub fn range(&self) -> (f64, f64) {
        (self.budget_min, self.budget_max)
    }

    /// The current budget (see the type's example).
    pub fn budget(&self) -> f64 {
        self.budget
    }

    /// Sets the requested budget; it must lie in the trained range (up to
    /// `1e-9`: the selector does not extrapolate).
    ///
    /// # Errors
    ///
    /// [`CascadeError::BudgetOutsideRange`] for a budget outside the
    /// trained range (or NaN); the budget is unchanged then.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::{BudgetSelector, CascadeError};
    ///
    /// let mut s = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.6, None);
    /// s.set_budget(0.2)?;
    /// let err = s.set_budget(0.65).unwrap_err();
    /// assert!(matches!(err, CascadeError::BudgetOutsideRange { budget, .. } if budget == 0.65));
    /// assert_eq!(s.budget(), 0.2);
    /// # Ok::<(), CascadeError>(())
    /// ```
    pub fn set_budget(&mut self, b: f64) -> Result<()> {
        let tol = 1e-9;
        if !(b >= self.budget_min - tol && b <= self.budget_max + tol) {
            return Err(CascadeError::BudgetOutsideRange {
                budget: b,
                min: self.budget_min,
                max: self.budget_max,
            });
        }
        self.budget = b;
        Ok(())
    }

    /// Builder form of [`BudgetSelector::set_budget`].
    ///
    /// # Errors
    ///
    /// As [`BudgetSelector::set_budget`] (see [`BudgetSelector::feature`]'s
    /// example).
    pub fn with_budget(mut self, b: f64) -> Result<Self> {
        self.set_budget(b)?;
        Ok(self)
    }

    /// The budget input: `2 (b - b_min) / (b_max - b_min) - 1`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::BudgetSelector;
    ///
    /// let s = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.6, None);
    /// assert_eq!(s.clone().with_budget(0.2)?.feature(), -1.0);
    /// assert!((s.with_budget(0.6)?.feature() - 1.0).abs() < 1e-12);
    /// # Ok::<(), caaps_cascade::CascadeError>(())
    /// ```
    pub fn feature(&self) -> f64 {
        2.0 * (self.budget - self.budget_min) / (self.budget_max - self.budget_min) - 1.0
    }

    /// The compute price at the current budget and pacing state,
    /// `mu_t = exp(theta_a + theta_c x_b + kappa E_t / H)` (the exponent
    /// clamped to `[-30, 30]`; see the type's example).
    pub fn price(&self) -> f64 {
        let [kappa, horizon] = self.pacing;
        let pace = if kappa > 0.0 {
            kappa * self.overspend() / horizon
        } else {
            0.0
        };
        (self.price[0] + self.price[1] * self.feature() + pace)
            .clamp(-30.0, 30.0)
            .exp()
    }

    /// The price parameters `(theta_a, theta_c)` (see
    /// [`BudgetSelector::from_parts`]'s example).
    pub fn price_params(&self) -> [f64; 2] {
        self.price
    }

    /// Each candidate's FLOPs as a fraction of the largest's (see
    /// [`BudgetSelector::with_pacing`]'s example).
    pub fn flops_frac(&self) -> &[f64] {
        &self.flops_frac
    }

    /// The network (input: observation, then the budget feature; see
    /// [`BudgetSelector::new`]'s example).
    pub fn net(&self) -> &Mlp {
        &self.net
    }
    /// Number of trainable parameters: the network's, then the two price
    /// parameters (see [`BudgetSelector::new`]'s example).
    pub fn num_params(&self) -> usize {
        self.net.num_params() + 2
    }
    /// Flat parameters: the network's ([`Mlp::params_flat`] order), then
    /// `theta_a`, `theta_c` (see [`BudgetSelector::set_params_flat`]'s
    /// example).
    pub fn params_flat(&self) -> Vec<f64> {
        let mut p = self.net.params_flat();
        p.extend(self.price);
        p
    }
    /// Sets the flat parameters (order of [`BudgetSelector::params_flat`]).
    /// The price parameters go through `f32` like the weights.
    ///
    /// # Errors
    ///
    /// [`CascadeError::Core`] with [`caaps_core::CoreError::Dimension`]
    /// when `p` is not [`BudgetSelector::num_params`] long.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cascade::BudgetSelector;
    ///
    /// let mut s = BudgetSelector::new(1, &[], vec![0.1, 1.0], 0.2, 0.6, None);
    /// let p: Vec<f64> = (0..s.num_params()).map(|i| i as f64 / 4.0).collect();
    /// s.set_params_flat(&p)?;
    /// assert_eq!(s.params_flat(), p);
    /// assert_eq!(s.price_params(), [1.5, 1.75]); // the last two
    /// assert!(s.set_params_flat(&p[1..]).is_err());
    /// # Ok::<(), caaps_cascade::CascadeError>(())
    /// ```
    pub fn set_params_flat(&mut self, p: &[f64]) -> Result<()> {
        let n = self.net.num_params();
        if p.len() != n + 2 {
            return Err(caaps_core::CoreError::Dimension {
                what: "budget selector parameters".into(),
                expected: n + 2,
                got: p.len(),
            }
            .into());
        }
        self.net.set_params_flat(&p[..n])?;
        // through f32 like the weights, so saved and trained selectors agree
        self.price = [p[n] as f32 as f64, p[n + 1] as f32 as f64];
        Ok(())
    }
}

impl Selector for BudgetSelector {
    fn obs_dim(&self) -> usize {
        self.net.obs_dim() - 1
    }
    fn num_candidates(&self) -> usize {
        self.net.out_dim()
    }
    fn flops(&self) -> u64 {
        self.net.flops()
    }
    #[inline]
    fn scores(&self, obs: &[f64], buf: &mut ForwardBuf, scores: &mut [f32]) {
        INPUT.with(|x| {
            let x = &mut *x.borrow_mut();
            x.clear();
            x.extend_from_slice(obs);
            x.push(self.feature());
            self.net.forward(x, buf, scores);
        });
        let mu = self.price();
        for (s, f) in scores.iter_mut().zip(&self.flops_frac) {
            *s -= (mu * f) as f32;
        }
    }
    fn begin_episode(&mut self) {
        self.spent = 0.0;
        self.steps = 0.0;
    }
    fn observe(&mut self, chosen: usize, ran: bool) {
        self.spent += self.flops_frac.get(chosen).copied().unwrap_or(0.0);
        if ran {
            self.spent += self.selector_frac;
        }
        self.steps += 1.0;
    }
}
