//! Objectives for black-box trainers and the evaluators that score whole
//! populations.
//!
//! An [`Objective`] maps a flat parameter vector and a seed to a fitness
//! (higher is better). An [`Evaluator`] scores a population; the trainers
//! only see that interface, so a distributed backend plugs in without
//! touching them. [`RayonEvaluator`] runs members in parallel and returns
//! results in population order: since every member carries its own seed,
//! the numbers do not depend on the number of threads.

use std::sync::Arc;

use rayon::prelude::*;

use crate::agent::{Agent, MetaPolicy};
use crate::cost::CostModel;
use crate::env::{EnvMaker, EnvRegistry};
use crate::error::{CoreError, Result};
use crate::mlp::Mlp;
use crate::policy_set::PolicySet;
use crate::rng::derive_seed;
use crate::rollout::{RolloutSpec, run_episode};
use crate::selector::{MlpSelector, SelectMode};

/// Seed stream for the episodes of one fitness evaluation.
use crate::streams::OBJECTIVE_ROLLOUT as STREAM_ROLLOUT;

/// A fitness function over flat parameter vectors (maximised).
pub trait Objective: Sync {
    /// Length of the parameter vector.
    fn dim(&self) -> usize;
    /// Fitness of `params`; `seed` fixes every random draw of the
    /// evaluation (episode initial states, stochastic choices).
    fn fitness(&self, params: &[f64], seed: u64) -> Result<f64>;
}

/// An objective from a closure, for test functions and users' own problems.
pub struct FnObjective<F> {
    dim: usize,
    f: F,
}

impl<F> FnObjective<F>
where
    F: Fn(&[f64], u64) -> f64 + Sync,
{
    /// Wraps `f`, a function of `dim` parameters and a seed.
    pub fn new(dim: usize, f: F) -> Self {
        FnObjective { dim, f }
    }
}

impl<F> Objective for FnObjective<F>
where
    F: Fn(&[f64], u64) -> f64 + Sync,
{
    fn dim(&self) -> usize {
        self.dim
    }
    fn fitness(&self, params: &[f64], seed: u64) -> Result<f64> {
        Ok((self.f)(params, seed))
    }
}

/// Scores a population.
pub trait Evaluator: Send + Sync {
    /// Fitness of every member, in order; `seeds[i]` is member `i`'s seed.
    fn evaluate(
        &self,
        objective: &dyn Objective,
        population: &[Vec<f64>],
        seeds: &[u64],
    ) -> Result<Vec<f64>>;
    /// Number of parallel workers (for reports).
    fn workers(&self) -> usize;
}

/// One member after the other on the calling thread.
#[derive(Clone, Copy, Debug, Default)]
pub struct SerialEvaluator;

impl Evaluator for SerialEvaluator {
    fn evaluate(
        &self,
        objective: &dyn Objective,
        population: &[Vec<f64>],
        seeds: &[u64],
    ) -> Result<Vec<f64>> {
        check_pop(objective, population, seeds)?;
        population
            .iter()
            .zip(seeds)
            .map(|(p, s)| objective.fitness(p, *s))
            .collect()
    }
    fn workers(&self) -> usize {
        1
    }
}

