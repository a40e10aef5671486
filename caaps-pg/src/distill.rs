//! Distillation of a large policy into smaller ones (thesis future work 5:
//! cheap candidates trained to imitate one expensive policy, so that the
//! set is similar; `docs/THESIS.md#future-work`), by DAgger (Ross, Gordon &
//! Bagnell 2011).
//!
//! Candidates trained independently disagree in the states where a
//! selector would like to swap them, so a switch in the middle of a
//! manoeuvre costs reward. A student distilled from the largest policy acts
//! like it wherever it can, which makes every switch cheap. DAgger
//! collects states with a mixture of teacher and student (teacher with
//! probability `beta`, decaying linearly from `beta0` to 0 over the rounds),
//! labels every state with the teacher's output (Gaussian mean or logits),
//! and fits the student to the aggregated data by mean squared error with
//! Adam. The student keeps the teacher's observation normaliser, so it
//! sees the inputs the teacher sees.
//!
//! [`Dagger`] is the core [`Trainer`] (one round per iteration, run by the
//! [`Executor`] with its checkpoints and resume); [`distill()`] runs it to
//! the end, and [`distill_in`] does so with a checkpoint after every round
//! (what a study runs).

use rand::RngExt;
use serde::{Deserialize, Serialize};

use caaps_core::config::{self, ConfigError, Interval};
use caaps_core::rng::{Rng, derive_seed, rng};
use caaps_core::{
    Activation, CoreError, Decision, Env, EnvMaker, EpisodeRecorder, Executor, ForwardBuf, Metrics,
    Mlp, Policy, RolloutSpec, TrainedWith, Trainer,
};

use crate::config::PpoConfig;
use crate::error::{PgError, Result};
use caaps_nn::adam::{Adam, AdamConfig};
use caaps_nn::grad::{MlpGrad, Tape, backward, forward, read_params, write_params};

use caaps_core::streams::{
    DISTILL_EPISODE as STREAM_EPISODE, DISTILL_INIT as STREAM_INIT, DISTILL_TRAIN as STREAM_TRAIN,
};

/// DAgger settings (`[policies.distill]` in a study config).
///
/// # Examples
///
/// ```
/// use caaps_pg::{DistillConfig, PgError};
///
/// // A trimmed specialist linear policy next to a plainly distilled [64].
/// let cfg = DistillConfig {
///     students: Some(vec![vec![], vec![64]]),
///     student_keep: Some(vec![0.5, 1.0]),
///     ..Default::default()
/// };
/// cfg.validate()?;
/// assert!(cfg.distils(&[]) && !cfg.distils(&[64, 64]));
/// assert_eq!((cfg.keep_for(&[]), cfg.keep_for(&[64])), (0.5, 1.0));
///
/// // `student_keep` needs one value per student.
/// let bad = DistillConfig { student_keep: Some(vec![0.5]), ..cfg };
/// assert!(matches!(
///     bad.validate(),
///     Err(PgError::Config(e)) if e.field == "distill.student_keep"
/// ));
/// # Ok::<(), PgError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct DistillConfig {
    /// Rounds of collect-and-fit.
    pub rounds: usize,
    /// Episodes collected per round.
    pub episodes_per_round: usize,
    /// Passes over the aggregated data per round.
    pub epochs: usize,
    /// Minibatch size.
    pub batch_size: usize,
    /// Adam step size.
    pub learning_rate: f64,
    /// Probability that the teacher acts in the first round (decays
    /// linearly to `beta_min` in the last).
    pub beta0: f64,
    /// Probability that the teacher acts in the last round. 1 (with
    /// `beta0 = 1`) collects every state under the teacher: behaviour
    /// cloning on the teacher's own state distribution, which is where a
    /// specialist acts when a selector calls it between the teacher's
    /// steps.
    pub beta_min: f64,
    /// Fraction of the data the student is fitted to, `(0, 1]`: after
    /// each round only the states on which the student's error is in the
    /// lowest `keep` quantile are kept for the next fit (trimmed least
    /// squares). Below 1 the student becomes a *specialist* that copies the
    /// teacher where it can (for a small network, the easy states) instead
    /// of a compromise that copies it nowhere; the selector then uses it
    /// there. 1: plain DAgger.
    pub keep: f64,
    /// Which shapes are distilled (the others are trained like the
    /// teacher); `None`: every shape but the teacher's.
    pub students: Option<Vec<Vec<usize>>>,
    /// The teacher: one of the study's shapes (`teacher = [64, 64]`,
    /// trained by the study's policy trainer), or `"best"`, the trained
    /// shape with the highest mean return on the study's validation
    /// episodes ([`TeacherRule::Best`]); `None`: the shape with the most
    /// FLOPs. On tasks where a smaller network is the best policy (Hopper-v5
    /// at a small PPO budget), or where which shape PPO trains best depends
    /// on the training seed (HalfCheetah-v5 at 2 M frames), the best one is
    /// the teacher to copy.
    pub teacher: Option<Teacher>,
    /// `keep` per student, in the order of `students` (which it needs):
    /// for example a trimmed specialist linear policy next to a plainly
    /// distilled `[64]`. `None`: `keep` for every student.
    pub student_keep: Option<Vec<f64>>,
    /// PPO fine-tuning of the distilled students, starting from their
    /// weights (`[policies.distill.finetune]`); `None`: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub finetune: Option<FinetuneConfig>,
}

/// Which policy the students of a [`DistillConfig`] copy.
///
/// In a config file a shape or a rule's name:
///
/// ```
/// use caaps_pg::{DistillConfig, Teacher, TeacherRule};
///
/// let d: DistillConfig = serde_json::from_str(r#"{"teacher": [64, 64]}"#)?;
/// assert_eq!(d.teacher, Some(Teacher::Shape(vec![64, 64])));
/// let d: DistillConfig = serde_json::from_str(r#"{"teacher": "best", "students": [[]]}"#)?;
/// assert_eq!(d.teacher, Some(Teacher::Rule(TeacherRule::Best)));
/// let e = serde_json::from_str::<DistillConfig>(r#"{"teacher": "biggest"}"#).unwrap_err();
/// assert!(e.to_string().contains("unknown teacher rule `biggest`"), "{e}");
/// # Ok::<(), serde_json::Error>(())
/// ```
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(untagged, try_from = "TeacherText")]
pub enum Teacher {
    /// This shape, one of the study's.
    Shape(Vec<usize>),
    /// The study chooses it by this rule.
    Rule(TeacherRule),
}

/// How a study chooses the teacher ([`Teacher::Rule`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum TeacherRule {
    /// `"best"`: of the shapes the study's policy trainer trains (those
    /// not among the students), the one with the highest mean return on
    /// the study's validation episodes; a tie goes to the cheaper.
    Best,
}

/// What a config file may give as a teacher, before it is checked.
#[derive(Deserialize)]
#[serde(untagged)]
enum TeacherText {
    Shape(Vec<usize>),
    Name(String),
}

