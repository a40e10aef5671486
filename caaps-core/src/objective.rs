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
use crate::rollout::{EpisodeStats, RolloutSpec, run_episode};
use crate::selector::{MlpSelector, SelectMode};
use crate::vector::{BatchAgent, BatchEpisode, Execution, MetaBatch, VecEnv, run_batch};
use crate::wire::Wire;

/// Seed stream for the episodes of one fitness evaluation.
use crate::streams::OBJECTIVE_ROLLOUT as STREAM_ROLLOUT;

/// A fitness function over flat parameter vectors (maximised).
///
/// # Examples
///
/// ```
/// use caaps_core::{Evaluator, Objective, Result, SerialEvaluator};
/// /// `-|x - target|²`, at its best (0) at the target.
/// struct Target(Vec<f64>);
/// impl Objective for Target {
///     fn dim(&self) -> usize { self.0.len() }
///     fn fitness(&self, x: &[f64], _seed: u64) -> Result<f64> {
///         Ok(-x.iter().zip(&self.0).map(|(a, b)| (a - b).powi(2)).sum::<f64>())
///     }
/// }
/// let target = Target(vec![1.0, 2.0]);
/// let pop = vec![vec![1.0, 2.0], vec![0.0, 0.0]];
/// assert_eq!(SerialEvaluator.evaluate(&target, &pop, &[0, 1])?, [0.0, -5.0]);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub trait Objective: Sync {
    /// Length of the parameter vector.
    fn dim(&self) -> usize;
    /// Fitness of `params`; `seed` fixes every random draw of the
    /// evaluation (episode initial states, stochastic choices).
    ///
    /// # Errors
    ///
    /// The implementation's; errors of another crate travel as
    /// [`CoreError::External`].
    fn fitness(&self, params: &[f64], seed: u64) -> Result<f64>;
    /// Fitness of several members at once (`seeds[i]` is member `i`'s),
    /// each what [`Objective::fitness`] gives it: an objective that can
    /// share work between members (the batched rollouts of
    /// [`RolloutObjective`]) overrides it. The default calls `fitness`
    /// member by member.
    ///
    /// # Errors
    ///
    /// The first member's error, as [`Objective::fitness`].
    fn fitness_batch(&self, params: &[Vec<f64>], seeds: &[u64]) -> Result<Vec<f64>> {
        params
            .iter()
            .zip(seeds)
            .map(|(p, s)| self.fitness(p, *s))
            .collect()
    }
    /// How many members [`Objective::fitness_batch`] wants at once to
    /// share its work well (1, the default: no sharing). The evaluators
    /// hand out chunks of at most this many members; the numbers do not
    /// depend on it.
    fn batch_hint(&self) -> usize {
        1
    }
}

/// Fitness of `population` in chunks of at most `objective.batch_hint()`
/// members (fewer when there are few members for `workers` threads), in
/// population order; the chunks are scored in parallel on the current
/// rayon pool when `parallel`, else one after the other.
fn chunked(
    objective: &dyn Objective,
    population: &[Vec<f64>],
    seeds: &[u64],
    workers: usize,
    parallel: bool,
) -> Result<Vec<f64>> {
    let chunk = crate::vector::chunk_len(population.len(), objective.batch_hint(), workers);
    let parts: Vec<Vec<f64>> = if parallel {
        population
            .par_chunks(chunk)
            .zip(seeds.par_chunks(chunk))
            .with_max_len(1)
            .map(|(p, s)| objective.fitness_batch(p, s))
            .collect::<Result<_>>()?
    } else {
        population
            .chunks(chunk)
            .zip(seeds.chunks(chunk))
            .map(|(p, s)| objective.fitness_batch(p, s))
            .collect::<Result<_>>()?
    };
    Ok(parts.into_iter().flatten().collect())
}

