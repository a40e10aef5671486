//! The stages of a study: train (or load) the candidates, train one
//! selector per `w`, evaluate everything on the same seeds, write the
//! report. Every stage leaves its results in the output folder and is
//! skipped when they are already there, so a killed run continues where it
//! stopped; `force` redoes a stage.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use serde::{Deserialize, Serialize};

use caaps_cem::Cem;
use caaps_core::model::{ModelMeta, load_policy, load_selector, save_selector};
use caaps_core::{
    Agent, BlackBox, EnvRegistry, EvalReport, Executor, JsonlObserver, MetaPolicy, MlpSelector,
    PolicySet, ProgressObserver, RayonEvaluator, RolloutSpec, SelectMode, SelectorTask,
    SinglePolicyAgent, StepRecord, derive_seed, evaluate, run_episode, write_json_atomic,
};

use super::config::{ExperimentConfig, PolicyTrainerConfig, SelectorConfig, SelectorTrainerConfig};
use super::similarity::{Similarity, similarity};

const STREAM_SELECTOR: u64 = 0x5E1E;
const STREAM_DISTILL: u64 = 0xD1D1;
const STREAM_FINETUNE: u64 = 0xF17E;
const STREAM_BASELINE: u64 = 0xBA5E;
const STREAM_TIMING: u64 = 77;

/// One single-policy baseline, evaluated.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct BaselineEval {
    /// Candidate name.
    pub name: String,
    /// Hidden widths.
    pub shape: Vec<usize>,
    /// FLOPs per forward pass.
    pub flops: u64,
    /// Normalised cost `p` under the configured model (0 for a baseline
    /// that is not a candidate).
    pub cost: f64,
    /// Where it comes from: `"ppo"`, `"distilled"` or `"file"`.
    pub source: String,
    /// Whether it is one of the selector's candidates (else an extra
    /// baseline, `policies.baselines`).
    pub candidate: bool,
    /// Its model file, relative to the study folder.
    pub file: PathBuf,
    /// Results on the validation episodes (what choices are made on).
    pub validation: EvalReport,
    /// Results on the test episodes (what is reported).
    pub report: EvalReport,
    /// Wall-clock inference time per step, nanoseconds (median of repeats).
    pub ns_per_step: f64,
}

/// One meta-policy, evaluated.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct CaapsEval {
    /// The cost weight it was trained with.
    pub w: f64,
    /// The trainer kind.
    pub trainer: String,
    /// The selector's model file, relative to the study folder (plain
    /// selectors only).
    pub selector_file: Option<PathBuf>,
    /// The selector's minimum dwell.
    pub min_dwell: usize,
    /// Results on the validation episodes.
    pub validation: EvalReport,
    /// Results on the test episodes.
    pub report: EvalReport,
    /// Wall-clock inference time per step (selector + chosen policy), ns.
    pub ns_per_step: f64,
    /// Seconds its training took (0 when it was trained in an earlier run
    /// and the time was not recorded).
    pub train_seconds: f64,
}

/// Everything the evaluation stage measured.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Evaluation {
    /// Environment id.
    pub env: String,
    /// The episodes everything was measured on.
    pub protocol: Protocol,
    /// Candidate names in order.
    pub candidates: Vec<String>,
    /// Cost model name.
    pub cost_model: String,
    /// Cost model values `p`.
    pub costs: Vec<f64>,
    /// Raw cost model values before normalisation.
    pub raw_costs: Vec<f64>,
    /// Cost model warnings (collapsed costs).
    pub cost_warnings: Vec<String>,
    /// Selector FLOPs per evaluation.
    pub selector_flops: u64,
    /// Every single policy: the candidates in order, then the distilled
    /// baselines.
    pub baselines: Vec<BaselineEval>,
    /// Meta-policies, one per `w`.
    pub caaps: Vec<CaapsEval>,
    /// Candidate similarity.
    pub similarity: Similarity,
    /// The first test episode of the headline meta-policy, step by step.
    pub trajectory: Trajectory,
}

/// The evaluation protocol of a study: the validation and test episodes
/// (seed ranges) and the training seeds.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Protocol {
    /// First seed of the validation episodes.
    pub validation_seed: u64,
    /// Number of validation episodes (seeds `validation_seed..+n`).
    pub validation_episodes: usize,
    /// First seed of the test episodes.
    pub test_seed: u64,
    /// Number of test episodes.
    pub test_episodes: usize,
    /// The training seeds.
    pub training_seeds: Vec<u64>,
}

/// A recorded episode of one meta-policy.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Trajectory {
    /// The `w` of the meta-policy.
    pub w: f64,
    /// The steps.
    pub steps: Vec<StepRecord>,
}

/// One single policy of a study, as the evaluation stage sees it.
struct SinglePolicy {
    name: String,
    policy: Arc<caaps_core::Mlp>,
    /// `"ppo"`, `"distilled"` or `"file"`.
    source: &'static str,
    /// Relative to the study folder.
    file: PathBuf,
    candidate: bool,
}

/// A study on disk.
pub struct Study {
    /// The configuration.
    pub cfg: ExperimentConfig,
    /// The output folder.
    pub out: PathBuf,
    /// The environment registry.
    pub registry: EnvRegistry,
    /// Redo stages even when their results exist.
    pub force: bool,
    /// Show progress bars.
    pub progress: bool,
    /// The claim on the output folder (`<out>/.lock`, with this process'
    /// pid): a second run on the same folder is refused while this one
    /// lives. `None` for a study not made by [`Study::new`].
    pub lock: Option<Arc<super::lock::FolderLock>>,
}

fn w_tag(w: f64) -> String {
    format!("w{w}")
}

impl Study {
    /// A study writing to the config's output folder (with several
    /// training seeds, one folder `seed<k>` per seed inside it).
    pub fn new(cfg: ExperimentConfig, force: bool) -> Result<Self> {
        let registry = caaps_envs::registry();
        registry.maker(&cfg.env).context("`env`")?;
        let out = cfg.out_dir();
        std::fs::create_dir_all(&out).with_context(|| format!("creating {}", out.display()))?;
        let mut study = Study {
            cfg,
            out,
            registry,
            force,
            progress: true,
            lock: None,
        };
        study.check_memory()?;
        study.lock = Some(Arc::new(super::lock::FolderLock::acquire(&study.out)?));
        study.sweep()?;
        // `config.toml` records the config of the files in the folder, so
        // it is written only once the files already there are known to
        // agree with this config.
        study.check_existing()?;
        for s in study.seed_studies() {
            std::fs::create_dir_all(&s.out)
                .with_context(|| format!("creating {}", s.out.display()))?;
            s.write_config()?;
        }
        study.write_config()?;
        Ok(study)
    }

