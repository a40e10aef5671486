//! Stage 2: one selector per `w` over the candidate set.
//!
//! The plain selector (`[selector] kind = "mlp"`) is trained by the
//! configured trainer (CEM, REINFORCE or the hybrid) through core's
//! `Executor`, with a checkpoint and a metrics file in its folder; a
//! cascade per `w` by CEM or REINFORCE, and one budget-conditioned
//! selector for every budget by CEM (caaps-cascade). A selector already
//! trained is reused once its settings are checked
//! ([`super::provenance`]).

use std::path::Path;
use std::sync::Arc;
use std::time::Instant;

use caaps_cem::Cem;
use caaps_core::model::{load_selector, save_selector};
use caaps_core::{
    BlackBox, Executor, MlpSelector, PolicySet, Progress, RolloutSpec, RunRecord, SelectMode,
    SelectorTask, derive_seed,
};

use super::Study;
use super::layout::{Layout, SELECTOR};
use super::observer::{StudyEvent, StudyObserver};
use super::provenance::STREAM_SELECTOR;
use crate::experiment::config::{SelectorConfig, SelectorTrainerConfig};
use crate::experiment::error::{ExperimentError, Result};

impl Study {
    /// The training task of the selector of `w` over `set`: the objective's
    /// rollout settings and the selector's shape and dwell.
    pub(super) fn task(&self, set: Arc<PolicySet>, w: f64) -> Result<SelectorTask> {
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
        task.factory.decision_period = self.cfg.selector.decision_period();
        task.execution = self.cfg.execution.core();
        Ok(task)
    }

    /// Stage 2 for one training seed.
    pub(super) fn train_selectors_one(&self, obs: &mut dyn StudyObserver) -> Result<()> {
        let set = self.policy_set()?;
        let kind = self.cfg.selector.kind();
        let trainer_kind = self.cfg.trainer.kind();
        match &self.cfg.selector {
            SelectorConfig::Mlp { .. } => {}
            SelectorConfig::Cascade(cc) => {
                let trainer = match &self.cfg.trainer {
                    SelectorTrainerConfig::Cem(c) => caaps_cascade::CascadeTrainer::Cem(c.clone()),
                    SelectorTrainerConfig::Reinforce(c) => {
                        caaps_cascade::CascadeTrainer::Reinforce(c.clone())
                    }
                    SelectorTrainerConfig::Hybrid(_) => {
                        return Err(ExperimentError::Config(caaps_core::ConfigError::other(
                            "trainer",
                            "a cascade is trained by `cem` or `reinforce`",
                        )));
                    }
                };
                for (i, w) in self.cfg.objective.w.iter().enumerate() {
                    let dir = self.layout().selector_dir(*w);
                    self.redo(&dir)?;
                    let gate = self.selector_file(*w);
                    if gate.exists() {
                        self.check_selector_file(&gate)?;
                        obs.event(&StudyEvent::SelectorReused {
                            kind,
                            w: *w,
                            path: &dir,
                        });
                        continue;
                    }
                    create_dir(&dir)?;
                    let t = Instant::now();
                    let task = self.task(set.clone(), *w)?;
                    let seed = derive_seed(self.cfg.seed, STREAM_SELECTOR, i as u64);
                    let trained = caaps_cascade::train_cascade_on(
                        self.evaluator.as_ref(),
                        cc,
                        &task,
                        &trainer,
                        seed,
                        Some(&Layout::checkpoint(&dir)),
                        Some(&Layout::metrics(&dir)),
                    )?;
                    let secs = t.elapsed().as_secs_f64();
                    trained.save(&dir, &self.variant_meta(&set, *w, secs))?;
                    obs.event(&StudyEvent::SelectorTrained {
                        kind,
                        w: *w,
                        trainer: trainer_kind,
                        seconds: secs,
                        path: &dir,
                    });
                }
                return Ok(());
            }
            SelectorConfig::Budget(bc) => {
                let SelectorTrainerConfig::Cem(cem) = &self.cfg.trainer else {
                    return Err(ExperimentError::Config(caaps_core::ConfigError::other(
                        "trainer",
                        "a budget-conditioned selector is trained by `cem`",
                    )));
                };
                let (dir, file) = (self.layout().budget_dir(), self.selector_file(0.0));
                self.redo(&dir)?;
                if file.exists() {
                    self.check_selector_file(&file)?;
                    obs.event(&StudyEvent::SelectorReused {
                        kind,
                        w: 0.0,
                        path: &file,
                    });
                    return Ok(());
                }
                create_dir(&dir)?;
                let t = Instant::now();
                let task = self.task(set.clone(), 0.0)?;
                let seed = derive_seed(self.cfg.seed, STREAM_SELECTOR, 0);
                let trained = caaps_cascade::train_budget_on(
                    self.evaluator.as_ref(),
                    bc,
                    &task,
                    cem,
                    seed,
                    Some(&Layout::checkpoint(&dir)),
                    Some(&Layout::metrics(&dir)),
                )?;
                let secs = t.elapsed().as_secs_f64();
                trained.save(&file, &self.variant_meta(&set, 0.0, secs))?;
                obs.event(&StudyEvent::SelectorTrained {
                    kind,
                    w: 0.0,
                    trainer: trainer_kind,
                    seconds: secs,
                    path: &file,
                });
                return Ok(());
            }
        }
        for (i, w) in self.cfg.objective.w.iter().enumerate() {
            let dir = self.layout().selector_dir(*w);
            let file = self.selector_file(*w);
            self.redo(&dir)?;
            if file.exists() {
                self.check_selector_file(&file)?;
                obs.event(&StudyEvent::SelectorReused {
                    kind,
                    w: *w,
                    path: &file,
                });
                continue;
            }
            create_dir(&dir)?;
            let t = Instant::now();
            let task = self.task(set.clone(), *w)?;
            let seed = derive_seed(self.cfg.seed, STREAM_SELECTOR, i as u64);
            let params = self.train_one(&task, seed, &dir, *w, obs.progress_bars())?;
            let selector = task.factory.selector(&params)?;
            let secs = t.elapsed().as_secs_f64();
            let mut meta = self.selector_meta("selector", &set, *w, secs);
            meta.extra
                .insert("min_dwell".into(), task.factory.min_dwell.to_string());
            save_selector(&file, &selector, &meta)?;
            obs.event(&StudyEvent::SelectorTrained {
                kind,
                w: *w,
                trainer: trainer_kind,
                seconds: secs,
                path: &file,
            });
        }
        Ok(())
    }

