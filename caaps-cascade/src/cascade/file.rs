//! The trained cascade and its files: [`TrainedCascade`] (shape, gate
//! parameters and how it was trained), writing it as core model files
//! ([`TrainedCascade::save`], one file per gate at [`gate_path`]) and
//! reading it back ([`load_cascade`]), and [`train_cascade`], which runs
//! the configured trainer under core's [`Executor`] and returns the
//! trained cascade (the crate's executor helper lives here too).

use std::path::Path;

use caaps_cem::Cem;
use caaps_core::model::{ModelKind, ModelMeta, load_mlp, save_mlp};
use caaps_core::{
    Agent, BlackBox, EnvMaker, Evaluator, Executor, Metrics, RayonEvaluator, RolloutSpec,
    RunRecord, SelectorTask, Trainer,
};

use super::agent::{Cascade, CascadeFactory};
use super::params;
use super::trainer::{CascadeReinforce, CascadeTask};
use crate::config::{CascadeConfig, CascadeTrainer};
use crate::error::{CascadeError, Result};

/// A trained cascade: its shape and gate parameters.
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{CascadeConfig, CascadeTrainer, train_cascade};
/// use caaps_cem::CemConfig;
///
/// let cfg = CascadeConfig { gate_hidden: vec![], ..Default::default() };
/// let cem = CascadeTrainer::Cem(CemConfig::default().samples(8).elites(2).epochs(2));
/// let trained = train_cascade(&cfg, &task, &cem, 0, None, None)?;
/// assert_eq!((trained.trainer.as_str(), trained.iters), ("cem", 2));
/// assert_eq!(trained.params.len(), 3); // one linear gate
/// let cascade = trained.cascade()?; // deterministic gates
/// assert_eq!(cascade.stages(), [0, 1]);
/// // Evaluated with core's evaluation: the gate runs at every step.
/// let report = trained.evaluate(&task.maker, &[1, 2, 3], &task.spec)?;
/// assert_eq!(report.selector_flops_per_step, 4.0);
/// assert!(report.policy_flops_per_step >= 2.0); // the cheap stage runs at every step
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct TrainedCascade {
    /// The cascade's parameterisation (deterministic gates).
    pub factory: CascadeFactory,
    /// The flat gate parameters.
    pub params: Vec<f64>,
    /// The trainer kind (`"cem"`, `"reinforce"`, or `"file"` when loaded).
    pub trainer: String,
    /// Metrics of the last training iteration.
    pub last_metrics: Metrics,
    /// Training iterations done.
    pub iters: usize,
}

impl TrainedCascade {
    /// The deterministic cascade, as a concrete agent (see the type's
    /// example).
    ///
    /// # Errors
    ///
    /// Those of [`CascadeFactory::cascade`] (parameters that do not fit
    /// the factory).
    pub fn cascade(&self) -> Result<Cascade> {
        self.factory.cascade(&self.params)
    }

    /// The deterministic cascade as a boxed agent (for
    /// [`caaps_core::evaluate`]).
    ///
    /// # Errors
    ///
    /// As [`TrainedCascade::cascade`] (see the type's example, whose
    /// `evaluate` uses it).
    pub fn agent(&self) -> Result<Box<dyn Agent>> {
        Ok(Box::new(self.cascade()?))
    }

    /// Evaluates the deterministic cascade on one episode per seed with
    /// core's [`caaps_core::evaluate`] (see the type's example).
    ///
    /// # Errors
    ///
    /// As [`TrainedCascade::cascade`], and [`CascadeError::Core`] for a
    /// spec core refuses or an environment that fails.
    pub fn evaluate(
        &self,
        maker: &EnvMaker,
        seeds: &[u64],
        spec: &RolloutSpec,
    ) -> Result<caaps_core::EvalReport> {
        Ok(caaps_core::evaluate(
            maker,
            || Ok(self.agent()?),
            seeds,
            spec,
        )?)
    }

