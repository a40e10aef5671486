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

use rand::RngExt;
use serde::{Deserialize, Serialize};

use caaps_core::config::{self, ConfigError, Interval};
use caaps_core::rng::{derive_seed, rng};
use caaps_core::{Activation, EnvMaker, ForwardBuf, Mlp, Policy};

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
    /// The teacher's shape (one of the study's shapes, trained by the
    /// study's policy trainer); `None`: the shape with the most FLOPs. On
    /// tasks where a smaller network is the best policy (Hopper-v5 at a
    /// small PPO budget) the best one is the teacher to copy.
    pub teacher: Option<Vec<usize>>,
    /// `keep` per student, in the order of `students` (which it needs):
    /// for example a trimmed specialist linear policy next to a plainly
    /// distilled `[64]`. `None`: `keep` for every student.
    pub student_keep: Option<Vec<f64>>,
    /// PPO fine-tuning of the distilled students, starting from their
    /// weights (`[policies.distill.finetune]`); `None`: none.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub finetune: Option<FinetuneConfig>,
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
    /// records (as JSON under [`RECIPE_KEY`]) and [`check_distilled_with`]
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

/// The metadata key of a student's [`DistillConfig::for_student`]; next to
/// it the file records `teacher` (the teacher's name) and `seed`.
pub const RECIPE_KEY: &str = "distill_config";

/// Refuses to reuse the student file `model` if it records another
/// recipe than `recipe` (a [`DistillConfig::for_student`]), another
/// teacher than `teacher` or another seed than `seed`
/// ([`PgError::StaleModel`] names each differing field). Files that were
/// not distilled, or written before the recipe was recorded, are taken as
/// they are.
///
/// # Errors
///
/// [`PgError::StaleModel`] listing every difference (as
/// `distill <field>: on file -> asked`), and [`PgError::Core`] for a file
/// that cannot be read.
///
/// # Examples
///
/// ```
/// use caaps_core::model::{ModelMeta, save_policy};
/// use caaps_core::{Activation, Head, Mlp};
/// use caaps_pg::distill::RECIPE_KEY;
/// use caaps_pg::{DistillConfig, PgError, check_distilled_with};
///
/// // A student file as a study writes it: the recipe, teacher and seed in
/// // its metadata.
/// let recipe = DistillConfig::default().for_student(&[]);
/// let mut meta = ModelMeta::default();
/// for (k, v) in [
///     ("trainer", "distill".to_string()),
///     (RECIPE_KEY, serde_json::to_string(&recipe)?),
///     ("teacher", "[64,64]".to_string()),
///     ("seed", "1".to_string()),
/// ] {
///     meta.extra.insert(k.to_string(), v);
/// }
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
///     text.contains("distill rounds: 8 -> 4")
///         && text.contains("distill teacher: [64,64] -> [64]"),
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
    if meta.extra.get("trainer").map(String::as_str) != Some("distill") {
        return Ok(());
    }
    let Some(have) = meta.extra.get(RECIPE_KEY) else {
        return Ok(());
    };
    let mut diff = crate::config::settings_diff(model, RECIPE_KEY, have, "distill ", recipe)?;
    for (key, asked) in [("teacher", teacher.to_string()), ("seed", seed.to_string())] {
        if let Some(on_file) = meta.extra.get(key)
            && *on_file != asked
        {
            diff.push(format!("distill {key}: {on_file} -> {asked}"));
        }
    }
    crate::config::refuse_if_any(model, &diff)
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