    /// Trains the plain selector of `w` on `task` in `dir` (checkpoint and
    /// metrics there; a progress bar if `progress`); its parameters.
    fn train_one(
        &self,
        task: &SelectorTask,
        seed: u64,
        dir: &Path,
        w: f64,
        progress: bool,
    ) -> Result<Vec<f64>> {
        let label = format!("{} w={w}", self.cfg.trainer.kind());
        // The checkpoint (every iteration, REINFORCE's every 10) and the
        // curve in the selector's folder.
        let record = |every| {
            RunRecord::new(&label)
                .checkpoint(Layout::checkpoint(dir), every)
                .metrics(Layout::metrics(dir))
                .progress(if progress {
                    Progress::Bar
                } else {
                    Progress::Quiet
                })
        };
        match &self.cfg.trainer {
            SelectorTrainerConfig::Cem(c) => {
                let objective = task.objective(SelectMode::Argmax);
                let problem = BlackBox::new(&objective, self.evaluator.as_ref());
                let out = Executor::new(Cem::new(c.clone())?, seed)
                    .record(record(1))
                    .run(&problem)?;
                Ok(out.trainer.solution(&out.state).to_vec())
            }
            SelectorTrainerConfig::Reinforce(c) => {
                let out = Executor::new(caaps_pg::Reinforce::new(c.clone())?, seed)
                    .record(record(10))
                    .run(task)?;
                Ok(out.state.params())
            }
            SelectorTrainerConfig::Hybrid(c) => {
                // The population work (gradient members, evaluations)
                // through the study's evaluator, as CEM's.
                let hybrid =
                    caaps_pg::Hybrid::new(c.clone())?.with_evaluator(self.evaluator.as_ref());
                let out = Executor::new(hybrid, seed).record(record(1)).run(task)?;
                Ok(caaps_pg::Hybrid::solution(&out.state).to_vec())
            }
        }
    }

    /// Loads the trained plain selector of `w`.
    pub fn selector(&self, w: f64) -> Result<MlpSelector> {
        let f = self.layout().selector_dir(w).join(SELECTOR);
        let (s, _) = load_selector(&f).map_err(|e| ExperimentError::NotTrained {
            action: "loading",
            path: f.clone(),
            source: Box::new(e.into()),
        })?;
        Ok(s)
    }
}

/// Creates a selector's folder.
fn create_dir(dir: &Path) -> Result<()> {
    std::fs::create_dir_all(dir).map_err(|e| ExperimentError::io("creating", dir, e))
}
