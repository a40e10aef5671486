//! What a study tells its caller while it runs.
//!
//! The pipeline prints nothing itself: every stage reports what it did as a
//! [`StudyEvent`] to the [`StudyObserver`] the caller hands to
//! [`Study::open`](super::Study::open) and to each stage (the `caaps`
//! binary passes a [`Printer`], which prints one line per event; a test
//! passes [`Quiet`] or a closure that collects them). The observer also
//! decides whether the trainers draw progress bars
//! ([`StudyObserver::progress_bars`]). The lines are
//! [`StudyEvent::line`]: one formatting for the command and for every
//! other caller that shows a study's progress (the Python package's
//! `run_study`).
//!
//! ```
//! use caaps::experiment::{StudyEvent, StudyObserver};
//!
//! let mut reused = 0;
//! let mut count = |e: &StudyEvent<'_>| {
//!     if matches!(e, StudyEvent::SelectorReused { .. }) {
//!         reused += 1;
//!     }
//! };
//! count.event(&StudyEvent::EvaluationReused { path: "evaluation.json".as_ref() });
//! assert_eq!(reused, 0);
//! ```

use std::path::Path;

use super::Stage;
use super::evaluation::{BaselineEval, CaapsEval};

/// One thing a study did, as it happens.
#[derive(Debug)]
#[non_exhaustive]
pub enum StudyEvent<'a> {
    /// Another run's lock on the folder was left by a process that is gone
    /// (a killed run); this run takes it over.
    LockTakenOver {
        /// The lock file.
        lock: &'a Path,
        /// What the lock file held (the gone run's pid, `no pid` if empty).
        holder: &'a str,
    },
    /// A file of the folder did not read back (a torn write): it was moved
    /// aside and the stage that writes it is redone.
    SetAside {
        /// The file.
        file: &'a Path,
        /// Why it does not read.
        reason: &'a str,
        /// Where it was moved (`<file>.corrupt`).
        moved_to: &'a Path,
    },
    /// A multi-seed study starts the study of one training seed.
    SeedStarted {
        /// The training seed.
        seed: u64,
        /// Its folder.
        dir: &'a Path,
    },
    /// A stage of one training seed starts.
    StageStarted {
        /// The stage.
        stage: Stage,
        /// The training seed.
        seed: u64,
    },
    /// A stage of one training seed finished.
    StageFinished {
        /// The stage.
        stage: Stage,
        /// The training seed.
        seed: u64,
        /// Its wall-clock time.
        seconds: f64,
    },
    /// The study starts from a model zoo set (`zoo`): its files were
    /// checked against the manifest and the missing ones copied in.
    ZooSeeded {
        /// The set's folder.
        set: &'a Path,
        /// Files copied into the study's folder.
        copied: usize,
        /// Files the set holds.
        shipped: usize,
    },
    /// Stage 1 with given model files (`policies.files`): they were read.
    PolicyFilesChecked {
        /// How many.
        count: usize,
    },
    /// The teacher was chosen by `teacher = "best"`: the trained shape with
    /// the highest mean return on the validation episodes.
    TeacherChosen {
        /// The chosen teacher's name.
        teacher: &'a str,
        /// Every trained shape's name and mean validation return, in the
        /// order of `policies.shapes`.
        returns: &'a [(String, f64)],
        /// Validation episodes each was run on.
        episodes: usize,
    },
    /// A student (or a distilled baseline) was distilled from the teacher
    /// by DAgger.
    Distilled {
        /// The student's name.
        name: &'a str,
        /// The teacher's name.
        teacher: &'a str,
        /// States in the final data set.
        states: usize,
        /// The final round's mean squared error (NaN without rounds).
        final_mse: f64,
    },
    /// A distilled student was fine-tuned by PPO.
    FineTuned {
        /// The student's name.
        name: &'a str,
        /// Frames the fine-tuning collected.
        frames: u64,
        /// With periodic evaluations, the update kept and its evaluation
        /// return.
        kept: Option<(usize, f64)>,
    },
    /// Stage 1 trained what was missing of the candidates and baselines.
    PoliciesDone {
        /// Model files trained by this run.
        trained: usize,
        /// Model files found and reused.
        reused: usize,
        /// Wall-clock time of the stage.
        seconds: f64,
        /// The policies folder.
        dir: &'a Path,
    },
    /// A trained selector was found and reused.
    SelectorReused {
        /// The selector kind ([`SelectorConfig::kind`](crate::experiment::config::SelectorConfig::kind):
        /// `mlp`, `cascade`, `budget`).
        kind: &'static str,
        /// The cost weight (0 for the budget selector, which serves every
        /// `w`).
        w: f64,
        /// The selector's file (a cascade's folder).
        path: &'a Path,
    },
    /// A selector was trained.
    SelectorTrained {
        /// The selector kind (`mlp`, `cascade`, `budget`).
        kind: &'static str,
        /// The cost weight (0 for the budget selector).
        w: f64,
        /// The trainer kind (`cem`, `reinforce`, `hybrid`).
        trainer: &'static str,
        /// Wall-clock training time.
        seconds: f64,
        /// The selector's file (a cascade's folder).
        path: &'a Path,
    },
    /// The evaluation of an earlier run under the same protocol was found
    /// and reused.
    EvaluationReused {
        /// `evaluation.json`.
        path: &'a Path,
    },
    /// A single policy was evaluated.
    SinglePolicyEvaluated(&'a BaselineEval),
    /// A meta-policy was evaluated.
    MetaPolicyEvaluated {
        /// What was measured.
        eval: &'a CaapsEval,
        /// Whether `eval.w` is a budget (the budget-conditioned selector)
        /// rather than a cost weight.
        budget: bool,
    },
    /// Stage 3 wrote its evaluation.
    EvaluationDone {
        /// Wall-clock time of the stage.
        seconds: f64,
        /// `evaluation.json`.
        path: &'a Path,
    },
    /// A report was written (one seed's, or the across-seed report).
    ReportWritten {
        /// Its `report.md`.
        path: &'a Path,
    },
    /// Every stage of the study is done.
    StudyFinished {
        /// The study's name.
        name: &'a str,
        /// Wall-clock time of the whole run.
        seconds: f64,
        /// The top-level `report.md`.
        report: &'a Path,
    },
}

