//! The trainer: thesis Algorithm 2 as a [`caaps_core::Trainer`], with its
//! epoch split into [`Cem::sample_population`] and [`Cem::update`] for
//! callers that work on the members in between.

use std::marker::PhantomData;

use caaps_core::{BlackBox, Metrics, Rng, Trainer, derive_seed};
use rand::RngExt;
use rand_distr::StandardNormal;

use crate::config::{CemConfig, ValidCemConfig};
use crate::error::{CemError, Result};
use crate::state::{CemState, Member};

/// Seed stream of the per-sample evaluation seeds of an epoch.
use caaps_core::streams::CEM_EVAL as STREAM_EVAL;

/// The Cross-Entropy Method (thesis Algorithm 2) over any
/// [`caaps_core::Objective`].
///
/// The search distribution is a diagonal Gaussian `N(mean, diag(var))` over
/// the objective's flat parameters, starting at `init_mean` and `init_var`
/// in every coordinate. Each epoch `t`:
///
/// 1. draw `N` samples `x_i = mean + sqrt(var) * eps_i`, `eps_i ~ N(0, I)`
///    (mirrored pairs with `antithetic`; the last sample replaced by the
///    previous epoch's best with `elitism`);
/// 2. score them all with the evaluator (sample `i` gets its own seed, or
///    all the same seed with `common_random_numbers`);
/// 3. rank by fitness (higher is better; ties keep population order) and
///    keep the `E` best, with weights `w_k` (`1/E`, or sepCEM's log weights);
/// 4. `mean_j = sum_k w_k x_kj`,
///    `var_j = max(sum_k w_k (x_kj - mean_j)^2 + Z_t, var_floor)`, with `Z_t`
///    the optional noise schedule.
///
/// The variance is the weighted maximum-likelihood fit around the *new*
/// mean, as in Algorithm 2 (sepCEM centres it on the old mean instead and
/// scales it by a further `1/E`; neither is done here).
///
/// The result is the final mean ([`Cem::solution`]), or the best sample ever
/// evaluated with `keep_best`.
///
/// # Running it
///
/// `Cem` is a [`Trainer`] whose problem is a [`BlackBox`] (objective +
/// evaluator); the `'a` lifetime is the black box's and is inferred:
/// `Executor::new(Cem::new(config)?, seed).run(&BlackBox::new(&objective,
/// &evaluator))`. The executor gives progress, metrics per epoch (`best`,
/// `mean`, `elite_mean` fitness and `mean_var`, plus `noise` and
/// `best_so_far` when those options are on), checkpoints and exact resume.
///
/// # Reusing an epoch (hybrids)
///
/// [`Trainer::next_iter`] is exactly
///
/// ```text
/// population = cem.sample_population(&state, rng)
/// seeds      = cem.evaluation_seeds(population.len(), rng)
/// fitness    = evaluator.evaluate(objective, &population, &seeds)
/// stats      = cem.update(&mut state, &population, &fitness)
/// ```
///
/// and each step is public, so a caller can change members between sampling
/// and update (CEM-RL: gradient steps on half of the population), add or
/// drop members (any number `>= E` is accepted), or evaluate them its own
/// way. Draw from the iteration's RNG in the same order to keep runs
/// reproducible. None of these methods needs the problem, so a hybrid
/// trainer can hold a `Cem<'static>` and keep the [`CemState`] inside its
/// own state:
///
/// ```
/// use caaps_cem::{Cem, CemConfig};
/// use caaps_core::rng::rng;
///
/// let cem: Cem<'static> = Cem::new(CemConfig::default().samples(10).elites(2))?;
/// let mut state = cem.initial_state(3)?;
/// let mut r = rng(0);
/// let mut population = cem.sample_population(&state, &mut r);
/// // e.g. a gradient step on the first half of the members
/// for member in &mut population[..5] {
///     member.iter_mut().for_each(|x| *x *= 0.5);
/// }
/// let fitness: Vec<f64> = population.iter().map(|p| -p.iter().map(|x| x * x).sum::<f64>()).collect();
/// let stats = cem.update(&mut state, &population, &fitness)?;
/// assert_eq!((state.epoch, stats.epoch), (1, 0));
/// # Ok::<(), caaps_cem::CemError>(())
/// ```
#[derive(Clone, Debug)]
pub struct Cem<'a> {
    config: ValidCemConfig,
    init_mean: Option<Vec<f64>>,
    weights: Vec<f64>,
    problem: PhantomData<fn() -> BlackBox<'a>>,
}