/// Distils `teacher` into a new network of hidden widths `hidden` on the
/// environments made by `maker`.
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
    cfg.validate()?;
    let (od, outd) = (teacher.obs_dim(), teacher.out_dim());
    let mut student = Mlp::new(od, hidden, outd, Activation::Tanh, teacher.head());
    student.init_orthogonal(1.0, &mut rng(derive_seed(seed, STREAM_INIT, 0)));
    student.log_std = teacher.log_std.clone();
    student.norm = teacher.norm.clone();
    let np = student.num_params();
    let mut params = vec![0.0f32; np];
    read_params(&student, &mut params);
    let mut adam = Adam::new(np);
    let adam_cfg = AdamConfig {
        lr: cfg.learning_rate,
        ..AdamConfig::default()
    };
    let mut xs: Vec<f32> = Vec::new();
    let mut ys: Vec<f32> = Vec::new();
    let mut report = DistillReport::default();
    let mut env = maker()?;
    let ad = env.action_space().flat_dim();
    let (mut buf, mut out, mut input) =
        (ForwardBuf::default(), vec![0.0f32; outd], vec![0.0f32; od]);
    let mut action = vec![0.0; ad];
    let (mut tape, mut grad) = (Tape::new(), MlpGrad::zeros_like(&student));
    let mut flat = vec![0.0f32; np];
    for round in 0..cfg.rounds {
        // A stop request (Ctrl-C, SIGTERM) ends the student here; it has
        // no checkpoint, so the resumed run distils it again.
        caaps_core::stop::check(&format!("distillation round {round}"))?;
        let beta = if cfg.rounds > 1 {
            let f = round as f64 / (cfg.rounds - 1) as f64;
            cfg.beta0 + (cfg.beta_min - cfg.beta0) * f
        } else {
            cfg.beta0
        };
        let mut r = rng(derive_seed(seed, STREAM_EPISODE, round as u64));
        for e in 0..cfg.episodes_per_round {
            let mut obs = env
                .reset(Some(derive_seed(
                    seed,
                    STREAM_EPISODE,
                    (round * cfg.episodes_per_round + e) as u64 + 1_000_000,
                )))
                .to_vec();
            loop {
                teacher.prepare_input(&obs, &mut input);
                teacher.forward_f32(&input, &mut buf, &mut out);
                xs.extend_from_slice(&input);
                ys.extend_from_slice(&out);
                if r.random::<f64>() < beta {
                    teacher.act(&obs, &mut action);
                } else {
                    student.act(&obs, &mut action);
                }
                let st = env.step(&action).map_err(PgError::from)?;
                let done = st.terminated || st.truncated;
                obs.copy_from_slice(st.obs);
                if done {
                    break;
                }
            }
        }
        let n = xs.len() / od;
        let mut order: Vec<usize> = (0..n).collect();
        let keep = cfg.keep_for(hidden);
        if keep < 1.0 && round > 0 {
            let pred = forward(&student, &xs, n, &mut tape);
            let err: Vec<f32> = (0..n)
                .map(|i| {
                    (0..outd)
                        .map(|o| (pred[i * outd + o] - ys[i * outd + o]).powi(2))
                        .sum()
                })
                .collect();
            order.sort_by(|a, b| err[*a].total_cmp(&err[*b]).then(a.cmp(b)));
            order.truncate(((n as f64 * keep).ceil() as usize).max(1));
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
                let pred = forward(&student, &bx, rows, &mut tape);
                let scale = 2.0 / (rows * outd) as f32;
                let dout: Vec<f32> = pred.iter().zip(&by).map(|(p, y)| scale * (p - y)).collect();
                grad.zero();
                backward(&student, &mut tape, &dout, &mut grad);
                grad.write_flat(&mut flat);
                adam.step(&adam_cfg, cfg.learning_rate, &mut params, &flat);
                write_params(&mut student, &params);
            }
        }
        let pred = forward(&student, &xs, n, &mut tape);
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
    }
    Ok((student, report))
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
                (RECIPE_KEY, recipe),
                ("teacher", "[64]".into()),
                ("seed", "7".into()),
            ],
        );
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
            "distill rounds: 8 -> 9",
            "distill teacher: [64] -> [32]",
            "distill seed: 7 -> 8",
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
                (RECIPE_KEY, partial.to_string()),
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
            e.contains("distill beta0: 1.0 (not recorded: the default) -> 0.5"),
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