/// Where the `caaps` command prints a [`StudyEvent`]'s line.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Channel {
    /// Standard output: what the study did.
    Stdout,
    /// Standard error: what went wrong before (a lock taken over, a torn
    /// file set aside).
    Stderr,
}

impl StudyEvent<'_> {
    /// The line the `caaps` command prints for this event (without the
    /// newline), and where; `None` for the events it does not print (a
    /// stage's start and end).
    ///
    /// ```
    /// use caaps::experiment::StudyEvent;
    /// use caaps::experiment::study::observer::Channel;
    ///
    /// let e = StudyEvent::SelectorTrained {
    ///     kind: "mlp",
    ///     w: 2.0,
    ///     trainer: "cem",
    ///     seconds: 1.25,
    ///     path: "runs/x/selectors/w2/selector.safetensors".as_ref(),
    /// };
    /// let line = "[selector w=2] trained with cem in 1.2 s: runs/x/selectors/w2/selector.safetensors";
    /// assert_eq!(e.line(), Some((Channel::Stdout, line.to_string())));
    /// let start = StudyEvent::StageStarted { stage: caaps::experiment::Stage::Report, seed: 0 };
    /// assert_eq!(start.line(), None);
    /// ```
    pub fn line(&self) -> Option<(Channel, String)> {
        use Channel::{Stderr, Stdout};
        use StudyEvent as E;
        let line = match self {
            E::LockTakenOver { lock, holder } => (
                Stderr,
                format!(
                    "[lock] {}: the run that held it ({holder}) is gone; taking it over",
                    lock.display()
                ),
            ),
            E::SetAside {
                file,
                reason,
                moved_to,
            } => (
                Stderr,
                format!(
                    "caaps: {} is corrupt ({reason}); moved to {}, its stage is redone",
                    file.display(),
                    moved_to.display()
                ),
            ),
            E::SeedStarted { seed, dir } => (
                Stdout,
                format!("[seeds] training seed {seed}: {}", dir.display()),
            ),
            E::ZooSeeded {
                set,
                copied,
                shipped,
            } => (
                Stdout,
                format!(
                    "[zoo] {}: {shipped} files match the manifest, {copied} copied in",
                    set.display()
                ),
            ),
            E::PolicyFilesChecked { count } => (
                Stdout,
                format!("[policies] {count} given model files checked"),
            ),
            E::TeacherChosen {
                teacher,
                returns,
                episodes,
            } => (
                Stdout,
                format!(
                    "[policies] teacher {teacher}: the best on {episodes} validation episodes ({})",
                    returns
                        .iter()
                        .map(|(n, r)| format!("{n} {r:.2}"))
                        .collect::<Vec<_>>()
                        .join(", ")
                ),
            ),
            E::Distilled {
                name,
                teacher,
                states,
                final_mse,
            } => (
                Stdout,
                format!(
                    "[policies] {name}: DAgger from {teacher} ({states} states, final MSE {final_mse:.5})"
                ),
            ),
            E::FineTuned { name, frames, kept } => (
                Stdout,
                format!(
                    "[policies] {name} fine-tuned by PPO for {frames} frames{}",
                    kept.map_or(String::new(), |(update, ret)| format!(
                        " (kept update {update}, evaluation return {ret:.1})"
                    ))
                ),
            ),
            E::PoliciesDone {
                trained,
                reused,
                seconds,
                dir,
            } => (
                Stdout,
                format!(
                    "[policies] {trained} trained, {reused} already there ({seconds:.1} s) in {}",
                    dir.display()
                ),
            ),
            E::SelectorReused { kind, w, path } => (
                Stdout,
                format!(
                    "{} already trained: {}",
                    selector_label(kind, *w),
                    path.display()
                ),
            ),
            E::SelectorTrained {
                kind,
                w,
                trainer,
                seconds,
                path,
            } => (
                Stdout,
                format!(
                    "{}: {}",
                    selector_trained(kind, *w, trainer, *seconds),
                    path.display()
                ),
            ),
            E::EvaluationReused { path } => (
                Stdout,
                format!("[evaluate] already done: {}", path.display()),
            ),
            E::SinglePolicyEvaluated(b) => (
                Stdout,
                format!(
                    "[evaluate] {:<18} test return {:9.2} ± {:7.2} (validation {:9.2})  {:6} FLOPs/step  {:7.1} ns/step",
                    b.name,
                    b.report.task_return.mean,
                    b.report.task_return.ci95,
                    b.validation.task_return.mean,
                    b.flops,
                    b.ns_per_step
                ),
            ),
            E::MetaPolicyEvaluated { eval: c, budget } => {
                let label = if *budget { "budget" } else { "w" };
                (
                    Stdout,
                    format!(
                        "[evaluate] CAAPS {label}={:<6} test return {:9.2} ± {:7.2} (validation {:9.2})  {:8.1} FLOPs/step (+{:.0} selector)  {:7.1} ns/step  usage {:?}",
                        c.w,
                        c.report.task_return.mean,
                        c.report.task_return.ci95,
                        c.validation.task_return.mean,
                        c.report.policy_flops_per_step,
                        c.report.selector_flops_per_step,
                        c.ns_per_step,
                        c.report
                            .usage
                            .iter()
                            .map(|u| (u * 1000.0).round() / 1000.0)
                            .collect::<Vec<_>>()
                    ),
                )
            }
            E::EvaluationDone { seconds, path } => (
                Stdout,
                format!("[evaluate] done in {seconds:.1} s: {}", path.display()),
            ),
            E::ReportWritten { path } => (Stdout, format!("[report] {}", path.display())),
            E::StudyFinished {
                name,
                seconds,
                report,
            } => (
                Stdout,
                format!("study {name} done in {seconds:.1} s: {}", report.display()),
            ),
            E::StageStarted { .. } | E::StageFinished { .. } => return None,
        };
        Some(line)
    }
}