    /// Refuses a config whose networks and buffers would take more than
    /// [`super::config::MEMORY_LIMIT`] bytes, from an estimate made before
    /// anything is allocated (parameters with their gradients and Adam
    /// moments, PPO's rollout buffer and minibatch activations, a CEM
    /// population, the timing observations); the error names the key.
    pub fn check_memory(&self) -> Result<()> {
        let env = self.registry.make(&self.cfg.env)?;
        let (od, ad) = (
            env.observation_space().flat_dim() as f64,
            env.action_space().policy_output_dim() as f64,
        );
        let params = |h: &[usize], out: f64| {
            let mut dims = vec![od];
            dims.extend(h.iter().map(|w| *w as f64));
            dims.push(out);
            dims.windows(2).map(|w| w[0] * w[1] + w[1]).sum::<f64>()
        };
        let limit = super::config::MEMORY_LIMIT;
        let gib = |b: f64| b / (1024.0 * 1024.0 * 1024.0);
        let refuse = |key: &str, what: String, bytes: f64| -> Result<()> {
            if bytes > limit {
                bail!(
                    "`{key}`: {what} needs about {:.1} GiB, above the limit of {:.0} GiB",
                    gib(bytes),
                    gib(limit)
                );
            }
            Ok(())
        };
        let p = &self.cfg.policies;
        let ppo = p.trainer.as_ref().map(|PolicyTrainerConfig::Ppo(c)| c);
        for (key, shapes) in [
            ("policies.shapes", &p.shapes),
            ("policies.baselines", &p.baselines),
        ] {
            for h in shapes {
                let n = params(h, ad);
                // weights, gradient, Adam's two moments (f32), and the f64
                // flat views the trainers take.
                let mut bytes = n * (4.0 * 4.0 + 8.0 * 2.0);
                if let Some(c) = ppo {
                    let v = params(&c.value_hidden, 1.0);
                    let mb = (c.frames_per_update / c.n_minibatches.max(1)) as f64;
                    let width: f64 = h.iter().chain(&c.value_hidden).map(|w| *w as f64).sum();
                    bytes += v * 32.0
                        + c.frames_per_update as f64 * (od + 2.0 * ad + 8.0) * 8.0
                        + mb * (od + width + ad) * 4.0 * 4.0;
                }
                refuse(
                    key,
                    format!("{h:?} ({n:.0} parameters) with its training buffers"),
                    bytes,
                )?;
            }
        }
        let k = p.shapes.len().max(p.files.len()) as f64;
        let sel_hidden = self
            .cfg
            .selector
            .hidden()
            .map(<[usize]>::to_vec)
            .unwrap_or_else(|| vec![(4.0 * k) as usize]);
        let sel = params(&sel_hidden, k);
        refuse("selector.hidden", format!("{sel_hidden:?}"), sel * 32.0)?;
        if let SelectorTrainerConfig::Cem(c) = &self.cfg.trainer {
            refuse(
                "trainer.samples",
                format!("{} samples of {sel:.0} parameters", c.samples),
                c.samples as f64 * sel * 8.0 * 3.0,
            )?;
        }
        let ev = &self.cfg.evaluation;
        refuse(
            "evaluation.timing_steps",
            format!("{} observations", ev.timing_steps),
            ev.timing_steps as f64 * (od * 8.0 + 24.0),
        )?;
        refuse(
            "evaluation.test_episodes",
            format!("{} episodes' statistics per agent", ev.test_episodes),
            (ev.test_episodes + ev.validation_episodes) as f64
                * (p.shapes.len() + p.baselines.len() + self.cfg.objective.w.len()) as f64
                * (96.0 + 8.0 * k),
        )
    }

    /// Clears the study folder of what a killed writer or another program
    /// may have left: `*.tmp` files (a write that never reached its rename)
    /// are removed, and a model file or JSON result (checkpoint, evaluation,
    /// report) that does not parse is renamed to `<file>.corrupt`, with a
    /// message, so the stage that writes it is redone instead of loading it.
    /// Returns the files set aside.
    pub fn sweep(&self) -> Result<Vec<PathBuf>> {
        let mut aside = Vec::new();
        let mut todo = vec![self.out.clone()];
        while let Some(dir) = todo.pop() {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries {
                let path = entry
                    .with_context(|| format!("listing {}", dir.display()))?
                    .path();
                if path.is_dir() {
                    todo.push(path);
                    continue;
                }
                let ext = path.extension().and_then(|e| e.to_str()).unwrap_or("");
                let name = path.file_name().and_then(|n| n.to_str()).unwrap_or("");
                let reason = match ext {
                    _ if name.contains(".tmp.") => {
                        // A plot drawn into `<name>.tmp.png` before its rename.
                        std::fs::remove_file(&path)
                            .with_context(|| format!("removing {}", path.display()))?;
                        continue;
                    }
                    "tmp" => {
                        std::fs::remove_file(&path)
                            .with_context(|| format!("removing {}", path.display()))?;
                        continue;
                    }
                    "safetensors" => caaps_core::model::load_mlp(&path)
                        .err()
                        .map(|e| e.to_string()),
                    "json" => std::fs::read(&path)
                        .map_err(|e| e.to_string())
                        .and_then(|b| {
                            serde_json::from_slice::<serde_json::Value>(&b)
                                .map_err(|e| e.to_string())
                        })
                        .err(),
                    _ => None,
                };
                if let Some(reason) = reason {
                    let to = caaps_core::trainer::set_aside(&path)?;
                    eprintln!(
                        "caaps: {} is corrupt ({reason}); moved to {}, its stage is redone",
                        path.display(),
                        to.display()
                    );
                    aside.push(to);
                }
            }
        }
        Ok(aside)
    }

    fn write_config(&self) -> Result<()> {
        let text = toml::to_string_pretty(&self.cfg).context("serialising the config")?;
        caaps_core::write_atomic(&self.out.join("config.toml"), text.as_bytes())
            .context("writing config.toml")
    }

    /// Whether the study runs over several training seeds (`seeds`).
    pub fn is_multi(&self) -> bool {
        !self.cfg.seeds.is_empty()
    }

    /// The study of one training seed of a multi-seed study: the same
    /// config with `seed` set, in the folder `seed<k>`.
    pub fn seed_study(&self, seed: u64) -> Study {
        let out = self.out.join(format!("seed{seed}"));
        let cfg = ExperimentConfig {
            seed,
            seeds: Vec::new(),
            out_dir: Some(out.clone()),
            ..self.cfg.clone()
        };
        Study {
            cfg,
            out,
            registry: self.registry.clone(),
            force: self.force,
            progress: self.progress,
            lock: self.lock.clone(),
        }
    }

    /// The per-seed studies (none for a single-seed study).
    pub fn seed_studies(&self) -> Vec<Study> {
        self.cfg.seeds.iter().map(|s| self.seed_study(*s)).collect()
    }

    /// `f` on this study, or on each per-seed study in turn.
    fn per_seed<T>(&self, f: impl Fn(&Study) -> Result<T>) -> Result<Vec<T>> {
        if !self.is_multi() {
            return Ok(vec![f(self)?]);
        }
        self.seed_studies().iter().map(f).collect()
    }

