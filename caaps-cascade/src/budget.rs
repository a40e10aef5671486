//! The budget-conditioned selector: the requested amortized compute budget
//! is an input, so one selector, trained over a range of budgets, serves
//! any budget of that range at deployment without retraining.
//!
//! # The budget
//!
//! A budget `b` is a fraction of the largest candidate's FLOPs per step:
//! the request is `b * F_max` FLOPs per step on average over an episode.
//! The realised cost of an episode is
//! `c = (policy FLOPs + selector FLOPs) / (steps * F_max)` (selector FLOPs
//! only with `count_selector`, the default, which is the thesis' amortized
//! cost, `docs/THESIS.md#selector-and-meta-policy`).
//!
//! # The selector: scores minus a budget-dependent price of compute
//!
//! ```text
//! score_k(obs, b) = net_k([norm(obs), x_b]) - mu(b) f_k
//! x_b   = 2 (b - b_min) / (b_max - b_min) - 1      (in [-1, 1] over the range)
//! mu(b) = exp(theta_a + theta_c x_b)               (a learned price)
//! f_k   = FLOPs_k / F_max
//! ```
//!
//! `net` is the thesis MLP with one more input. The price term is the
//! Lagrangian's shape (Tessler et al. 2019's RCPO prices the constraint
//! with a multiplier): for a fixed state, a higher price never picks a
//! dearer candidate, so with `theta_c < 0` the realised cost grows with
//! the budget and the selector interpolates between budgets instead of
//! jumping between two regimes. Without it (a plain MLP on `[obs, x_b]`)
//! CEM found selectors whose realised cost jumped between regimes from one
//! budget to the next, far from the request in between.
//! The base multiplier is two parameters that CEM learns with the
//! network, as a function of `b`.
//!
//! # Pacing: a feedback on the price within the episode
//!
//! A price that is fixed per budget only tracks the request on average
//! over the states the training episodes visited, and CEM's ranking
//! cannot make it exact (docs/RESULTS.md, "Budget-conditioned selector",
//! for the paced selector's gaps). So the price also reacts to
//! what the episode has spent so far, in the manner of RCPO's dual ascent
//! on the multiplier (and of budget pacing in ad auctions), but inside the
//! episode and at deployment:
//!
//! ```text
//! mu_t = exp(theta_a + theta_c x_b + kappa E_t / H)
//! E_t  = (S_t - b t) / b            (overspend so far, in steps of budget)
//! S_t  = sum over the steps so far of f_chosen (+ the selector's FLOPs
//!        fraction on the steps it ran, with `count_selector`)
//! ```
//!
//! `kappa` (`pacing_gain`) and `H` (`pacing_horizon`) are configuration:
//! overspending by `H` steps of budget multiplies the price by `e^kappa`,
//! underspending lowers it the same way. It is an integral controller on
//! the log-price, so the episode's average spend settles on the request
//! whatever the state distribution, and the network only has to rank the
//! states by how much they need the dear candidates. The state lives in
//! the selector and is driven by core's [`Selector::begin_episode`] and
//! [`Selector::observe`], which [`MetaPolicy`] calls; `pacing_gain = 0`
//! gives back the fixed price.
//! The scores go through core's [`MetaPolicy`], so argmax / softmax,
//! `min_dwell` and the accounting are core's; the price's `K` multiply-adds
//! are not counted in the selector's FLOPs (like biases and activations).
//!
//! # Training formulation: a penalty on the budget gap
//!
//! CEM (caaps-cem) maximises, over the selector's flat parameters,
//!
//! ```text
//! F = 1/R sum_j [ G_j - lambda H_j max(0, |c_j - b_j| / b_j - tol) ]
//! ```
//!
//! over `R = rollouts` episodes, episode `j` run at budget
//! `b_j = b_min + (b_max - b_min) (j + u_j) / R` (stratified over the range,
//! `u_j ~ U(0, 1)` from the evaluation seed), where `G_j` is the
//! discounted return of the task reward minus the switching penalty (`w` is
//! not used: the budget replaces it), `c_j` the episode's realised cost,
//! `H_j = sum_t gamma^t` over the episode (so `lambda` is in reward units
//! per step and per unit of relative gap), and `tol` a dead zone.
//!
//! Why a two-sided gap penalty and not a one-sided constraint or RCPO's
//! dual ascent: the deliverable is a selector whose cost *tracks*
//! the request, and with a one-sided constraint a selector that does not
//! profit from more compute would rightly leave budget unused, so the curve
//! would not be a curve of the request. Dual ascent would need one
//! multiplier per budget learnt alongside, with its own step size; the
//! fixed penalty has one number, `lambda`, and CEM's ranking
//! makes its scale matter little once gaps dominate the ranking. What the
//! penalty gives up: at a budget where the gap costs less than the reward it
//! buys, the selector overspends; `lambda` large against the per-step reward
//! (Pendulum's is about -1) prevents it.