impl TryFrom<TeacherText> for Teacher {
    type Error = String;
    fn try_from(t: TeacherText) -> std::result::Result<Self, String> {
        match t {
            TeacherText::Shape(h) => Ok(Teacher::Shape(h)),
            TeacherText::Name(n) if n == "best" => Ok(Teacher::Rule(TeacherRule::Best)),
            TeacherText::Name(n) => Err(format!(
                "unknown teacher rule `{n}`: give a shape such as [64, 64], or \"best\" (the best trained policy on the validation episodes)"
            )),
        }
    }
}

/// PPO fine-tuning after DAgger: a student that copies its teacher on the
/// teacher's states can still drift into states neither has seen (a small
/// Humanoid network that falls in a few episodes); PPO on the task's own
/// reward, starting from the student's weights, log std and normaliser,
/// trains it where it drifts.
///
/// # Examples
///
/// ```
/// use caaps_pg::{DistillConfig, FinetuneConfig, PpoConfig};
///
/// let tune = FinetuneConfig {
///     students: Some(vec![vec![64]]),
///     ppo: PpoConfig { value_warmup: 5, learning_rate: 1e-4, ..Default::default() },
///     ..Default::default()
/// };
/// assert!(tune.tunes(&[64]) && !tune.tunes(&[]));
/// assert!(tune.validate().is_ok());
///
/// let cfg = DistillConfig { finetune: Some(tune), ..Default::default() };
/// assert!(cfg.finetune_for(&[64]).is_some() && cfg.finetune_for(&[]).is_none());
///
/// // Its PPO settings are checked as PPO's.
/// let bad = FinetuneConfig {
///     ppo: PpoConfig { value_warmup: 600, ..Default::default() },
///     ..Default::default()
/// };
/// assert_eq!(bad.validate().unwrap_err().field(), Some("value_warmup"));
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct FinetuneConfig {
    /// Which students are fine-tuned (each one of the distilled students);
    /// `None`: every one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub students: Option<Vec<Vec<usize>>>,
    /// The log standard deviation the fine-tuning starts from (every
    /// action dimension); `None`: the student's own, which is its
    /// teacher's. A student that is fragile under its teacher's exploration
    /// noise (it falls where the deterministic student walks) is better
    /// fine-tuned from a smaller one.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub log_std: Option<f64>,
    /// The PPO run (`[policies.distill.finetune.ppo]`, PPO's defaults for
    /// what it does not set). A fine-tuning wants a few
    /// [`PpoConfig::value_warmup`] updates (the value network starts
    /// fresh) and usually a smaller `learning_rate`.
    pub ppo: PpoConfig,
}

impl FinetuneConfig {
    /// Whether student `hidden` is fine-tuned (see the type's example).
    pub fn tunes(&self, hidden: &[usize]) -> bool {
        self.students
            .as_ref()
            .is_none_or(|s| s.iter().any(|h| h == hidden))
    }

    /// Checks the PPO settings and the students' shapes.
    ///
    /// # Errors
    ///
    /// [`PgError::Config`] for a zero hidden width (field
    /// `distill.finetune.students`) and a non-finite `log_std` (field
    /// `distill.finetune.log_std`), and those of [`PpoConfig::validate`]
    /// (see the type's example).
    pub fn validate(&self) -> Result<()> {
        for s in self.students.iter().flatten() {
            config::hidden_widths("distill.finetune.students", s)?;
        }
        if let Some(l) = self.log_std {
            config::finite("distill.finetune.log_std", l)?;
        }
        self.ppo.validate()
    }
}

impl Default for DistillConfig {
    fn default() -> Self {
        DistillConfig {
            rounds: 8,
            episodes_per_round: 10,
            epochs: 10,
            batch_size: 256,
            learning_rate: 1e-3,
            beta0: 1.0,
            beta_min: 0.0,
            keep: 1.0,
            students: None,
            student_keep: None,
            teacher: None,
            finetune: None,
        }
    }
}

impl DistillConfig {
    /// Whether `hidden` is to be distilled (see the type's example).
    pub fn distils(&self, hidden: &[usize]) -> bool {
        self.students
            .as_ref()
            .is_none_or(|s| s.iter().any(|h| h == hidden))
    }

    /// The `keep` of student `hidden`: its entry of `student_keep`, else
    /// `keep` (see the type's example).
    pub fn keep_for(&self, hidden: &[usize]) -> f64 {
        match (&self.students, &self.student_keep) {
            (Some(s), Some(k)) => s
                .iter()
                .position(|h| h == hidden)
                .and_then(|i| k.get(i).copied())
                .unwrap_or(self.keep),
            _ => self.keep,
        }
    }

    /// The fine-tuning of student `hidden`, if it is fine-tuned (see
    /// [`FinetuneConfig`]'s example).
    pub fn finetune_for(&self, hidden: &[usize]) -> Option<&FinetuneConfig> {
        self.finetune.as_ref().filter(|f| f.tunes(hidden))
    }

    /// Checks every value.
    ///
    /// # Errors
    ///
    /// [`PgError::Config`], every field named with its `distill.` prefix,
    /// with the reason ([`caaps_core::ConfigReason`]): `Zero` for `rounds`,
    /// `episodes_per_round`, `epochs` and `batch_size`; `NotPositive` for
    /// `learning_rate`; `OutOfRange` for `keep` or a `student_keep` value
    /// outside `(0, 1]` and `beta0` outside `[0, 1]`; `Other` for a
    /// `beta_min` outside `[0, beta0]`, a `student_keep` without one value
    /// per student and a fine-tuned student that is not a student; and
    /// those of [`FinetuneConfig::validate`].
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::DistillConfig;
    ///
    /// let bad = DistillConfig { beta0: 0.5, beta_min: 0.8, ..Default::default() };
    /// let err = bad.validate().unwrap_err();
    /// assert_eq!(err.field(), Some("distill.beta_min"));
    /// assert!(err.to_string().contains("[0, beta0]"));
    /// ```
    pub fn validate(&self) -> Result<()> {
        if let Some(f) = &self.finetune {
            f.validate()?;
            if let (Some(tuned), Some(students)) = (&f.students, &self.students)
                && let Some(h) = tuned.iter().find(|h| !students.contains(h))
            {
                return Err(ConfigError::other(
                    "distill.finetune.students",
                    format!("{h:?} is not one of the students {students:?}"),
                )
                .into());
            }
        }
        for (field, v) in [
            ("distill.rounds", self.rounds),
            ("distill.episodes_per_round", self.episodes_per_round),
            ("distill.epochs", self.epochs),
            ("distill.batch_size", self.batch_size),
        ] {
            config::at_least_one(field, v)?;
        }
        config::positive("distill.learning_rate", self.learning_rate)?;
        config::in_range("distill.keep", self.keep, Interval::left_open(0.0, 1.0))?;
        if self.teacher == Some(Teacher::Rule(TeacherRule::Best)) && self.students.is_none() {
            return Err(ConfigError::other(
                "distill.teacher",
                "\"best\" needs `students`: the shapes not listed are trained, and the best of them on the validation episodes is the teacher",
            )
            .into());
        }
        if let Some(k) = &self.student_keep {
            let n = self.students.as_ref().map(Vec::len);
            if n != Some(k.len()) {
                return Err(ConfigError::other(
                    "distill.student_keep",
                    format!(
                        "{} values for {} students (student_keep needs students, one value each)",
                        k.len(),
                        n.map_or("no list of".to_string(), |n| n.to_string())
                    ),
                )
                .into());
            }
            for &v in k {
                config::in_range("distill.student_keep", v, Interval::left_open(0.0, 1.0))?;
            }
        }
        config::in_range("distill.beta0", self.beta0, Interval::closed(0.0, 1.0))?;
        if !Interval::closed(0.0, self.beta0).contains(self.beta_min) {
            return Err(ConfigError::other(
                "distill.beta_min",
                format!(
                    "{} is not in [0, beta0] = [0, {}]",
                    self.beta_min, self.beta0
                ),
            )
            .into());
        }
        Ok(())
    }
}