    /// Runs stage `n` (1 to 4) of this training seed: refused if a stop
    /// was requested before it, and any error names the stage and seed.
    fn stage<T>(&self, n: usize, f: impl Fn(&Study) -> Result<T>) -> Result<T> {
        let name = match n {
            1 => "1 (policies)",
            2 => "2 (selectors)",
            3 => "3 (evaluation)",
            _ => "4 (report)",
        };
        let what = format!("stage {name} of {} seed {}", self.cfg.name, self.cfg.seed);
        caaps_core::stop::check(&what)?;
        f(self).with_context(|| what)
    }

    /// Stage 1: trains the candidates and the distilled baselines (or
    /// checks the given files), per training seed; the model files.
    pub fn train_policies(&self) -> Result<Vec<PathBuf>> {
        Ok(self
            .per_seed(|s| s.stage(1, Study::train_policies_one))?
            .into_iter()
            .flatten()
            .collect())
    }

    /// Stage 2: one selector per `w` (one cascade per `w`; one
    /// budget-conditioned selector for all budgets), per training seed.
    pub fn train_selectors(&self) -> Result<()> {
        self.per_seed(|s| s.stage(2, Study::train_selectors_one))
            .map(|_| ())
    }

    /// Stage 3: evaluates every single policy and every meta-policy on the
    /// same validation episodes and the same test episodes, times their
    /// inference, measures candidate similarity, and records one test
    /// episode of the headline meta-policy (chosen on validation); one
    /// evaluation per training seed.
    pub fn evaluate(&self) -> Result<Vec<Evaluation>> {
        self.per_seed(|s| s.stage(3, Study::evaluate_one))
    }

    /// Stage 4: the report (markdown, JSON, plots), per training seed and,
    /// with several, the across-seed report in the study folder.
    pub fn report(&self) -> Result<()> {
        self.per_seed(|s| s.stage(4, Study::report_one))?;
        self.write_seeds_report()
    }

    /// With several training seeds, the across-seed report from every
    /// seed's evaluation (nothing for one seed).
    fn write_seeds_report(&self) -> Result<()> {
        if !self.is_multi() {
            return Ok(());
        }
        let evals = self
            .seed_studies()
            .iter()
            .map(Study::load_evaluation)
            .collect::<Result<Vec<_>>>()?;
        super::report::write_seeds_report(&self.out, &self.cfg, &evals)?;
        println!("[report] {}", self.out.join("report.md").display());
        Ok(())
    }

    fn load_evaluation(&self) -> Result<Evaluation> {
        let file = self.eval_file();
        let text = std::fs::read_to_string(&file)
            .with_context(|| format!("reading {} (run evaluate first)", file.display()))?;
        serde_json::from_str(&text).with_context(|| format!("parsing {}", file.display()))
    }

    /// Refuses the study before any stage runs if a trained file it would
    /// reuse (a PPO candidate, a selector, a cascade, a budget selector) was
    /// trained with other settings than the config's; the stages check
    /// again as they reuse each file. With `force` every stage retrains, so
    /// nothing is checked.
    pub fn check_existing(&self) -> Result<()> {
        if self.force {
            return Ok(());
        }
        if self.is_multi() {
            return self.per_seed(Study::check_existing).map(|_| ());
        }
        if let Some(PolicyTrainerConfig::Ppo(ppo)) = &self.cfg.policies.trainer {
            for h in &self.cfg.policies.shapes {
                caaps_pg::ppo::check_policy_file(
                    ppo,
                    &self.cfg.env,
                    h,
                    &self.policies_dir(),
                    self.cfg.seed,
                )?;
            }
        }
        if let Some(d) = &self.cfg.policies.distill {
            let big = self.teacher_index(d)?;
            for (i, (h, f)) in self
                .cfg
                .policies
                .shapes
                .iter()
                .zip(self.policy_files())
                .enumerate()
            {
                if i != big && d.distils(h) && f.exists() {
                    self.check_student_file(d, i, big, &f)?;
                }
            }
            for j in 0..self.cfg.policies.baselines.len() {
                self.check_baseline_file(d, j, big)?;
            }
        }
        for w in &self.cfg.objective.w {
            let f = self.selector_file(*w);
            if f.exists() {
                self.check_selector_file(&f)?;
            }
        }
        Ok(())
    }

    /// Runs every stage (per training seed, then the across-seed report).
    pub fn run(&self) -> Result<()> {
        let t = Instant::now();
        // Seed by seed, so that the seeds done are whole when a run stops.
        self.per_seed(|s| {
            if self.is_multi() {
                println!("[seeds] training seed {}: {}", s.cfg.seed, s.out.display());
            }
            s.stage(1, Study::train_policies_one)?;
            s.stage(2, Study::train_selectors_one)?;
            s.stage(3, Study::evaluate_one)?;
            s.stage(4, Study::report_one)
        })?;
        self.write_seeds_report()?;
        println!(
            "study {} done in {:.1} s: {}",
            self.cfg.name,
            t.elapsed().as_secs_f64(),
            self.out.join("report.md").display()
        );
        Ok(())
    }

    /// The index of the distillation teacher in `policies.shapes`: the
    /// configured shape, else the one with the most FLOPs.
    fn teacher_index(&self, d: &caaps_pg::DistillConfig) -> Result<usize> {
        let shapes = &self.cfg.policies.shapes;
        if let Some(t) = &d.teacher {
            return shapes.iter().position(|h| h == t).with_context(|| {
                format!(
                    "`policies.distill.teacher`: {t:?} is not one of `policies.shapes` {shapes:?}"
                )
            });
        }
        let env = self.registry.make(&self.cfg.env)?;
        let (od, ad) = (
            env.observation_space().flat_dim(),
            env.action_space().policy_output_dim(),
        );
        let flops = |h: &Vec<usize>| {
            let mut s = vec![od];
            s.extend(h);
            s.push(ad);
            s.windows(2).map(|w| w[0] * w[1]).sum::<usize>()
        };
        Ok((0..shapes.len())
            .max_by_key(|i| flops(&shapes[*i]))
            .unwrap_or(0))
    }

    /// The seed of the student at index `i` of `policies.shapes`.
    fn student_seed(&self, i: usize) -> u64 {
        derive_seed(self.cfg.seed, STREAM_DISTILL, i as u64)
    }

    /// The seed of the distilled baseline at index `j` of
    /// `policies.baselines`.
    fn baseline_seed(&self, j: usize) -> u64 {
        derive_seed(self.cfg.seed, STREAM_BASELINE, j as u64)
    }

    /// The DAgger recipe of the distilled baseline `h`: the study's
    /// `[policies.distill]` settings, plain (keep = 1, no fine-tuning).
    fn baseline_recipe(d: &caaps_pg::DistillConfig, h: &[usize]) -> caaps_pg::DistillConfig {
        caaps_pg::DistillConfig {
            keep: 1.0,
            student_keep: None,
            students: None,
            finetune: None,
            ..d.clone()
        }
        .for_student(h)
    }