    /// Writes the gates to `dir` as core model files `gate_{k}.safetensors`
    /// ([`ModelKind::Selector`], output 1), with `meta` plus, in `extra`:
    /// `variant = "cascade_gate"`, `gate`, `num_gates`, `stages` (JSON list
    /// of candidate indices), `gate_cost`, `min_dwell`; and the trainer as
    /// the trainer of its record ([`ModelMeta::trained_with`], the rest of
    /// `meta`'s record kept).
    ///
    /// # Errors
    ///
    /// [`CascadeError::Core`] when `dir` cannot be created or a file cannot
    /// be written.
    ///
    /// # Examples
    ///
    /// See [`load_cascade`].
    pub fn save(&self, dir: &Path, meta: &ModelMeta) -> Result<()> {
        std::fs::create_dir_all(dir).map_err(|e| caaps_core::CoreError::io(dir, e))?;
        let gates = self.factory.gates(&self.params)?;
        let stages: Vec<usize> = self.factory.stages.to_vec();
        for (k, g) in gates.iter().enumerate() {
            let mut m = meta.clone();
            m.candidates = Some(self.factory.set.names().to_vec());
            m.extra.insert("variant".into(), "cascade_gate".into());
            m.extra.insert("gate".into(), k.to_string());
            m.extra.insert("num_gates".into(), gates.len().to_string());
            m.extra.insert(
                "stages".into(),
                serde_json::to_string(&stages).unwrap_or_default(),
            );
            m.extra
                .insert("gate_cost".into(), self.factory.gate_cost.to_string());
            m.extra
                .insert("min_dwell".into(), self.factory.min_dwell.to_string());
            m.trained_with.get_or_insert_with(Default::default).trainer =
                Some(self.trainer.clone());
            save_mlp(&gate_path(dir, k), g, ModelKind::Selector, &m)?;
        }
        Ok(())
    }
}

/// The file of gate `k` in a cascade folder.
///
/// # Examples
///
/// ```
/// let p = caaps_cascade::gate_path(std::path::Path::new("runs/cascade"), 1);
/// assert_eq!(p, std::path::Path::new("runs/cascade/gate_1.safetensors"));
/// ```
pub fn gate_path(dir: &Path, k: usize) -> std::path::PathBuf {
    dir.join(format!("gate_{k}.safetensors"))
}