impl DistillConfig {
    /// The settings that shape student `hidden`: this config with the
    /// student's own `keep`, its fine-tuning if it has one, and without the
    /// lists that pick the students and the teacher. What a student's file
    /// records (the settings of its [`distilled_with`]) and [`check_distilled_with`]
    /// compares.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_pg::DistillConfig;
    ///
    /// let cfg = DistillConfig {
    ///     students: Some(vec![vec![], vec![64]]),
    ///     student_keep: Some(vec![0.5, 1.0]),
    ///     ..Default::default()
    /// };
    /// let recipe = cfg.for_student(&[]);
    /// assert_eq!((recipe.keep, recipe.students, recipe.student_keep), (0.5, None, None));
    /// assert_eq!(recipe.rounds, cfg.rounds);
    /// ```
    pub fn for_student(&self, hidden: &[usize]) -> DistillConfig {
        DistillConfig {
            keep: self.keep_for(hidden),
            students: None,
            student_keep: None,
            teacher: None,
            finetune: self.finetune_for(hidden).map(|f| FinetuneConfig {
                students: None,
                ..f.clone()
            }),
            ..self.clone()
        }
    }
}

/// What a student distilled by `recipe` (a [`DistillConfig::for_student`])
/// from the teacher named `teacher` with seed `seed` records
/// ([`caaps_core::ModelMeta::trained_with`]): trainer `distill`, the
/// teacher, the seed and the recipe as its settings; what
/// [`check_distilled_with`] compares.
///
/// # Examples
///
/// ```
/// use caaps_pg::{DistillConfig, distilled_with};
/// let rec = distilled_with(&DistillConfig::default(), "[64,64]", 3);
/// assert_eq!((rec.trainer.as_deref(), rec.teacher.as_deref(), rec.seed), (Some("distill"), Some("[64,64]"), Some(3)));
/// assert_eq!(rec.settings["rounds"], 8);
/// ```
pub fn distilled_with(recipe: &DistillConfig, teacher: &str, seed: u64) -> TrainedWith {
    TrainedWith::new("distill")
        .teacher(teacher)
        .seed(seed)
        .settings(recipe)
}

/// Refuses to reuse the student file `model` if it records another
/// recipe than `recipe` (a [`DistillConfig::for_student`]), another
/// teacher than `teacher` or another seed than `seed`
/// ([`PgError::StaleModel`] names each differing field; a recipe field the
/// file does not record counts as its default). Files that were not
/// distilled, or written before the recipe was recorded, are taken as they
/// are.
///
/// # Errors
///
/// [`PgError::StaleModel`] listing every difference (as
/// `distill.<field>: on file -> asked`), and [`PgError::Core`] for a file that
/// cannot be read.
///
/// # Examples
///
/// ```
/// use caaps_core::model::{ModelMeta, save_policy};
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_pg::{DistillConfig, PgError, check_distilled_with, distilled_with};
///
/// // A student file as a study writes it: the recipe, teacher and seed in
/// // its record.
/// let recipe = DistillConfig::default().for_student(&[]);
/// let meta = ModelMeta { trained_with: Some(distilled_with(&recipe, "[64,64]", 1)), ..ModelMeta::default() };
/// let dir = tempfile::tempdir()?;
/// let file = dir.path().join("policy_linear.safetensors");
/// save_policy(&file, &Mlp::new(3, &[], 1, Activation::Tanh, Head::Gaussian), &meta)?;
///
/// check_distilled_with(&file, &recipe, "[64,64]", 1)?; // the same recipe: reused
/// let other = DistillConfig { rounds: 4, ..recipe.clone() };
/// let err = check_distilled_with(&file, &other, "[64]", 1).unwrap_err();
/// assert!(matches!(err, PgError::StaleModel { .. }));
/// let text = err.to_string();
/// assert!(
///     text.contains("distill.rounds: 8 -> 4") && text.contains("distill.teacher: [64,64] -> [64]"),
///     "{text}"
/// );
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn check_distilled_with(
    model: &std::path::Path,
    recipe: &DistillConfig,
    teacher: &str,
    seed: u64,
) -> Result<()> {
    let (_, meta) = caaps_core::model::load_policy(model)?;
    let Some(have) = meta
        .trained_with
        .filter(|t| t.trainer.as_deref() == Some("distill") && !t.settings.is_null())
    else {
        return Ok(());
    };
    let default = serde_json::to_value(DistillConfig::default()).unwrap_or_default();
    let asked = distilled_with(recipe, teacher, seed);
    let mut diff = have.diff(&asked, &default);
    for d in &mut diff {
        // named as in the study config's `[policies.distill]`
        d.field = format!("distill.{}", d.field);
    }
    crate::config::refuse_if_any(model, diff)
}

/// What a distillation run measured.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_pg::{DistillConfig, distill};
///
/// let maker = caaps_envs::registry().maker("Pendulum-v1")?;
/// let teacher = Mlp::new(3, &[8], 1, Activation::Tanh, Head::Gaussian);
/// let cfg = DistillConfig { rounds: 2, episodes_per_round: 2, epochs: 2, ..Default::default() };
/// let (_, report) = distill(&cfg, &teacher, &[], &maker, 0)?;
/// assert_eq!(report.mse.len(), 2); // one per round
/// assert_eq!(report.states, 2 * 2 * 200); // Pendulum's episodes are 200 steps
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct DistillReport {
    /// Mean squared error of the student on the data it was fitted to (the
    /// kept fraction) after each round.
    pub mse: Vec<f64>,
    /// States in the final data set.
    pub states: usize,
}

/// What a [`Dagger`] run distils from: the teacher and its environments.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_pg::DaggerTask;
///
/// let maker = caaps_envs::registry().maker("Pendulum-v1")?;
/// let teacher = Mlp::new(3, &[8], 1, Activation::Tanh, Head::Gaussian);
/// let task = DaggerTask { teacher, maker };
/// assert_eq!(task.teacher.obs_dim(), 3);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone)]
pub struct DaggerTask {
    /// The policy the student copies (its outputs label every state).
    pub teacher: Mlp,
    /// The teacher's environment.
    pub maker: EnvMaker,
}

