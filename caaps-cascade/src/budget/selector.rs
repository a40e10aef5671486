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
    pub fn with_pacing(mut self, kappa: f64, horizon: f64, selector_frac: f64) -> Result<Self> {
        if !(kappa.is_finite() && kappa >= 0.0) {
            return Err(CascadeError::Negative {
                field: "pacing_gain",
                value: kappa,
            });
        }
        if !(horizon.is_finite() && horizon > 0.0) {
            return Err(CascadeError::NotPositive {
                field: "pacing_horizon",
                value: horizon,
            });
        }
        self.pacing = [kappa, horizon];
        self.selector_frac = selector_frac;
        Ok(self)
    }

    /// The pacing `(gain, horizon)`.
    pub fn pacing(&self) -> [f64; 2] {
        self.pacing
    }

    /// The spending error of the episode so far in steps of the budget,
    /// `E_t = (S_t - b t) / b`: positive when the selector has spent more
    /// than `b` per step on average.
    pub fn overspend(&self) -> f64 {
        (self.spent - self.budget * self.steps) / self.budget
    }

    /// Wraps a network of input `obs_dim + 1` (the last input is the budget
    /// feature) trained over `[budget_min, budget_max]`, with the price
    /// parameters `price` and the candidates' FLOPs fractions.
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

    /// The trained range.
    pub fn range(&self) -> (f64, f64) {
        (self.budget_min, self.budget_max)
    }

    /// The current budget.
    pub fn budget(&self) -> f64 {
        self.budget
    }

    /// Sets the requested budget; it must lie in the trained range (up to
    /// `1e-9`: the selector does not extrapolate).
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
    pub fn with_budget(mut self, b: f64) -> Result<Self> {
        self.set_budget(b)?;
        Ok(self)
    }

    /// The budget input: `2 (b - b_min) / (b_max - b_min) - 1`.
    pub fn feature(&self) -> f64 {
        2.0 * (self.budget - self.budget_min) / (self.budget_max - self.budget_min) - 1.0
    }

    /// The compute price at the current budget and pacing state,
    /// `mu_t = exp(theta_a + theta_c x_b + kappa E_t / H)`.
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

    /// The price parameters `(theta_a, theta_c)`.
    pub fn price_params(&self) -> [f64; 2] {
        self.price
    }

    /// Each candidate's FLOPs as a fraction of the largest's.
    pub fn flops_frac(&self) -> &[f64] {
        &self.flops_frac
    }

    /// The network (input: observation, then the budget feature).
    pub fn net(&self) -> &Mlp {
        &self.net
    }
    /// Number of trainable parameters: the network's, then the two price
    /// parameters.
    pub fn num_params(&self) -> usize {
        self.net.num_params() + 2
    }
    /// Flat parameters: the network's ([`Mlp::params_flat`] order), then
    /// `theta_a`, `theta_c`.
    pub fn params_flat(&self) -> Vec<f64> {
        let mut p = self.net.params_flat();
        p.extend(self.price);
        p
    }
    /// Sets the flat parameters (order of [`BudgetSelector::params_flat`]).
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