/// An objective from a closure, for test functions and users' own problems.
///
/// # Examples
///
/// ```
/// use caaps_core::{FnObjective, Objective};
/// // The negated sphere function, plus noise drawn from the seed.
/// let noisy = FnObjective::new(3, |x: &[f64], seed| {
///     -x.iter().map(|v| v * v).sum::<f64>() + (seed % 2) as f64 * 1e-3
/// });
/// assert_eq!(noisy.dim(), 3);
/// assert_eq!(noisy.fitness(&[1.0, 2.0, 0.0], 0)?, -5.0);
/// assert_eq!(noisy.fitness(&[0.0; 3], 1)?, 1e-3);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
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
///
/// # Examples
///
/// Trainers take a `&dyn Evaluator`, so the backend is the caller's
/// choice and does not change the numbers:
///
/// ```
/// use caaps_core::{Evaluator, FnObjective, RayonEvaluator, SerialEvaluator};
/// let f = FnObjective::new(1, |x: &[f64], seed| x[0] * seed as f64);
/// let pop: Vec<Vec<f64>> = (0..16).map(|i| vec![i as f64]).collect();
/// let seeds: Vec<u64> = (0..16).collect();
/// let backends: [&dyn Evaluator; 2] = [&SerialEvaluator, &RayonEvaluator::global()];
/// let [serial, rayon] = backends.map(|e| e.evaluate(&f, &pop, &seeds).unwrap());
/// assert_eq!(serial, rayon); // population order, whatever the threads
/// assert_eq!(serial[3], 9.0);
/// ```
pub trait Evaluator: Send + Sync {
    /// Fitness of every member, in order; `seeds[i]` is member `i`'s seed.
    ///
    /// # Errors
    ///
    /// The built-in evaluators return [`CoreError::Dimension`] when
    /// `seeds` is not as long as `population` or a member is not
    /// `objective.dim()` long, and the first error of
    /// [`Objective::fitness`].
    fn evaluate(
        &self,
        objective: &dyn Objective,
        population: &[Vec<f64>],
        seeds: &[u64],
    ) -> Result<Vec<f64>>;
    /// Number of parallel workers (for reports).
    fn workers(&self) -> usize;
    /// The episodes `0..n` of an evaluation, in order: `run` gives the
    /// episodes of a contiguous block of them (`run(a..b)` is `b - a` long).
    /// The default runs the whole range on this process; a distributed
    /// evaluator (caaps-mpi) hands each process a block and gathers the
    /// blocks, so, as every episode is seeded by its own seed, the result
    /// is the same.
    ///
    /// # Errors
    ///
    /// `run`'s, and [`CoreError::Dimension`] when it gives a block of
    /// another length.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{EpisodeStats, Evaluator, SerialEvaluator};
    /// let ep = |i: usize| EpisodeStats { task_return: i as f64, ..EpisodeStats::default() };
    /// let eps = SerialEvaluator.episodes(3, &|r| Ok(r.map(ep).collect()))?;
    /// assert_eq!(eps.iter().map(|e| e.task_return).collect::<Vec<_>>(), [0.0, 1.0, 2.0]);
    /// assert!(SerialEvaluator.episodes(3, &|_| Ok(vec![])).is_err());
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    fn episodes(&self, n: usize, run: &EpisodeBlock<'_>) -> Result<Vec<EpisodeStats>> {
        let eps = run(0..n)?;
        check_block(0..n, &eps)?;
        Ok(eps)
    }
    /// The results `0..n` of any computation split into independent items,
    /// in order, each as the bytes `run` encoded it: `run(a..b)` gives the
    /// encoded results of the items `a..b` (`b - a` of them). The seam for
    /// work that is not a fitness or an evaluation episode (the hybrid
    /// trainer's gradient members and its members' episodes); callers use
    /// the typed [`gather_on`], which encodes with [`crate::wire`]. The
    /// default runs the whole range on this process; a distributed
    /// evaluator hands each process a block and gathers the blocks on every
    /// process, so, as every item is computed from its own index and
    /// seeds, the result is the same.
    ///
    /// # Errors
    ///
    /// `run`'s, and [`CoreError::Dimension`] when it gives a block of
    /// another length.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Evaluator, SerialEvaluator};
    /// let items = SerialEvaluator.gather(3, &|r| Ok(r.map(|i| vec![i as u8; i]).collect()))?;
    /// assert_eq!(items, [vec![], vec![1], vec![2, 2]]);
    /// assert!(SerialEvaluator.gather(3, &|_| Ok(vec![])).is_err());
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    fn gather(&self, n: usize, run: &ItemBlock<'_>) -> Result<Vec<Vec<u8>>> {
        let items = run(0..n)?;
        check_items(0..n, items.len())?;
        Ok(items)
    }
}