/// What a [`Dagger`] run carries from round to round (and what its
/// checkpoints hold): the student, Adam's moments, the aggregated data set
/// (every state collected so far with the teacher's output; a checkpoint
/// grows with it) and the report so far.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Executor, Head, Mlp};
/// use caaps_pg::{Dagger, DaggerTask, DistillConfig};
///
/// let maker = caaps_envs::registry().maker("Pendulum-v1")?;
/// let teacher = Mlp::new(3, &[8], 1, Activation::Tanh, Head::Gaussian);
/// let cfg = DistillConfig { rounds: 2, episodes_per_round: 1, epochs: 1, ..Default::default() };
/// let state = Executor::new(Dagger::new(&cfg, &[4], 0)?, 0)
///     .run(&DaggerTask { teacher, maker })?
///     .state;
/// assert_eq!((state.round, state.report.mse.len()), (2, 2));
/// assert_eq!(state.inputs.len(), 2 * 200 * 3); // two Pendulum episodes of 3 inputs a step
/// assert_eq!(state.student.hidden(), &[4]);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct DaggerState {
    /// The student as the last round left it.
    pub student: Mlp,
    /// Adam's moments and step count over the student's parameters.
    pub adam: Adam,
    /// The teacher-prepared (normalised) inputs of every collected state,
    /// `obs_dim` per state.
    pub inputs: Vec<f32>,
    /// The teacher's output on every collected state, `out_dim` per state.
    pub targets: Vec<f32>,
    /// Rounds done.
    pub round: usize,
    /// The report so far.
    pub report: DistillReport,
}

/// DAgger as a core [`Trainer`] (name `"distill"`, one round of
/// collect-and-fit per iteration, [`DistillConfig::rounds`] of them), run
/// by [`caaps_core::Executor`] like every other trainer (observers,
/// checkpoints and resume, the stop flag). [`distill()`] runs it to the end.
///
/// Metrics per round: `mse` (the student's error on the data it was fitted
/// to, after the fit), `states` (the size of the data set), `beta` (the
/// teacher's probability of acting), `teacher_share` (the fraction of the
/// round's steps at which the teacher acted) and `task_return` (the mean
/// return of the round's episodes under the mixture).
///
/// Every draw derives from the trainer's own `seed` (the student's initial
/// weights, each round's mixture draws, resets and minibatch shuffles), not
/// from the executor's generator: the streams distillation has always used,
/// so students stay the same; a resumed run continues exactly.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Executor, Head, Mlp, rng::rng};
/// use caaps_pg::{Dagger, DaggerTask, DistillConfig, distill};
///
/// let maker = caaps_envs::registry().maker("Pendulum-v1")?;
/// let mut teacher = Mlp::new(3, &[16], 1, Activation::Tanh, Head::Gaussian);
/// teacher.init_orthogonal(1.0, &mut rng(0));
/// let cfg = DistillConfig { rounds: 2, episodes_per_round: 2, epochs: 5, ..Default::default() };
/// let task = DaggerTask { teacher: teacher.clone(), maker: maker.clone() };
/// let run = Executor::new(Dagger::new(&cfg, &[8], 1)?, 0).run(&task)?;
/// assert_eq!(run.last_metrics.get("states"), Some(2.0 * 2.0 * 200.0));
/// assert_eq!(run.last_metrics.get("beta"), Some(0.0)); // the last round: the student acts
/// // `distill` is this run.
/// assert_eq!(distill(&cfg, &teacher, &[8], &maker, 1)?.0, run.state.student);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub struct Dagger {
    /// The settings that shape this student (its own `keep`, no lists).
    cfg: DistillConfig,
    hidden: Vec<usize>,
    seed: u64,
    /// A digest of the teacher, when told ([`Dagger::for_teacher`]).
    teacher: Option<u64>,
    adam: AdamConfig,
    env: Option<Box<dyn Env>>,
    buf: ForwardBuf,
    tape: Tape,
    flat: Vec<f32>,
}

impl Dagger {
    /// A DAgger run of `cfg` training a student of hidden widths `hidden`,
    /// every draw derived from `seed`.
    ///
    /// # Errors
    ///
    /// Those of [`DistillConfig::validate`] (see the type's example for a
    /// run).
    pub fn new(cfg: &DistillConfig, hidden: &[usize], seed: u64) -> Result<Self> {
        cfg.validate()?;
        let cfg = DistillConfig {
            keep: cfg.keep_for(hidden),
            students: None,
            student_keep: None,
            teacher: None,
            finetune: None,
            ..cfg.clone()
        };
        Ok(Dagger {
            adam: AdamConfig {
                lr: cfg.learning_rate,
                ..AdamConfig::default()
            },
            cfg,
            hidden: hidden.to_vec(),
            seed,
            teacher: None,
            env: None,
            buf: ForwardBuf::default(),
            tape: Tape::new(),
            flat: Vec::new(),
        })
    }

    /// This run, told its teacher: a digest of the teacher's weights, log
    /// std and normaliser joins the checkpoint settings, so a checkpoint
    /// written while copying another teacher (one retrained under the same
    /// name) is refused instead of resumed.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::rng::rng;
    /// use caaps_core::{Activation, Head, Mlp, Trainer};
    /// use caaps_pg::{Dagger, DistillConfig};
    ///
    /// let mut teacher = Mlp::new(3, &[8], 1, Activation::Tanh, Head::Gaussian);
    /// let cfg = DistillConfig::default();
    /// let one = Dagger::new(&cfg, &[4], 0)?.for_teacher(&teacher).settings();
    /// teacher.init_orthogonal(1.0, &mut rng(1));
    /// let other = Dagger::new(&cfg, &[4], 0)?.for_teacher(&teacher).settings();
    /// assert_ne!(one["teacher"], other["teacher"]);
    /// # Ok::<(), Box<dyn std::error::Error>>(())
    /// ```
    #[must_use]
    pub fn for_teacher(mut self, teacher: &Mlp) -> Self {
        self.teacher = Some(crate::ppo::policy_digest(teacher));
        self
    }

    /// Whether `state` fits the teacher of `task` and this student's shape.
    fn check(&self, task: &DaggerTask, state: &DaggerState) -> caaps_core::Result<()> {
        let t = &task.teacher;
        let s = &state.student;
        let dim = CoreError::check_dim;
        dim("distill student inputs", t.obs_dim(), s.obs_dim())?;
        dim("distill student outputs", t.out_dim(), s.out_dim())?;
        dim(
            "distill student layers",
            self.hidden.len(),
            s.hidden().len(),
        )?;
        for (h, g) in self.hidden.iter().zip(s.hidden()) {
            dim("distill student width", *h, *g)?;
        }
        dim("distill Adam moments", s.num_params(), state.adam.m.len())?;
        let n = state.inputs.len() / t.obs_dim().max(1);
        dim("distill inputs", n * t.obs_dim(), state.inputs.len())?;
        dim("distill targets", n * t.out_dim(), state.targets.len())?;
        Ok(())
    }
}