    /// The model files of the distilled baselines, in the order of
    /// `policies.baselines`.
    pub fn baseline_files(&self) -> Vec<PathBuf> {
        self.cfg
            .policies
            .baselines
            .iter()
            .map(|h| {
                self.policies_dir().join(format!(
                    "{}.baseline.safetensors",
                    caaps_pg::ppo::shape_stem(h)
                ))
            })
            .collect()
    }

    /// The name of a distilled baseline in tables.
    fn baseline_name(h: &[usize]) -> String {
        format!("{} distilled", caaps_pg::ppo::shape_name(h))
    }

    /// Refuses the existing file `f` of student `i` (teacher at index `big`)
    /// if it was distilled otherwise than the config asks.
    fn check_student_file(
        &self,
        d: &caaps_pg::DistillConfig,
        i: usize,
        big: usize,
        f: &Path,
    ) -> Result<()> {
        let shapes = &self.cfg.policies.shapes;
        caaps_pg::check_distilled_with(
            f,
            &d.for_student(&shapes[i]),
            &caaps_pg::ppo::shape_name(&shapes[big]),
            self.student_seed(i),
        )?;
        Ok(())
    }

    /// Refuses the existing file of distilled baseline `j` if it was
    /// distilled otherwise than the config asks.
    fn check_baseline_file(&self, d: &caaps_pg::DistillConfig, j: usize, big: usize) -> Result<()> {
        let f = &self.baseline_files()[j];
        if f.exists() {
            caaps_pg::check_distilled_with(
                f,
                &Self::baseline_recipe(d, &self.cfg.policies.baselines[j]),
                &caaps_pg::ppo::shape_name(&self.cfg.policies.shapes[big]),
                self.baseline_seed(j),
            )?;
        }
        Ok(())
    }

    /// Distils student `h` by `recipe` (a [`caaps_pg::DistillConfig::for_student`])
    /// from `teacher` and, if the recipe fine-tunes it, fine-tunes it with
    /// PPO; writes it to `file` as `name`, with its recipe. A fine-tuned
    /// student's DAgger result is kept as `<stem>.distilled.safetensors`
    /// and its PPO run checkpoints as `<stem>.finetune.ckpt.json`, so a
    /// killed run resumes.
    #[allow(clippy::too_many_arguments)]
    fn make_student(
        &self,
        recipe: &caaps_pg::DistillConfig,
        h: &[usize],
        seed: u64,
        name: &str,
        teacher_name: &str,
        teacher: &caaps_core::Mlp,
        file: &Path,
    ) -> Result<()> {
        let (name, teacher_name) = (name.to_string(), teacher_name.to_string());
        let meta_for = |recipe: &caaps_pg::DistillConfig| -> Result<ModelMeta> {
            let mut meta = ModelMeta {
                env_id: Some(self.cfg.env.clone()),
                name: Some(name.clone()),
                ..Default::default()
            };
            meta.extra.insert("trainer".into(), "distill".into());
            meta.extra.insert("teacher".into(), teacher_name.clone());
            meta.extra.insert("seed".into(), seed.to_string());
            meta.extra.insert(
                caaps_pg::distill::RECIPE_KEY.into(),
                serde_json::to_string(recipe)?,
            );
            Ok(meta)
        };
        let recipe = recipe.clone();
        let dagger = caaps_pg::DistillConfig {
            finetune: None,
            ..recipe.clone()
        };
        let stem = file
            .file_name()
            .and_then(|n| n.to_str())
            .and_then(|n| n.strip_suffix(".safetensors"))
            .context("a student file name ends in .safetensors")?
            .to_string();
        let dir = self.policies_dir();
        let distilled_file = match &recipe.finetune {
            None => file.to_path_buf(),
            Some(_) => dir.join(format!("{stem}.distilled.safetensors")),
        };
        let (student, mse) = if distilled_file.exists() {
            caaps_pg::check_distilled_with(&distilled_file, &dagger, &teacher_name, seed)?;
            let (m, meta) = load_policy(&distilled_file)?;
            (
                m,
                meta.extra.get("distill_mse").cloned().unwrap_or_default(),
            )
        } else {
            let maker = self.registry.maker(&self.cfg.env)?;
            let (student, rep) = caaps_pg::distill(&dagger, teacher, h, &maker, seed)?;
            let mse = format!("{:?}", rep.mse);
            let mut meta = meta_for(&dagger)?;
            meta.extra.insert("distill_mse".into(), mse.clone());
            caaps_core::model::save_policy(&distilled_file, &student, &meta)?;
            println!(
                "[policies] {name}: DAgger from {teacher_name} ({} states, final MSE {:.5})",
                rep.states,
                rep.mse.last().copied().unwrap_or(f64::NAN)
            );
            // What a resumed run reads back, so both start the same run.
            (load_policy(&distilled_file)?.0, mse)
        };
        let Some(ft) = &recipe.finetune else {
            return Ok(());
        };
        let mut student = student;
        if let Some(l) = ft.log_std {
            student.log_std.iter_mut().for_each(|s| *s = l as f32);
        }
        let out = caaps_pg::finetune_policy(
            &ft.ppo,
            &self.registry,
            &self.cfg.env,
            &student,
            &dir,
            &format!("{stem}.finetune"),
            derive_seed(seed, STREAM_FINETUNE, 0),
            self.progress,
        )?;
        let mut meta = meta_for(&recipe)?;
        meta.extra.insert("distill_mse".into(), mse);
        meta.extra
            .insert("finetune_frames".into(), out.frames.to_string());
        if let Some(b) = &out.best {
            meta.extra
                .insert("selected_update".into(), b.update.to_string());
            meta.extra
                .insert("selected_eval_return".into(), b.mean_return.to_string());
        }
        caaps_core::model::save_policy(file, &out.policy, &meta)?;
        println!(
            "[policies] {name} fine-tuned by PPO for {} frames{}",
            out.frames,
            out.best.as_ref().map_or(String::new(), |b| format!(
                " (kept update {}, evaluation return {:.1})",
                b.update, b.mean_return
            ))
        );
        Ok(())
    }

    fn policies_dir(&self) -> PathBuf {
        self.out.join("policies")
    }

    fn selector_dir(&self, w: f64) -> PathBuf {
        self.out.join("selectors").join(w_tag(w))
    }

    /// The model file of `w`'s trained selector, the one that records how
    /// it was trained: the plain selector, a cascade's first gate, or the
    /// budget selector (one for every `w`).
    fn selector_file(&self, w: f64) -> PathBuf {
        match &self.cfg.selector {
            SelectorConfig::Mlp { .. } => self.selector_dir(w).join("selector.safetensors"),
            SelectorConfig::Cascade(_) => caaps_cascade::gate_path(&self.selector_dir(w), 0),
            SelectorConfig::Budget(_) => self.budget_dir().join("selector.safetensors"),
        }
    }