impl Default for Cem<'_> {
    /// The thesis' Table A.2 configuration.
    fn default() -> Self {
        Cem::from_valid(ValidCemConfig::try_from(CemConfig::default()).expect("defaults are valid"))
    }
}

/// What one epoch's update saw and did; [`EpochStats::metrics`] is what
/// the trainer reports.
///
/// # Examples
///
/// ```
/// use caaps_cem::{Cem, CemConfig};
///
/// let config = CemConfig::default().samples(4).elites(2);
/// let cem = Cem::new(config.clone())?;
/// let mut state = cem.initial_state(2)?;
/// let population = vec![vec![1.0, 0.0], vec![3.0, 2.0], vec![-5.0, 9.0], vec![0.0, 0.0]];
/// let stats = cem.update(&mut state, &population, &[1.0, 2.0, -1.0, 0.5])?;
/// assert_eq!((stats.epoch, stats.best, stats.best_index), (0, 2.0, 1));
/// assert_eq!((stats.mean, stats.elite_mean), (2.5 / 4.0, 1.5));
///
/// let metrics = stats.metrics(&config);
/// let names: Vec<&str> = metrics.0.iter().map(|(n, _)| n.as_str()).collect();
/// assert_eq!(names, ["best", "mean", "elite_mean", "mean_var"]);
/// # Ok::<(), caaps_cem::CemError>(())
/// ```
#[derive(Clone, Debug, PartialEq)]
pub struct EpochStats {
    /// The epoch (0-based).
    pub epoch: usize,
    /// Highest fitness of the epoch.
    pub best: f64,
    /// Mean fitness over the population.
    pub mean: f64,
    /// Mean fitness of the elites (unweighted).
    pub elite_mean: f64,
    /// Mean over coordinates of the variance after the update.
    pub mean_var: f64,
    /// The noise `Z_t` added to the variance (0 without a schedule).
    pub noise: f64,
    /// Best fitness seen so far (with `keep_best`).
    pub best_so_far: Option<f64>,
    /// Index of the epoch's best member in the population.
    pub best_index: usize,
}

impl EpochStats {
    /// The metrics reported per epoch: `best`, `mean`, `elite_mean`,
    /// `mean_var`, then `noise` if a schedule is set and `best_so_far` with
    /// `keep_best` (see the type's example).
    pub fn metrics(&self, config: &CemConfig) -> Metrics {
        let mut m = Metrics::new()
            .with("best", self.best)
            .with("mean", self.mean)
            .with("elite_mean", self.elite_mean)
            .with("mean_var", self.mean_var);
        if config.noise.is_some() {
            m.push("noise", self.noise);
        }
        if let Some(b) = self.best_so_far {
            m.push("best_so_far", b);
        }
        m
    }
}

impl<'a> Cem<'a> {
    /// A trainer with configuration `config`, validated here.
    ///
    /// # Errors
    ///
    /// Every rejection of [`CemConfig::check`], a [`CemError`] naming the
    /// field ([`CemError::field`]).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig, CemError};
    ///
    /// let cem = Cem::new(CemConfig::default().samples(50).elites(5))?;
    /// assert_eq!((cem.config().samples, cem.elite_weights().len()), (50, 5));
    ///
    /// let err = Cem::new(CemConfig::default().samples(0)).unwrap_err();
    /// assert!(matches!(err, CemError::Config(_)));
    /// assert_eq!(err.field(), Some("samples"));
    /// # Ok::<(), CemError>(())
    /// ```
    pub fn new(config: CemConfig) -> Result<Self> {
        Ok(Self::from_valid(config.check()?))
    }