impl Trainer for Dagger {
    type Problem = DaggerTask;
    type State = DaggerState;
    type Error = PgError;

    fn name(&self) -> &'static str {
        "distill"
    }

    /// The recipe (the number of rounds included: the teacher's share is
    /// scheduled over them), the student's shape, the seed and, when told,
    /// the teacher's digest.
    fn settings(&self) -> serde_json::Value {
        let mut s =
            serde_json::json!({ "config": &self.cfg, "hidden": &self.hidden, "seed": self.seed });
        if let Some(t) = self.teacher {
            s["teacher"] = format!("{t:016x}").into();
        }
        s
    }

    fn max_iters(&self) -> usize {
        self.cfg.rounds
    }

    fn init(&mut self, task: &DaggerTask, _rng: &mut Rng) -> Result<DaggerState> {
        let teacher = &task.teacher;
        let (od, outd) = (teacher.obs_dim(), teacher.out_dim());
        let mut student = Mlp::new(od, &self.hidden, outd, Activation::Tanh, teacher.head());
        student.init_orthogonal(1.0, &mut rng(derive_seed(self.seed, STREAM_INIT, 0)));
        student.log_std = teacher.log_std.clone();
        student.norm = teacher.norm.clone();
        Ok(DaggerState {
            adam: Adam::new(student.num_params()),
            student,
            inputs: Vec::new(),
            targets: Vec::new(),
            round: 0,
            report: DistillReport::default(),
        })
    }

    fn next_iter(
        &mut self,
        task: &DaggerTask,
        state: &mut DaggerState,
        _rng: &mut Rng,
    ) -> Result<Metrics> {
        self.check(task, state)?;
        let env = match self.env.take() {
            Some(env) => env,
            None => (task.maker)()?,
        };
        let env = self.env.insert(env);
        let cfg = &self.cfg;
        let (seed, round) = (self.seed, state.round);
        let teacher = &task.teacher;
        let DaggerState {
            student,
            adam,
            inputs: xs,
            targets: ys,
            report,
            ..
        } = state;
        let (od, outd) = (teacher.obs_dim(), teacher.out_dim());
        let np = student.num_params();
        let mut params = vec![0.0f32; np];
        read_params(student, &mut params);
        self.flat.resize(np, 0.0);
        let (buf, tape, flat) = (&mut self.buf, &mut self.tape, &mut self.flat);
        let mut grad = MlpGrad::zeros_like(student);
        let (mut out, mut input) = (vec![0.0f32; outd], vec![0.0f32; od]);
        let mut action = vec![0.0; env.action_space().flat_dim()];
        let beta = if cfg.rounds > 1 {
            let f = round as f64 / (cfg.rounds - 1) as f64;
            cfg.beta0 + (cfg.beta_min - cfg.beta0) * f
        } else {
            cfg.beta0
        };
        // Candidate 0 is the teacher, 1 the student.
        let acting = [
            Decision {
                candidate: 0,
                policy_flops: teacher.flops(),
                ..Decision::default()
            },
            Decision {
                candidate: 1,
                policy_flops: student.flops(),
                ..Decision::default()
            },
        ];
        let (mut teacher_steps, mut steps, mut returns) = (0u64, 0usize, 0.0f64);
        let mut r = rng(derive_seed(seed, STREAM_EPISODE, round as u64));
        for e in 0..cfg.episodes_per_round {
            let mut obs = env
                .reset(Some(derive_seed(
                    seed,
                    STREAM_EPISODE,
                    (round * cfg.episodes_per_round + e) as u64 + 1_000_000,
                )))
                .to_vec();
            let mut rec = EpisodeRecorder::new(&RolloutSpec::default(), 2);
            loop {
                teacher.prepare_input(&obs, &mut input);
                teacher.forward_f32(&input, buf, &mut out);
                xs.extend_from_slice(&input);
                ys.extend_from_slice(&out);
                let by_teacher = r.random::<f64>() < beta;
                if by_teacher {
                    teacher.act(&obs, &mut action);
                } else {
                    student.act(&obs, &mut action);
                }
                let st = env.step(&action).map_err(PgError::from)?;
                rec.step(&acting[usize::from(!by_teacher)], st.reward);
                let done = st.terminated || st.truncated;
                obs.copy_from_slice(st.obs);
                if done {
                    break;
                }
            }
            let ep = rec.finish(false);
            teacher_steps += ep.usage[0];
            steps += ep.length;
            returns += ep.task_return;
        }
        let n = xs.len() / od;
        let mut order: Vec<usize> = (0..n).collect();
        if cfg.keep < 1.0 && round > 0 {
            let pred = forward(student, xs, n, tape);
            let err: Vec<f32> = (0..n)
                .map(|i| {
                    (0..outd)
                        .map(|o| (pred[i * outd + o] - ys[i * outd + o]).powi(2))
                        .sum()
                })
                .collect();
            order.sort_by(|a, b| err[*a].total_cmp(&err[*b]).then(a.cmp(b)));
            order.truncate(((n as f64 * cfg.keep).ceil() as usize).max(1));
            order.sort_unstable();
        }
        let m = order.len();
        let mut tr = rng(derive_seed(seed, STREAM_TRAIN, round as u64));
        let (mut bx, mut by) = (Vec::new(), Vec::new());
        for _ in 0..cfg.epochs {
            for i in (1..m).rev() {
                order.swap(i, tr.random_range(0..=i));
            }
            for chunk in order.chunks(cfg.batch_size) {
                bx.clear();
                by.clear();
                for &i in chunk {
                    bx.extend_from_slice(&xs[i * od..(i + 1) * od]);
                    by.extend_from_slice(&ys[i * outd..(i + 1) * outd]);
                }
                let rows = chunk.len();
                let pred = forward(student, &bx, rows, tape);
                let scale = 2.0 / (rows * outd) as f32;
                let dout: Vec<f32> = pred.iter().zip(&by).map(|(p, y)| scale * (p - y)).collect();
                grad.zero();
                backward(student, tape, &dout, &mut grad);
                grad.write_flat(flat);
                adam.step(&self.adam, cfg.learning_rate, &mut params, flat);
                write_params(student, &params);
            }
        }
        let pred = forward(student, xs, n, tape);
        let mse = order
            .iter()
            .map(|i| {
                (0..outd)
                    .map(|o| ((pred[i * outd + o] - ys[i * outd + o]) as f64).powi(2))
                    .sum::<f64>()
            })
            .sum::<f64>()
            / (m * outd) as f64;
        report.mse.push(mse);
        report.states = n;
        state.round += 1;
        Ok(Metrics::new()
            .with("mse", mse)
            .with("states", n as f64)
            .with("beta", beta)
            .with("teacher_share", teacher_steps as f64 / steps.max(1) as f64)
            .with(
                "task_return",
                returns / cfg.episodes_per_round.max(1) as f64,
            ))
    }
}

