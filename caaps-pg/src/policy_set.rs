//! A candidate policy set as files: the study plumbing around PPO.
//!
//! [`train_policy_set`] trains one PPO policy per shape and writes each as a
//! core model file (`policy_<shape>.safetensors`, with its checkpoint
//! `<stem>.ckpt.json` and curve `<stem>.jsonl`), skipping shapes whose file
//! exists after checking that it was trained with the same environment,
//! seed and config ([`check_policy_file`]). [`finetune_policy`] continues
//! PPO from a trained policy into the same kind of files. The file names
//! ([`shape_stem`]), the names in model metadata ([`shape_name`]) and the
//! per-shape seeds ([`shape_seed`]) are defined here once.

use std::path::{Path, PathBuf};

use caaps_core::digest::Digest;
use caaps_core::model::{ModelMeta, save_policy};
use caaps_core::rng::derive_seed;
use caaps_core::streams::PPO_SHAPE as STREAM_SHAPE;
use caaps_core::{EnvRegistry, Executor, Mlp, Progress, RunOutput, RunRecord, TrainedWith};
use rayon::prelude::*;

use crate::config::PpoConfig;
use crate::error::Result;
use crate::ppo::{BestPolicy, Ppo, PpoProblem};

/// The name of a shape in model metadata: `"[]"`, `"[64]"`, `"[64,64]"`.
///
/// # Examples
///
/// ```
/// use caaps_pg::shape_name;
/// assert_eq!(shape_name(&[]), "[]");
/// assert_eq!(shape_name(&[64, 64]), "[64,64]");
/// ```
pub fn shape_name(hidden: &[usize]) -> String {
    format!(
        "[{}]",
        hidden
            .iter()
            .map(|w| w.to_string())
            .collect::<Vec<_>>()
            .join(",")
    )
}

/// The file stem of a shape: `policy_linear`, `policy_64`, `policy_64x64`.
///
/// # Examples
///
/// ```
/// use caaps_pg::{shape_stem, thesis_shapes};
/// let stems: Vec<String> = thesis_shapes().iter().map(|h| shape_stem(h)).collect();
/// assert_eq!(stems, ["policy_linear", "policy_64", "policy_64x64", "policy_64x64x64"]);
/// ```
pub fn shape_stem(hidden: &[usize]) -> String {
    if hidden.is_empty() {
        "policy_linear".into()
    } else {
        format!(
            "policy_{}",
            hidden
                .iter()
                .map(|w| w.to_string())
                .collect::<Vec<_>>()
                .join("x")
        )
    }
}

/// The run seed of one shape of a policy set: derived from the set's seed
/// and the shape itself (not its position in the list), so training a
/// subset of shapes gives the same policies.
///
/// # Examples
///
/// ```
/// use caaps_pg::shape_seed;
/// // the same shape, the same seed, wherever it is in the list
/// assert_eq!(shape_seed(7, &[64]), shape_seed(7, &[64]));
/// assert_ne!(shape_seed(7, &[64]), shape_seed(7, &[64, 64]));
/// assert_ne!(shape_seed(7, &[64]), shape_seed(8, &[64]));
/// assert_ne!(shape_seed(7, &[]), shape_seed(7, &[0])); // no two shapes collide
/// ```
pub fn shape_seed(seed: u64, hidden: &[usize]) -> u64 {
    let h = hidden
        .iter()
        .fold(Digest::new(), |d, w| d.word(*w as u64 + 1))
        .finish();
    derive_seed(seed, STREAM_SHAPE, h)
}

/// The thesis' four candidate shapes: `[]`, `[64]`, `[64, 64]`,
/// `[64, 64, 64]` (`docs/THESIS.md#candidates-and-their-cost`).
///
/// # Examples
///
/// ```
/// let shapes = caaps_pg::thesis_shapes();
/// assert_eq!(shapes.len(), 4);
/// assert_eq!((shapes[0].len(), shapes[3].as_slice()), (0, &[64, 64, 64][..]));
/// ```
pub fn thesis_shapes() -> Vec<Vec<usize>> {
    vec![vec![], vec![64], vec![64, 64], vec![64, 64, 64]]
}