    fn budget_dir(&self) -> PathBuf {
        self.out.join("selectors").join("budget")
    }

    /// The candidate model files, in order (trained or given).
    pub fn policy_files(&self) -> Vec<PathBuf> {
        if !self.cfg.policies.files.is_empty() {
            return self.cfg.policies.files.clone();
        }
        self.cfg
            .policies
            .shapes
            .iter()
            .map(|h| {
                self.policies_dir()
                    .join(format!("{}.safetensors", caaps_pg::ppo::shape_stem(h)))
            })
            .collect()
    }

    /// Stage 1 for one training seed.
    fn train_policies_one(&self) -> Result<Vec<PathBuf>> {
        let t = Instant::now();
        let files = self.policy_files();
        match &self.cfg.policies.trainer {
            None => {
                for f in &files {
                    load_policy(f).with_context(|| format!("`policies.files`: {}", f.display()))?;
                }
                println!("[policies] {} given model files checked", files.len());
            }
            Some(PolicyTrainerConfig::Ppo(ppo)) => {
                let dir = self.policies_dir();
                if self.force && dir.exists() {
                    std::fs::remove_dir_all(&dir)
                        .with_context(|| format!("removing {}", dir.display()))?;
                }
                let baselines = self.baseline_files();
                let todo = files
                    .iter()
                    .chain(&baselines)
                    .filter(|f| !f.exists())
                    .count();
                let shapes = &self.cfg.policies.shapes;
                match &self.cfg.policies.distill {
                    None => {
                        caaps_pg::train_policy_set(
                            ppo,
                            &self.registry,
                            &self.cfg.env,
                            shapes,
                            &dir,
                            self.cfg.seed,
                            self.progress,
                        )?;
                    }
                    Some(d) => {
                        let big = self.teacher_index(d)?;
                        let teacher_file = caaps_pg::train_policy(
                            ppo,
                            &self.registry,
                            &self.cfg.env,
                            &shapes[big],
                            &dir,
                            self.cfg.seed,
                            self.progress,
                        )?;
                        let (teacher, _) = load_policy(&teacher_file)?;
                        let trained: Vec<Vec<usize>> = shapes
                            .iter()
                            .enumerate()
                            .filter(|(i, h)| *i != big && !d.distils(h))
                            .map(|(_, h)| h.clone())
                            .collect();
                        caaps_pg::train_policy_set(
                            ppo,
                            &self.registry,
                            &self.cfg.env,
                            &trained,
                            &dir,
                            self.cfg.seed,
                            self.progress,
                        )?;
                        for (i, h) in shapes.iter().enumerate() {
                            if i == big || !d.distils(h) {
                                continue;
                            }
                            if files[i].exists() {
                                self.check_student_file(d, i, big, &files[i])?;
                                continue;
                            }
                            self.make_student(
                                &d.for_student(h),
                                h,
                                self.student_seed(i),
                                &caaps_pg::ppo::shape_name(h),
                                &caaps_pg::ppo::shape_name(&shapes[big]),
                                &teacher,
                                &files[i],
                            )?;
                        }
                        for (j, (h, f)) in self
                            .cfg
                            .policies
                            .baselines
                            .iter()
                            .zip(self.baseline_files())
                            .enumerate()
                        {
                            if f.exists() {
                                self.check_baseline_file(d, j, big)?;
                                continue;
                            }
                            self.make_student(
                                &Self::baseline_recipe(d, h),
                                h,
                                self.baseline_seed(j),
                                &Self::baseline_name(h),
                                &caaps_pg::ppo::shape_name(&shapes[big]),
                                &teacher,
                                &f,
                            )?;
                        }
                    }
                }
                println!(
                    "[policies] {} trained, {} already there ({:.1} s) in {}",
                    todo,
                    files.len() + baselines.len() - todo,
                    t.elapsed().as_secs_f64(),
                    dir.display()
                );
            }
        }
        Ok(files)
    }

    /// The candidate set, loaded from the model files.
    pub fn policy_set(&self) -> Result<Arc<PolicySet>> {
        let mut members = Vec::new();
        for f in self.policy_files() {
            let (m, meta) =
                load_policy(&f).with_context(|| format!("loading candidate {}", f.display()))?;
            if let Some(e) = &meta.env_id
                && e != &self.cfg.env
            {
                bail!(
                    "{}: trained on {e}, but the study's env is {}",
                    f.display(),
                    self.cfg.env
                );
            }
            let name = meta
                .name
                .clone()
                .unwrap_or_else(|| caaps_pg::ppo::shape_name(m.hidden()));
            members.push((name, m));
        }
        Ok(Arc::new(PolicySet::new(members)?))
    }

    fn task(&self, set: Arc<PolicySet>, w: f64) -> Result<SelectorTask> {
        let (hidden, min_dwell) = (self.cfg.selector.hidden(), self.cfg.selector.min_dwell());
        let o = &self.cfg.objective;
        let spec = RolloutSpec {
            w,
            gamma: o.gamma,
            switch_penalty: o.switch_penalty,
            max_steps: None,
        };
        let mut task = SelectorTask::new(
            &self.registry,
            &self.cfg.env,
            set,
            &self.cfg.cost,
            spec,
            o.rollouts_per_sample,
            hidden,
        )?;
        task.factory.min_dwell = min_dwell;
        Ok(task)
    }

    /// The `w` values (or budgets) the study trains and evaluates.
    fn points(&self) -> Vec<f64> {
        match &self.cfg.selector {
            // Rounded so that 0.1 + 0.2 prints as 0.3 in tables and names.
            SelectorConfig::Budget(b) => b
                .curve_budgets()
                .iter()
                .map(|x| (x * 1e9).round() / 1e9)
                .collect(),
            _ => self.cfg.objective.w.clone(),
        }
    }

    fn variant_meta(&self, set: &PolicySet, w: f64, secs: f64) -> ModelMeta {
        self.selector_meta(self.cfg.selector.kind(), set, w, secs)
    }

    /// Metadata of a trained selector file: env, `label w...` as its name,
    /// the candidates, `w`, the trainer and the training time.
    fn selector_meta(&self, label: &str, set: &PolicySet, w: f64, secs: f64) -> ModelMeta {
        let mut meta = ModelMeta {
            env_id: Some(self.cfg.env.clone()),
            name: Some(format!("{label} {}", w_tag(w))),
            candidates: Some(set.names().to_vec()),
            ..Default::default()
        };
        meta.extra.insert("w".into(), w.to_string());
        meta.extra
            .insert("trainer".into(), self.cfg.trainer.kind().into());
        meta.extra
            .insert("train_seconds".into(), format!("{secs:.3}"));
        meta.extra
            .insert("settings".into(), self.selector_settings().to_string());
        meta
    }

