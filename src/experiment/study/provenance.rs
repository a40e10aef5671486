//! What the files of a study were trained with, and when a file may be
//! reused.
//!
//! A study skips every stage whose output exists, so a killed run
//! continues. To keep a changed config from silently reusing the old one's
//! outputs, the files record what they were trained with: a PPO candidate
//! its env, seed and PPO config (caaps-pg), a distilled student its DAgger
//! recipe ([`caaps_pg::DistillConfig::for_student`], the teacher's name and
//! its seed), a selector the seed and the `cost`, `selector`, `trainer` and
//! `objective` sections (`Study::selector_settings`). A file trained
//! otherwise is refused before any stage runs ([`Study::check_existing`])
//! and again by the stage that would reuse it; `force` redoes the stages
//! instead (`Study::redo`). A file that does not read back at all (a torn
//! write) is set aside by [`Study::sweep`] so that its stage is redone.
//!
//! The seeds of everything trained derive from the study's seed here, so
//! that a resumed run trains what the uninterrupted run would have.

use std::path::{Path, PathBuf};

use caaps_core::TrainedWith;
use caaps_core::derive_seed;
use caaps_core::model::ModelMeta;

use super::observer::{StudyEvent, StudyObserver};
use super::{Study, layout};
use crate::experiment::config::PolicyTrainerConfig;
use crate::experiment::error::{ExperimentError, Result};

// Seed streams (core's registry): the selectors (index: the position of
// `w`), the distilled students (the shape's position), a student's PPO
// fine-tuning (from the student's seed), the distilled baselines (the
// baseline's position).
pub(super) use caaps_core::streams::{
    STUDY_BASELINE as STREAM_BASELINE, STUDY_DISTILL as STREAM_DISTILL,
    STUDY_FINETUNE as STREAM_FINETUNE, STUDY_SELECTOR as STREAM_SELECTOR,
};