/// Members in parallel on a rayon pool.
#[derive(Clone, Debug)]
pub struct RayonEvaluator {
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl RayonEvaluator {
    /// Uses rayon's global pool (as many threads as cores, or
    /// `RAYON_NUM_THREADS`).
    pub fn global() -> Self {
        RayonEvaluator { pool: None }
    }

    /// Uses a pool of its own with `threads` threads.
    pub fn with_threads(threads: usize) -> Result<Self> {
        if threads == 0 {
            return Err(CoreError::config("threads", "must be at least 1"));
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|e| CoreError::config("threads", e.to_string()))?;
        Ok(RayonEvaluator {
            pool: Some(Arc::new(pool)),
        })
    }
}

impl Default for RayonEvaluator {
    fn default() -> Self {
        Self::global()
    }
}

impl Evaluator for RayonEvaluator {
    fn evaluate(
        &self,
        objective: &dyn Objective,
        population: &[Vec<f64>],
        seeds: &[u64],
    ) -> Result<Vec<f64>> {
        check_pop(objective, population, seeds)?;
        let run = || {
            population
                .par_iter()
                .zip(seeds.par_iter())
                .with_max_len(1)
                .map(|(p, s)| objective.fitness(p, *s))
                .collect::<Result<Vec<f64>>>()
        };
        match &self.pool {
            Some(pool) => pool.install(run),
            None => run(),
        }
    }
    fn workers(&self) -> usize {
        match &self.pool {
            Some(p) => p.current_num_threads(),
            None => rayon::current_num_threads(),
        }
    }
}

fn check_pop(objective: &dyn Objective, population: &[Vec<f64>], seeds: &[u64]) -> Result<()> {
    if population.len() != seeds.len() {
        return Err(CoreError::Dimension {
            what: "seeds for the population".into(),
            expected: population.len(),
            got: seeds.len(),
        });
    }
    if let Some(p) = population.iter().find(|p| p.len() != objective.dim()) {
        return Err(CoreError::Dimension {
            what: "population member".into(),
            expected: objective.dim(),
            got: p.len(),
        });
    }
    Ok(())
}

/// Builds an agent from a flat parameter vector.
pub trait AgentFactory: Send + Sync {
    /// Length of the parameter vector.
    fn num_params(&self) -> usize;
    /// The agent with parameters `params`.
    fn build(&self, params: &[f64]) -> Result<Box<dyn Agent>>;
}

/// Makes [`MetaPolicy`]s with an [`MlpSelector`] of a fixed shape over a
/// fixed policy set: the CAAPS selector's parameterisation.
#[derive(Clone, Debug)]
pub struct SelectorFactory {
    /// The selector shape (its weights are replaced by the parameters).
    pub template: MlpSelector,
    /// The candidates.
    pub set: Arc<PolicySet<Mlp>>,
    /// Normalised cost of each candidate.
    pub costs: Arc<[f64]>,
    /// How scores become a choice.
    pub mode: SelectMode,
    /// Minimum number of steps a choice is kept.
    pub min_dwell: usize,
}

impl SelectorFactory {
    /// The selector with parameters `params`.
    pub fn selector(&self, params: &[f64]) -> Result<MlpSelector> {
        let mut s = self.template.clone();
        s.set_params_flat(params)?;
        Ok(s)
    }

    /// The meta-policy with parameters `params`, as a concrete type.
    pub fn meta_policy(&self, params: &[f64]) -> Result<MetaPolicy<MlpSelector>> {
        Ok(MetaPolicy::new(
            self.selector(params)?,
            self.set.clone(),
            self.costs.clone(),
            self.mode,
        )
        .with_min_dwell(self.min_dwell))
    }
}

impl AgentFactory for SelectorFactory {
    fn num_params(&self) -> usize {
        self.template.num_params()
    }
    fn build(&self, params: &[f64]) -> Result<Box<dyn Agent>> {
        Ok(Box::new(self.meta_policy(params)?))
    }
}

/// The problem of a black-box trainer: an objective and the evaluator
/// that scores populations on it.
#[derive(Clone, Copy)]
pub struct BlackBox<'a> {
    /// What is maximised.
    pub objective: &'a dyn Objective,
    /// How populations are scored.
    pub evaluator: &'a dyn Evaluator,
}

impl<'a> BlackBox<'a> {
    /// Pairs an objective with an evaluator.
    pub fn new(objective: &'a dyn Objective, evaluator: &'a dyn Evaluator) -> Self {
        BlackBox {
            objective,
            evaluator,
        }
    }
}

/// Everything a selector trainer needs: where to act, the candidates with
/// their costs, the selector's shape, and how episodes are scored.
///
/// Black-box trainers use [`SelectorTask::objective`]; gradient trainers
/// use the parts directly.
#[derive(Clone)]
pub struct SelectorTask {
    /// Environment id (for reports).
    pub env_id: String,
    /// The environment constructor.
    pub maker: EnvMaker,
    /// Selector shape, candidates, costs, choice mode and dwell.
    pub factory: SelectorFactory,
    /// Reward weighting (`w`, `gamma`, switching penalty).
    pub spec: RolloutSpec,
    /// Episodes per fitness evaluation.
    pub rollouts: usize,
}