    /// What a trained selector depends on besides its `w` and the
    /// candidates: the seed and the `cost`, `selector`, `trainer` and
    /// `objective` sections, one JSON object; without what only the
    /// evaluation reads (the list of `w`, a budget selector's
    /// `curve_points`).
    fn selector_settings(&self) -> serde_json::Value {
        let o = &self.cfg.objective;
        let mut selector = serde_json::to_value(&self.cfg.selector).unwrap_or_default();
        if let Some(m) = selector.as_object_mut() {
            m.remove("curve_points");
        }
        serde_json::json!({
            "seed": self.cfg.seed,
            "cost": self.cfg.cost,
            "selector": selector,
            "trainer": self.cfg.trainer,
            "objective": {
                "gamma": o.gamma,
                "rollouts_per_sample": o.rollouts_per_sample,
                "switch_penalty": o.switch_penalty,
            },
        })
    }

    /// Refuses to reuse the trained selector `file` if its metadata says it
    /// was trained with other settings than the config's (files written
    /// before the settings were recorded are taken as they are).
    fn check_selector_file(&self, file: &Path) -> Result<()> {
        let (_, _, meta) = caaps_core::model::load_mlp(file)
            .with_context(|| format!("reading {}", file.display()))?;
        let Some(have) = meta.extra.get("settings") else {
            return Ok(());
        };
        let have: serde_json::Value = serde_json::from_str(have)
            .with_context(|| format!("{}: malformed `settings` metadata", file.display()))?;
        let want = self.selector_settings();
        let differ: Vec<&str> = ["seed", "cost", "selector", "trainer", "objective"]
            .into_iter()
            .filter(|k| have.get(k) != want.get(k))
            .collect();
        if differ.is_empty() {
            Ok(())
        } else {
            bail!(
                "{} was trained with other settings than the config's (differing: {}); \
                 redo the stage (--force) to retrain, or write to another folder (--out)",
                file.display(),
                differ.join(", ")
            )
        }
    }

    /// Stage 2 for one training seed.
    fn train_selectors_one(&self) -> Result<()> {
        let set = self.policy_set()?;
        match &self.cfg.selector {
            SelectorConfig::Mlp { .. } => {}
            SelectorConfig::Cascade(cc) => {
                let trainer = match &self.cfg.trainer {
                    SelectorTrainerConfig::Cem(c) => caaps_cascade::CascadeTrainer::Cem(c.clone()),
                    SelectorTrainerConfig::Reinforce(c) => {
                        caaps_cascade::CascadeTrainer::Reinforce(c.clone())
                    }
                    SelectorTrainerConfig::Hybrid(_) => {
                        bail!("`trainer`: a cascade is trained by `cem` or `reinforce`")
                    }
                };
                for (i, w) in self.cfg.objective.w.iter().enumerate() {
                    let dir = self.selector_dir(*w);
                    if self.force && dir.exists() {
                        std::fs::remove_dir_all(&dir)
                            .with_context(|| format!("removing {}", dir.display()))?;
                    }
                    let gate = self.selector_file(*w);
                    if gate.exists() {
                        self.check_selector_file(&gate)?;
                        println!("[cascade w={w}] already trained: {}", dir.display());
                        continue;
                    }
                    std::fs::create_dir_all(&dir)?;
                    let t = Instant::now();
                    let task = self.task(set.clone(), *w)?;
                    let seed = derive_seed(self.cfg.seed, STREAM_SELECTOR, i as u64);
                    let trained = caaps_cascade::train_cascade(
                        cc,
                        &task,
                        &trainer,
                        seed,
                        Some(&dir.join("checkpoint.json")),
                        Some(&dir.join("metrics.jsonl")),
                    )?;
                    let secs = t.elapsed().as_secs_f64();
                    trained.save(&dir, &self.variant_meta(&set, *w, secs))?;
                    println!(
                        "[cascade w={w}] trained with {} in {secs:.1} s: {}",
                        self.cfg.trainer.kind(),
                        dir.display()
                    );
                }
                return Ok(());
            }
            SelectorConfig::Budget(bc) => {
                let SelectorTrainerConfig::Cem(cem) = &self.cfg.trainer else {
                    bail!("`trainer`: a budget-conditioned selector is trained by `cem`");
                };
                let (dir, file) = (self.budget_dir(), self.selector_file(0.0));
                if self.force && dir.exists() {
                    std::fs::remove_dir_all(&dir)
                        .with_context(|| format!("removing {}", dir.display()))?;
                }
                if file.exists() {
                    self.check_selector_file(&file)?;
                    println!("[budget selector] already trained: {}", file.display());
                    return Ok(());
                }
                std::fs::create_dir_all(&dir)?;
                let t = Instant::now();
                let task = self.task(set.clone(), 0.0)?;
                let seed = derive_seed(self.cfg.seed, STREAM_SELECTOR, 0);
                let trained = caaps_cascade::train_budget(
                    bc,
                    &task,
                    cem,
                    seed,
                    Some(&dir.join("checkpoint.json")),
                    Some(&dir.join("metrics.jsonl")),
                )?;
                let secs = t.elapsed().as_secs_f64();
                trained.save(&file, &self.variant_meta(&set, 0.0, secs))?;
                println!(
                    "[budget selector] trained with cem in {secs:.1} s: {}",
                    file.display()
                );
                return Ok(());
            }
        }
        for (i, w) in self.cfg.objective.w.iter().enumerate() {
            let dir = self.selector_dir(*w);
            let file = self.selector_file(*w);
            if self.force && dir.exists() {
                std::fs::remove_dir_all(&dir)
                    .with_context(|| format!("removing {}", dir.display()))?;
            }
            if file.exists() {
                self.check_selector_file(&file)?;
                println!("[selector w={w}] already trained: {}", file.display());
                continue;
            }
            std::fs::create_dir_all(&dir)?;
            let t = Instant::now();
            let task = self.task(set.clone(), *w)?;
            let seed = derive_seed(self.cfg.seed, STREAM_SELECTOR, i as u64);
            let params = self.train_one(&task, seed, &dir, *w)?;
            let selector = task.factory.selector(&params)?;
            let secs = t.elapsed().as_secs_f64();
            let mut meta = self.selector_meta("selector", &set, *w, secs);
            meta.extra
                .insert("min_dwell".into(), task.factory.min_dwell.to_string());
            save_selector(&file, &selector, &meta)?;
            println!(
                "[selector w={w}] trained with {} in {secs:.1} s: {}",
                self.cfg.trainer.kind(),
                file.display()
            );
        }
        Ok(())
    }

