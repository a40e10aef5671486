//! An evolutionary / policy-gradient hybrid for selectors, in the manner of
//! CEM-RL (Pourchot & Sigaud 2019), as a core [`Trainer`] on a
//! [`SelectorTask`].
//!
//! # Design
//!
//! One generation:
//!
//! 1. Draw the CEM population with caaps-cem's [`Cem::sample_population`].
//! 2. The first `rl_fraction` of the members (CEM-RL: half) each take
//!    `pg_steps` REINFORCE steps on the softmax selector, from their own
//!    sampled parameters, with their own episodes (`pg.episodes_per_iter`
//!    per step) and a fresh Adam, all members in parallel (through the
//!    trainer's [`Evaluator`], see below).
//! 3. Every member, moved or not, is evaluated as CEM evaluates: the
//!    argmax selector's mean discounted augmented return over the task's
//!    `rollouts` episodes.
//! 4. The distribution is refitted with [`Cem::update`] to the evaluated
//!    members, moved members included (CEM-RL's Lamarckian step: the
//!    gradient-improved actors go back into the population).
//!
//! **Shared experience.** CEM-RL shares a replay buffer and a TD3 critic
//! between all actors. REINFORCE is on-policy, so a replay buffer of other
//! members' transitions would need importance weights that explode for
//! far-apart selectors; what members *can* share is the critic. Here the
//! REINFORCE baseline is one value network `V(s, t)` (see
//! [`crate::reinforce::ValueBaseline`]) fitted after every generation to
//! the returns of **all** episodes of that generation: the gradient
//! members' training episodes and every member's evaluation episodes. Each
//! gradient member therefore subtracts a baseline learnt from about
//! `N x rollouts` episodes instead of its own few, which is where plain
//! REINFORCE's variance (the instability the thesis saw) comes from.
//!
//! **Why CEM-RL rather than ERL.** ERL (Khadka & Tumer 2018) runs one
//! separate RL agent that is injected into an evolving population every few
//! generations; CEM-RL applies the gradient to the population itself, which
//! fits the existing CEM (its sample/update split) without a second
//! learner, keeps one search distribution (the thesis' method) and, in the
//! CEM-RL paper, was the more sample-efficient of the two.
//!
//! Everything random derives from the generation's generator in a fixed
//! order, and members run in parallel only on their own seeds, so results
//! do not depend on the number of threads.
//!
//! **Where the population work runs.** Steps 2 and 3 are each one call of
//! [`caaps_core::gather_on`] on the trainer's [`Evaluator`]
//! ([`Hybrid::with_evaluator`]; rayon's global pool by default): step 2's
//! items are the gradient members (each gives back its new parameters and
//! its training episodes), step 3's are all members (each gives back its
//! evaluation episodes, from which its fitness is the mean augmented
//! return). The items travel by their bits ([`caaps_core::wire`]), so
//! caaps-mpi's `MpiEvaluator` spreads both over the ranks of an MPI job
//! and every rank, running the same trainer, receives every member's
//! parameters and episodes: the critic learns from the same experience
//! on every rank, and the run is the same, to the bit, on any number of
//! ranks and threads.

use caaps_cem::{Cem, CemConfig, CemState};
use caaps_core::rng::{Rng, derive_seed};
use caaps_core::{
    Evaluator, Metrics, MlpSelector, RayonEvaluator, SelectMode, SelectorTask, Trainer, gather_on,
};
use rand::RngExt;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::config::{Baseline, ReinforceConfig};
use crate::error::{PgError, Result};
use crate::reinforce::{
    BaselineState, SelectorEpisode, advantages, apply_gradient, refresh_norm,
    run_selector_episodes, selector_gradient,
};
use caaps_core::config::{Interval, at_least_one, in_range};
use caaps_nn::adam::Adam;

use caaps_core::streams::HYBRID_EVAL as STREAM_EVAL;

