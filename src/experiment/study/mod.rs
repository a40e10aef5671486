//! A study on disk and its stages: train (or load) the candidates, train one
//! selector per `w`, evaluate everything on the same seeds, write the
//! report.
//!
//! A study's life has three steps:
//!
//! 1. [`Study::new`] checks the config against the environment (its id,
//!    the memory its networks and buffers would take) and plans the
//!    folder. It writes nothing.
//! 2. [`Study::open`] claims the folder for this run (the lock, held until
//!    the study is dropped), sets aside torn files, refuses files trained
//!    otherwise than the config asks and records the config in
//!    `config.toml`.
//! 3. The stages ([`Study::run`], or one at a time): every stage leaves its
//!    results in the folder and is skipped when they are already there, so
//!    a killed run continues where it stopped; `force` redoes a stage.
//!
//! Everything a stage has to say goes to the [`StudyObserver`] the caller
//! passes. The files: [`layout`] names them, [`provenance`] checks what
//! they were trained with, one file per stage ([`policies`],
//! [`selectors`], [`evaluation`], [`report`]) writes them, and [`timing`]
//! measures inference time.

use std::path::PathBuf;
use std::sync::Arc;
use std::time::Instant;

use caaps_core::{EnvRegistry, Evaluator, RayonEvaluator};

use super::config::ExperimentConfig;
use super::error::{ExperimentError, Result};
use super::lock::FolderLock;

pub mod evaluation;
pub mod layout;
mod memory;
pub mod observer;
pub mod policies;
pub mod provenance;
pub mod report;
pub mod selectors;
pub mod timing;

pub use evaluation::{BaselineEval, CaapsEval, Evaluation, Protocol, Trajectory};
pub use layout::Layout;
pub use observer::{Channel, Printer, Quiet, StudyEvent, StudyObserver};

/// The four stages of a study, in order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Stage {
    /// Stage 1: the candidates (and the distilled baselines).
    Policies,
    /// Stage 2: one selector per `w`.
    Selectors,
    /// Stage 3: every single policy and meta-policy on the same episodes.
    Evaluation,
    /// Stage 4: report.md, report.json, plots.
    Report,
}

impl Stage {
    /// 1 to 4.
    pub fn number(self) -> usize {
        match self {
            Stage::Policies => 1,
            Stage::Selectors => 2,
            Stage::Evaluation => 3,
            Stage::Report => 4,
        }
    }

    /// `policies`, `selectors`, `evaluation` or `report`.
    pub fn name(self) -> &'static str {
        match self {
            Stage::Policies => "policies",
            Stage::Selectors => "selectors",
            Stage::Evaluation => "evaluation",
            Stage::Report => "report",
        }
    }
}

impl std::fmt::Display for Stage {
    /// `1 (policies)`.
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{} ({})", self.number(), self.name())
    }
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
    /// The claim on the output folder (`<out>/.lock`, with this process'
    /// pid): a second run on the same folder is refused while this one
    /// lives. `None` until [`Study::open`].
    pub lock: Option<Arc<FolderLock>>,
    /// What scores the black-box stages' populations (CEM's, the
    /// cascade's and the budget selector's) and runs the evaluation
    /// stage's episodes: rayon's global pool unless
    /// [`Study::with_evaluator`] says otherwise (caaps-mpi's
    /// `MpiEvaluator` for `caaps run --mpi`). It changes no number.
    pub evaluator: Arc<dyn Evaluator>,
}

impl Study {
    /// A study writing to the config's output folder (with several
    /// training seeds, one folder `seed<k>` per seed inside it). Checks the
    /// environment id and the memory estimate ([`Study::check_memory`]);
    /// touches no file: [`Study::open`] does, before any stage runs.
    pub fn new(cfg: ExperimentConfig, force: bool) -> Result<Self> {
        let registry = caaps_envs::registry();
        registry
            .maker(&cfg.env)
            .map_err(|e| ExperimentError::from(e).at_key("env"))?;
        let out = cfg.out_dir();
        let study = Study {
            cfg,
            out,
            registry,
            force,
            lock: None,
            evaluator: Arc::new(RayonEvaluator::global()),
        };
        study.check_memory()?;
        Ok(study)
    }