use std::cell::RefCell;
use std::path::Path;
use std::sync::Arc;

use caaps_cem::{Cem, CemConfig};
use caaps_core::model::{ModelKind, ModelMeta, load_mlp, save_mlp};
use caaps_core::rng::derive_seed;
use caaps_core::{
    Activation, Agent, BlackBox, EnvMaker, ForwardBuf, Head, MetaPolicy, Metrics, Mlp, Objective,
    PolicySet, RayonEvaluator, RolloutSpec, RunningNorm, SelectMode, Selector, SelectorTask,
    Summary, evaluate, run_episode,
};
use rand::RngExt;
use serde::{Deserialize, Serialize};

use crate::cascade::executor;
use crate::config::BudgetConfig;
use crate::error::{CascadeError, Result};

const STREAM_ROLLOUT: u64 = 0xB0D6;
const STREAM_BUDGET: u64 = 0xB0D7;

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
    selector_frac: f64,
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
    /// (module docs; `kappa = 0`: a fixed price per budget), charging
    /// `selector_frac` (the selector's FLOPs over the largest candidate's)
    /// for every step the selector runs.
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

/// The budget selector's training problem: the task, the configuration
/// and the selector's shape.
#[derive(Clone)]
pub struct BudgetTask {
    /// The selector task (environment, candidates, costs, rollouts,
    /// gamma, switching penalty, dwell).
    pub task: SelectorTask,
    /// The configuration, validated.
    pub cfg: BudgetConfig,
    /// The selector's shape (weights replaced by the parameters).
    pub template: BudgetSelector,
    /// FLOPs of the largest candidate (the budget's unit).
    pub max_flops: u64,
}

impl BudgetTask {
    /// The budget task of `cfg` over `task`. Checks that `budget_max` can
    /// be realised (at most the largest candidate plus the selector).
    pub fn new(cfg: &BudgetConfig, task: &SelectorTask) -> Result<Self> {
        cfg.validate()?;
        let set = &task.factory.set;
        let k = set.len();
        let hidden = cfg.hidden.clone().unwrap_or_else(|| vec![4 * k]);
        let max_flops = set.flops().into_iter().max().unwrap_or(1).max(1);
        let frac = set
            .flops()
            .iter()
            .map(|f| *f as f64 / max_flops as f64)
            .collect();
        let template = BudgetSelector::new(
            set.obs_dim(),
            &hidden,
            frac,
            cfg.budget_min,
            cfg.budget_max,
            task.factory.template.net().norm.as_ref(),
        );
        let sel = if cfg.count_selector {
            template.flops() as f64 / max_flops as f64
        } else {
            0.0
        };
        let template = template.with_pacing(cfg.pacing_gain, cfg.pacing_horizon, sel)?;
        let top = 1.0 + sel;
        for (field, v) in [
            ("budget_min", cfg.budget_min),
            ("budget_max", cfg.budget_max),
        ] {
            if v > top {
                return Err(CascadeError::BudgetTooLarge {
                    field,
                    value: v,
                    max: top,
                });
            }
        }
        Ok(BudgetTask {
            task: task.clone(),
            cfg: cfg.clone(),
            template,
            max_flops,
        })
    }

    /// The dwell: the larger of the config's and the task's.
    pub fn min_dwell(&self) -> usize {
        self.cfg.min_dwell.max(self.task.factory.min_dwell)
    }

    /// The rollout spec of training and evaluation: the task's with `w = 0`
    /// (the budget replaces the cost weight).
    pub fn spec(&self) -> RolloutSpec {
        RolloutSpec {
            w: 0.0,
            ..self.task.spec
        }
    }

    /// The selector with parameters `params` at budget `budget`.
    pub fn selector(&self, params: &[f64], budget: f64) -> Result<BudgetSelector> {
        let mut s = self.template.clone();
        s.set_params_flat(params)?;
        s.set_budget(budget)?;
        Ok(s)
    }

    /// The meta-policy of `selector` over the task's candidates.
    pub fn meta_policy(
        &self,
        selector: BudgetSelector,
        mode: SelectMode,
    ) -> MetaPolicy<BudgetSelector> {
        MetaPolicy::new(
            selector,
            self.task.factory.set.clone(),
            self.task.factory.costs.clone(),
            mode,
        )
        .with_min_dwell(self.min_dwell())
    }