/// Configuration of the hybrid.
///
/// [`Default`] is CEM-RL's split: 20 members of which half take 2
/// REINFORCE steps each per generation (0.3 step size, GAE(0.9)), 5
/// elites, 30 generations, initial variance 1.
///
/// # Examples
///
/// ```
/// use caaps_pg::{HybridConfig, PgConfig};
///
/// let c = HybridConfig::default();
/// assert_eq!((c.cem.samples, c.cem.elites, c.rl_fraction, c.pg_steps), (20, 5, 0.5, 2));
///
/// // In a config file, under `kind = "hybrid"`, with the CEM part nested.
/// let c: PgConfig =
///     serde_json::from_str(r#"{"kind": "hybrid", "cem": {"samples": 10, "elites": 20}}"#)?;
/// // the CEM part is checked by caaps-cem's rules, named by its field
/// assert_eq!(c.validate().unwrap_err().field(), Some("elites"));
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct HybridConfig {
    /// The CEM part (its `epochs` are the generations).
    pub cem: CemConfig,
    /// Fraction of each population that takes gradient steps (CEM-RL:
    /// 0.5).
    pub rl_fraction: f64,
    /// REINFORCE steps per gradient member per generation.
    pub pg_steps: usize,
    /// The REINFORCE step (episodes per step, step size, temperature,
    /// baseline, entropy bonus, clipping; `iterations` is unused).
    pub pg: ReinforceConfig,
}

impl Default for HybridConfig {
    fn default() -> Self {
        HybridConfig {
            cem: CemConfig {
                samples: 20,
                elites: 5,
                epochs: 30,
                init_var: 1.0,
                ..CemConfig::default()
            },
            rl_fraction: 0.5,
            pg_steps: 2,
            pg: ReinforceConfig {
                episodes_per_iter: 2,
                learning_rate: 0.3,
                gae_lambda: 0.9,
                ..ReinforceConfig::default()
            },
        }
    }
}

impl HybridConfig {
    /// Checks every value (the CEM part with caaps-cem's own checks).
    ///
    /// # Errors
    ///
    /// [`PgError::Config`]: caaps-cem's rejection, naming the CEM field
    /// (`samples`, `elites`, ...), for a bad CEM part; `rl_fraction` outside
    /// `[0, 1]`; 0 `pg_steps`;
    /// and those of [`ReinforceConfig::validate_step`] for the REINFORCE
    /// step.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::HybridConfig;
    ///
    /// let bad = HybridConfig { rl_fraction: 1.5, ..Default::default() };
    /// assert_eq!(bad.validate().unwrap_err().field(), Some("rl_fraction"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        self.cem.check_ref().map_err(cem_rejection)?;
        in_range("rl_fraction", self.rl_fraction, Interval::closed(0.0, 1.0))?;
        at_least_one("pg_steps", self.pg_steps)?;
        self.pg.validate_step()
    }
}

/// A rejection of the CEM part as the hybrid's own [`PgError::Config`]
/// (its field as caaps-cem names it).
fn cem_rejection(e: caaps_cem::CemError) -> PgError {
    match e {
        caaps_cem::CemError::Config(c) => PgError::Config(c),
        other => PgError::Cem(other),
    }
}