    fn train_one(&self, task: &SelectorTask, seed: u64, dir: &Path, w: f64) -> Result<Vec<f64>> {
        let label = format!("{} w={w}", self.cfg.trainer.kind());
        let ck = dir.join("checkpoint.json");
        let metrics = dir.join("metrics.jsonl");
        match &self.cfg.trainer {
            SelectorTrainerConfig::Cem(c) => {
                let objective = task.objective(SelectMode::Argmax);
                let evaluator = RayonEvaluator::global();
                let problem = BlackBox::new(&objective, &evaluator);
                let mut exec = Executor::new(Cem::new(c.clone())?, seed)
                    .checkpoint(&ck, 1)
                    .observe(JsonlObserver::new(&metrics));
                if self.progress {
                    exec = exec.observe(ProgressObserver::new(&label));
                }
                let out = exec.run(&problem)?;
                Ok(Cem::new(c.clone())?.solution(&out.state).to_vec())
            }
            SelectorTrainerConfig::Reinforce(c) => {
                let mut exec = Executor::new(caaps_pg::Reinforce::new(c.clone())?, seed)
                    .checkpoint(&ck, 10)
                    .observe(JsonlObserver::new(&metrics));
                if self.progress {
                    exec = exec.observe(ProgressObserver::new(&label));
                }
                Ok(exec.run(task)?.state.params())
            }
            SelectorTrainerConfig::Hybrid(c) => {
                let mut exec = Executor::new(caaps_pg::Hybrid::new(c.clone())?, seed)
                    .checkpoint(&ck, 1)
                    .observe(JsonlObserver::new(&metrics));
                if self.progress {
                    exec = exec.observe(ProgressObserver::new(&label));
                }
                Ok(caaps_pg::Hybrid::solution(&exec.run(task)?.state).to_vec())
            }
        }
    }

    /// Loads the trained selector of `w`.
    pub fn selector(&self, w: f64) -> Result<MlpSelector> {
        let f = self.selector_dir(w).join("selector.safetensors");
        let (s, _) = load_selector(&f)
            .with_context(|| format!("loading {} (run train-selector first)", f.display()))?;
        Ok(s)
    }

    fn train_seconds(&self, w: f64) -> f64 {
        caaps_core::model::load_mlp(&self.selector_file(w))
            .ok()
            .and_then(|(_, _, m)| m.extra.get("train_seconds").and_then(|s| s.parse().ok()))
            .unwrap_or(0.0)
    }

    /// One constructor of meta-policy agents per evaluation point (`w`,
    /// or budget for the budget-conditioned selector).
    #[allow(clippy::type_complexity)]
    fn agent_makers(
        &self,
        set: &Arc<PolicySet>,
        costs: &Arc<[f64]>,
        points: &[f64],
    ) -> Result<Vec<Box<dyn Fn() -> caaps_core::Result<Box<dyn Agent>> + Sync>>> {
        let mut out: Vec<Box<dyn Fn() -> caaps_core::Result<Box<dyn Agent>> + Sync>> = Vec::new();
        match &self.cfg.selector {
            SelectorConfig::Mlp { min_dwell, .. } => {
                for w in points {
                    let sel = self.selector(*w)?;
                    let (set, costs, d) = (set.clone(), costs.clone(), *min_dwell);
                    out.push(Box::new(move || {
                        Ok(Box::new(
                            MetaPolicy::new(
                                sel.clone(),
                                set.clone(),
                                costs.clone(),
                                SelectMode::Argmax,
                            )
                            .with_min_dwell(d),
                        ) as Box<dyn Agent>)
                    }));
                }
            }
            SelectorConfig::Cascade(_) => {
                for w in points {
                    let task = self.task(set.clone(), *w)?;
                    let dir = self.selector_dir(*w);
                    let trained = caaps_cascade::load_cascade(&dir, &task).with_context(|| {
                        format!(
                            "loading the cascade in {} (run train-selector first)",
                            dir.display()
                        )
                    })?;
                    out.push(Box::new(move || trained.agent().map_err(Into::into)));
                }
            }
            SelectorConfig::Budget(_) => {
                let file = self.selector_file(0.0);
                let trained = Arc::new(caaps_cascade::load_budget(&file).with_context(|| {
                    format!("loading {} (run train-selector first)", file.display())
                })?);
                for b in points {
                    let (set, costs, trained, b) =
                        (set.clone(), costs.clone(), trained.clone(), *b);
                    out.push(Box::new(move || {
                        Ok(Box::new(caaps_cascade::budget_agent(
                            &trained,
                            set.clone(),
                            costs.clone(),
                            b,
                        )?) as Box<dyn Agent>)
                    }));
                }
            }
        }
        Ok(out)
    }

    fn eval_file(&self) -> PathBuf {
        self.out.join("evaluation.json")
    }

    /// `path` relative to the study folder where it lies inside it.
    fn relative(&self, path: &Path) -> PathBuf {
        path.strip_prefix(&self.out)
            .map(Path::to_path_buf)
            .unwrap_or_else(|_| path.to_path_buf())
    }

    /// Every single policy of the study, candidates first (in order), then
    /// the distilled baselines.
    fn single_policies(&self) -> Result<Vec<SinglePolicy>> {
        let set = self.policy_set()?;
        let shapes = &self.cfg.policies.shapes;
        let distill = self.cfg.policies.distill.as_ref();
        let teacher = distill.map(|d| self.teacher_index(d)).transpose()?;
        let mut out = Vec::new();
        for (i, f) in self.policy_files().iter().enumerate() {
            let source = if !self.cfg.policies.files.is_empty() {
                "file"
            } else if distill.is_some_and(|d| Some(i) != teacher && d.distils(&shapes[i])) {
                "distilled"
            } else {
                "ppo"
            };
            out.push(SinglePolicy {
                name: set.name(i).to_string(),
                policy: set.get_arc(i),
                source,
                file: self.relative(f),
                candidate: true,
            });
        }
        for (h, f) in self
            .cfg
            .policies
            .baselines
            .iter()
            .zip(self.baseline_files())
        {
            let (m, _) =
                load_policy(&f).with_context(|| format!("loading baseline {}", f.display()))?;
            out.push(SinglePolicy {
                name: Self::baseline_name(h),
                policy: Arc::new(m),
                source: "distilled",
                file: self.relative(&f),
                candidate: false,
            });
        }
        Ok(out)
    }