/// What [`Evaluator::gather`] runs: the encoded results of a block of
/// items, one byte vector per item.
pub type ItemBlock<'a> = dyn Fn(std::ops::Range<usize>) -> Result<Vec<Vec<u8>>> + Sync + 'a;

/// Refuses a block of `got` items for `range`.
///
/// # Errors
///
/// [`CoreError::Dimension`] when `got` is not `range.len()`.
pub fn check_items(range: std::ops::Range<usize>, got: usize) -> Result<()> {
    if got != range.len() {
        return Err(CoreError::Dimension {
            what: format!("items of the block {range:?}"),
            expected: range.len(),
            got,
        });
    }
    Ok(())
}

/// The results `0..n` of `run` through `evaluator`, in order, typed:
/// [`Evaluator::gather`] with every item encoded by [`Wire`] (by its bits,
/// so what comes back from another process is what was computed there).
/// `run(a..b)` gives the items `a..b`; each must depend on its index and
/// the caller's data only, never on which other items share its block,
/// for the result to be the same on any evaluator.
///
/// # Errors
///
/// `run`'s; [`CoreError::Dimension`] when it gives a block of another
/// length; [`CoreError::External`] for an item that does not decode (a
/// reader of another type than the writer's).
///
/// # Examples
///
/// ```
/// use caaps_core::{RayonEvaluator, SerialEvaluator, gather_on};
/// // (index, its square root): the same on every evaluator, to the bit
/// let run = |r: std::ops::Range<usize>| Ok(r.map(|i| (i, (i as f64).sqrt())).collect());
/// let a = gather_on(&SerialEvaluator, 5, &run)?;
/// let b = gather_on(&RayonEvaluator::with_threads(2)?, 5, &run)?;
/// assert_eq!(a, b);
/// assert_eq!(a[4], (4, 2.0));
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn gather_on<T: Wire>(
    evaluator: &dyn Evaluator,
    n: usize,
    run: &(dyn Fn(std::ops::Range<usize>) -> Result<Vec<T>> + Sync),
) -> Result<Vec<T>> {
    let items = evaluator.gather(n, &|r: std::ops::Range<usize>| {
        let items = run(r.clone())?;
        check_items(r, items.len())?;
        Ok(items.iter().map(crate::wire::to_bytes).collect())
    })?;
    items.iter().map(|b| crate::wire::from_bytes(b)).collect()
}

/// What [`Evaluator::episodes`] runs: the episodes of a block of indices.
pub type EpisodeBlock<'a> = dyn Fn(std::ops::Range<usize>) -> Result<Vec<EpisodeStats>> + Sync + 'a;

/// Refuses a block of episodes that is not as long as its range.
///
/// # Errors
///
/// [`CoreError::Dimension`].
pub fn check_block(range: std::ops::Range<usize>, eps: &[EpisodeStats]) -> Result<()> {
    if eps.len() != range.len() {
        return Err(CoreError::Dimension {
            what: format!("episodes of the block {range:?}"),
            expected: range.len(),
            got: eps.len(),
        });
    }
    Ok(())
}

/// One member after the other on the calling thread.
///
/// # Examples
///
/// ```
/// use caaps_core::{CoreError, Evaluator, FnObjective, SerialEvaluator};
/// let f = FnObjective::new(2, |x: &[f64], _| x[0] + x[1]);
/// assert_eq!(SerialEvaluator.evaluate(&f, &[vec![1.0, 2.0]], &[0])?, [3.0]);
/// assert_eq!(SerialEvaluator.workers(), 1);
/// // Every member needs a seed and `dim` parameters.
/// let e = SerialEvaluator.evaluate(&f, &[vec![1.0, 2.0]], &[]).unwrap_err();
/// assert!(matches!(e, CoreError::Dimension { expected: 1, got: 0, .. }), "{e}");
/// assert!(SerialEvaluator.evaluate(&f, &[vec![1.0]], &[0]).is_err());
/// # Ok::<(), CoreError>(())
/// ```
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
        chunked(objective, population, seeds, 1, false)
    }
    fn workers(&self) -> usize {
        1
    }
}