/// Everything the hybrid needs to continue a run.
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = PolicySet::new(vec![
/// #     ("+1".into(), constant_policy(&[], 1.0)),
/// #     ("-1".into(), constant_policy(&[], -1.0)),
/// # ])?;
/// # let task = SelectorTask::new(
/// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 2, None,
/// # )?;
/// // `task`: the sign task of `Hybrid`'s example, 2 rollouts per fitness
/// use caaps_core::Executor;
/// use caaps_pg::{Hybrid, HybridConfig};
///
/// let out = Executor::new(Hybrid::new(HybridConfig::default())?, 0).max_iters(2).run(&task)?;
/// let state = &out.state;
/// assert_eq!((state.cem.epoch, state.cem.evaluations), (2, 2 * 20));
/// assert_eq!(out.last_metrics.get("steps"), Some(state.steps as f64));
/// let (best, fitness) = state.best.as_ref().unwrap();
/// assert_eq!(best.len(), task.num_params());
/// assert!(*fitness >= out.last_metrics.get("best").unwrap());
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct HybridState {
    /// The CEM search distribution.
    pub cem: CemState,
    /// The shared baseline (critic).
    pub baseline: BaselineState,
    /// Environment steps taken (gradient and evaluation episodes).
    pub steps: u64,
    /// Best evaluated member so far and its fitness.
    pub best: Option<(Vec<f64>, f64)>,
}

/// The CEM-RL style hybrid trainer (the [module docs](self) give one
/// generation).
///
/// # Examples
///
/// On the sign task, whose right selection is known: `x ~ U(-1, 1)` is
/// observed and the reward is 1 when the action has the sign of `x`; one
/// candidate always answers +1, the other -1.
///
/// ```
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// use caaps_core::{CostModel, Executor, PolicySet, RolloutSpec, SelectMode, SelectorTask};
/// use caaps_pg::{Hybrid, HybridConfig, run_selector_episode};
/// use std::sync::Arc;
///
/// let set = PolicySet::new(vec![
///     ("+1".into(), constant_policy(&[], 1.0)),
///     ("-1".into(), constant_policy(&[], -1.0)),
/// ])?;
/// let task = SelectorTask::new(
///     &sign_registry(),
///     SignEnv::ID,
///     Arc::new(set),
///     &CostModel::Thesis,
///     RolloutSpec::default(),
///     2,
///     None,
/// )?;
///
/// let cfg = HybridConfig::default();
/// let out = Executor::new(Hybrid::new(cfg)?, 4).max_iters(10).run(&task)?;
/// assert_eq!(out.iters, 10);
///
/// // The answer is the CEM mean, as a selector of the task's shape.
/// let selector = task.factory.selector(Hybrid::solution(&out.state))?;
/// let mut total = 0.0;
/// for seed in 0..10 {
///     total += run_selector_episode(&task, &selector, SelectMode::Argmax, seed)?.task_return;
/// }
/// assert!(total / 10.0 >= 18.5, "mean return {}", total / 10.0); // of 20
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Hybrid<'a> {
    cfg: HybridConfig,
    cem: Cem<'static>,
    evaluator: &'a dyn Evaluator,
}

/// The evaluator of [`Hybrid::new`]: rayon's global pool.
static LOCAL: RayonEvaluator = RayonEvaluator::global();

impl Hybrid<'static> {
    /// A trainer whose population work runs on rayon's global pool (see
    /// [`Hybrid::with_evaluator`] for another evaluator); validates `cfg`.
    ///
    /// # Errors
    ///
    /// Those of [`HybridConfig::validate`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::{Hybrid, HybridConfig, PgError};
    ///
    /// let mut cfg = HybridConfig::default();
    /// cfg.cem.samples = 0;
    /// let err = Hybrid::new(cfg).err().unwrap();
    /// assert!(matches!(&err, PgError::Config(c) if c.field == "samples"));
    /// assert_eq!(err.to_string(), "invalid config value for `samples`: must be at least 1");
    /// assert_eq!(Hybrid::new(HybridConfig::default())?.config().pg_steps, 2);
    /// # Ok::<(), PgError>(())
    /// ```
    pub fn new(cfg: HybridConfig) -> Result<Self> {
        cfg.validate()?;
        let cem = Cem::new(cfg.cem.clone()).map_err(cem_rejection)?;
        Ok(Hybrid {
            cfg,
            cem,
            evaluator: &LOCAL,
        })
    }
}