    /// The study with its populations and evaluation episodes run by
    /// `evaluator` (see [`Study::evaluator`]).
    pub fn with_evaluator(mut self, evaluator: Arc<dyn Evaluator>) -> Self {
        self.evaluator = evaluator;
        self
    }

    /// Claims the folder for this run and makes it ready for the stages:
    /// creates it, takes its lock (held until the study is dropped; a
    /// second run on the folder is refused meanwhile), sets aside torn
    /// files ([`Study::sweep`]), refuses files trained otherwise than the
    /// config asks ([`Study::check_existing`]; nothing with `force`) and
    /// only then records the config in `config.toml` (and in each seed's
    /// folder).
    pub fn open(&mut self, obs: &mut dyn StudyObserver) -> Result<()> {
        std::fs::create_dir_all(&self.out)
            .map_err(|e| ExperimentError::io("creating", &self.out, e))?;
        self.lock = Some(Arc::new(FolderLock::acquire(&self.out, obs)?));
        self.sweep(obs)?;
        self.start_from_zoo(obs)?;
        // `config.toml` records the config of the files in the folder, so
        // it is written only once the files already there are known to
        // agree with this config.
        self.check_existing()?;
        for s in self.seed_studies() {
            std::fs::create_dir_all(&s.out)
                .map_err(|e| ExperimentError::io("creating", &s.out, e))?;
            s.write_config()?;
        }
        self.write_config()
    }

    /// With `zoo`: per training seed, the set's files checked against its
    /// manifest and those the folder lacks copied in (before the files of
    /// the folder are checked against the config, so a shipped model
    /// trained otherwise than the config asks is refused like any other).
    fn start_from_zoo(&self, obs: &mut dyn StudyObserver) -> Result<()> {
        let Some(zoo) = &self.cfg.zoo else {
            return Ok(());
        };
        let multi = self.is_multi();
        self.per_seed(|s| {
            let set = super::zoo::set_for(zoo, s.cfg.seed, multi)?;
            set.check_for(&s.cfg.env, s.cfg.seed)?;
            let copied = set.seed_into(&s.out)?;
            obs.event(&StudyEvent::ZooSeeded {
                set: &set.dir,
                copied,
                shipped: set.manifest.model.len(),
            });
            Ok(())
        })
        .map(|_| ())
    }

    /// Refuses to run a stage on a study that was not opened.
    fn check_open(&self) -> Result<()> {
        match self.lock {
            Some(_) => Ok(()),
            None => Err(ExperimentError::NotOpen {
                dir: self.out.clone(),
            }),
        }
    }

    fn write_config(&self) -> Result<()> {
        let text = toml::to_string_pretty(&self.cfg).map_err(|e| ExperimentError::Serialise {
            source: Box::new(e),
        })?;
        caaps_core::write_atomic(&self.layout().config(), text.as_bytes())
            .map_err(|e| ExperimentError::from(e).on_file("writing", layout::CONFIG))
    }

    /// Whether the study runs over several training seeds (`seeds`).
    pub fn is_multi(&self) -> bool {
        !self.cfg.seeds.is_empty()
    }