    /// A trainer from an already validated configuration (see
    /// [`CemConfig::check`]'s example).
    pub fn from_valid(config: ValidCemConfig) -> Self {
        let weights = config.weights.weights(config.elites);
        Cem {
            config,
            init_mean: None,
            weights,
            problem: PhantomData,
        }
    }

    /// Starts the search at `mean` instead of `init_mean` in every
    /// coordinate (for example a policy's current weights); its length is
    /// checked against the objective at [`Trainer::init`].
    ///
    /// # Errors
    ///
    /// [`CemError::Config`] (field `init_mean`) for a
    /// NaN or infinite entry. A length that is not the objective's is
    /// [`CemError::InitialMeanLength`], from [`Cem::initial_state`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig, CemError};
    ///
    /// let cem = Cem::new(CemConfig::default())?.with_initial_mean(vec![0.5, -0.5])?;
    /// assert_eq!(cem.initial_state(2)?.mean, [0.5, -0.5]);
    /// assert!(matches!(
    ///     cem.initial_state(3),
    ///     Err(CemError::InitialMeanLength { expected: 3, got: 2 })
    /// ));
    ///
    /// let err =
    ///     Cem::new(CemConfig::default())?.with_initial_mean(vec![0.0, f64::NAN]).unwrap_err();
    /// assert_eq!(err.field(), Some("init_mean"));
    /// # Ok::<(), CemError>(())
    /// ```
    pub fn with_initial_mean(mut self, mean: Vec<f64>) -> Result<Self> {
        if let Some((index, value)) = mean.iter().enumerate().find(|(_, v)| !v.is_finite()) {
            return Err(caaps_core::ConfigError::other(
                "init_mean",
                format!("entry {index} of the initial mean is {value}, not finite"),
            )
            .into());
        }
        self.init_mean = Some(mean);
        Ok(self)
    }

    /// The configuration (see [`Cem::new`]'s example).
    pub fn config(&self) -> &CemConfig {
        &self.config
    }

    /// The elite weights, best elite first (they sum to 1; see
    /// [`CemConfig::check`]'s example).
    pub fn elite_weights(&self) -> &[f64] {
        &self.weights
    }

    /// The state before the first epoch for an objective of `dim`
    /// parameters.
    ///
    /// # Errors
    ///
    /// [`CemError::ZeroDimension`] for `dim = 0`, and
    /// [`CemError::InitialMeanLength`] when an explicit initial mean
    /// ([`Cem::with_initial_mean`]) is not `dim` long.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig, CemError};
    ///
    /// let cem = Cem::new(CemConfig::default().init_mean(1.0).init_var(0.5))?;
    /// let state = cem.initial_state(3)?;
    /// assert_eq!((state.mean, state.var, state.epoch), (vec![1.0; 3], vec![0.5; 3], 0));
    /// assert!(matches!(cem.initial_state(0), Err(CemError::ZeroDimension)));
    /// # Ok::<(), CemError>(())
    /// ```
    pub fn initial_state(&self, dim: usize) -> Result<CemState> {
        if dim == 0 {
            return Err(CemError::ZeroDimension);
        }
        let mean = match &self.init_mean {
            Some(m) if m.len() != dim => {
                return Err(CemError::InitialMeanLength {
                    expected: dim,
                    got: m.len(),
                });
            }
            Some(m) => m.clone(),
            None => vec![self.config.init_mean; dim],
        };
        Ok(CemState::new(mean, vec![self.config.init_var; dim]))
    }