    /// Stage 3 for one training seed.
    fn evaluate_one(&self) -> Result<Evaluation> {
        let file = self.eval_file();
        // An evaluation made under another protocol (or an older format)
        // is redone.
        if !self.force
            && file.exists()
            && let Ok(e) = self.load_evaluation()
            && e.protocol == self.protocol()
        {
            println!("[evaluate] already done: {}", file.display());
            return Ok(e);
        }
        let t = Instant::now();
        let set = self.policy_set()?;
        let costs = set.costs(&self.cfg.cost)?;
        let costs_arc: Arc<[f64]> = costs.p.clone().into();
        let maker = self.registry.maker(&self.cfg.env)?;
        let ev = &self.cfg.evaluation;
        let (val_seeds, test_seeds) = (ev.validation_seeds(), ev.test_seeds());
        let spec = RolloutSpec {
            w: 0.0,
            gamma: self.cfg.objective.gamma,
            switch_penalty: 0.0,
            max_steps: None,
        };
        let both = |make: &(dyn Fn() -> caaps_core::Result<Box<dyn Agent>> + Sync)| -> Result<(EvalReport, EvalReport)> {
            Ok((
                evaluate(&maker, make, &val_seeds, &spec)?,
                evaluate(&maker, make, &test_seeds, &spec)?,
            ))
        };

        // Observations for the timing: the largest policy's visited states.
        let largest = set.largest();
        let mut timing_obs: Vec<Vec<f64>> = Vec::new();
        {
            let mut env = maker();
            let mut agent = SinglePolicyAgent::new(set.get_arc(largest), largest, 1.0);
            let mut k = 0u64;
            while timing_obs.len() < ev.timing_steps {
                let mut rec = Vec::new();
                run_episode(
                    env.as_mut(),
                    &mut agent,
                    derive_seed(ev.validation_seed, STREAM_TIMING, k),
                    &spec,
                    Some(&mut rec),
                )?;
                timing_obs.extend(rec.into_iter().map(|r| r.obs));
                k += 1;
            }
            timing_obs.truncate(ev.timing_steps);
        }

        let mut baselines = Vec::new();
        for (i, sp) in self.single_policies()?.into_iter().enumerate() {
            let SinglePolicy {
                name,
                policy: p,
                source,
                file: f,
                candidate,
            } = sp;
            // A baseline that is not a candidate is charged nothing: its
            // cost only matters to a selector.
            let c = costs.p.get(i).copied().unwrap_or(0.0);
            let (validation, rep) =
                both(&|| Ok(Box::new(SinglePolicyAgent::new(p.clone(), i, c)) as Box<dyn Agent>))?;
            let mut agent = SinglePolicyAgent::new(p.clone(), i, c);
            let ns = time_agent(&mut agent, &timing_obs, set.action_dim());
            println!(
                "[evaluate] {:<18} test return {:9.2} ± {:7.2} (validation {:9.2})  {:6} FLOPs/step  {:7.1} ns/step",
                name,
                rep.task_return.mean,
                rep.task_return.ci95,
                validation.task_return.mean,
                p.flops(),
                ns
            );
            baselines.push(BaselineEval {
                name,
                shape: p.hidden().to_vec(),
                flops: p.flops(),
                cost: c,
                source: source.to_string(),
                candidate,
                file: f,
                validation,
                report: rep,
                ns_per_step: ns,
            });
        }

        let mut caaps = Vec::new();
        let mut selector_flops = 0;
        let points = self.points();
        let makers = self.agent_makers(&set, &costs_arc, &points)?;
        let is_mlp = matches!(self.cfg.selector, SelectorConfig::Mlp { .. });
        for (w, make) in points.iter().zip(&makers) {
            let (validation, rep) = both(make.as_ref())?;
            let mut agent = make()?;
            let ns = time_agent(agent.as_mut(), &timing_obs, set.action_dim());
            let train_seconds = self.train_seconds(*w);
            if selector_flops == 0 {
                selector_flops = match &self.cfg.selector {
                    SelectorConfig::Mlp { .. } => caaps_core::Selector::flops(&self.selector(*w)?),
                    _ => rep.selector_flops_per_step.round() as u64,
                };
            }
            let label = if matches!(self.cfg.selector, SelectorConfig::Budget(_)) {
                "budget"
            } else {
                "w"
            };
            println!(
                "[evaluate] CAAPS {label}={w:<6} test return {:9.2} ± {:7.2} (validation {:9.2})  {:8.1} FLOPs/step (+{:.0} selector)  {:7.1} ns/step  usage {:?}",
                rep.task_return.mean,
                rep.task_return.ci95,
                validation.task_return.mean,
                rep.policy_flops_per_step,
                rep.selector_flops_per_step,
                ns,
                rep.usage
                    .iter()
                    .map(|u| (u * 1000.0).round() / 1000.0)
                    .collect::<Vec<_>>()
            );
            caaps.push(CaapsEval {
                w: *w,
                trainer: format!("{} ({})", self.cfg.trainer.kind(), self.cfg.selector.kind()),
                selector_file: is_mlp.then(|| self.relative(&self.selector_file(*w))),
                min_dwell: self.cfg.selector.min_dwell(),
                validation,
                report: rep,
                ns_per_step: ns,
                train_seconds,
            });
        }

        let sim = similarity(&maker, &set, &val_seeds[..val_seeds.len().min(10)], &spec)?;
        let mut e = Evaluation {
            env: self.cfg.env.clone(),
            protocol: self.protocol(),
            candidates: set.names().to_vec(),
            cost_model: self.cfg.cost.name().into(),
            costs: costs.p.clone(),
            raw_costs: costs.raw.clone(),
            cost_warnings: costs.warnings.clone(),
            selector_flops,
            baselines,
            caaps,
            similarity: sim,
            trajectory: Trajectory {
                w: 0.0,
                steps: Vec::new(),
            },
        };
        let pick = super::report::Decisions::of(&e).headline.unwrap_or(0);
        let mut agent = makers[pick]()?;
        let mut env = maker();
        run_episode(
            env.as_mut(),
            agent.as_mut(),
            test_seeds[0],
            &spec,
            Some(&mut e.trajectory.steps),
        )?;
        e.trajectory.w = points[pick];
        write_json_atomic(&file, &e)?;
        println!(
            "[evaluate] done in {:.1} s: {}",
            t.elapsed().as_secs_f64(),
            file.display()
        );
        Ok(e)
    }

    /// The evaluation protocol of this study (one training seed).
    fn protocol(&self) -> Protocol {
        let ev = &self.cfg.evaluation;
        Protocol {
            validation_seed: ev.validation_seed,
            validation_episodes: ev.validation_episodes,
            test_seed: ev.test_seed,
            test_episodes: ev.test_episodes,
            training_seeds: vec![self.cfg.seed],
        }
    }

    /// Stage 4 for one training seed.
    fn report_one(&self) -> Result<()> {
        let e = self.load_evaluation()?;
        super::report::write_report(&self.out, &self.cfg, &e)?;
        println!("[report] {}", self.out.join("report.md").display());
        Ok(())
    }
}

/// Median over repeats of the wall-clock time per step of `agent` acting on
/// `obs` (inference only: no environment).
fn time_agent(agent: &mut dyn Agent, obs: &[Vec<f64>], action_dim: usize) -> f64 {
    let mut a = vec![0.0; action_dim];
    let mut rng = caaps_core::rng::rng(0);
    let mut times = Vec::new();
    for _ in 0..7 {
        agent.begin_episode(&mut rng);
        let t = Instant::now();
        for o in obs {
            let d = agent.act(o, &mut a, &mut rng);
            std::hint::black_box(d);
        }
        times.push(t.elapsed().as_nanos() as f64 / obs.len().max(1) as f64);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    times[times.len() / 2]
}