/// Reads a cascade written by [`TrainedCascade::save`] for `task`'s
/// candidates: stages, gate cost and dwell come from the files, and every
/// gate's shape is checked against the task.
///
/// # Errors
///
/// [`CascadeError::Core`] for a gate file that is missing or cannot be
/// read; [`CascadeError::Model`] for a file that is not a cascade gate
/// (another kind, missing or unreadable metadata, stages that do not fit
/// the gates) or gates whose shape does not fit `task`; and the stage
/// checks of [`CascadeFactory::new`] for `task`'s candidates.
///
/// # Examples
///
/// ```
/// # use std::sync::Arc;
/// # use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// # use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// # let set = Arc::new(PolicySet::new(vec![
/// #     ("cheap+1".into(), constant_policy(&[], 1.0)),
/// #     ("dear-1".into(), constant_policy(&[8], -1.0)),
/// # ])?);
/// # let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// # let task = SelectorTask::new(&sign_registry(), SignEnv::ID, set.clone(), &CostModel::Linear, spec, 4, None)?;
/// // `task`: the sign task of `train_cascade`'s example: the cheap stage
/// // (2 FLOPs) answers +1, the dear one (32 FLOPs) -1; reward 1 for the sign of x
/// use caaps_cascade::{CascadeConfig, CascadeTrainer, train_cascade};
/// use caaps_cem::CemConfig;
///
/// let cfg = CascadeConfig { gate_hidden: vec![], ..Default::default() };
/// let cem = CascadeTrainer::Cem(CemConfig::default().samples(8).elites(2).epochs(2));
/// let trained = train_cascade(&cfg, &task, &cem, 0, None, None)?;
/// use caaps_cascade::{CascadeError, gate_path, load_cascade};
/// use caaps_core::model::ModelMeta;
///
/// let dir = tempfile::tempdir()?;
/// trained.save(dir.path(), &ModelMeta::default())?;
/// assert!(gate_path(dir.path(), 0).exists());
/// let back = load_cascade(dir.path(), &task)?;
/// assert_eq!((back.params.as_slice(), back.trainer.as_str()), (trained.params.as_slice(), "cem"));
/// let seeds = [4, 5];
/// assert_eq!(
///     back.evaluate(&task.maker, &seeds, &spec)?.task_return,
///     trained.evaluate(&task.maker, &seeds, &spec)?.task_return
/// );
///
/// // A plain selector file is not a cascade gate.
/// let other = tempfile::tempdir()?;
/// caaps_core::model::save_selector(
///     &gate_path(other.path(), 0),
///     &task.factory.template,
///     &ModelMeta::default(),
/// )?;
/// assert!(matches!(load_cascade(other.path(), &task), Err(CascadeError::Model { .. })));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn load_cascade(dir: &Path, task: &SelectorTask) -> Result<TrainedCascade> {
    let bad = |reason: String| CascadeError::Model {
        path: dir.display().to_string(),
        reason,
    };
    let (g0, kind, meta) = load_mlp(&gate_path(dir, 0))?;
    let get = |key: &str| {
        meta.extra
            .get(key)
            .cloned()
            .ok_or_else(|| bad(format!("metadata `{key}` missing (not a cascade folder?)")))
    };
    if kind != ModelKind::Selector || get("variant")? != "cascade_gate" {
        return Err(bad("gate_0 is not a cascade gate file".into()));
    }
    let n: usize = get("num_gates")?
        .parse()
        .map_err(|e| bad(format!("num_gates: {e}")))?;
    let stages: Vec<usize> =
        serde_json::from_str(&get("stages")?).map_err(|e| bad(format!("stages: {e}")))?;
    let gate_cost: f64 = get("gate_cost")?
        .parse()
        .map_err(|e| bad(format!("gate_cost: {e}")))?;
    let min_dwell: usize = get("min_dwell")?
        .parse()
        .map_err(|e| bad(format!("min_dwell: {e}")))?;
    if stages.len() != n + 1 {
        return Err(bad(format!("{} stages for {n} gates", stages.len())));
    }
    let cfg = CascadeConfig {
        stages: Some(stages),
        gate_hidden: g0.hidden().to_vec(),
        charge_gates: gate_cost > 0.0,
        min_dwell,
    };
    let mut factory = CascadeFactory::new(&cfg, task)?;
    factory.gate_cost = gate_cost;
    let mut gates = vec![g0];
    for k in 1..n {
        gates.push(load_mlp(&gate_path(dir, k))?.0);
    }
    for (k, g) in gates.iter().enumerate() {
        let t = &factory.gate_templates[k];
        if g.obs_dim() != t.obs_dim() || g.out_dim() != 1 || g.hidden() != t.hidden() {
            return Err(bad(format!(
                "gate {k} has input {} and hidden {:?}; the task needs input {} and hidden {:?}",
                g.obs_dim(),
                g.hidden(),
                t.obs_dim(),
                t.hidden()
            )));
        }
    }
    let params = params::join(&gates);
    // The files' own normalisers are what the gates were trained with.
    factory.gate_templates = gates.into();
    Ok(TrainedCascade {
        factory,
        params,
        trainer: meta
            .trained_with
            .and_then(|t| t.trainer)
            .unwrap_or_else(|| "file".into()),
        last_metrics: Metrics::new(),
        iters: 0,
    })
}

