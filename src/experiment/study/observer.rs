//! What a study tells its caller while it runs.
//!
//! The pipeline prints nothing itself: every stage reports what it did as a
//! [`StudyEvent`] to the [`StudyObserver`] the caller hands to
//! [`Study::open`](super::Study::open) and to each stage (the `caaps`
//! binary prints one line per event; a test passes [`Quiet`] or a closure
//! that collects them). The observer also decides whether the trainers
//! draw progress bars ([`StudyObserver::progress_bars`]).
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