/// Members in parallel on a rayon pool.
///
/// # Examples
///
/// ```
/// use caaps_core::{Evaluator, FnObjective, RayonEvaluator};
/// let f = FnObjective::new(1, |x: &[f64], seed| x[0] + seed as f64);
/// let two = RayonEvaluator::with_threads(2)?;
/// assert_eq!(two.workers(), 2);
/// let pop = vec![vec![0.5], vec![1.5], vec![2.5]];
/// assert_eq!(two.evaluate(&f, &pop, &[10, 20, 30])?, [10.5, 21.5, 32.5]);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug)]
pub struct RayonEvaluator {
    pool: Option<Arc<rayon::ThreadPool>>,
}

impl RayonEvaluator {
    /// Uses rayon's global pool (as many threads as cores, or
    /// `RAYON_NUM_THREADS`).
    pub const fn global() -> Self {
        RayonEvaluator { pool: None }
    }

    /// Uses a pool of its own with `threads` threads.
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] (field `threads`) for 0 threads, or when
    /// rayon cannot build the pool.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Evaluator, RayonEvaluator};
    /// assert_eq!(RayonEvaluator::with_threads(1)?.workers(), 1);
    /// assert!(RayonEvaluator::with_threads(0).is_err());
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn with_threads(threads: usize) -> Result<Self> {
        crate::config::at_least_one("threads", threads)?;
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
            chunked(
                objective,
                population,
                seeds,
                rayon::current_num_threads(),
                true,
            )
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
    /// The whole range, on this evaluator's pool.
    fn episodes(&self, n: usize, run: &EpisodeBlock<'_>) -> Result<Vec<EpisodeStats>> {
        let eps = match &self.pool {
            Some(pool) => pool.install(|| run(0..n))?,
            None => run(0..n)?,
        };
        check_block(0..n, &eps)?;
        Ok(eps)
    }
    /// The whole range, on this evaluator's pool.
    fn gather(&self, n: usize, run: &ItemBlock<'_>) -> Result<Vec<Vec<u8>>> {
        let items = match &self.pool {
            Some(pool) => pool.install(|| run(0..n))?,
            None => run(0..n)?,
        };
        check_items(0..n, items.len())?;
        Ok(items)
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
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{Agent, AgentFactory, Objective, Result, RolloutObjective, RolloutSpec, SinglePolicyAgent};
/// use caaps_core::testing::{constant_policy, sign_registry};
/// /// One parameter: the constant answer of a single policy.
/// struct Constant;
/// impl AgentFactory for Constant {
///     fn num_params(&self) -> usize { 1 }
///     fn build(&self, p: &[f64]) -> Result<Box<dyn Agent>> {
///         let policy = Arc::new(constant_policy(&[], p[0] as f32));
///         Ok(Box::new(SinglePolicyAgent::new(policy, 0, 0.0)))
///     }
/// }
/// let maker = sign_registry().maker("Sign-v0")?;
/// let obj = RolloutObjective::new(maker, Arc::new(Constant), RolloutSpec::default(), 4)?;
/// assert_eq!(obj.dim(), 1);
/// assert_eq!(obj.fitness(&[0.0], 1)?, 0.0); // an answer of 0 is never rewarded
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub trait AgentFactory: Send + Sync {
    /// Length of the parameter vector.
    fn num_params(&self) -> usize;
    /// The agent with parameters `params`.
    ///
    /// # Errors
    ///
    /// The implementation's, typically [`CoreError::Dimension`] for a
    /// `params` that is not [`AgentFactory::num_params`] long.
    fn build(&self, params: &[f64]) -> Result<Box<dyn Agent>>;
    /// The agents of several parameter vectors as one batched agent, group
    /// `i` acting as `build(&params[i])` would ([`crate::vector`]); `None`
    /// (the default) when the factory has no batched twin, and the
    /// rollouts go one episode at a time.
    ///
    /// # Errors
    ///
    /// As [`AgentFactory::build`].
    fn build_batch(&self, _params: &[Vec<f64>]) -> Result<Option<Box<dyn BatchAgent>>> {
        Ok(None)
    }
}

/// Makes [`MetaPolicy`]s with an [`MlpSelector`] of a fixed shape over a
/// fixed policy set: the CAAPS selector's parameterisation.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{AgentFactory, MlpSelector, PolicySet, SelectMode, SelectorFactory, rng::rng};
/// use caaps_core::testing::constant_policy;
/// let (plus, minus) = (constant_policy(&[], 1.0), constant_policy(&[], -1.0));
/// let factory = SelectorFactory {
///     template: MlpSelector::with_hidden(1, &[], 2), // linear scores
///     set: Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?),
///     costs: vec![0.5, 1.0].into(),
///     mode: SelectMode::Argmax,
///     min_dwell: 1,
///     decision_period: 1,
/// };
/// assert_eq!(factory.num_params(), 2 + 2);
/// let mut meta = factory.meta_policy(&[1.0, -1.0, 0.0, 0.0])?; // scores (x, -x)
/// assert_eq!(meta.choose(&[-0.3], &mut rng(0)), (1, true)); // x < 0: the -1 policy
/// assert!(factory.build(&[1.0]).is_err()); // the wrong number of parameters
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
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
    /// The selector runs every this many steps ([`MetaPolicy::with_decision_period`]).
    pub decision_period: usize,
}

impl SelectorFactory {
    /// The selector with parameters `params`.
    ///
    /// # Errors
    ///
    /// [`CoreError::Dimension`] if `params` is not as long as the
    /// template's parameters.
    pub fn selector(&self, params: &[f64]) -> Result<MlpSelector> {
        let mut s = self.template.clone();
        s.set_params_flat(params)?;
        Ok(s)
    }

    /// The meta-policy with parameters `params`, as a concrete type.
    ///
    /// # Errors
    ///
    /// As [`SelectorFactory::selector`].
    pub fn meta_policy(&self, params: &[f64]) -> Result<MetaPolicy<MlpSelector>> {
        Ok(MetaPolicy::new(
            self.selector(params)?,
            self.set.clone(),
            self.costs.clone(),
            self.mode,
        )
        .with_min_dwell(self.min_dwell)
        .with_decision_period(self.decision_period))
    }
}

impl AgentFactory for SelectorFactory {
    fn num_params(&self) -> usize {
        self.template.num_params()
    }
    fn build(&self, params: &[f64]) -> Result<Box<dyn Agent>> {
        Ok(Box::new(self.meta_policy(params)?))
    }
    fn build_batch(&self, params: &[Vec<f64>]) -> Result<Option<Box<dyn BatchAgent>>> {
        let selectors = params
            .iter()
            .map(|p| self.selector(p))
            .collect::<Result<Vec<_>>>()?;
        Ok(Some(Box::new(MetaBatch::new(
            selectors,
            self.set.clone(),
            self.costs.clone(),
            self.mode,
            self.min_dwell,
            self.decision_period,
        )?)))
    }
}

/// The problem of a black-box trainer: an objective and the evaluator
/// that scores populations on it.
///
/// # Examples
///
/// ```
/// use caaps_core::{BlackBox, FnObjective, SerialEvaluator};
/// let sphere = FnObjective::new(2, |x: &[f64], _| -(x[0] * x[0] + x[1] * x[1]));
/// let problem = BlackBox::new(&sphere, &SerialEvaluator);
/// // What a black-box trainer does with it each generation:
/// let pop = vec![vec![0.0, 0.0], vec![1.0, 1.0]];
/// let fit = problem.evaluator.evaluate(problem.objective, &pop, &[0, 1])?;
/// assert_eq!(fit, [0.0, -2.0]);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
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
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{CostModel, Objective, PolicySet, RolloutSpec, SelectMode, SelectorTask};
/// use caaps_core::testing::{constant_policy, sign_registry};
/// let (plus, minus) = (constant_policy(&[], 1.0), constant_policy(&[], -1.0));
/// let set = Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?);
/// let (reg, spec, cost) = (sign_registry(), RolloutSpec::default(), CostModel::Thesis);
/// let task = SelectorTask::new(&reg, "Sign-v0", set.clone(), &cost, spec, 3, None)?;
/// assert_eq!(task.num_params(), 1 * 8 + 8 + 8 * 2 + 2); // the thesis selector, 4K = 8 hidden
/// // A linear selector scoring (x, -x) is right at every step: with w = 0
/// // the fitness is the discounted count of 20 rewarded steps.
/// let linear = SelectorTask::new(&reg, "Sign-v0", set, &cost, spec, 3, Some(&[]))?;
/// let fit = linear.objective(SelectMode::Argmax).fitness(&[1.0, -1.0, 0.0, 0.0], 0)?;
/// assert!((fit - (1.0 - 0.99f64.powi(20)) / 0.01).abs() < 1e-9, "{fit}");
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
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
    /// Batched or one-at-a-time rollouts (the same numbers).
    pub execution: Execution,
}