/// Distils `teacher` into a new network of hidden widths `hidden` on the
/// environments made by `maker`: a [`Dagger`] run to the end by
/// [`caaps_core::Executor`], without checkpoints.
///
/// The student has the teacher's inputs, outputs, head, log std and
/// observation normaliser; the result is a function of `seed` alone.
///
/// # Errors
///
/// Those of [`DistillConfig::validate`]; [`PgError::Core`] for an
/// environment that cannot be made or refuses an action (a teacher of
/// another environment) and for a stop request
/// ([`caaps_core::CoreError::Interrupted`], checked between rounds).
///
/// # Examples
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_pg::{DistillConfig, distill};
///
/// let maker = caaps_envs::registry().maker("Pendulum-v1")?;
/// let mut teacher = Mlp::new(3, &[16], 1, Activation::Tanh, Head::Gaussian);
/// teacher.init_orthogonal(1.0, &mut rng(0));
/// let cfg = DistillConfig {
///     rounds: 3,
///     episodes_per_round: 2,
///     epochs: 20,
///     batch_size: 64,
///     ..Default::default()
/// };
/// let (student, report) = distill(&cfg, &teacher, &[16], &maker, 1)?;
/// assert_eq!((student.hidden(), student.head()), (&[16][..], Head::Gaussian));
/// assert_eq!(student.log_std, teacher.log_std);
/// // the student's error on the teacher's outputs shrinks round after round
/// assert!(report.mse[2] < report.mse[0], "{:?}", report.mse);
/// assert!(report.mse[2] < 0.01, "{:?}", report.mse);
///
/// // The same seed gives the same student.
/// assert_eq!(distill(&cfg, &teacher, &[16], &maker, 1)?.0, student);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
pub fn distill(
    cfg: &DistillConfig,
    teacher: &Mlp,
    hidden: &[usize],
    maker: &EnvMaker,
    seed: u64,
) -> Result<(Mlp, DistillReport)> {
    run_dagger(
        cfg,
        teacher,
        hidden,
        maker,
        seed,
        caaps_core::RunRecord::new("dagger"),
    )
}

/// The one body of [`distill()`] and [`distill_in`]: a [`Dagger`] run told
/// its teacher, to the end, recorded as `record` says.
fn run_dagger(
    cfg: &DistillConfig,
    teacher: &Mlp,
    hidden: &[usize],
    maker: &EnvMaker,
    seed: u64,
    record: caaps_core::RunRecord,
) -> Result<(Mlp, DistillReport)> {
    let task = DaggerTask {
        teacher: teacher.clone(),
        maker: maker.clone(),
    };
    let state = Executor::new(Dagger::new(cfg, hidden, seed)?.for_teacher(teacher), seed)
        .record(record)
        .run(&task)?
        .state;
    Ok((state.student, state.report))
}

/// [`distill()`] with a checkpoint: the rounds run by [`caaps_core::Executor`]
/// with `out_dir/<stem>.dagger.ckpt.json` written after every round and the
/// curve in `out_dir/<stem>.dagger.jsonl`, so a run killed (or stopped by a
/// signal) in the middle resumes at its last round and gives the student an
/// uninterrupted run gives.
///
/// The checkpoint holds the aggregated data set (every collected state with
/// the teacher's output), so it grows with the rounds: tens to hundreds of
/// MB on Humanoid. It is left in place when the run ends; the caller
/// removes it once the student is saved ([`dagger_checkpoint`] names it).
///
/// # Errors
///
/// Those of [`distill()`]; [`PgError::Core`] with
/// [`caaps_core::CoreError::Io`] when `out_dir` cannot be written and
/// [`caaps_core::CoreError::Checkpoint`] for a checkpoint of another
/// recipe, student shape, seed or teacher.
///
/// # Examples
///
/// ```
/// use caaps_core::rng::rng;
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_pg::{DistillConfig, dagger_checkpoint, distill, distill_in};
///
/// let maker = caaps_envs::registry().maker("Pendulum-v1")?;
/// let mut teacher = Mlp::new(3, &[8], 1, Activation::Tanh, Head::Gaussian);
/// teacher.init_orthogonal(1.0, &mut rng(0));
/// let cfg = DistillConfig { rounds: 2, episodes_per_round: 1, epochs: 2, ..Default::default() };
/// let dir = tempfile::tempdir()?;
/// let (student, _) = distill_in(&cfg, &teacher, &[4], &maker, 5, dir.path(), "s", false)?;
/// assert!(dagger_checkpoint(dir.path(), "s").exists());
/// // the same student as a run without a checkpoint
/// assert_eq!(distill(&cfg, &teacher, &[4], &maker, 5)?.0, student);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[allow(clippy::too_many_arguments)]
pub fn distill_in(
    cfg: &DistillConfig,
    teacher: &Mlp,
    hidden: &[usize],
    maker: &EnvMaker,
    seed: u64,
    out_dir: &std::path::Path,
    stem: &str,
    progress: bool,
) -> Result<(Mlp, DistillReport)> {
    std::fs::create_dir_all(out_dir).map_err(|e| CoreError::io(out_dir, e))?;
    let record = caaps_core::RunRecord::new(&format!("dagger {stem}"))
        .checkpoint(dagger_checkpoint(out_dir, stem), 1)
        .metrics(out_dir.join(format!("{stem}.dagger.jsonl")))
        .progress(if progress {
            caaps_core::Progress::Auto { every: 1 }
        } else {
            caaps_core::Progress::Quiet
        });
    run_dagger(cfg, teacher, hidden, maker, seed, record)
}

/// `out_dir/<stem>.dagger.ckpt.json`, the checkpoint [`distill_in`] keeps.
///
/// # Examples
///
/// ```
/// let p = caaps_pg::dagger_checkpoint(std::path::Path::new("runs/x"), "policy_64");
/// assert_eq!(p, std::path::Path::new("runs/x/policy_64.dagger.ckpt.json"));
/// ```
pub fn dagger_checkpoint(out_dir: &std::path::Path, stem: &str) -> std::path::PathBuf {
    out_dir.join(format!("{stem}.dagger.ckpt.json"))
}

#[cfg(test)]
mod tests {
    use super::*;
    use caaps_core::{ConfigReason, EnvRegistry, Head};