    /// The study of one training seed of a multi-seed study: the same
    /// config with `seed` set, in the folder `seed<k>`, sharing this
    /// study's lock.
    pub fn seed_study(&self, seed: u64) -> Study {
        let out = self.layout().seed_dir(seed);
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
            lock: self.lock.clone(),
            evaluator: self.evaluator.clone(),
        }
    }

    /// The per-seed studies (none for a single-seed study).
    pub fn seed_studies(&self) -> Vec<Study> {
        self.cfg.seeds.iter().map(|s| self.seed_study(*s)).collect()
    }

    /// `f` on this study, or on each per-seed study in turn.
    fn per_seed<T>(&self, mut f: impl FnMut(&Study) -> Result<T>) -> Result<Vec<T>> {
        if !self.is_multi() {
            return Ok(vec![f(self)?]);
        }
        self.seed_studies().iter().map(f).collect()
    }

    /// Runs `stage` of this training seed: refused if a stop was requested
    /// before it, and any error names the stage and seed.
    fn stage<T>(
        &self,
        stage: Stage,
        obs: &mut dyn StudyObserver,
        f: impl FnOnce(&Study, &mut dyn StudyObserver) -> Result<T>,
    ) -> Result<T> {
        let (name, seed) = (&self.cfg.name, self.cfg.seed);
        caaps_core::stop::check(&format!("stage {stage} of {name} seed {seed}"))?;
        obs.event(&StudyEvent::StageStarted { stage, seed });
        let t = Instant::now();
        let out = f(self, obs).map_err(|e| ExperimentError::Stage {
            stage,
            study: name.clone(),
            seed,
            source: Box::new(e),
        })?;
        obs.event(&StudyEvent::StageFinished {
            stage,
            seed,
            seconds: t.elapsed().as_secs_f64(),
        });
        Ok(out)
    }

    /// Stage 1: trains the candidates and the distilled baselines (or
    /// checks the given files), per training seed; the model files.
    pub fn train_policies(&self, obs: &mut dyn StudyObserver) -> Result<Vec<PathBuf>> {
        self.check_open()?;
        Ok(self
            .per_seed(|s| s.stage(Stage::Policies, obs, Study::train_policies_one))?
            .into_iter()
            .flatten()
            .collect())
    }

    /// Stage 2: one selector per `w` (one cascade per `w`; one
    /// budget-conditioned selector for all budgets), per training seed.
    pub fn train_selectors(&self, obs: &mut dyn StudyObserver) -> Result<()> {
        self.check_open()?;
        self.per_seed(|s| s.stage(Stage::Selectors, obs, Study::train_selectors_one))
            .map(|_| ())
    }

    /// Stage 3: evaluates every single policy and every meta-policy on the
    /// same validation episodes and the same test episodes, times their
    /// inference, measures candidate similarity, and records one test
    /// episode of the headline meta-policy (chosen on validation); one
    /// evaluation per training seed.
    pub fn evaluate(&self, obs: &mut dyn StudyObserver) -> Result<Vec<Evaluation>> {
        self.check_open()?;
        self.per_seed(|s| s.stage(Stage::Evaluation, obs, Study::evaluate_one))
    }

    /// Stage 4: the report (markdown, JSON, plots), per training seed and,
    /// with several, the across-seed report in the study folder.
    pub fn report(&self, obs: &mut dyn StudyObserver) -> Result<()> {
        self.check_open()?;
        self.per_seed(|s| s.stage(Stage::Report, obs, Study::report_one))?;
        self.write_seeds_report(obs)
    }

    /// Runs every stage (per training seed, then the across-seed report).
    pub fn run(&self, obs: &mut dyn StudyObserver) -> Result<()> {
        self.check_open()?;
        let t = Instant::now();
        // Seed by seed, so that the seeds done are whole when a run stops.
        self.per_seed(|s| {
            if self.is_multi() {
                obs.event(&StudyEvent::SeedStarted {
                    seed: s.cfg.seed,
                    dir: &s.out,
                });
            }
            s.stage(Stage::Policies, obs, Study::train_policies_one)?;
            s.stage(Stage::Selectors, obs, Study::train_selectors_one)?;
            s.stage(Stage::Evaluation, obs, Study::evaluate_one)?;
            s.stage(Stage::Report, obs, Study::report_one)
        })?;
        self.write_seeds_report(obs)?;
        obs.event(&StudyEvent::StudyFinished {
            name: &self.cfg.name,
            seconds: t.elapsed().as_secs_f64(),
            report: &self.layout().report_md(),
        });
        Ok(())
    }
}