impl Study {
    /// Clears the study folder of what a killed writer or another program
    /// may have left: `*.tmp` files (a write that never reached its rename)
    /// are removed, and a model file or JSON result (checkpoint, evaluation,
    /// report) that does not parse is renamed to `<file>.corrupt`
    /// ([`StudyEvent::SetAside`]), so the stage that writes it is redone
    /// instead of loading it. Returns the files set aside.
    pub fn sweep(&self, obs: &mut dyn StudyObserver) -> Result<Vec<PathBuf>> {
        let mut aside = Vec::new();
        let mut todo = vec![self.out.clone()];
        let remove =
            |p: &Path| std::fs::remove_file(p).map_err(|e| ExperimentError::io("removing", p, e));
        while let Some(dir) = todo.pop() {
            let Ok(entries) = std::fs::read_dir(&dir) else {
                continue;
            };
            for entry in entries {
                let path = entry
                    .map_err(|e| ExperimentError::io("listing", &dir, e))?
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
                        remove(&path)?;
                        continue;
                    }
                    "tmp" => {
                        remove(&path)?;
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
                    obs.event(&StudyEvent::SetAside {
                        file: &path,
                        reason: &reason,
                        moved_to: &to,
                    });
                    aside.push(to);
                }
            }
        }
        Ok(aside)
    }

    /// With `force`, removes `dir` (a stage's output folder) so that its
    /// files are trained again; without, keeps it for reuse.
    pub(super) fn redo(&self, dir: &Path) -> Result<()> {
        if self.force && dir.exists() {
            std::fs::remove_dir_all(dir).map_err(|e| ExperimentError::io("removing", dir, e))?;
        }
        Ok(())
    }

    /// Refuses the study before any stage runs if a trained file it would
    /// reuse (a PPO candidate, a distilled student or baseline, a
    /// selector, a cascade, a budget selector) was trained with other
    /// settings than the config's; the stages check again as they reuse
    /// each file. With `force` every stage retrains, so nothing is checked.
    pub fn check_existing(&self) -> Result<()> {
        if self.force {
            return Ok(());
        }
        if self.is_multi() {
            return self.per_seed(Study::check_existing).map(|_| ());
        }
        if let Some(PolicyTrainerConfig::Ppo(ppo)) = &self.cfg.policies.trainer {
            for h in &self.cfg.policies.shapes {
                caaps_pg::check_policy_file(
                    ppo,
                    &self.cfg.env,
                    h,
                    &self.layout().policies_dir(),
                    self.cfg.seed,
                )?;
            }
        }
        // With `teacher = "best"` and no choice recorded yet, the students
        // are checked once the policies stage has chosen.
        if let Some(d) = &self.cfg.policies.distill
            && let Some(big) = self.known_teacher_index(d)?
        {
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

    /// The seed of the student at index `i` of `policies.shapes`.
    pub(super) fn student_seed(&self, i: usize) -> u64 {
        derive_seed(self.cfg.seed, STREAM_DISTILL, i as u64)
    }

    /// The seed of the distilled baseline at index `j` of
    /// `policies.baselines`.
    pub(super) fn baseline_seed(&self, j: usize) -> u64 {
        derive_seed(self.cfg.seed, STREAM_BASELINE, j as u64)
    }

    /// The DAgger recipe of the distilled baseline `h`: the study's
    /// `[policies.distill]` settings, plain (keep = 1, no fine-tuning).
    pub(super) fn baseline_recipe(
        d: &caaps_pg::DistillConfig,
        h: &[usize],
    ) -> caaps_pg::DistillConfig {
        caaps_pg::DistillConfig {
            keep: 1.0,
            student_keep: None,
            students: None,
            finetune: None,
            ..d.clone()
        }
        .for_student(h)
    }

    /// Refuses the existing file `f` of student `i` (teacher at index `big`)
    /// if it was distilled otherwise than the config asks.
    pub(super) fn check_student_file(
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
            &caaps_pg::shape_name(&shapes[big]),
            self.student_seed(i),
        )?;
        Ok(())
    }

    /// Refuses the existing file of distilled baseline `j` if it was
    /// distilled otherwise than the config asks.
    pub(super) fn check_baseline_file(
        &self,
        d: &caaps_pg::DistillConfig,
        j: usize,
        big: usize,
    ) -> Result<()> {
        let f = &self.baseline_files()[j];
        if f.exists() {
            caaps_pg::check_distilled_with(
                f,
                &Self::baseline_recipe(d, &self.cfg.policies.baselines[j]),
                &caaps_pg::shape_name(&self.cfg.policies.shapes[big]),
                self.baseline_seed(j),
            )?;
        }
        Ok(())
    }

    /// Metadata of a distilled student `name` (teacher `teacher`, seed
    /// `seed`): what [`caaps_pg::check_distilled_with`] compares.
    pub(super) fn student_meta(
        &self,
        recipe: &caaps_pg::DistillConfig,
        name: &str,
        teacher: &str,
        seed: u64,
    ) -> Result<ModelMeta> {
        Ok(ModelMeta {
            env_id: Some(self.cfg.env.clone()),
            name: Some(name.to_string()),
            trained_with: Some(caaps_pg::distilled_with(recipe, teacher, seed).env(&self.cfg.env)),
            ..Default::default()
        })
    }

    /// Metadata of a trained variant selector (cascade, budget): as
    /// `selector_meta`, labelled by the selector kind.
    pub(super) fn variant_meta(&self, set: &caaps_core::PolicySet, w: f64, secs: f64) -> ModelMeta {
        self.selector_meta(self.cfg.selector.kind(), set, w, secs)
    }

    /// Metadata of a trained selector file: env, `label w...` as its name,
    /// the candidates, `w`, the training time and what it was trained with
    /// (the trainer kind and `selector_settings` as the record's settings).
    pub(super) fn selector_meta(
        &self,
        label: &str,
        set: &caaps_core::PolicySet,
        w: f64,
        secs: f64,
    ) -> ModelMeta {
        let mut meta = ModelMeta {
            env_id: Some(self.cfg.env.clone()),
            name: Some(format!("{label} {}", layout::w_tag(w))),
            candidates: Some(set.names().to_vec()),
            trained_with: Some(TrainedWith {
                settings: self.selector_settings(),
                ..TrainedWith::new(self.cfg.trainer.kind()).env(&self.cfg.env)
            }),
            ..Default::default()
        };
        meta.extra.insert("w".into(), w.to_string());
        meta.extra
            .insert("train_seconds".into(), format!("{secs:.3}"));
        meta
    }

    /// What a trained selector depends on besides its `w` and the
    /// candidates: the seed and the `cost`, `selector`, `trainer` and
    /// `objective` sections, one JSON object; without what only the
    /// evaluation reads (the list of `w`, a budget selector's
    /// `curve_points`).
    pub(super) fn selector_settings(&self) -> serde_json::Value {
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

    /// Refuses to reuse the trained selector `file` if its record says it
    /// was trained with other settings than the config's, naming every
    /// differing field (files written before the settings were recorded
    /// are taken as they are). The settings have no defaults: a field
    /// recorded on one side only differs.
    pub(super) fn check_selector_file(&self, file: &Path) -> Result<()> {
        let (_, _, meta) = caaps_core::model::load_mlp(file)
            .map_err(|e| ExperimentError::from(e).on_file("reading", file))?;
        let Some(have) = meta.trained_with else {
            return Ok(());
        };
        let asked = TrainedWith {
            settings: self.selector_settings(),
            ..TrainedWith::default()
        };
        let differing = have.diff(&asked, &serde_json::Value::Null);
        if differing.is_empty() {
            Ok(())
        } else {
            Err(ExperimentError::StaleSelector {
                path: file.to_path_buf(),
                differing,
            })
        }
    }

    /// The training time a selector file records (0 when it records none).
    pub(super) fn train_seconds(&self, w: f64) -> f64 {
        caaps_core::model::load_mlp(&self.selector_file(w))
            .ok()
            .and_then(|(_, _, m)| m.extra.get("train_seconds").and_then(|s| s.parse().ok()))
            .unwrap_or(0.0)
    }
}