    /// Draws the epoch's `samples` members from the state's distribution
    /// (see the type's docs for antithetic pairs and elitism).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig};
    /// use caaps_core::rng::rng;
    ///
    /// let cem = Cem::new(CemConfig::default().samples(6).elites(2).antithetic(true))?;
    /// let mut state = cem.initial_state(3)?;
    /// state.mean = vec![1.0, -2.0, 0.5];
    /// let population = cem.sample_population(&state, &mut rng(1));
    /// assert_eq!(population.len(), 6);
    /// // antithetic: member i + 3 is member i mirrored through the mean
    /// for i in 0..3 {
    ///     for j in 0..3 {
    ///         let mid = 0.5 * (population[i][j] + population[i + 3][j]);
    ///         assert!((mid - state.mean[j]).abs() < 1e-12);
    ///     }
    /// }
    /// // the same generator draws the same members
    /// assert_eq!(population, cem.sample_population(&state, &mut rng(1)));
    /// # Ok::<(), caaps_cem::CemError>(())
    /// ```
    pub fn sample_population(&self, state: &CemState, rng: &mut Rng) -> Vec<Vec<f64>> {
        let n = self.config.samples;
        let std: Vec<f64> = state.var.iter().map(|v| v.sqrt()).collect();
        let mut pop = Vec::with_capacity(n);
        if self.config.antithetic {
            let mut mirrored = Vec::with_capacity(n / 2);
            for _ in 0..n / 2 {
                let mut plus = Vec::with_capacity(state.dim());
                let mut minus = Vec::with_capacity(state.dim());
                for (m, s) in state.mean.iter().zip(&std) {
                    let step = s * rng.sample::<f64, _>(StandardNormal);
                    plus.push(m + step);
                    minus.push(m - step);
                }
                pop.push(plus);
                mirrored.push(minus);
            }
            pop.append(&mut mirrored);
        } else {
            for _ in 0..n {
                pop.push(
                    state
                        .mean
                        .iter()
                        .zip(&std)
                        .map(|(m, s)| m + s * rng.sample::<f64, _>(StandardNormal))
                        .collect(),
                );
            }
        }
        if self.config.elitism
            && let Some(e) = &state.elite
            && e.params.len() == state.dim()
            && let Some(last) = pop.last_mut()
        {
            last.clone_from(&e.params);
        }
        pop
    }

    /// The evaluation seeds of an epoch's `n` members: one base seed drawn
    /// from `rng`, then member `i` gets `derive_seed(base, _, i)` (never a
    /// thread index), or every member the same seed with
    /// `common_random_numbers`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig};
    /// use caaps_core::rng::rng;
    ///
    /// let own = Cem::new(CemConfig::default().samples(4).elites(1))?;
    /// let seeds = own.evaluation_seeds(4, &mut rng(0));
    /// assert!((1..4).all(|i| !seeds[..i].contains(&seeds[i]))); // one seed per member
    ///
    /// let crn = Cem::new(CemConfig::default().samples(4).elites(1).common_random_numbers(true))?;
    /// let shared = crn.evaluation_seeds(4, &mut rng(0));
    /// assert_eq!(shared, [seeds[0]; 4]); // member 0's seed for everyone
    /// # Ok::<(), caaps_cem::CemError>(())
    /// ```
    pub fn evaluation_seeds(&self, n: usize, rng: &mut Rng) -> Vec<u64> {
        let base: u64 = rng.random();
        if self.config.common_random_numbers {
            vec![derive_seed(base, STREAM_EVAL, 0); n]
        } else {
            (0..n as u64)
                .map(|i| derive_seed(base, STREAM_EVAL, i))
                .collect()
        }
    }