impl SelectorTask {
    /// The CAAPS selector task: the thesis selector (hidden width `4 K`,
    /// or `hidden`) over `set` on environment `env_id`, costs from `cost`.
    /// The selector's input is normalised with the largest candidate's
    /// observation statistics when it has them.
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] for an invalid `spec` or `rollouts` of 0;
    /// [`CoreError::UnknownEnv`] or [`CoreError::UnavailableEnv`] for an
    /// `env_id` the registry cannot make, and the constructor's own error;
    /// [`CoreError::Dimension`] when the candidates' observation or action
    /// size does not fit the environment; and the errors of
    /// [`CostModel::costs`].
    ///
    /// # Examples
    ///
    /// ```
    /// use std::sync::Arc;
    /// use caaps_core::{Activation, CoreError, CostModel, Head, Mlp, PolicySet, RolloutSpec, SelectorTask};
    /// use caaps_core::testing::sign_registry;
    /// // Candidates for a 3-dimensional observation; Sign-v0 has 1.
    /// let three = Mlp::new(3, &[], 1, Activation::Tanh, Head::Gaussian);
    /// let set = Arc::new(PolicySet::new(vec![("three".into(), three)])?);
    /// let (reg, spec, cost) = (sign_registry(), RolloutSpec::default(), CostModel::Linear);
    /// let e = SelectorTask::new(&reg, "Sign-v0", set.clone(), &cost, spec, 1, None).err().unwrap();
    /// assert!(matches!(e, CoreError::Dimension { expected: 1, got: 3, .. }), "{e}");
    /// let e = SelectorTask::new(&reg, "Sign-v9", set, &cost, spec, 1, None).err().unwrap();
    /// assert!(matches!(e, CoreError::UnknownEnv { .. }), "{e}");
    /// # Ok::<(), CoreError>(())
    /// ```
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
        crate::config::at_least_one("rollouts_per_sample", rollouts)?;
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
                decision_period: 1,
            },
            spec,
            rollouts,
            execution: Execution::default(),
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
            execution: self.execution,
        }
    }
}