/// Trains one policy of shape `hidden` on `env_id` and writes, in
/// `out_dir`, the model file `<stem>.safetensors` (policy with normaliser,
/// metadata `env_id`, `name`, the record of what it was trained with,
/// [`caaps_core::TrainedWith`]: trainer `ppo`, env, seed and the config as
/// its settings, and `frames` in the extra metadata), the training curve `<stem>.jsonl` and the
/// checkpoint `<stem>.ckpt.json` (a rerun resumes from it). With
/// [`PpoConfig::eval_every`] the saved policy is the best one evaluated
/// (metadata `selected_update`, `selected_eval_return`). Returns the
/// model path; an existing model file is not retrained.
///
/// # Errors
///
/// Those of [`Ppo::new`] and of the run ([`caaps_core::Executor::run`]:
/// environment failures, a checkpoint of another configuration or seed, a
/// diverged update, a stop request); [`crate::PgError::Core`] when a file cannot
/// be written; and [`crate::PgError::StaleModel`] when the existing model file was
/// trained on another environment, from another seed or with another
/// config (the error lists what differs).
///
/// # Examples
///
/// ```
/// use caaps_pg::{PgError, PpoConfig, train_policy};
///
/// let dir = tempfile::tempdir()?;
/// let registry = caaps_envs::registry();
/// let cfg =
///     PpoConfig { updates: 2, frames_per_update: 256, n_minibatches: 4, ..Default::default() };
/// let model = train_policy(&cfg, &registry, "CartPole-v1", &[8], dir.path(), 0, false)?;
/// assert!(model.ends_with("policy_8.safetensors"));
/// assert!(dir.path().join("policy_8.jsonl").exists()); // the training curve
/// let (policy, meta) = caaps_core::model::load_policy(&model)?;
/// assert_eq!((policy.hidden(), meta.extra["frames"].as_str()), (&[8][..], "512"));
///
/// // Asked again with the same settings, the file is reused; with others,
/// // refused with what differs.
/// assert_eq!(train_policy(&cfg, &registry, "CartPole-v1", &[8], dir.path(), 0, false)?, model);
/// let other = PpoConfig { learning_rate: 1e-3, ..cfg };
/// let err =
///     train_policy(&other, &registry, "CartPole-v1", &[8], dir.path(), 0, false).unwrap_err();
/// assert!(matches!(err, PgError::StaleModel { .. }));
/// assert!(err.to_string().contains("learning_rate: 0.0003 -> 0.001"), "{err}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn train_policy(
    cfg: &PpoConfig,
    registry: &EnvRegistry,
    env_id: &str,
    hidden: &[usize],
    out_dir: &Path,
    seed: u64,
    progress: bool,
) -> Result<PathBuf> {
    let stem = shape_stem(hidden);
    let model = out_dir.join(format!("{stem}.safetensors"));
    let run_seed = shape_seed(seed, hidden);
    if model.exists() {
        check_trained_with(&model, cfg, env_id, run_seed)?;
        return Ok(model);
    }
    let problem = PpoProblem::new(registry, env_id)?;
    let trainer = Ppo::new(cfg.clone(), hidden)?;
    let label = format!("ppo {env_id} {}", shape_name(hidden));
    let out = run_ppo(
        trainer, &problem, out_dir, &stem, &label, run_seed, progress,
    )?;
    let mut meta = ModelMeta {
        env_id: Some(env_id.to_string()),
        name: Some(shape_name(hidden)),
        ..Default::default()
    };
    meta.trained_with = Some(trained_with(cfg, env_id, run_seed));
    meta.extra
        .insert("frames".into(), out.state.frames.to_string());
    if let Some(b) = &out.state.best {
        meta.extra
            .insert("selected_update".into(), b.update.to_string());
        meta.extra
            .insert("selected_eval_return".into(), b.mean_return.to_string());
    }
    save_policy(&model, out.state.selected_policy(), &meta)?;
    Ok(model)
}

/// Runs `trainer` on `problem` with the checkpoint `<stem>.ckpt.json`
/// (every 10 updates; a rerun resumes from it) and the curve
/// `<stem>.jsonl` in `out_dir`.
fn run_ppo(
    trainer: Ppo,
    problem: &PpoProblem,
    out_dir: &Path,
    stem: &str,
    label: &str,
    seed: u64,
    progress: bool,
) -> Result<RunOutput<Ppo>> {
    let every = (trainer.config().updates / 20).max(1);
    let record = RunRecord::new(label)
        .checkpoint(out_dir.join(format!("{stem}.ckpt.json")), 10)
        .metrics(out_dir.join(format!("{stem}.jsonl")))
        .progress(if progress {
            Progress::Auto { every }
        } else {
            Progress::Quiet
        });
    Executor::new(trainer, seed).record(record).run(problem)
}

