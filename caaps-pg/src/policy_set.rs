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
use caaps_core::{EnvRegistry, Executor, Mlp, Progress, RunOutput, RunRecord};
use rayon::prelude::*;

use crate::config::PpoConfig;
use crate::error::Result;
use crate::ppo::{BestPolicy, Ppo, PpoProblem};

/// The name of a shape in model metadata: `"[]"`, `"[64]"`, `"[64,64]"`.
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
pub fn shape_seed(seed: u64, hidden: &[usize]) -> u64 {
    let h = hidden
        .iter()
        .fold(Digest::new(), |d, w| d.word(*w as u64 + 1))
        .finish();
    derive_seed(seed, STREAM_SHAPE, h)
}

/// The thesis' four candidate shapes: `[]`, `[64]`, `[64, 64]`,
/// `[64, 64, 64]` (`docs/THESIS.md#candidates-and-their-cost`).
pub fn thesis_shapes() -> Vec<Vec<usize>> {
    vec![vec![], vec![64], vec![64, 64], vec![64, 64, 64]]
}

/// Trains one policy of shape `hidden` on `env_id` and writes, in
/// `out_dir`, the model file `<stem>.safetensors` (policy with normaliser,
/// metadata `env_id`, `name`, and `trainer`, `frames`, `seed`, `ppo_config`
/// in the extra metadata), the training curve `<stem>.jsonl` and the
/// checkpoint `<stem>.ckpt.json` (a rerun resumes from it). With
/// [`PpoConfig::eval_every`] the saved policy is the best one evaluated
/// (metadata `selected_update`, `selected_eval_return`). Returns the
/// model path; an existing model file is not retrained.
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
    meta.extra.insert("trainer".into(), "ppo".into());
    meta.extra
        .insert("frames".into(), out.state.frames.to_string());
    meta.extra.insert("seed".into(), run_seed.to_string());
    meta.extra.insert(
        "ppo_config".into(),
        serde_json::to_string(cfg).unwrap_or_default(),
    );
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
/// other work is done ([`PgError::StaleModel`] names the differing fields).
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

/// Refuses to reuse the PPO model file `model` if its metadata says it was
/// trained on another environment, from another seed or with another
/// config than `cfg` (files without that metadata are taken as they are).
fn check_trained_with(model: &Path, cfg: &PpoConfig, env_id: &str, seed: u64) -> Result<()> {
    let (_, meta) = caaps_core::model::load_policy(model)?;
    if meta.extra.get("trainer").map(String::as_str) != Some("ppo") {
        return Ok(());
    }
    let mut diff = Vec::new();
    if let Some(e) = &meta.env_id
        && e != env_id
    {
        diff.push(format!("env: {e} -> {env_id}"));
    }
    if let Some(s) = meta.extra.get("seed")
        && *s != seed.to_string()
    {
        diff.push(format!("seed: {s} -> {seed}"));
    }
    if let Some(have) = meta.extra.get("ppo_config") {
        diff.extend(crate::config::settings_diff(
            model,
            "ppo_config",
            have,
            "",
            cfg,
        )?);
    }
    crate::config::refuse_if_any(model, &diff)
}

/// Trains a candidate policy set: one PPO run per shape (in parallel on
/// rayon's pool, each run single-threaded and seeded by [`shape_seed`], so
/// the policies do not depend on the number of threads), each saved as
/// described in [`train_policy`]. Shapes whose model file exists are
/// skipped. Returns the model paths in the order of `shapes`.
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
        crate::config::shape("shapes", s)?;
    }
    std::fs::create_dir_all(out_dir).map_err(|e| caaps_core::CoreError::io(out_dir, e))?;
    shapes
        .par_iter()
        .with_max_len(1)
        .map(|h| train_policy(cfg, registry, env_id, h, out_dir, seed, progress))
        .collect()
}