/// Fitness = mean discounted augmented return of the agent over
/// `rollouts` episodes (thesis Eq. 3.14-3.16).
///
/// Episode `j` of the evaluation with seed `s` resets with
/// `derive_seed(s, OBJECTIVE_ROLLOUT, j)`
/// ([`crate::streams::OBJECTIVE_ROLLOUT`]), so the same seed gives the
/// same fitness.
///
/// # Examples
///
/// ```
/// use std::sync::Arc;
/// use caaps_core::{MlpSelector, Objective, PolicySet, RolloutObjective, RolloutSpec, SelectMode, SelectorFactory};
/// use caaps_core::testing::{constant_policy, sign_registry};
/// let (plus, minus) = (constant_policy(&[], 1.0), constant_policy(&[], -1.0));
/// let factory = SelectorFactory {
///     template: MlpSelector::with_hidden(1, &[], 2),
///     set: Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?),
///     costs: vec![0.5, 1.0].into(),
///     mode: SelectMode::Argmax,
///     min_dwell: 1,
///     decision_period: 1,
/// };
/// let spec = RolloutSpec { w: 1.0, gamma: 1.0, ..RolloutSpec::default() };
/// let obj = RolloutObjective::new(sign_registry().maker("Sign-v0")?, Arc::new(factory), spec, 4)?;
/// // Always the +1 candidate (a bias of 1 on its score), at cost 0.5 per step.
/// let always_plus = [0.0, 0.0, 1.0, 0.0];
/// let fit = obj.fitness(&always_plus, 3)?;
/// assert_eq!(fit, obj.fitness(&always_plus, 3)?); // same seed, same episodes
/// assert!((-10.0..10.0).contains(&fit)); // a mean task return in (0, 20), less 20 x 0.5
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone)]
pub struct RolloutObjective {
    maker: EnvMaker,
    factory: Arc<dyn AgentFactory>,
    spec: RolloutSpec,
    rollouts: usize,
    execution: Execution,
}