/// What [`finetune_policy`] gives back.
///
/// # Examples
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Head, Mlp, RunningNorm};
/// use caaps_pg::{PpoConfig, finetune_policy};
///
/// let dir = tempfile::tempdir()?;
/// let mut start = Mlp::new(4, &[8], 2, Activation::Tanh, Head::Categorical);
/// start.init_orthogonal(0.01, &mut rng(0));
/// start.norm = Some(RunningNorm::new(4)); // as `normalize_obs` wants
/// let cfg = PpoConfig {
///     updates: 2,
///     frames_per_update: 256,
///     n_minibatches: 4,
///     eval_every: 2,
///     eval_episodes: 2,
///     ..Default::default()
/// };
/// let registry = caaps_envs::registry();
/// let tuned =
///     finetune_policy(&cfg, &registry, "CartPole-v1", &start, dir.path(), "ft", 0, false)?;
/// assert_eq!(tuned.frames, 512);
/// let best = tuned.best.as_ref().unwrap(); // evaluated after update 2
/// assert_eq!((best.update, &best.policy), (2, &tuned.policy));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct Finetuned {
    /// The policy to deploy (the best evaluated one with
    /// [`PpoConfig::eval_every`], else the last).
    pub policy: Mlp,
    /// Frames collected by the fine-tuning.
    pub frames: u64,
    /// The best evaluation kept by `eval_every`, if on.
    pub best: Option<BestPolicy>,
}

/// Fine-tunes `init` with PPO on `env_id` ([`Ppo::starting_from`]), with
/// the checkpoint `<stem>.ckpt.json` and the curve `<stem>.jsonl` in
/// `out_dir` (a rerun resumes from the checkpoint; one written for another
/// starting policy or config is refused). Saves nothing else: the caller
/// records how the result was made.
///
/// # Errors
///
/// Those of [`PpoProblem::new`], [`Ppo::new`], [`Ppo::starting_from`]
/// (a policy that does not fit) and of the run; [`crate::PgError::Core`] when
/// `out_dir` cannot be created or a file cannot be written; a checkpoint
/// written for another starting policy, config or seed is refused
/// ([`caaps_core::CoreError::Checkpoint`]).
///
/// # Examples
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Head, Mlp, RunningNorm};
/// use caaps_pg::{PpoConfig, finetune_policy};
///
/// let dir = tempfile::tempdir()?;
/// let mut start = Mlp::new(4, &[8], 2, Activation::Tanh, Head::Categorical);
/// start.init_orthogonal(0.01, &mut rng(0));
/// start.norm = Some(RunningNorm::new(4));
/// let cfg = PpoConfig {
///     updates: 2,
///     value_warmup: 1, // the value network first, the policy in update 2
///     frames_per_update: 256,
///     n_minibatches: 4,
///     ..Default::default()
/// };
/// let registry = caaps_envs::registry();
/// let tuned =
///     finetune_policy(&cfg, &registry, "CartPole-v1", &start, dir.path(), "ft", 0, false)?;
/// assert_ne!(tuned.policy.params_flat(), start.params_flat());
/// assert!(dir.path().join("ft.ckpt.json").exists() && dir.path().join("ft.jsonl").exists());
///
/// // Another starting policy does not resume that checkpoint.
/// let mut other = start.clone();
/// other.layers_mut()[0].b[0] = 0.5;
/// assert!(
///     finetune_policy(&cfg, &registry, "CartPole-v1", &other, dir.path(), "ft", 0, false)
///         .is_err()
/// );
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[allow(clippy::too_many_arguments)]
pub fn finetune_policy(
    cfg: &PpoConfig,
    registry: &EnvRegistry,
    env_id: &str,
    init: &Mlp,
    out_dir: &Path,
    stem: &str,
    seed: u64,
    progress: bool,
) -> Result<Finetuned> {
    std::fs::create_dir_all(out_dir).map_err(|e| caaps_core::CoreError::io(out_dir, e))?;
    let problem = PpoProblem::new(registry, env_id)?;
    let trainer = Ppo::new(cfg.clone(), init.hidden())?.starting_from(init.clone())?;
    let label = format!("ppo fine-tune {env_id} {}", shape_name(init.hidden()));
    let out = run_ppo(trainer, &problem, out_dir, stem, &label, seed, progress)?;
    Ok(Finetuned {
        policy: out.state.selected_policy().clone(),
        frames: out.state.frames,
        best: out.state.best,
    })
}