    /// Realised cost (fraction of the largest candidate's FLOPs per step)
    /// of `policy_flops` and `selector_flops` per step.
    pub fn realised(&self, policy_flops: f64, selector_flops: f64) -> f64 {
        let s = if self.cfg.count_selector {
            selector_flops
        } else {
            0.0
        };
        (policy_flops + s) / self.max_flops as f64
    }

    /// The black-box objective of the module docs (argmax choice).
    pub fn objective(&self) -> BudgetObjective {
        BudgetObjective { task: self.clone() }
    }
}

/// The training fitness of the budget selector (module docs): return
/// minus the penalised relative budget gap, over budgets stratified across
/// the range.
#[derive(Clone)]
pub struct BudgetObjective {
    task: BudgetTask,
}

impl BudgetObjective {
    /// The budget of episode `j` of an evaluation seeded `seed`.
    pub fn budget_of(&self, seed: u64, j: usize) -> f64 {
        let c = &self.task.cfg;
        let r = self.task.task.rollouts as f64;
        let u: f64 = caaps_core::rng::rng(derive_seed(seed, STREAM_BUDGET, j as u64)).random();
        c.budget_min + (c.budget_max - c.budget_min) * (j as f64 + u) / r
    }
}

impl Objective for BudgetObjective {
    fn dim(&self) -> usize {
        self.task.template.num_params()
    }
    fn fitness(&self, params: &[f64], seed: u64) -> caaps_core::Result<f64> {
        let t = &self.task;
        let spec = t.spec();
        let mut env = (t.task.maker)();
        let mut total = 0.0;
        for j in 0..t.task.rollouts {
            let b = self.budget_of(seed, j);
            let mut agent = t.meta_policy(t.selector(params, b)?, SelectMode::Argmax);
            let s = derive_seed(seed, STREAM_ROLLOUT, j as u64);
            let st = run_episode(env.as_mut(), &mut agent, s, &spec, None)?;
            let len = st.length.max(1) as f64;
            let c = t.realised(st.policy_flops / len, st.selector_flops / len);
            let gap = ((c - b).abs() / b - t.cfg.tolerance).max(0.0);
            let horizon = if spec.gamma < 1.0 {
                (1.0 - spec.gamma.powi(st.length as i32)) / (1.0 - spec.gamma)
            } else {
                len
            };
            total += st.augmented_return - t.cfg.gap_penalty * horizon * gap;
        }
        Ok(total / t.task.rollouts as f64)
    }
}

/// A trained budget selector.
#[derive(Clone, Debug)]
pub struct TrainedBudget {
    /// The selector (at the middle of its range; set the budget to use it).
    pub selector: BudgetSelector,
    /// The configuration it was trained with.
    pub cfg: BudgetConfig,
    /// Metrics of the last CEM epoch.
    pub last_metrics: Metrics,
    /// Epochs done.
    pub iters: usize,
}

impl TrainedBudget {
    /// The selector at budget `b`.
    pub fn at(&self, b: f64) -> Result<BudgetSelector> {
        self.selector.clone().with_budget(b)
    }

    /// Writes the selector as a core model file ([`ModelKind::Selector`],
    /// the network of input `obs_dim + 1`), with `meta` plus, in `extra`:
    /// `variant = "budget"`, `budget_min`, `budget_max`, `count_selector`,
    /// `min_dwell`, `gap_penalty`, `tolerance`, and the two parts that are
    /// not weights of the network: `price` (JSON `[theta_a, theta_c]`) and
    /// `flops_frac` (JSON list of `f_k`).
    pub fn save(&self, path: &Path, meta: &ModelMeta) -> Result<()> {
        let mut m = meta.clone();
        let c = &self.cfg;
        for (k, v) in [
            ("variant", "budget".to_string()),
            ("budget_min", c.budget_min.to_string()),
            ("budget_max", c.budget_max.to_string()),
            ("count_selector", c.count_selector.to_string()),
            ("min_dwell", c.min_dwell.to_string()),
            ("gap_penalty", c.gap_penalty.to_string()),
            ("tolerance", c.tolerance.to_string()),
            ("pacing_gain", c.pacing_gain.to_string()),
            ("pacing_horizon", c.pacing_horizon.to_string()),
            ("selector_frac", self.selector.selector_frac.to_string()),
            (
                "price",
                serde_json::to_string(&self.selector.price_params()).unwrap_or_default(),
            ),
            (
                "flops_frac",
                serde_json::to_string(self.selector.flops_frac()).unwrap_or_default(),
            ),
        ] {
            m.extra.insert(k.into(), v);
        }
        save_mlp(path, self.selector.net(), ModelKind::Selector, &m)?;
        Ok(())
    }
}