/// How a selector's lines start: `[selector w=2]`, `[cascade w=2]`,
/// `[budget selector]`, for the selector kind `kind` (`mlp`, `cascade`,
/// `budget`) at cost weight `w`.
pub fn selector_label(kind: &str, w: f64) -> String {
    match kind {
        "cascade" => format!("[cascade w={w}]"),
        "budget" => "[budget selector]".into(),
        _ => format!("[selector w={w}]"),
    }
}

/// The line of a trained selector up to its file: `[selector w=2] trained
/// with cem in 1.2 s` (the command adds `: <file>`; the Python package's
/// `train_selector`, which writes no file, prints it as it is).
pub fn selector_trained(kind: &str, w: f64, trainer: &str, seconds: f64) -> String {
    format!(
        "{} trained with {trainer} in {seconds:.1} s",
        selector_label(kind, w)
    )
}

/// The `caaps` command's observer: prints every event's
/// [`StudyEvent::line`] (standard output, or standard error for
/// [`Channel::Stderr`]) and draws the trainers' progress bars when
/// `progress`.
#[derive(Clone, Copy, Debug, Default)]
pub struct Printer {
    /// Draw the trainers' progress bars.
    pub progress: bool,
    /// Print nothing (the ranks of an MPI job other than 0).
    pub silent: bool,
}

impl StudyObserver for Printer {
    fn event(&mut self, event: &StudyEvent<'_>) {
        if self.silent {
            return;
        }
        match event.line() {
            Some((Channel::Stdout, line)) => println!("{line}"),
            Some((Channel::Stderr, line)) => eprintln!("{line}"),
            None => {}
        }
    }

    fn progress_bars(&self) -> bool {
        self.progress
    }
}

/// Receives the events of a study.
pub trait StudyObserver {
    /// Called for every event, in order.
    fn event(&mut self, event: &StudyEvent<'_>);

    /// Whether the trainers draw progress bars on the terminal (core's
    /// `ProgressObserver`). Off unless the observer asks for them.
    fn progress_bars(&self) -> bool {
        false
    }
}

/// An observer that ignores every event and draws no progress bars.
#[derive(Clone, Copy, Debug, Default)]
pub struct Quiet;

impl StudyObserver for Quiet {
    fn event(&mut self, _: &StudyEvent<'_>) {}
}

/// A closure is an observer (without progress bars).
impl<F: FnMut(&StudyEvent<'_>)> StudyObserver for F {
    fn event(&mut self, event: &StudyEvent<'_>) {
        self(event)
    }
}