    #[test]
    fn a_student_learns_its_teacher() {
        let mut reg = EnvRegistry::new();
        caaps_envs_stub(&mut reg);
        let maker = reg.maker("Lin-v0").unwrap();
        let mut teacher = Mlp::new(2, &[8], 1, Activation::Tanh, Head::Gaussian);
        teacher.init_orthogonal(1.0, &mut rng(3));
        let cfg = DistillConfig {
            rounds: 3,
            episodes_per_round: 4,
            epochs: 200,
            batch_size: 64,
            learning_rate: 3e-3,
            ..Default::default()
        };
        let (student, rep) = distill(&cfg, &teacher, &[16], &maker, 1).unwrap();
        assert_eq!(rep.mse.len(), 3);
        assert!(
            rep.mse[2] < 2e-3 && rep.mse[2] < rep.mse[0],
            "{:?}",
            rep.mse
        );
        assert_eq!(student.hidden(), &[16]);
        let again = distill(&cfg, &teacher, &[16], &maker, 1).unwrap().0;
        assert_eq!(student, again);
        let bad = DistillConfig {
            beta0: 2.0,
            ..Default::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(PgError::Config(ConfigError {
                field,
                reason: ConfigReason::OutOfRange { .. },
            })) if field == "distill.beta0"
        ));
    }

    /// The student and report of a small run (trimmed data, a teacher and
    /// student mixture), as digests: taken before `distill` became a
    /// [`caaps_core::Trainer`] (the trainer gave the same bits), and taken
    /// again when the tanh became the rational one of
    /// `caaps_core::math::fast_tanh` (the only change of those bits since).
    #[test]
    fn distill_gives_the_recorded_student() {
        use caaps_core::digest::Digest;
        let mut reg = EnvRegistry::new();
        caaps_envs_stub(&mut reg);
        let maker = reg.maker("Lin-v0").unwrap();
        let mut teacher = Mlp::new(2, &[8], 1, Activation::Tanh, Head::Gaussian);
        teacher.init_orthogonal(1.0, &mut rng(5));
        let cfg = DistillConfig {
            rounds: 4,
            episodes_per_round: 3,
            epochs: 5,
            batch_size: 32,
            learning_rate: 3e-3,
            beta0: 0.8,
            beta_min: 0.1,
            keep: 0.7,
            ..Default::default()
        };
        let (student, rep) = distill(&cfg, &teacher, &[6], &maker, 9).unwrap();
        let params = Digest::new().f64s(&student.params_flat()).finish();
        let report = Digest::new().f64s(&rep.mse).u64(rep.states as u64).finish();
        assert_eq!(
            (params, report),
            (0x9818727b06c66ccc, 0x9ae80c2a4ea22026),
            "{params:#018x} {report:#018x} {rep:?}"
        );
    }

    /// A run cut after two rounds and resumed from its checkpoint ends
    /// with the student (and data, Adam moments, report) of an
    /// uninterrupted run, bit for bit.
    #[test]
    fn resume_gives_the_uninterrupted_student() {
        let mut reg = EnvRegistry::new();
        caaps_envs_stub(&mut reg);
        let mut teacher = Mlp::new(2, &[8], 1, Activation::Tanh, Head::Gaussian);
        teacher.init_orthogonal(1.0, &mut rng(5));
        let task = DaggerTask {
            teacher,
            maker: reg.maker("Lin-v0").unwrap(),
        };
        let cfg = DistillConfig {
            rounds: 4,
            episodes_per_round: 2,
            epochs: 3,
            batch_size: 32,
            beta0: 0.8,
            keep: 0.7,
            ..Default::default()
        };
        let dagger = || Dagger::new(&cfg, &[6], 3).unwrap();
        let full = Executor::new(dagger(), 3).run(&task).unwrap();
        assert_eq!((full.iters, full.state.round), (4, 4));
        let dir = tempfile::tempdir().unwrap();
        let ck = dir.path().join("ck.json");
        let cut = Executor::new(dagger(), 3)
            .max_iters(2)
            .checkpoint(&ck, 1)
            .run(&task)
            .unwrap();
        assert_eq!(cut.state.report.mse.len(), 2);
        assert_ne!(cut.state.student, full.state.student);
        let rest = Executor::new(dagger(), 3)
            .checkpoint(&ck, 1)
            .run(&task)
            .unwrap();
        assert_eq!(rest.iters, 4);
        assert_eq!(rest.state, full.state);
        assert_eq!(
            rest.state.student.params_flat(),
            full.state.student.params_flat()
        );
        assert_eq!(rest.last_metrics, full.last_metrics);
        // Told another teacher, the run refuses the checkpoint of this one.
        let told = |t: &Mlp| Dagger::new(&cfg, &[6], 3).unwrap().for_teacher(t);
        let ck2 = dir.path().join("ck2.json");
        Executor::new(told(&task.teacher), 3)
            .max_iters(1)
            .checkpoint(&ck2, 1)
            .run(&task)
            .unwrap();
        let mut retrained = task.teacher.clone();
        retrained.init_orthogonal(1.0, &mut rng(99));
        let refused = Executor::new(told(&retrained), 3)
            .checkpoint(&ck2, 1)
            .run(&task);
        assert!(
            matches!(
                &refused,
                Err(PgError::Core(caaps_core::CoreError::Checkpoint { .. }))
            ) && refused
                .as_ref()
                .err()
                .unwrap()
                .to_string()
                .contains("teacher"),
            "{:?}",
            refused.err()
        );
        // Told the same teacher, it resumes.
        let resumed = Executor::new(told(&task.teacher), 3)
            .checkpoint(&ck2, 1)
            .run(&task)
            .unwrap();
        assert_eq!(resumed.state, full.state);
        // Another student shape refuses the checkpoint.
        let other = Executor::new(Dagger::new(&cfg, &[7], 3).unwrap(), 3)
            .checkpoint(&ck, 1)
            .run(&task);
        assert!(
            matches!(
                other,
                Err(PgError::Core(caaps_core::CoreError::Checkpoint { .. }))
            ),
            "{:?}",
            other.err()
        );
    }

    /// The metrics of a round: the mixture's schedule and who acted.
    #[test]
    fn rounds_report_the_mixture() {
        let mut reg = EnvRegistry::new();
        caaps_envs_stub(&mut reg);
        let task = DaggerTask {
            teacher: Mlp::new(2, &[4], 1, Activation::Tanh, Head::Gaussian),
            maker: reg.maker("Lin-v0").unwrap(),
        };
        let cfg = DistillConfig {
            rounds: 3,
            episodes_per_round: 2,
            epochs: 1,
            beta0: 1.0,
            beta_min: 0.0,
            ..Default::default()
        };
        let mut dagger = Dagger::new(&cfg, &[], 0).unwrap();
        let mut r = rng(0);
        let mut state = dagger.init(&task, &mut r).unwrap();
        let shares: Vec<(f64, f64, f64)> = (0..3)
            .map(|_| {
                let m = dagger.next_iter(&task, &mut state, &mut r).unwrap();
                let get = |n: &str| m.get(n).unwrap();
                (get("beta"), get("teacher_share"), get("states"))
            })
            .collect();
        // Lin-v0 episodes are 50 steps; two per round.
        assert_eq!(shares[0], (1.0, 1.0, 100.0));
        assert_eq!((shares[1].0, shares[1].2), (0.5, 200.0));
        assert!(shares[1].1 > 0.2 && shares[1].1 < 0.8, "{shares:?}");
        assert_eq!(shares[2], (0.0, 0.0, 300.0));
        assert_eq!(state.report.mse.len(), 3);
    }

    #[test]
    fn a_student_file_is_checked_against_its_recipe() {
        use caaps_core::model::{ModelMeta, save_policy};
        let dir = tempfile::tempdir().unwrap();
        let student = Mlp::new(2, &[4], 1, Activation::Tanh, Head::Gaussian);
        let cfg = DistillConfig {
            students: Some(vec![vec![4]]),
            student_keep: Some(vec![0.5]),
            ..Default::default()
        };
        let save = |name: &str, extra: &[(&str, String)]| {
            let mut meta = ModelMeta::default();
            for (k, v) in extra {
                meta.extra.insert(k.to_string(), v.clone());
            }
            let f = dir.path().join(name);
            save_policy(&f, &student, &meta).unwrap();
            f
        };
        let recipe = serde_json::to_string(&cfg.for_student(&[4])).unwrap();
        let full = save(
            "full.safetensors",
            &[
                ("trainer", "distill".into()),
                ("distill_config", recipe),
                ("teacher", "[64]".into()),
                ("seed", "7".into()),
            ],
        );
        // A file of the older keys loads into the record a study writes now.
        let rec = caaps_core::model::load_policy(&full)
            .unwrap()
            .1
            .trained_with;
        assert_eq!(rec, Some(distilled_with(&cfg.for_student(&[4]), "[64]", 7)));
        // The recipe carries the student's own keep, not the lists.
        assert_eq!(cfg.for_student(&[4]).keep, 0.5);
        assert!(cfg.for_student(&[4]).students.is_none());
        check_distilled_with(&full, &cfg.for_student(&[4]), "[64]", 7).unwrap();
        let more_rounds = DistillConfig {
            rounds: cfg.rounds + 1,
            ..cfg.clone()
        };
        let e = check_distilled_with(&full, &more_rounds.for_student(&[4]), "[32]", 8)
            .unwrap_err()
            .to_string();
        for part in [
            "distill.rounds: 8 -> 9",
            "distill.teacher: [64] -> [32]",
            "distill.seed: 7 -> 8",
        ] {
            assert!(e.contains(part), "{e}");
        }
        // Files from before the record, and files not distilled, are taken.
        let old = save("old.safetensors", &[("trainer", "distill".into())]);
        check_distilled_with(&old, &more_rounds.for_student(&[4]), "[32]", 8).unwrap();
        // A setting missing from the record counts as its default.
        let mut partial = serde_json::to_value(cfg.for_student(&[4])).unwrap();
        partial.as_object_mut().unwrap().remove("beta0");
        let partial = save(
            "partial.safetensors",
            &[
                ("trainer", "distill".into()),
                ("distill_config", partial.to_string()),
            ],
        );
        check_distilled_with(&partial, &cfg.for_student(&[4]), "[64]", 7).unwrap();
        let other_beta = DistillConfig {
            beta0: 0.5,
            ..cfg.clone()
        };
        let e = check_distilled_with(&partial, &other_beta.for_student(&[4]), "[64]", 7)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("distill.beta0: 1.0 (not recorded: the default) -> 0.5"),
            "{e}"
        );
        let ppo = save("ppo.safetensors", &[("trainer", "ppo".into())]);
        check_distilled_with(&ppo, &more_rounds.for_student(&[4]), "[32]", 8).unwrap();
    }

    #[test]
    fn keep_can_differ_per_student() {
        let cfg = DistillConfig {
            keep: 0.5,
            students: Some(vec![vec![], vec![64]]),
            student_keep: Some(vec![0.3, 1.0]),
            ..Default::default()
        };
        cfg.validate().unwrap();
        assert_eq!(cfg.keep_for(&[]), 0.3);
        assert_eq!(cfg.keep_for(&[64]), 1.0);
        assert_eq!(cfg.keep_for(&[64, 64]), 0.5);
        let plain = DistillConfig {
            keep: 0.5,
            ..Default::default()
        };
        assert_eq!(plain.keep_for(&[]), 0.5);
        // one value per student, each in (0, 1]
        for bad in [
            DistillConfig {
                student_keep: Some(vec![0.3]),
                ..cfg.clone()
            },
            DistillConfig {
                students: None,
                ..cfg.clone()
            },
        ] {
            let e = bad.validate().unwrap_err();
            assert!(
                matches!(
                    &e,
                    PgError::Config(ConfigError {
                        field,
                        reason: ConfigReason::Other(_),
                    }) if field == "distill.student_keep"
                ),
                "{e}"
            );
        }
        let e = DistillConfig {
            student_keep: Some(vec![0.3, 0.0]),
            ..cfg
        }
        .validate()
        .unwrap_err();
        assert!(
            matches!(
                &e,
                PgError::Config(ConfigError {
                    field,
                    reason: ConfigReason::OutOfRange { value, .. },
                }) if field == "distill.student_keep" && *value == 0.0
            ),
            "{e}"
        );
    }

    /// A 2-D toy environment: state drifts by the action.
    fn caaps_envs_stub(reg: &mut EnvRegistry) {
        use caaps_core::{Env, Space, Step};
        struct Lin {
            s: [f64; 2],
            t: usize,
            r: caaps_core::Rng,
            os: Space,
            acs: Space,
        }
        impl Env for Lin {
            fn id(&self) -> &str {
                "Lin-v0"
            }
            fn observation_space(&self) -> &Space {
                &self.os
            }
            fn action_space(&self) -> &Space {
                &self.acs
            }
            fn max_episode_steps(&self) -> Option<usize> {
                Some(50)
            }
            fn reset(&mut self, seed: Option<u64>) -> &[f64] {
                if let Some(s) = seed {
                    self.r = rng(s);
                }
                self.s = [
                    self.r.random_range(-1.0..1.0),
                    self.r.random_range(-1.0..1.0),
                ];
                self.t = 0;
                &self.s
            }
            fn step(&mut self, a: &[f64]) -> caaps_core::Result<Step<'_>> {
                self.s[0] = (self.s[0] + 0.1 * a[0].clamp(-1.0, 1.0)).clamp(-2.0, 2.0);
                self.s[1] = (0.9 * self.s[1] + 0.1 * self.s[0]).clamp(-2.0, 2.0);
                self.t += 1;
                Ok(Step {
                    obs: &self.s,
                    reward: 0.0,
                    terminated: false,
                    truncated: self.t >= 50,
                })
            }
            fn state(&self) -> Vec<f64> {
                self.s.to_vec()
            }
            fn set_state(&mut self, s: &[f64]) -> caaps_core::Result<()> {
                self.s = [s[0], s[1]];
                Ok(())
            }
            fn obs(&self) -> &[f64] {
                &self.s
            }
        }
        reg.register("Lin-v0", "toy", || {
            Box::new(Lin {
                s: [0.0; 2],
                t: 0,
                r: rng(0),
                os: Space::uniform_box(2, -2.0, 2.0),
                acs: Space::uniform_box(1, -1.0, 1.0),
            })
        });
    }
}