impl SelectorTask {
    /// The CAAPS selector task: the thesis selector (hidden width `4 K`,
    /// or `hidden`) over `set` on environment `env_id`, costs from `cost`.
    /// The selector's input is normalised with the largest candidate's
    /// observation statistics when it has them.
    pub fn new(
        registry: &EnvRegistry,
        env_id: &str,
        set: Arc<PolicySet<Mlp>>,
        cost: &CostModel,
        spec: RolloutSpec,
        rollouts: usize,
        hidden: Option<&[usize]>,
    ) -> Result<Self> {
        spec.validate()?;
        if rollouts == 0 {
            return Err(CoreError::config(
                "rollouts_per_sample",
                "must be at least 1",
            ));
        }
        let maker = registry.maker(env_id)?;
        let env = maker()?;
        if env.observation_space().flat_dim() != set.obs_dim() {
            return Err(CoreError::Dimension {
                what: format!("policy observation size for {env_id}"),
                expected: env.observation_space().flat_dim(),
                got: set.obs_dim(),
            });
        }
        if env.action_space().flat_dim() != set.action_dim() {
            return Err(CoreError::Dimension {
                what: format!("policy action size for {env_id}"),
                expected: env.action_space().flat_dim(),
                got: set.action_dim(),
            });
        }
        let costs = set.costs(cost)?;
        let k = set.len();
        let default_hidden = [4 * k];
        let template =
            MlpSelector::with_hidden(set.obs_dim(), hidden.unwrap_or(&default_hidden), k)
                .with_norm(set.get(set.largest()).norm.clone());
        Ok(SelectorTask {
            env_id: env_id.to_string(),
            maker,
            factory: SelectorFactory {
                template,
                set,
                costs: costs.p.into(),
                mode: SelectMode::Argmax,
                min_dwell: 1,
            },
            spec,
            rollouts,
        })
    }

    /// Number of selector parameters.
    pub fn num_params(&self) -> usize {
        self.factory.num_params()
    }

    /// The black-box objective of this task with the given choice mode
    /// (argmax for CEM, as in the thesis).
    pub fn objective(&self, mode: SelectMode) -> RolloutObjective {
        let mut f = self.factory.clone();
        f.mode = mode;
        RolloutObjective {
            maker: self.maker.clone(),
            factory: Arc::new(f),
            spec: self.spec,
            rollouts: self.rollouts,
        }
    }
}

/// Fitness = mean discounted augmented return of the agent over
/// `rollouts` episodes (thesis Eq. 3.14-3.16).
#[derive(Clone)]
pub struct RolloutObjective {
    maker: EnvMaker,
    factory: Arc<dyn AgentFactory>,
    spec: RolloutSpec,
    rollouts: usize,
}

impl RolloutObjective {
    /// The objective of agents made by `factory` in environments made by
    /// `maker`.
    pub fn new(
        maker: EnvMaker,
        factory: Arc<dyn AgentFactory>,
        spec: RolloutSpec,
        rollouts: usize,
    ) -> Result<Self> {
        spec.validate()?;
        if rollouts == 0 {
            return Err(CoreError::config(
                "rollouts_per_sample",
                "must be at least 1",
            ));
        }
        Ok(RolloutObjective {
            maker,
            factory,
            spec,
            rollouts,
        })
    }

    /// The rollout settings.
    pub fn spec(&self) -> &RolloutSpec {
        &self.spec
    }
    /// Episodes per fitness evaluation.
    pub fn rollouts(&self) -> usize {
        self.rollouts
    }
    /// The agent factory.
    pub fn factory(&self) -> &Arc<dyn AgentFactory> {
        &self.factory
    }
    /// The environment constructor.
    pub fn maker(&self) -> &EnvMaker {
        &self.maker
    }
}

impl Objective for RolloutObjective {
    fn dim(&self) -> usize {
        self.factory.num_params()
    }
    fn fitness(&self, params: &[f64], seed: u64) -> Result<f64> {
        let mut env = (self.maker)()?;
        let mut agent = self.factory.build(params)?;
        let mut total = 0.0;
        for j in 0..self.rollouts {
            let s = derive_seed(seed, STREAM_ROLLOUT, j as u64);
            total +=
                run_episode(env.as_mut(), agent.as_mut(), s, &self.spec, None)?.augmented_return;
        }
        Ok(total / self.rollouts as f64)
    }
}
