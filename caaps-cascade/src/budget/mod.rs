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
//! [`Selector::begin_episode`]: caaps_core::Selector::begin_episode
//! [`Selector::observe`]: caaps_core::Selector::observe
//! [`MetaPolicy`]: caaps_core::MetaPolicy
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
//!
//! # Where the parts live
//!
//! | file | what it holds |
//! |---|---|
//! | `selector.rs` | the selector: [`BudgetSelector`] (budget input, price, pacing, flat parameters) and its [`caaps_core::Selector`] impl |
//! | `task.rs` | the training problem: [`BudgetTask`] (the selector's shape over a task's candidates) and the fitness [`BudgetObjective`] |
//! | `train.rs` | training: [`train_budget`] (CEM under core's executor) |
//! | `file.rs` | the trained selector: [`TrainedBudget`], writing it ([`TrainedBudget::save`]) and reading it ([`load_budget`]) |
//! | `curve.rs` | evaluation against the request: [`BudgetPoint`], [`BudgetCurve`], [`evaluate_budget_curve`], [`budget_agent`], [`evaluate_at_budget`] |

mod curve;
mod file;
mod selector;
mod task;
mod train;

pub use curve::{
    BudgetCurve, BudgetPoint, budget_agent, evaluate_at_budget, evaluate_budget_curve,
};
pub use file::{TrainedBudget, load_budget};
pub use selector::BudgetSelector;
pub use task::{BudgetObjective, BudgetTask};
pub use train::{train_budget, train_budget_on};
