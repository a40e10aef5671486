//! Stage 1: the candidate policy set.
//!
//! With `policies.files`, the given model files are read and checked. With
//! a PPO trainer, every shape of `policies.shapes` is trained by PPO, or,
//! with `[policies.distill]`, the teacher (the configured shape, the best
//! trained shape on the validation episodes with `teacher = "best"`, else
//! the one with the most FLOPs) is trained by PPO and the students are
//! distilled from it by DAgger (optionally fine-tuned by PPO), and the
//! distilled baselines (`policies.baselines`, not candidates) beside them.
//! Files already there are reused once their recipe is checked
//! ([`super::provenance`]).

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use caaps_core::PolicySet;
use caaps_core::derive_seed;
use caaps_core::model::load_policy;

use super::Study;
use super::layout::Layout;
use super::observer::{StudyEvent, StudyObserver};
use super::provenance::STREAM_FINETUNE;
use crate::experiment::config::PolicyTrainerConfig;
use crate::experiment::error::{ExperimentError, Result};

/// `policies/teacher.json`: the teacher `teacher = "best"` chose, and why.
#[derive(serde::Serialize, serde::Deserialize)]
struct TeacherRecord {
    /// The rule (`"best"`).
    rule: String,
    /// The teacher's hidden widths.
    shape: Vec<usize>,
    /// Its name in tables.
    name: String,
    /// Validation episodes each trained shape ran.
    validation_episodes: usize,
    /// Every trained shape's mean validation return.
    validation_returns: Vec<TeacherReturn>,
}

/// One row of [`TeacherRecord::validation_returns`].
#[derive(serde::Serialize, serde::Deserialize)]
struct TeacherReturn {
    policy: String,
    mean_return: f64,
}

/// A student to distil: its recipe, shape, seed and names.
struct Student<'a> {
    /// Its [`caaps_pg::DistillConfig::for_student`] recipe.
    recipe: caaps_pg::DistillConfig,
    /// Hidden widths.
    shape: &'a [usize],
    /// The DAgger seed.
    seed: u64,
    /// Its name in tables.
    name: String,
    /// The model file to write.
    file: &'a Path,
}