impl<'a> Hybrid<'a> {
    /// The same trainer with its population work done through
    /// `evaluator` ([`caaps_core::gather_on`]): the gradient members'
    /// REINFORCE steps and the evaluation of every member, each a block of
    /// independent items. Every item carries its own seeds, so the run is
    /// the same, to the bit, on any evaluator: a rayon pool of any size,
    /// or caaps-mpi's `MpiEvaluator` over any number of ranks (every rank
    /// runs the same trainer and receives every member's results, the
    /// experience the shared critic learns from included).
    ///
    /// # Examples
    ///
    /// ```
    /// # use std::sync::Arc;
    /// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    /// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
    /// # let set = PolicySet::new(vec![
    /// #     ("+1".into(), constant_policy(&[], 1.0)),
    /// #     ("-1".into(), constant_policy(&[], -1.0)),
    /// # ])?;
    /// # let task = SelectorTask::new(
    /// #     &sign_registry(), SignEnv::ID, Arc::new(set), &CostModel::Thesis, RolloutSpec::default(), 2, None,
    /// # )?;
    /// // `task`: the sign task of the type's example
    /// use caaps_core::{Executor, RayonEvaluator, SerialEvaluator};
    /// use caaps_pg::{Hybrid, HybridConfig};
    ///
    /// let cfg = HybridConfig::default();
    /// let run = |h: Hybrid<'_>| Executor::new(h, 3).max_iters(2).run(&task).map(|o| o.state);
    /// let serial = run(Hybrid::new(cfg.clone())?.with_evaluator(&SerialEvaluator))?;
    /// let three = RayonEvaluator::with_threads(3)?;
    /// assert_eq!(run(Hybrid::new(cfg)?.with_evaluator(&three))?, serial);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    pub fn with_evaluator<'b>(self, evaluator: &'b dyn Evaluator) -> Hybrid<'b> {
        Hybrid {
            cfg: self.cfg,
            cem: self.cem,
            evaluator,
        }
    }

    /// The configuration (see [`Hybrid::new`]'s example).
    pub fn config(&self) -> &HybridConfig {
        &self.cfg
    }

    /// The answer of a run: the CEM mean (as CEM returns it), the flat
    /// parameters of a selector of the task's shape (see the type's
    /// example).
    pub fn solution(state: &HybridState) -> &[f64] {
        &state.cem.mean
    }
}

/// The argmax episodes of every member of `population` (`task.rollouts`
/// each, from the member's evaluation seed), through `evaluator`: one item
/// per member, its episodes.
fn member_episodes(
    evaluator: &dyn Evaluator,
    task: &SelectorTask,
    population: &[Vec<f64>],
    seeds: &[u64],
) -> Result<Vec<Vec<SelectorEpisode>>> {
    let r = task.rollouts;
    let block = |range: std::ops::Range<usize>| -> caaps_core::Result<Vec<Vec<SelectorEpisode>>> {
        let members: Vec<MlpSelector> = population[range.clone()]
            .iter()
            .map(|p| {
                let mut s = task.factory.selector(p)?;
                refresh_norm(&mut s);
                Ok(s)
            })
            .collect::<caaps_core::Result<_>>()?;
        let jobs: Vec<(usize, u64)> = range
            .clone()
            .enumerate()
            .flat_map(|(k, m)| {
                (0..r).map(move |j| (k, derive_seed(seeds[m], STREAM_EVAL, j as u64)))
            })
            .collect();
        let eps = crate::reinforce::run_member_episodes(task, &members, SelectMode::Argmax, &jobs)?;
        Ok(eps
            .chunks(r.max(1))
            .map(<[SelectorEpisode]>::to_vec)
            .collect())
    };
    Ok(gather_on(evaluator, population.len(), &block)?)
}

/// The CEM fitness of a member: the mean augmented return of its
/// evaluation episodes.
fn fitness_of(eps: &[SelectorEpisode]) -> f64 {
    eps.iter().map(|e| e.augmented_return).sum::<f64>() / eps.len() as f64
}