/// Reads a budget selector written by [`TrainedBudget::save`].
pub fn load_budget(path: &Path) -> Result<TrainedBudget> {
    let bad = |reason: String| CascadeError::Model {
        path: path.display().to_string(),
        reason,
    };
    let (net, kind, meta) = load_mlp(path)?;
    let get = |key: &str| {
        meta.extra
            .get(key)
            .cloned()
            .ok_or_else(|| bad(format!("metadata `{key}` missing (not a budget selector?)")))
    };
    if kind != ModelKind::Selector || get("variant")? != "budget" {
        return Err(bad("not a budget selector file".into()));
    }
    let num = |key: &str| -> Result<f64> {
        get(key)?
            .parse::<f64>()
            .map_err(|e| bad(format!("{key}: {e}")))
    };
    // Keys that files written before pacing existed lack: there the price
    // was fixed per budget (pacing off) and nothing was charged for pacing.
    let num_or = |key: &str, old: f64| -> Result<f64> {
        if meta.extra.contains_key(key) {
            num(key)
        } else {
            Ok(old)
        }
    };
    let cfg = BudgetConfig {
        budget_min: num("budget_min")?,
        budget_max: num("budget_max")?,
        hidden: Some(net.hidden().to_vec()),
        gap_penalty: num("gap_penalty")?,
        tolerance: num("tolerance")?,
        count_selector: get("count_selector")? == "true",
        min_dwell: num("min_dwell")? as usize,
        pacing_gain: num_or("pacing_gain", 0.0)?,
        pacing_horizon: num_or("pacing_horizon", 1.0)?,
        ..BudgetConfig::default()
    };
    cfg.validate()?;
    let price: [f64; 2] =
        serde_json::from_str(&get("price")?).map_err(|e| bad(format!("price: {e}")))?;
    let frac: Vec<f64> =
        serde_json::from_str(&get("flops_frac")?).map_err(|e| bad(format!("flops_frac: {e}")))?;
    let selector = BudgetSelector::from_parts(net, frac, price, cfg.budget_min, cfg.budget_max)?;
    // the selector's FLOPs over the largest candidate's (0 unless charged)
    let sel_frac = num_or("selector_frac", 0.0)?;
    let selector = selector.with_pacing(cfg.pacing_gain, cfg.pacing_horizon, sel_frac)?;
    Ok(TrainedBudget {
        selector,
        cfg,
        last_metrics: Metrics::new(),
        iters: 0,
    })
}

/// Trains the budget selector of `cfg` on `task` with CEM (`cem`), run by
/// core's [`caaps_core::Executor`] with run seed `seed`; `checkpoint` and
/// `metrics` as in [`crate::train_cascade`].
pub fn train_budget(
    cfg: &BudgetConfig,
    task: &SelectorTask,
    cem: &CemConfig,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Result<TrainedBudget> {
    let bt = BudgetTask::new(cfg, task)?;
    let objective = bt.objective();
    let evaluator = RayonEvaluator::global();
    let bb = BlackBox::new(&objective, &evaluator);
    let trainer = Cem::new(cem.clone())?;
    let out = executor(Cem::new(cem.clone())?, seed, checkpoint, metrics).run(&bb)?;
    let mut selector = bt.template.clone();
    selector.set_params_flat(trainer.solution(&out.state))?;
    Ok(TrainedBudget {
        selector,
        cfg: cfg.clone(),
        last_metrics: out.last_metrics,
        iters: out.iters,
    })
}

/// One point of the budget curve.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct BudgetPoint {
    /// The requested budget (fraction of the largest candidate's FLOPs).
    pub budget: f64,
    /// The realised cost, same unit (selector included with
    /// `count_selector`).
    pub realised: f64,
    /// `(realised - budget) / budget`.
    pub relative_gap: f64,
    /// Task return over the evaluation episodes.
    pub task_return: Summary,
    /// Policy FLOPs per step.
    pub policy_flops_per_step: f64,
    /// Selector FLOPs per step.
    pub selector_flops_per_step: f64,
    /// Fraction of steps each candidate acted.
    pub usage: Vec<f64>,
    /// Switches per step.
    pub switches_per_step: f64,
}

/// Realised cost and return against the requested budget.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct BudgetCurve {
    /// The points, in the order of the requested budgets.
    pub points: Vec<BudgetPoint>,
}

impl BudgetCurve {
    /// Largest `|realised - budget| / budget` over the points.
    pub fn max_relative_gap(&self) -> f64 {
        self.points
            .iter()
            .map(|p| p.relative_gap.abs())
            .fold(0.0, f64::max)
    }