    /// Refits the distribution to the elites of an evaluated population
    /// and advances the state by one epoch (see the type's docs for the
    /// formulas). `population` may differ from what
    /// [`Cem::sample_population`] drew (members changed, added or removed)
    /// as long as it has at least `elites` members of the state's
    /// dimension.
    ///
    /// # Errors
    ///
    /// [`CemError::FitnessLength`] when `fitness` and `population` differ
    /// in length, [`CemError::TooFewMembers`] for fewer members than
    /// elites, [`CemError::MemberLength`] for a member of another
    /// dimension, and [`CemError::NonFiniteFitness`] for a NaN or infinite
    /// fitness. The state is unchanged on error.
    ///
    /// # Examples
    ///
    /// The two best of four members are the elites; the mean and variance
    /// are theirs:
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig, CemError};
    ///
    /// let cem = Cem::new(CemConfig::default().samples(4).elites(2))?;
    /// let mut state = cem.initial_state(2)?;
    /// let population = vec![vec![1.0, 0.0], vec![3.0, 2.0], vec![-5.0, 9.0], vec![0.0, 0.0]];
    /// cem.update(&mut state, &population, &[1.0, 2.0, -1.0, 0.5])?;
    /// assert_eq!(
    ///     (state.mean.as_slice(), state.var.as_slice()),
    ///     (&[2.0, 1.0][..], &[1.0, 1.0][..])
    /// );
    /// assert_eq!((state.epoch, state.evaluations), (1, 4));
    ///
    /// let err = cem.update(&mut state, &population, &[1.0, f64::NAN, 0.0, 0.0]).unwrap_err();
    /// assert!(matches!(err, CemError::NonFiniteFitness { index: 1, .. }));
    /// assert_eq!(state.epoch, 1);
    /// # Ok::<(), CemError>(())
    /// ```
    pub fn update(
        &self,
        state: &mut CemState,
        population: &[Vec<f64>],
        fitness: &[f64],
    ) -> Result<EpochStats> {
        let (n, d, e) = (population.len(), state.dim(), self.config.elites);
        if fitness.len() != n {
            return Err(CemError::FitnessLength {
                members: n,
                fitness: fitness.len(),
            });
        }
        if n < e {
            return Err(CemError::TooFewMembers {
                members: n,
                elites: e,
            });
        }
        if let Some((index, p)) = population.iter().enumerate().find(|(_, p)| p.len() != d) {
            return Err(CemError::MemberLength {
                index,
                expected: d,
                got: p.len(),
            });
        }
        if let Some((index, f)) = fitness.iter().enumerate().find(|(_, f)| !f.is_finite()) {
            return Err(CemError::NonFiniteFitness { index, value: *f });
        }

        // Stable: equal fitness keeps population order, so the ranking is a
        // function of the numbers alone.
        let mut order: Vec<usize> = (0..n).collect();
        order.sort_by(|&a, &b| fitness[b].total_cmp(&fitness[a]));
        let elites = &order[..e];

        let mut mean = vec![0.0; d];
        for (w, &i) in self.weights.iter().zip(elites) {
            for (m, x) in mean.iter_mut().zip(&population[i]) {
                *m += w * x;
            }
        }
        let mut var = vec![0.0; d];
        for (w, &i) in self.weights.iter().zip(elites) {
            for ((v, x), m) in var.iter_mut().zip(&population[i]).zip(&mean) {
                let z = x - m;
                *v += w * z * z;
            }
        }
        let t = state.epoch;
        let noise = self.config.noise.map_or(0.0, |s| s.at(t));
        let floor = self.config.var_floor;
        for v in &mut var {
            *v = (*v + noise).max(floor);
        }
        state.mean = mean;
        state.var = var;

        let bi = order[0];
        let best = fitness[bi];
        if self.config.elitism {
            state.elite = Some(Member {
                params: population[bi].clone(),
                fitness: best,
                epoch: t,
            });
        }
        if self.config.keep_best && state.best.as_ref().is_none_or(|b| best > b.fitness) {
            state.best = Some(Member {
                params: population[bi].clone(),
                fitness: best,
                epoch: t,
            });
        }
        state.epoch += 1;
        state.evaluations += n as u64;

        Ok(EpochStats {
            epoch: t,
            best,
            mean: fitness.iter().sum::<f64>() / n as f64,
            elite_mean: elites.iter().map(|&i| fitness[i]).sum::<f64>() / e as f64,
            mean_var: state.mean_var(),
            noise,
            best_so_far: state.best.as_ref().map(|b| b.fitness),
            best_index: bi,
        })
    }

    /// One whole epoch on `problem` (what [`Trainer::next_iter`] runs),
    /// with the typed error.
    ///
    /// # Errors
    ///
    /// [`CemError::StateDimension`] when the state's dimension is not the
    /// objective's, the objective's or evaluator's own failure
    /// ([`CemError::Core`]), and those of [`Cem::update`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig, CemError};
    /// use caaps_core::rng::rng;
    /// use caaps_core::{BlackBox, FnObjective, SerialEvaluator};
    ///
    /// // Maximise -|x|^2 in 2 dimensions, ten epochs by hand.
    /// let objective =
    ///     FnObjective::new(2, |x: &[f64], _seed| -x.iter().map(|v| v * v).sum::<f64>());
    /// let problem = BlackBox::new(&objective, &SerialEvaluator);
    /// let cem = Cem::new(CemConfig::default().samples(30).elites(5))?;
    /// let mut state = cem.initial_state(2)?;
    /// let mut r = rng(0);
    /// for _ in 0..10 {
    ///     cem.epoch(&problem, &mut state, &mut r)?;
    /// }
    /// assert_eq!((state.epoch, state.evaluations), (10, 300));
    /// assert!(state.mean.iter().all(|m| m.abs() < 0.1), "{:?}", state.mean);
    /// assert!(state.mean_var() < 0.1); // from 10: the search narrowed
    ///
    /// let mut wrong = cem.initial_state(3)?;
    /// assert!(matches!(
    ///     cem.epoch(&problem, &mut wrong, &mut r),
    ///     Err(CemError::StateDimension { expected: 2, got: 3 })
    /// ));
    /// # Ok::<(), CemError>(())
    /// ```
    pub fn epoch(
        &self,
        problem: &BlackBox<'_>,
        state: &mut CemState,
        rng: &mut Rng,
    ) -> Result<EpochStats> {
        let d = problem.objective.dim();
        if state.dim() != d {
            return Err(CemError::StateDimension {
                expected: d,
                got: state.dim(),
            });
        }
        let population = self.sample_population(state, rng);
        let seeds = self.evaluation_seeds(population.len(), rng);
        let fitness = problem
            .evaluator
            .evaluate(problem.objective, &population, &seeds)?;
        self.update(state, &population, &fitness)
    }

    /// The answer of a run: the best sample seen with `keep_best` (once
    /// there is one), the distribution's mean otherwise.
    ///
    /// # Examples
    ///
    /// After a run, read it from the trainer and state the executor gives
    /// back:
    ///
    /// ```
    /// use caaps_cem::{Cem, CemConfig};
    /// use caaps_core::{BlackBox, Executor, FnObjective, SerialEvaluator, Termination};
    ///
    /// // Maximise -(x - 3)^2.
    /// let objective = FnObjective::new(1, |x: &[f64], _seed| -(x[0] - 3.0).powi(2));
    /// let problem = BlackBox::new(&objective, &SerialEvaluator);
    /// let config = CemConfig::default().samples(30).elites(6).epochs(15);
    ///
    /// let out = Executor::new(Cem::new(config.clone())?, 1).run(&problem)?;
    /// assert_eq!(out.termination, Termination::MaxIters);
    /// let x = out.trainer.solution(&out.state);
    /// assert!((x[0] - 3.0).abs() < 1e-3, "{x:?}");
    /// assert_eq!(x, out.state.mean.as_slice()); // Algorithm 2: the mean
    ///
    /// // With `keep_best`: the best sample ever evaluated.
    /// let out = Executor::new(Cem::new(config.keep_best(true))?, 1).run(&problem)?;
    /// let best = out.state.best.as_ref().unwrap();
    /// assert_eq!(out.trainer.solution(&out.state), best.params.as_slice());
    /// assert!(best.fitness > -1e-4);
    /// # Ok::<(), caaps_cem::CemError>(())
    /// ```
    pub fn solution<'s>(&self, state: &'s CemState) -> &'s [f64] {
        match (&state.best, self.config.keep_best) {
            (Some(b), true) => &b.params,
            _ => &state.mean,
        }
    }
}