impl Trainer for Hybrid<'_> {
    /// The means of an empty half of the population (no RL members, or
    /// no ES members) are undefined, and so is the value loss of a
    /// baseline without a value function.
    fn metric_may_be_undefined(&self, name: &str) -> bool {
        matches!(name, "rl_mean" | "es_mean" | "value_loss")
    }
    type Problem = SelectorTask;
    type State = HybridState;
    type Error = PgError;

    fn name(&self) -> &'static str {
        "hybrid"
    }

    /// The config, less the CEM epochs (the iteration count).
    fn settings(&self) -> serde_json::Value {
        let mut c = self.cfg.clone();
        c.cem.epochs = 0;
        serde_json::to_value(&c).unwrap_or_default()
    }

    fn max_iters(&self) -> usize {
        self.cfg.cem.epochs
    }

    fn init(&mut self, task: &SelectorTask, rng: &mut Rng) -> Result<HybridState, PgError> {
        let cem = self.cem.initial_state(task.num_params())?;
        let kind = match self.cfg.pg.baseline {
            // the shared critic is the point of the design; a running mean
            // or none are allowed for ablations
            b @ (Baseline::None | Baseline::Mean | Baseline::Value) => b,
        };
        Ok(HybridState {
            cem,
            baseline: BaselineState::new(kind, &self.cfg.pg, task, rng)?,
            steps: 0,
            best: None,
        })
    }

    fn next_iter(
        &mut self,
        task: &SelectorTask,
        state: &mut HybridState,
        rng: &mut Rng,
    ) -> Result<Metrics, PgError> {
        let cfg = &self.cfg;
        let pop = self.cem.sample_population(&state.cem, rng);
        let n = pop.len();
        let n_rl = ((cfg.rl_fraction * n as f64).round() as usize).min(n);
        // Seeds of every gradient episode, drawn in a fixed order.
        let pg_seeds: Vec<Vec<Vec<u64>>> = (0..n_rl)
            .map(|_| {
                (0..cfg.pg_steps)
                    .map(|_| {
                        (0..cfg.pg.episodes_per_iter)
                            .map(|_| rng.random())
                            .collect()
                    })
                    .collect()
            })
            .collect();
        let eval_seeds = self.cem.evaluation_seeds(n, rng);
        let mode = SelectMode::Softmax {
            temperature: cfg.pg.temperature,
        };
        let baseline = &state.baseline;
        // Gradient members, through the evaluator (in parallel, and over
        // the ranks of an MPI job); the critic is read-only here.
        let step = |params: &Vec<f64>,
                    seeds: &Vec<Vec<u64>>|
         -> Result<(Vec<f64>, Vec<SelectorEpisode>)> {
            let mut sel = task.factory.selector(params)?;
            refresh_norm(&mut sel);
            let mut adam = Adam::new(sel.num_params());
            let mut all = Vec::new();
            for s in seeds {
                let eps = run_selector_episodes(task, &sel, mode, s)?;
                let base = baseline.predict(&eps);
                let adv = advantages(&eps, &base, cfg.pg.gae_lambda, cfg.pg.normalize_advantage);
                let (mut g, _) =
                    selector_gradient(&sel, &eps, &adv, cfg.pg.temperature, cfg.pg.entropy_coef);
                apply_gradient(
                    &mut sel,
                    &mut adam,
                    &mut g,
                    cfg.pg.learning_rate,
                    cfg.pg.max_grad_norm,
                );
                all.extend(eps);
            }
            Ok((sel.params_flat(), all))
        };
        let moved = gather_on(self.evaluator, n_rl, &|r: std::ops::Range<usize>| {
            pop[r.clone()]
                .par_iter()
                .zip(pg_seeds[r].par_iter())
                .with_max_len(1)
                .map(|(params, seeds)| step(params, seeds).map_err(caaps_core::CoreError::from))
                .collect::<caaps_core::Result<Vec<_>>>()
        })?;
        let mut population = pop;
        let mut experience = Vec::new();
        for (i, (p, eps)) in moved.into_iter().enumerate() {
            population[i] = p;
            experience.extend(eps);
        }
        let evaluated = member_episodes(self.evaluator, task, &population, &eval_seeds)?;
        let fitness: Vec<f64> = evaluated.iter().map(|e| fitness_of(e)).collect();
        experience.extend(evaluated.into_iter().flatten());
        let steps: u64 = experience.iter().map(|e| e.length as u64).sum();
        state.steps += steps;
        let vloss = state.baseline.learn(&experience, &cfg.pg);
        let stats = self.cem.update(&mut state.cem, &population, &fitness)?;
        if state.best.as_ref().is_none_or(|(_, f)| stats.best > *f) {
            state.best = Some((population[stats.best_index].clone(), stats.best));
        }
        let mean_of = |r: std::ops::Range<usize>| {
            if r.is_empty() {
                f64::NAN
            } else {
                let len = r.len() as f64;
                fitness[r].iter().sum::<f64>() / len
            }
        };
        Ok(Metrics::new()
            .with("best", stats.best)
            .with("mean", stats.mean)
            .with("elite_mean", stats.elite_mean)
            .with("mean_var", stats.mean_var)
            .with("rl_mean", mean_of(0..n_rl))
            .with("es_mean", mean_of(n_rl..n))
            .with(
                "best_is_rl",
                if stats.best_index < n_rl { 1.0 } else { 0.0 },
            )
            .with("value_loss", vloss)
            .with("steps", state.steps as f64))
    }
}