    /// Largest drop of the mean return from one point to a later one
    /// (0 when the return never decreases as the budget grows; points
    /// sorted by budget).
    pub fn max_return_drop(&self) -> f64 {
        let mut pts: Vec<&BudgetPoint> = self.points.iter().collect();
        pts.sort_by(|a, b| a.budget.total_cmp(&b.budget));
        let mut best = f64::NEG_INFINITY;
        let mut drop = 0.0f64;
        for p in pts {
            best = best.max(p.task_return.mean);
            drop = drop.max(best - p.task_return.mean);
        }
        drop
    }

    /// A markdown table of the curve.
    pub fn to_markdown(&self, names: &[String]) -> String {
        let mut s = String::from(
            "| budget | realised | gap | return (mean ± 95% CI) | policy FLOPs/step | selector FLOPs/step | usage |\n|---|---|---|---|---|---|---|\n",
        );
        for p in &self.points {
            let usage = p
                .usage
                .iter()
                .enumerate()
                .map(|(i, u)| {
                    format!(
                        "{} {:.0}%",
                        names.get(i).map_or("?", |n| n.as_str()),
                        100.0 * u
                    )
                })
                .collect::<Vec<_>>()
                .join(", ");
            s.push_str(&format!(
                "| {:.3} | {:.3} | {:+.1}% | {:.1} ± {:.1} | {:.0} | {:.0} | {} |\n",
                p.budget,
                p.realised,
                100.0 * p.relative_gap,
                p.task_return.mean,
                p.task_return.ci95,
                p.policy_flops_per_step,
                p.selector_flops_per_step,
                usage
            ));
        }
        s
    }
}

/// Evaluates `trained` on `task` at every budget of `budgets` (argmax
/// choice, one episode per seed, the same seeds at every budget) with
/// core's [`evaluate`]. Budgets outside the trained range are an error.
pub fn evaluate_budget_curve(
    trained: &TrainedBudget,
    task: &SelectorTask,
    budgets: &[f64],
    seeds: &[u64],
) -> Result<BudgetCurve> {
    let bt = BudgetTask::new(&trained.cfg, task)?;
    if trained.selector.net().obs_dim() != bt.template.net().obs_dim()
        || trained.selector.num_candidates() != bt.template.num_candidates()
    {
        return Err(caaps_core::CoreError::Dimension {
            what: "budget selector input (observation + budget)".into(),
            expected: bt.template.net().obs_dim(),
            got: trained.selector.net().obs_dim(),
        }
        .into());
    }
    let spec = bt.spec();
    let mut points = Vec::with_capacity(budgets.len());
    for &b in budgets {
        let sel = trained.at(b)?;
        let rep = evaluate(
            &task.maker,
            || Ok(Box::new(bt.meta_policy(sel.clone(), SelectMode::Argmax)) as Box<dyn Agent>),
            seeds,
            &spec,
        )?;
        let realised = bt.realised(rep.policy_flops_per_step, rep.selector_flops_per_step);
        points.push(BudgetPoint {
            budget: b,
            realised,
            relative_gap: (realised - b) / b,
            task_return: rep.task_return,
            policy_flops_per_step: rep.policy_flops_per_step,
            selector_flops_per_step: rep.selector_flops_per_step,
            usage: rep.usage.clone(),
            switches_per_step: rep.switches_per_step,
        });
    }
    Ok(BudgetCurve { points })
}

/// The meta-policy of a trained budget selector at budget `b` over `set`
/// (for callers that evaluate it themselves).
pub fn budget_agent(
    trained: &TrainedBudget,
    set: Arc<PolicySet>,
    costs: Arc<[f64]>,
    b: f64,
) -> Result<MetaPolicy<BudgetSelector>> {
    Ok(
        MetaPolicy::new(trained.at(b)?, set, costs, SelectMode::Argmax)
            .with_min_dwell(trained.cfg.min_dwell),
    )
}

/// Evaluates at one budget with a caller's maker and spec (a thin wrapper
/// of core's [`evaluate`]).
pub fn evaluate_at_budget(
    trained: &TrainedBudget,
    maker: &EnvMaker,
    set: Arc<PolicySet>,
    costs: Arc<[f64]>,
    b: f64,
    seeds: &[u64],
    spec: &RolloutSpec,
) -> Result<caaps_core::EvalReport> {
    let agent = budget_agent(trained, set, costs, b)?;
    Ok(evaluate(
        maker,
        || Ok(Box::new(agent.clone()) as Box<dyn Agent>),
        seeds,
        spec,
    )?)
}