impl Study {
    /// Stage 1 for one training seed.
    pub(super) fn train_policies_one(&self, obs: &mut dyn StudyObserver) -> Result<Vec<PathBuf>> {
        let t = Instant::now();
        let files = self.policy_files();
        let progress = obs.progress_bars();
        match &self.cfg.policies.trainer {
            None => {
                for f in &files {
                    load_policy(f)
                        .map_err(|e| ExperimentError::from(e).on_file("`policies.files`:", f))?;
                }
                obs.event(&StudyEvent::PolicyFilesChecked { count: files.len() });
            }
            Some(PolicyTrainerConfig::Ppo(ppo)) => {
                let dir = self.layout().policies_dir();
                self.redo(&dir)?;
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
                            progress,
                        )?;
                    }
                    Some(d) => {
                        let train = |hs: &[Vec<usize>]| {
                            caaps_pg::train_policy_set(
                                ppo,
                                &self.registry,
                                &self.cfg.env,
                                hs,
                                &dir,
                                self.cfg.seed,
                                progress,
                            )
                        };
                        let big = if matches!(d.teacher, Some(caaps_pg::Teacher::Rule(_))) {
                            // Every trained shape first, then the choice.
                            let trained: Vec<Vec<usize>> =
                                shapes.iter().filter(|h| !d.distils(h)).cloned().collect();
                            train(&trained)?;
                            self.choose_teacher(d, obs)?
                        } else {
                            let big = self.teacher_index(d)?;
                            caaps_pg::train_policy(
                                ppo,
                                &self.registry,
                                &self.cfg.env,
                                &shapes[big],
                                &dir,
                                self.cfg.seed,
                                progress,
                            )?;
                            let trained: Vec<Vec<usize>> = shapes
                                .iter()
                                .enumerate()
                                .filter(|(i, h)| *i != big && !d.distils(h))
                                .map(|(_, h)| h.clone())
                                .collect();
                            train(&trained)?;
                            big
                        };
                        let (teacher, _) = load_policy(&files[big])?;
                        let teacher_name = caaps_pg::shape_name(&shapes[big]);
                        for (i, h) in shapes.iter().enumerate() {
                            if i == big || !d.distils(h) {
                                continue;
                            }
                            if files[i].exists() {
                                self.check_student_file(d, i, big, &files[i])?;
                                continue;
                            }
                            let student = Student {
                                recipe: d.for_student(h),
                                shape: h,
                                seed: self.student_seed(i),
                                name: caaps_pg::shape_name(h),
                                file: &files[i],
                            };
                            self.make_student(&student, &teacher_name, &teacher, obs)?;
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
                            let student = Student {
                                recipe: Self::baseline_recipe(d, h),
                                shape: h,
                                seed: self.baseline_seed(j),
                                name: Self::baseline_name(h),
                                file: &f,
                            };
                            self.make_student(&student, &teacher_name, &teacher, obs)?;
                        }
                    }
                }
                obs.event(&StudyEvent::PoliciesDone {
                    trained: todo,
                    reused: files.len() + baselines.len() - todo,
                    seconds: t.elapsed().as_secs_f64(),
                    dir: &dir,
                });
            }
        }
        Ok(files)
    }

    /// The index of the distillation teacher in `policies.shapes`: the
    /// configured shape; with `teacher = "best"`, the choice the policies
    /// stage recorded in `policies/teacher.json`; else the shape with the
    /// most FLOPs.
    ///
    /// # Errors
    ///
    /// With `"best"`, a missing or unreadable `teacher.json` (the policies
    /// stage has not run).
    pub(super) fn teacher_index(&self, d: &caaps_pg::DistillConfig) -> Result<usize> {
        self.known_teacher_index(d)?.ok_or_else(|| {
            ExperimentError::Io {
                action: "reading the teacher chosen on validation episodes (run train-policies first):",
                path: self.teacher_record(),
                source: std::io::Error::from(std::io::ErrorKind::NotFound),
            }
        })
    }

    /// [`Study::teacher_index`], or `None` where `teacher = "best"` has not
    /// been chosen yet (no `policies/teacher.json`).
    pub(super) fn known_teacher_index(&self, d: &caaps_pg::DistillConfig) -> Result<Option<usize>> {
        let shapes = &self.cfg.policies.shapes;
        match &d.teacher {
            Some(caaps_pg::Teacher::Shape(t)) => {
                return shapes.iter().position(|h| h == t).map(Some).ok_or_else(|| {
                    ExperimentError::Config(caaps_core::ConfigError::other(
                        "policies.distill.teacher",
                        format!("{t:?} is not one of `policies.shapes` {shapes:?}"),
                    ))
                });
            }
            Some(caaps_pg::Teacher::Rule(_)) => {
                let path = self.teacher_record();
                if !path.exists() {
                    return Ok(None);
                }
                let text = std::fs::read_to_string(&path).map_err(|e| ExperimentError::Io {
                    action: "reading",
                    path: path.clone(),
                    source: e,
                })?;
                let rec: TeacherRecord =
                    serde_json::from_str(&text).map_err(|e| ExperimentError::Parse {
                        path: path.clone(),
                        source: e,
                    })?;
                return shapes
                    .iter()
                    .position(|h| *h == rec.shape)
                    .map(Some)
                    .ok_or_else(|| {
                        ExperimentError::Config(caaps_core::ConfigError::other(
                            "policies.distill.teacher",
                            format!(
                                "{} names the teacher {:?}, not one of `policies.shapes` {shapes:?} (delete it to choose again)",
                                path.display(),
                                rec.shape
                            ),
                        ))
                    });
            }
            None => {}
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
        Ok(Some(
            (0..shapes.len())
                .max_by_key(|i| flops(&shapes[*i]))
                .unwrap_or(0),
        ))
    }

    /// `policies/teacher.json`: the teacher `teacher = "best"` chose.
    pub(super) fn teacher_record(&self) -> PathBuf {
        self.layout().policies_dir().join("teacher.json")
    }

    /// `teacher = "best"`: evaluates every trained shape (those not among
    /// the students) on the study's validation episodes, deterministically,
    /// and returns the index of the highest mean return (a tie goes to the
    /// earlier, cheaper shape); records the choice and every return in
    /// `policies/teacher.json`. Recomputed on every run of the stage, so a
    /// retrained policy cannot leave a stale choice behind; students
    /// distilled from another teacher are then refused by their recipe
    /// check.
    fn choose_teacher(
        &self,
        d: &caaps_pg::DistillConfig,
        obs: &mut dyn StudyObserver,
    ) -> Result<usize> {
        use caaps_core::{Agent, RolloutSpec, SinglePolicyAgent, evaluate_on};
        let shapes = &self.cfg.policies.shapes;
        let files = self.policy_files();
        let maker = self.registry.maker(&self.cfg.env)?;
        let seeds = self.cfg.evaluation.validation_seeds();
        let spec = RolloutSpec {
            w: 0.0,
            gamma: self.cfg.objective.gamma,
            switch_penalty: 0.0,
            max_steps: None,
        };
        let execution = self.cfg.execution.core();
        let mut returns = Vec::new();
        let mut best: Option<(usize, f64)> = None;
        for (i, h) in shapes.iter().enumerate() {
            if d.distils(h) {
                continue;
            }
            let (policy, _) = load_policy(&files[i]).map_err(|e| {
                ExperimentError::from(e).on_file("the teacher candidate", &files[i])
            })?;
            let policy = Arc::new(policy);
            let make =
                || Ok(Box::new(SinglePolicyAgent::new(policy.clone(), 0, 0.0)) as Box<dyn Agent>);
            let rep = evaluate_on(
                self.evaluator.as_ref(),
                &maker,
                make,
                &seeds,
                &spec,
                &execution,
            )?;
            let r = rep.task_return.mean;
            returns.push((caaps_pg::shape_name(h), r));
            if best.is_none_or(|(_, b)| r > b) {
                best = Some((i, r));
            }
        }
        let (big, _) = best.expect("the config check refuses \"best\" without a trained shape");
        let record = TeacherRecord {
            rule: "best".into(),
            shape: shapes[big].clone(),
            name: caaps_pg::shape_name(&shapes[big]),
            validation_episodes: seeds.len(),
            validation_returns: returns
                .iter()
                .map(|(n, r)| TeacherReturn {
                    policy: n.clone(),
                    mean_return: *r,
                })
                .collect(),
        };
        let path = self.teacher_record();
        let text = serde_json::to_string_pretty(&record)?;
        std::fs::write(&path, text + "\n").map_err(|e| ExperimentError::Io {
            action: "writing",
            path: path.clone(),
            source: e,
        })?;
        obs.event(&StudyEvent::TeacherChosen {
            teacher: &record.name,
            returns: &returns,
            episodes: seeds.len(),
        });
        Ok(big)
    }

    /// The name of a distilled baseline in tables.
    pub(super) fn baseline_name(h: &[usize]) -> String {
        format!("{} distilled", caaps_pg::shape_name(h))
    }

    /// Distils `student` by its recipe from `teacher` (named
    /// `teacher_name`) and, if the recipe fine-tunes it, fine-tunes it with
    /// PPO; writes it to its file, with its recipe. A fine-tuned student's
    /// DAgger result is kept as `<stem>.distilled.safetensors` and its PPO
    /// run checkpoints as `<stem>.finetune.ckpt.json`; the DAgger rounds
    /// checkpoint as `<stem>.dagger.ckpt.json` (removed once the student is
    /// saved), so a run killed at any point resumes.
    fn make_student(
        &self,
        student: &Student<'_>,
        teacher_name: &str,
        teacher: &caaps_core::Mlp,
        obs: &mut dyn StudyObserver,
    ) -> Result<()> {
        let Student {
            recipe,
            shape: h,
            seed,
            name,
            file,
        } = student;
        let seed = *seed;
        let dagger = caaps_pg::DistillConfig {
            finetune: None,
            ..recipe.clone()
        };
        let stem = Layout::student_stem(file).ok_or_else(|| ExperimentError::StudentFileName {
            path: file.to_path_buf(),
        })?;
        let l = self.layout();
        let distilled_file = match &recipe.finetune {
            None => file.to_path_buf(),
            Some(_) => l.dagger(stem),
        };
        let (student, mse) = if distilled_file.exists() {
            caaps_pg::check_distilled_with(&distilled_file, &dagger, teacher_name, seed)?;
            let (m, meta) = load_policy(&distilled_file)?;
            (
                m,
                meta.extra.get("distill_mse").cloned().unwrap_or_default(),
            )
        } else {
            let maker = self.registry.maker(&self.cfg.env)?;
            let dir = l.policies_dir();
            let (student, rep) = caaps_pg::distill_in(
                &dagger,
                teacher,
                h,
                &maker,
                seed,
                &dir,
                stem,
                obs.progress_bars(),
            )?;
            let mse = format!("{:?}", rep.mse);
            let mut meta = self.student_meta(&dagger, name, teacher_name, seed)?;
            meta.extra.insert("distill_mse".into(), mse.clone());
            caaps_core::model::save_policy(&distilled_file, &student, &meta)?;
            // The rounds' checkpoint holds the whole data set: once the
            // student is saved it is only disk.
            let ck = caaps_pg::dagger_checkpoint(&dir, stem);
            match std::fs::remove_file(&ck) {
                Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                    return Err(ExperimentError::Io {
                        action: "removing",
                        path: ck,
                        source: e,
                    });
                }
                _ => {}
            }
            obs.event(&StudyEvent::Distilled {
                name,
                teacher: teacher_name,
                states: rep.states,
                final_mse: rep.mse.last().copied().unwrap_or(f64::NAN),
            });
            // What a resumed run reads back, so both start the same run.
            (load_policy(&distilled_file)?.0, mse)
        };
        let Some(ft) = &recipe.finetune else {
            return Ok(());
        };
        let mut student = student;
        if let Some(log_std) = ft.log_std {
            student.log_std.iter_mut().for_each(|s| *s = log_std as f32);
        }
        let out = caaps_pg::finetune_policy(
            &ft.ppo,
            &self.registry,
            &self.cfg.env,
            &student,
            &l.policies_dir(),
            &Layout::finetune_stem(stem),
            derive_seed(seed, STREAM_FINETUNE, 0),
            obs.progress_bars(),
        )?;
        let mut meta = self.student_meta(recipe, name, teacher_name, seed)?;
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
        obs.event(&StudyEvent::FineTuned {
            name,
            frames: out.frames,
            kept: out.best.as_ref().map(|b| (b.update, b.mean_return)),
        });
        Ok(())
    }

    /// The candidate set, loaded from the model files.
    pub fn policy_set(&self) -> Result<Arc<PolicySet>> {
        let mut members = Vec::new();
        for f in self.policy_files() {
            let (m, meta) = load_policy(&f)
                .map_err(|e| ExperimentError::from(e).on_file("loading candidate", &f))?;
            if let Some(e) = &meta.env_id
                && e != &self.cfg.env
            {
                return Err(ExperimentError::WrongEnv {
                    path: f,
                    trained: e.clone(),
                    env: self.cfg.env.clone(),
                });
            }
            let name = meta
                .name
                .clone()
                .unwrap_or_else(|| caaps_pg::shape_name(m.hidden()));
            members.push((name, m));
        }
        Ok(Arc::new(PolicySet::new(members)?))
    }
}