impl RolloutObjective {
    /// The objective of agents made by `factory` in environments made by
    /// `maker`.
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] for an invalid `spec` or `rollouts` of 0.
    ///
    /// # Examples
    ///
    /// ```
    /// use std::sync::Arc;
    /// use caaps_core::{CostModel, PolicySet, RolloutObjective, RolloutSpec, SelectorTask};
    /// use caaps_core::testing::{constant_policy, sign_registry};
    /// let set = Arc::new(PolicySet::new(vec![("+1".into(), constant_policy(&[], 1.0))])?);
    /// let (reg, spec) = (sign_registry(), RolloutSpec::default());
    /// let task = SelectorTask::new(&reg, "Sign-v0", set, &CostModel::Linear, spec, 1, None)?;
    /// let factory = Arc::new(task.factory.clone());
    /// assert!(RolloutObjective::new(task.maker.clone(), factory.clone(), spec, 0).is_err());
    /// let obj = RolloutObjective::new(task.maker.clone(), factory, spec, 5)?;
    /// assert_eq!(obj.rollouts(), 5);
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn new(
        maker: EnvMaker,
        factory: Arc<dyn AgentFactory>,
        spec: RolloutSpec,
        rollouts: usize,
    ) -> Result<Self> {
        spec.validate()?;
        crate::config::at_least_one("rollouts_per_sample", rollouts)?;
        Ok(RolloutObjective {
            maker,
            factory,
            spec,
            rollouts,
            execution: Execution::default(),
        })
    }

    /// Runs the rollouts as `execution` says (batched by default).
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] for an invalid `execution`.
    ///
    /// # Examples
    ///
    /// The two paths give the same fitness, to the bit:
    ///
    /// ```
    /// use std::sync::Arc;
    /// use caaps_core::{CostModel, Execution, Objective, PolicySet, RolloutSpec, SelectMode, SelectorTask};
    /// use caaps_core::testing::{constant_policy, sign_registry};
    /// let (plus, minus) = (constant_policy(&[8], 1.0), constant_policy(&[8], -1.0));
    /// let set = Arc::new(PolicySet::new(vec![("+1".into(), plus), ("-1".into(), minus)])?);
    /// let (reg, spec) = (sign_registry(), RolloutSpec { w: 0.5, ..RolloutSpec::default() });
    /// let task = SelectorTask::new(&reg, "Sign-v0", set, &CostModel::Thesis, spec, 4, None)?;
    /// let batched = task.objective(SelectMode::Argmax);
    /// let serial = batched.clone().with_execution(Execution::one_at_a_time())?;
    /// let pop: Vec<Vec<f64>> = (0..6).map(|i| vec![0.1 * i as f64; task.num_params()]).collect();
    /// let seeds: Vec<u64> = (0..6).collect();
    /// assert_eq!(batched.fitness_batch(&pop, &seeds)?, serial.fitness_batch(&pop, &seeds)?);
    /// assert_eq!(batched.fitness_batch(&pop, &seeds)?[2], serial.fitness(&pop[2], 2)?);
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
    pub fn with_execution(mut self, execution: Execution) -> Result<Self> {
        execution.validate()?;
        self.execution = execution;
        Ok(self)
    }

    /// How the rollouts run.
    pub fn execution(&self) -> &Execution {
        &self.execution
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
    fn fitness_batch(&self, params: &[Vec<f64>], seeds: &[u64]) -> Result<Vec<f64>> {
        let batch = if self.execution.batched {
            self.factory.build_batch(params)?
        } else {
            None
        };
        let Some(mut agent) = batch else {
            return params
                .iter()
                .zip(seeds)
                .map(|(p, s)| self.fitness(p, *s))
                .collect();
        };
        let n = self.rollouts;
        let episodes: Vec<BatchEpisode> = seeds
            .iter()
            .enumerate()
            .flat_map(|(group, &seed)| {
                (0..n).map(move |j| {
                    BatchEpisode::new(group, derive_seed(seed, STREAM_ROLLOUT, j as u64))
                })
            })
            .collect();
        let mut envs = VecEnv::new(self.maker.clone());
        let stats = run_batch(
            &mut envs,
            agent.as_mut(),
            &episodes,
            &self.spec,
            self.execution.lanes,
        )?;
        Ok(stats
            .chunks(n)
            .map(|member| {
                let mut total = 0.0;
                for e in member {
                    total += e.augmented_return;
                }
                total / n as f64
            })
            .collect())
    }
    fn batch_hint(&self) -> usize {
        if self.execution.batched {
            self.execution.lanes.div_ceil(self.rollouts).max(1)
        } else {
            1
        }
    }
}