/// Checks the model file that [`train_policy`] would reuse for `hidden` in
/// `out_dir` (if there is one) against `cfg`, `env_id` and `seed`, without
/// training anything: the error [`train_policy`] would give, before any
/// other work is done ([`crate::PgError::StaleModel`] names the differing fields).
///
/// # Errors
///
/// [`crate::PgError::StaleModel`] for a file trained otherwise, and
/// [`crate::PgError::Core`] for a model file that cannot be read.
///
/// # Examples
///
/// ```
/// use caaps_pg::{PpoConfig, check_policy_file, train_policy};
///
/// let dir = tempfile::tempdir()?;
/// let cfg =
///     PpoConfig { updates: 1, frames_per_update: 256, n_minibatches: 4, ..Default::default() };
/// // no file yet: nothing to refuse
/// check_policy_file(&cfg, "CartPole-v1", &[], dir.path(), 3)?;
/// train_policy(&cfg, &caaps_envs::registry(), "CartPole-v1", &[], dir.path(), 3, false)?;
/// check_policy_file(&cfg, "CartPole-v1", &[], dir.path(), 3)?;
/// let err = check_policy_file(&cfg, "Acrobot-v1", &[], dir.path(), 4).unwrap_err().to_string();
/// assert!(err.contains("env_id: CartPole-v1 -> Acrobot-v1") && err.contains("seed: "), "{err}");
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn check_policy_file(
    cfg: &PpoConfig,
    env_id: &str,
    hidden: &[usize],
    out_dir: &Path,
    seed: u64,
) -> Result<()> {
    let model = out_dir.join(format!("{}.safetensors", shape_stem(hidden)));
    if model.exists() {
        check_trained_with(&model, cfg, env_id, shape_seed(seed, hidden))?;
    }
    Ok(())
}

/// What a PPO policy file trained with `cfg` on `env_id` from `seed`
/// records.
fn trained_with(cfg: &PpoConfig, env_id: &str, seed: u64) -> TrainedWith {
    TrainedWith::new("ppo").env(env_id).seed(seed).settings(cfg)
}

/// Refuses to reuse the PPO model file `model` if its record says it was
/// trained on another environment, from another seed or with another
/// config than `cfg` (what a file does not record is not compared, and
/// files not trained by PPO are taken as they are).
fn check_trained_with(model: &Path, cfg: &PpoConfig, env_id: &str, seed: u64) -> Result<()> {
    let (_, meta) = caaps_core::model::load_policy(model)?;
    let Some(have) = meta
        .trained_with
        .filter(|t| t.trainer.as_deref() == Some("ppo"))
    else {
        return Ok(());
    };
    let default = serde_json::to_value(PpoConfig::default()).unwrap_or_default();
    crate::config::refuse_if_any(model, have.diff(&trained_with(cfg, env_id, seed), &default))
}

/// Trains a candidate policy set: one PPO run per shape (in parallel on
/// rayon's pool, each run single-threaded and seeded by [`shape_seed`], so
/// the policies do not depend on the number of threads), each saved as
/// described in [`train_policy`]. Shapes whose model file exists are
/// skipped. Returns the model paths in the order of `shapes`.
///
/// # Errors
///
/// Those of [`PpoConfig::validate`] before anything runs,
/// [`crate::PgError::Config`] (field `shapes`) for a zero width,
/// [`crate::PgError::Core`] when `out_dir` cannot be created, and those of
/// [`train_policy`] for each shape.
///
/// # Examples
///
/// ```
/// use caaps_core::model::load_policy_set;
/// use caaps_pg::{PpoConfig, train_policy_set};
///
/// let dir = tempfile::tempdir()?;
/// let cfg =
///     PpoConfig { updates: 2, frames_per_update: 256, n_minibatches: 4, ..Default::default() };
/// let shapes = vec![vec![], vec![8]];
/// let registry = caaps_envs::registry();
/// let paths = train_policy_set(&cfg, &registry, "Pendulum-v1", &shapes, dir.path(), 0, false)?;
/// assert!(
///     paths[0].ends_with("policy_linear.safetensors")
///         && paths[1].ends_with("policy_8.safetensors")
/// );
///
/// // The candidate set, cheapest first, ready for a selector.
/// let set = load_policy_set(&paths)?;
/// assert_eq!((set.len(), set.names()), (2, &["[]".to_string(), "[8]".to_string()][..]));
/// assert!(set.flops()[0] < set.flops()[1]);
///
/// let bad = train_policy_set(&cfg, &registry, "Pendulum-v1", &[vec![0]], dir.path(), 0, false);
/// assert_eq!(bad.unwrap_err().field(), Some("shapes"));
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn train_policy_set(
    cfg: &PpoConfig,
    registry: &EnvRegistry,
    env_id: &str,
    shapes: &[Vec<usize>],
    out_dir: &Path,
    seed: u64,
    progress: bool,
) -> Result<Vec<PathBuf>> {
    cfg.validate()?;
    for s in shapes {
        caaps_core::config::hidden_widths("shapes", s)?;
    }
    std::fs::create_dir_all(out_dir).map_err(|e| caaps_core::CoreError::io(out_dir, e))?;
    shapes
        .par_iter()
        .with_max_len(1)
        .map(|h| train_policy(cfg, registry, env_id, h, out_dir, seed, progress))
        .collect()
}