impl<'a> Trainer for Cem<'a> {
    type Problem = BlackBox<'a>;
    type State = CemState;
    type Error = CemError;

    fn name(&self) -> &'static str {
        CemConfig::KIND
    }

    /// The config and, for a run from a given mean, its length and digest.
    fn settings(&self) -> serde_json::Value {
        let mut s = serde_json::json!({ "config": &*self.config });
        if let Some(m) = &self.init_mean {
            s["init_mean"] = format!(
                "{}:{:016x}",
                m.len(),
                caaps_core::digest::Digest::new().f64s(m).finish()
            )
            .into();
        }
        s
    }

    fn max_iters(&self) -> usize {
        self.config.epochs
    }

    fn init(&mut self, problem: &BlackBox<'a>, _rng: &mut Rng) -> Result<CemState> {
        self.initial_state(problem.objective.dim())
    }

    fn next_iter(
        &mut self,
        problem: &BlackBox<'a>,
        state: &mut CemState,
        rng: &mut Rng,
    ) -> Result<Metrics> {
        Ok(self.epoch(problem, state, rng)?.metrics(&self.config))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{EliteWeights, NoiseSchedule};
    use caaps_core::rng::rng;

    #[test]
    fn update_fits_the_elites() {
        let cem = Cem::new(CemConfig::default().samples(4).elites(2)).unwrap();
        let mut s = cem.initial_state(2).unwrap();
        let pop = vec![
            vec![1.0, 0.0],
            vec![3.0, 2.0],
            vec![-5.0, 9.0],
            vec![0.0, 0.0],
        ];
        let st = cem.update(&mut s, &pop, &[1.0, 2.0, -1.0, 0.5]).unwrap();
        assert_eq!(s.mean, vec![2.0, 1.0]);
        assert_eq!(s.var, vec![1.0, 1.0]);
        assert_eq!((st.best, st.best_index, st.elite_mean), (2.0, 1, 1.5));
        assert_eq!(st.mean, 2.5 / 4.0);
        assert_eq!((s.epoch, s.evaluations), (1, 4));
    }

    #[test]
    fn log_weights_noise_and_floor() {
        let w = EliteWeights::Log.weights(3);
        let raw = [4f64.ln(), 2f64.ln(), (4.0f64 / 3.0).ln()];
        let s: f64 = raw.iter().sum();
        for (a, b) in w.iter().zip(raw) {
            assert!((a - b / s).abs() < 1e-15);
        }
        assert_eq!(NoiseSchedule::szita_lorincz().at(0), 5.0);
        assert!((NoiseSchedule::szita_lorincz().at(20) - 3.0).abs() < 1e-12);
        assert_eq!(NoiseSchedule::szita_lorincz().at(60), 0.0);
        let e = NoiseSchedule::cem_rl();
        assert!((e.at(0) - (0.95 * 1e-3 + 0.05 * 1e-5)).abs() < 1e-18);
        let cem = Cem::new(
            CemConfig::default()
                .samples(2)
                .elites(2)
                .var_floor(0.5)
                .noise(Some(NoiseSchedule::Constant { value: 0.25 })),
        )
        .unwrap();
        let mut s = cem.initial_state(2).unwrap();
        cem.update(&mut s, &[vec![0.0, 0.0], vec![2.0, 0.0]], &[0.0, 1.0])
            .unwrap();
        assert_eq!(s.var, vec![1.25, 0.5]);
    }

    #[test]
    fn antithetic_pairs_mirror_and_elitism_carries() {
        let cem = Cem::new(
            CemConfig::default()
                .samples(6)
                .elites(2)
                .antithetic(true)
                .elitism(true),
        )
        .unwrap();
        let mut s = cem.initial_state(3).unwrap();
        s.mean = vec![1.0, -2.0, 0.5];
        let pop = cem.sample_population(&s, &mut rng(1));
        for i in 0..3 {
            for ((a, b), m) in pop[i].iter().zip(&pop[i + 3]).zip(&s.mean) {
                assert!(((a - m) + (b - m)).abs() < 1e-12);
            }
        }
        let fit: Vec<f64> = pop.iter().map(|p| -p[0] * p[0]).collect();
        let st = cem.update(&mut s, &pop, &fit).unwrap();
        let next = cem.sample_population(&s, &mut rng(2));
        assert_eq!(next[5], pop[st.best_index]);
    }
}