/// Trains the gates of the cascade `cfg` on `task` with `trainer` (CEM on
/// the black-box objective, or REINFORCE with stochastic gates), run by
/// core's [`Executor`] with run seed `seed`. With `checkpoint` the run
/// checkpoints every iteration and resumes from the file if it exists;
/// with `metrics` every iteration's metrics go to that JSON-lines file.
///
/// CEM evaluates its population with rayon's global pool; results depend
/// on the seed only.
///
/// # Errors
///
/// The rejections of [`CascadeConfig::validate`] and
/// [`CascadeTrainer::validate`] (each naming its field,
/// [`CascadeError::field`]) and of the stages for `task`'s candidates
/// ([`CascadeConfig::stages_for`]), before anything runs; then the
/// trainer's errors ([`CascadeError::Cem`], or the cascade REINFORCE's
/// own), and core's from the run (a checkpoint of another trainer,
/// configuration or seed, a stop request, a diverged iteration, a file that
/// cannot be written).
///
/// # Examples
///
/// On the sign task, whose right cascade is known: `x ~ U(-1, 1)` is
/// observed, the reward is 1 when the action has the sign of `x`; the
/// cheap stage always answers +1, the dear one -1. The right cascade runs
/// the cheap stage and escalates exactly when `x < 0`.
///
/// ```
/// use caaps_cascade::{CascadeConfig, CascadeTrainer, train_cascade};
/// use caaps_cem::CemConfig;
/// use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
/// use caaps_core::{CostModel, PolicySet, RolloutSpec, SelectorTask};
/// use std::sync::Arc;
///
/// let set = Arc::new(PolicySet::new(vec![
///     ("cheap+1".into(), constant_policy(&[], 1.0)), // 2 FLOPs
///     ("dear-1".into(), constant_policy(&[8], -1.0)), // 32 FLOPs
/// ])?);
/// let spec = RolloutSpec { w: 0.1, ..Default::default() };
/// let task = SelectorTask::new(
///     &sign_registry(),
///     SignEnv::ID,
///     set.clone(),
///     &CostModel::Linear,
///     spec,
///     4,
///     None,
/// )?;
///
/// let cfg = CascadeConfig { gate_hidden: vec![], ..Default::default() }; // one linear gate
/// let cem =
///     CascadeTrainer::Cem(CemConfig::default().samples(30).elites(6).epochs(8).init_var(1.0));
/// let trained = train_cascade(&cfg, &task, &cem, 3, None, None)?;
///
/// let seeds: Vec<u64> = (0..50).collect();
/// let report = trained.evaluate(&task.maker, &seeds, &spec)?;
/// assert!(report.task_return.mean >= 19.0, "{}", report.task_return.mean); // of 20
/// // it escalates about half of the time, and pays for both stages then
/// assert!((report.usage[1] - 0.5).abs() < 0.1, "{:?}", report.usage);
/// assert!((report.policy_flops_per_step - (2.0 + 0.5 * 32.0)).abs() < 3.0);
/// assert_eq!(report.selector_flops_per_step, 4.0); // the gate, at every step
///
/// // Bad values are refused before anything runs, naming their field.
/// let bad = CascadeConfig { stages: Some(vec![1, 0]), ..cfg };
/// assert_eq!(
///     train_cascade(&bad, &task, &cem, 3, None, None).unwrap_err().field(),
///     Some("stages")
/// );
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn train_cascade(
    cfg: &CascadeConfig,
    task: &SelectorTask,
    trainer: &CascadeTrainer,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Result<TrainedCascade> {
    train_cascade_on(
        &RayonEvaluator::global(),
        cfg,
        task,
        trainer,
        seed,
        checkpoint,
        metrics,
    )
}

/// [`train_cascade`] with CEM's populations scored by `evaluator` (a
/// distributed one, caaps-mpi's, gives the same cascade to the bit;
/// REINFORCE does not use it).
///
/// # Errors
///
/// As [`train_cascade`].
pub fn train_cascade_on(
    evaluator: &dyn Evaluator,
    cfg: &CascadeConfig,
    task: &SelectorTask,
    trainer: &CascadeTrainer,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Result<TrainedCascade> {
    cfg.validate()?;
    trainer.validate()?;
    let problem = CascadeTask::new(cfg, task)?;
    match trainer {
        CascadeTrainer::Cem(c) => {
            let objective = problem.objective()?;
            let bb = BlackBox::new(&objective, evaluator);
            let out = executor(Cem::new(c.clone())?, seed, checkpoint, metrics).run(&bb)?;
            Ok(TrainedCascade {
                factory: problem.factory.clone(),
                // Through the gates' f32 weights, so that the parameters are
                // those of the deployed (and saved) cascade.
                params: params::join(&problem.factory.gates(out.trainer.solution(&out.state))?),
                trainer: "cem".into(),
                last_metrics: out.last_metrics,
                iters: out.iters,
            })
        }
        CascadeTrainer::Reinforce(r) => {
            let out = executor(CascadeReinforce::new(r.clone())?, seed, checkpoint, metrics)
                .run(&problem)?;
            Ok(TrainedCascade {
                factory: problem.factory.clone(),
                params: out.state.params(),
                trainer: "reinforce".into(),
                last_metrics: out.last_metrics,
                iters: out.iters,
            })
        }
    }
}

/// An executor for `t` keeping the checkpoint (every iteration) and the
/// metrics curve the caller names, if any.
pub(crate) fn executor<T: Trainer>(
    t: T,
    seed: u64,
    checkpoint: Option<&Path>,
    metrics: Option<&Path>,
) -> Executor<T> {
    Executor::new(t, seed).record(RunRecord {
        checkpoint: checkpoint.map(|c| (c.to_path_buf(), 1)),
        metrics: metrics.map(Path::to_path_buf),
        ..RunRecord::default()
    })
}
