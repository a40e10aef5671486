//! Trainers and the loop that runs them, in the manner of argmin's
//! `Solver` / `Executor`.
//!
//! A [`Trainer`] says how to start ([`Trainer::init`]) and how to take one
//! iteration ([`Trainer::next_iter`]); the [`Executor`] owns the loop: the
//! iteration limit, observers (progress bar, log lines, metrics as JSON
//! lines), checkpoints every N iterations, and resume from the last
//! checkpoint. Every trainer gets all of that without writing a loop.
//!
//! Randomness: iteration `i` receives a generator seeded with
//! `derive_seed(seed, ITER, i)`, so a run resumed from a checkpoint draws
//! exactly the numbers an uninterrupted run would have drawn. A trainer
//! keeps everything else it needs in its serialisable `State`.

use std::fs;
use std::io::Write;
use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;
use serde::{Deserialize, Serialize};

use std::sync::Arc;
use std::sync::atomic::AtomicUsize;

use crate::error::{CoreError, Result, TrainerError};
use crate::rng::{Rng, derive_seed, rng};

use crate::streams::{TRAINER_INIT as STREAM_INIT, TRAINER_ITER as STREAM_ITER};

/// Named numbers that an iteration reports (in the order given).
///
/// # Examples
///
/// ```
/// use caaps_core::Metrics;
/// let mut m = Metrics::new().with("best", 1.5);
/// m.push("mean", 0.5).push("std", 0.1);
/// assert_eq!(m.get("mean"), Some(0.5));
/// assert_eq!(m.get("worst"), None);
/// let names: Vec<&str> = m.0.iter().map(|(n, _)| n.as_str()).collect();
/// assert_eq!(names, ["best", "mean", "std"]); // in the order given
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct Metrics(pub Vec<(String, f64)>);

impl Metrics {
    /// No metrics.
    pub fn new() -> Self {
        Metrics(Vec::new())
    }
    /// Adds one.
    pub fn push(&mut self, name: &str, value: f64) -> &mut Self {
        self.0.push((name.to_string(), value));
        self
    }
    /// Builder form of [`Metrics::push`].
    pub fn with(mut self, name: &str, value: f64) -> Self {
        self.push(name, value);
        self
    }
    /// The value of `name`.
    pub fn get(&self, name: &str) -> Option<f64> {
        self.0.iter().find(|(n, _)| n == name).map(|(_, v)| *v)
    }
}

/// An iterative trainer.
///
/// # Examples
///
/// ```
/// use caaps_core::{CoreError, Executor, Metrics, Rng, Termination, Trainer};
/// /// Gradient descent on f(x) = x², from x = 1.
/// struct Descent { rate: f64 }
/// impl Trainer for Descent {
///     type Problem = ();
///     type State = f64;
///     type Error = CoreError;
///     fn name(&self) -> &'static str { "descent" }
///     fn max_iters(&self) -> usize { 100 }
///     fn init(&mut self, _: &(), _: &mut Rng) -> Result<f64, CoreError> { Ok(1.0) }
///     fn next_iter(&mut self, _: &(), x: &mut f64, _: &mut Rng) -> Result<Metrics, CoreError> {
///         *x -= self.rate * 2.0 * *x;
///         Ok(Metrics::new().with("x", *x))
///     }
///     fn terminate(&self, x: &f64) -> Option<Termination> {
///         (x.abs() < 1e-3).then(|| Termination::Converged { reason: "|x| < 1e-3".into() })
///     }
/// }
/// let out = Executor::new(Descent { rate: 0.25 }, 0).run(&())?;
/// assert_eq!(out.iters, 10); // x halves each time: 2^-10 < 1e-3 < 2^-9
/// assert_eq!(out.termination.to_string(), "converged: |x| < 1e-3");
/// # Ok::<(), CoreError>(())
/// ```
pub trait Trainer {
    /// What it trains on (an [`crate::Objective`] with an evaluator for
    /// black-box trainers, an environment for policy-gradient ones).
    type Problem: ?Sized;
    /// Everything that must survive a restart; serialised in checkpoints.
    type State: Clone + Serialize + DeserializeOwned;
    /// The trainer crate's own error type (`CemError`, `PgError`, ...,
    /// or [`CoreError`]); [`Executor::run`] returns it unchanged.
    type Error: TrainerError;

    /// Short name (`"cem"`, `"ppo"`, ...), stored in checkpoints.
    fn name(&self) -> &'static str;
    /// The settings a run depends on (the serialised configuration, less
    /// what may change between a run and its resumption), stored in
    /// checkpoints: a checkpoint written with other settings is refused on
    /// resume, naming the fields that differ
    /// ([`crate::trained_with::diff`]). The default is `null` (no check).
    fn settings(&self) -> serde_json::Value {
        serde_json::Value::Null
    }
    /// The trainer's own iteration budget (CEM's epochs, PPO's updates).
    fn max_iters(&self) -> usize;
    /// The initial state.
    ///
    /// # Errors
    ///
    /// The trainer's own; [`Executor::run`] returns it unchanged.
    fn init(&mut self, problem: &Self::Problem, rng: &mut Rng) -> Result<Self::State, Self::Error>;
    /// Takes one iteration and reports its metrics.
    ///
    /// # Errors
    ///
    /// The trainer's own; [`Executor::run`] returns it unchanged (a
    /// [`CoreError::Diverged`] inside it is completed with the checkpoint
    /// kept).
    fn next_iter(
        &mut self,
        problem: &Self::Problem,
        state: &mut Self::State,
        rng: &mut Rng,
    ) -> Result<Metrics, Self::Error>;
    /// Stop before the iteration budget: `Some(Termination::Converged
    /// {..})` when the trainer's own rule says it is done. Asked before the
    /// first iteration and after every one.
    fn terminate(&self, _state: &Self::State) -> Option<Termination> {
        None
    }
    /// Whether the metric `name` may legitimately be NaN or infinite (a
    /// mean over no finished episode, say). Every other metric must be
    /// finite: the [`Executor`] stops a run whose iteration reports a
    /// non-finite one with [`CoreError::Diverged`]. The default allows
    /// none.
    fn metric_may_be_undefined(&self, _name: &str) -> bool {
        false
    }
}

/// Watches a run.
///
/// # Examples
///
/// ```
/// use std::{cell::RefCell, rc::Rc};
/// use caaps_core::{Executor, Observer};
/// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
/// # struct Count;
/// # impl Trainer for Count {
/// #     type Problem = ();
/// #     type State = usize;
/// #     type Error = CoreError;
/// #     fn name(&self) -> &'static str { "count" }
/// #     fn max_iters(&self) -> usize { 10 }
/// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
/// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
/// #         *n += 1;
/// #         Ok(Metrics::new().with("n", *n as f64))
/// #     }
/// # }
/// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
/// // iterations in its state, reports the count as `n`, and stops after 10.
/// struct Collect(Rc<RefCell<Vec<f64>>>);
/// impl Observer for Collect {
///     fn iteration(&mut self, _iter: usize, m: &Metrics) -> caaps_core::Result<()> {
///         self.0.borrow_mut().extend(m.get("n"));
///         Ok(())
///     }
/// }
/// let seen = Rc::new(RefCell::new(Vec::new()));
/// Executor::new(Count, 0).max_iters(3).observe(Collect(seen.clone())).run(&())?;
/// assert_eq!(*seen.borrow(), [1.0, 2.0, 3.0]);
/// # Ok::<(), CoreError>(())
/// ```
pub trait Observer {
    /// Called once before the first iteration (`start` > 0 on resume).
    fn start(&mut self, _trainer: &str, _start: usize, _max_iters: usize) -> Result<()> {
        Ok(())
    }
    /// Called after every iteration with its index (0-based) and metrics.
    ///
    /// # Errors
    ///
    /// The observer's own (a file it cannot write); it stops the run, and
    /// [`Executor::run`] returns it. The same holds for the other methods.
    fn iteration(&mut self, iter: usize, metrics: &Metrics) -> Result<()>;
    /// Called once at the end, with why the run stopped.
    fn finish(&mut self, _termination: &Termination) -> Result<()> {
        Ok(())
    }
    /// Called when the run's checkpoint could not be parsed at all (a torn
    /// or foreign file) and was renamed to `moved_to`; the trainer starts
    /// over. Printing observers say so; the default does nothing.
    fn set_aside(&mut self, _path: &Path, _moved_to: &Path, _reason: &str) -> Result<()> {
        Ok(())
    }
}

/// Why a run stopped.
///
/// # Examples
///
/// ```
/// use caaps_core::Termination;
/// assert_eq!(Termination::MaxIters.to_string(), "reached the iteration budget");
/// let t = Termination::Converged { reason: "spread below 1e-6".into() };
/// assert_eq!(t.to_string(), "converged: spread below 1e-6");
/// ```
///
/// [`Trainer`] shows a run that ends by converging.
#[derive(Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[non_exhaustive]
pub enum Termination {
    /// The iteration budget was reached.
    MaxIters,
    /// The trainer's own rule ([`Trainer::terminate`]) ended the run: it
    /// converged, or reached its target, as the reason says.
    Converged {
        /// What the rule saw, in words.
        reason: String,
    },
}

impl std::fmt::Display for Termination {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Termination::MaxIters => f.write_str("reached the iteration budget"),
            Termination::Converged { reason } => write!(f, "converged: {reason}"),
        }
    }
}

fn set_aside_message(path: &Path, moved_to: &Path, reason: &str) -> String {
    format!(
        "caaps: checkpoint {} is corrupt ({reason}); moved to {}, starting this trainer over",
        path.display(),
        moved_to.display()
    )
}

/// A progress bar (indicatif) showing the latest metrics.
///
/// The bar is drawn on standard error when it is a terminal, and not at
/// all otherwise.
///
/// # Examples
///
/// ```
/// use caaps_core::{Executor, ProgressObserver};
/// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
/// # struct Count;
/// # impl Trainer for Count {
/// #     type Problem = ();
/// #     type State = usize;
/// #     type Error = CoreError;
/// #     fn name(&self) -> &'static str { "count" }
/// #     fn max_iters(&self) -> usize { 10 }
/// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
/// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
/// #         *n += 1;
/// #         Ok(Metrics::new().with("n", *n as f64))
/// #     }
/// # }
/// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
/// // iterations in its state, reports the count as `n`, and stops after 10.
/// let out = Executor::new(Count, 0).observe(ProgressObserver::new("count")).run(&())?;
/// assert_eq!(out.iters, 10); // the bar ends at 10/10, showing `n=10.0000`
/// # Ok::<(), CoreError>(())
/// ```
pub struct ProgressObserver {
    bar: Option<indicatif::ProgressBar>,
    label: String,
}

impl ProgressObserver {
    /// A bar labelled `label`.
    pub fn new(label: &str) -> Self {
        ProgressObserver {
            bar: None,
            label: label.to_string(),
        }
    }
}

impl Observer for ProgressObserver {
    fn start(&mut self, _trainer: &str, start: usize, max_iters: usize) -> Result<()> {
        let bar = indicatif::ProgressBar::new(max_iters as u64);
        bar.set_style(
            indicatif::ProgressStyle::with_template(
                "{prefix} [{elapsed_precise}] {bar:30} {pos}/{len} eta {eta} {msg}",
            )
            .unwrap_or_else(|_| indicatif::ProgressStyle::default_bar()),
        );
        bar.set_prefix(self.label.clone());
        bar.set_position(start as u64);
        self.bar = Some(bar);
        Ok(())
    }
    fn iteration(&mut self, iter: usize, metrics: &Metrics) -> Result<()> {
        if let Some(b) = &self.bar {
            b.set_position(iter as u64 + 1);
            let msg = metrics
                .0
                .iter()
                .take(3)
                .map(|(n, v)| format!("{n}={v:.4}"))
                .collect::<Vec<_>>()
                .join(" ");
            b.set_message(msg);
        }
        Ok(())
    }
    fn finish(&mut self, _termination: &Termination) -> Result<()> {
        if let Some(b) = self.bar.take() {
            b.finish();
        }
        Ok(())
    }
    fn set_aside(&mut self, path: &Path, moved_to: &Path, reason: &str) -> Result<()> {
        eprintln!("{}", set_aside_message(path, moved_to, reason));
        Ok(())
    }
}

/// A log line on standard error every `every` iterations.
///
/// # Examples
///
/// ```
/// use caaps_core::{Executor, LogObserver};
/// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
/// # struct Count;
/// # impl Trainer for Count {
/// #     type Problem = ();
/// #     type State = usize;
/// #     type Error = CoreError;
/// #     fn name(&self) -> &'static str { "count" }
/// #     fn max_iters(&self) -> usize { 10 }
/// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
/// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
/// #         *n += 1;
/// #         Ok(Metrics::new().with("n", *n as f64))
/// #     }
/// # }
/// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
/// // iterations in its state, reports the count as `n`, and stops after 10.
/// // Prints `[count] iter 5 n=5.00000` and `[count] iter 10 n=10.00000`.
/// let out = Executor::new(Count, 0).observe(LogObserver::new("count", 5)).run(&())?;
/// assert_eq!(out.state, 10);
/// # Ok::<(), CoreError>(())
/// ```
pub struct LogObserver {
    every: usize,
    label: String,
}

impl LogObserver {
    /// Logs every `every` iterations (at least 1).
    pub fn new(label: &str, every: usize) -> Self {
        LogObserver {
            every: every.max(1),
            label: label.to_string(),
        }
    }
}

impl Observer for LogObserver {
    fn iteration(&mut self, iter: usize, metrics: &Metrics) -> Result<()> {
        if (iter + 1).is_multiple_of(self.every) {
            let msg = metrics
                .0
                .iter()
                .map(|(n, v)| format!("{n}={v:.5}"))
                .collect::<Vec<_>>()
                .join(" ");
            eprintln!("[{}] iter {} {}", self.label, iter + 1, msg);
        }
        Ok(())
    }
    fn set_aside(&mut self, path: &Path, moved_to: &Path, reason: &str) -> Result<()> {
        eprintln!("{}", set_aside_message(path, moved_to, reason));
        Ok(())
    }
}

/// Metrics as JSON lines, one object per iteration:
/// `{"iter": 0, "best": ..., ...}`. On resume, lines of iterations that
/// will be redone are dropped, so the file always matches the state.
///
/// # Errors
///
/// Its [`Observer::start`] returns [`CoreError::Io`] when the folder or
/// the file cannot be written, and [`Observer::iteration`] when a line
/// cannot be appended; either stops the run.
///
/// # Examples
///
/// ```
/// use caaps_core::{Executor, JsonlObserver};
/// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
/// # struct Count;
/// # impl Trainer for Count {
/// #     type Problem = ();
/// #     type State = usize;
/// #     type Error = CoreError;
/// #     fn name(&self) -> &'static str { "count" }
/// #     fn max_iters(&self) -> usize { 10 }
/// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
/// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
/// #         *n += 1;
/// #         Ok(Metrics::new().with("n", *n as f64))
/// #     }
/// # }
/// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
/// // iterations in its state, reports the count as `n`, and stops after 10.
/// let dir = tempfile::tempdir().unwrap();
/// let curve = dir.path().join("metrics.jsonl");
/// Executor::new(Count, 0).max_iters(3).observe(JsonlObserver::new(&curve)).run(&())?;
/// let text = std::fs::read_to_string(&curve).unwrap();
/// assert_eq!(text.lines().next(), Some(r#"{"iter":0,"n":1.0}"#));
/// assert_eq!(text.lines().count(), 3);
/// # Ok::<(), CoreError>(())
/// ```
pub struct JsonlObserver {
    path: PathBuf,
    file: Option<fs::File>,
}

impl JsonlObserver {
    /// Writes to `path`.
    pub fn new(path: impl Into<PathBuf>) -> Self {
        JsonlObserver {
            path: path.into(),
            file: None,
        }
    }
}

impl Observer for JsonlObserver {
    fn start(&mut self, _trainer: &str, start: usize, _max_iters: usize) -> Result<()> {
        if let Some(dir) = self.path.parent()
            && !dir.as_os_str().is_empty()
        {
            fs::create_dir_all(dir).map_err(|e| CoreError::io(dir, e))?;
        }
        let kept: String = if start > 0 && self.path.exists() {
            let text = fs::read_to_string(&self.path).map_err(|e| CoreError::io(&self.path, e))?;
            text.lines()
                .filter(|l| {
                    serde_json::from_str::<serde_json::Value>(l)
                        .ok()
                        .and_then(|v| v.get("iter").and_then(|i| i.as_u64()))
                        .is_some_and(|i| (i as usize) < start)
                })
                .map(|l| format!("{l}\n"))
                .collect()
        } else {
            String::new()
        };
        // The kept lines replace the file atomically: a run killed here
        // leaves the old curve, not a truncated one.
        write_atomic(&self.path, kept.as_bytes())?;
        let f = fs::OpenOptions::new()
            .append(true)
            .open(&self.path)
            .map_err(|e| CoreError::io(&self.path, e))?;
        self.file = Some(f);
        Ok(())
    }
    fn iteration(&mut self, iter: usize, metrics: &Metrics) -> Result<()> {
        let mut obj = serde_json::Map::new();
        obj.insert("iter".into(), iter.into());
        for (n, v) in &metrics.0 {
            obj.insert(
                n.clone(),
                serde_json::Number::from_f64(*v)
                    .map(serde_json::Value::Number)
                    .unwrap_or(serde_json::Value::Null),
            );
        }
        if let Some(f) = &mut self.file {
            writeln!(f, "{}", serde_json::Value::Object(obj))
                .map_err(|e| CoreError::io(&self.path, e))?;
        }
        Ok(())
    }
}

/// The format this build writes. Its predecessor, `caaps-checkpoint-1`,
/// recorded the settings as an opaque string (`fingerprint`); its state
/// still reads ([`read_checkpoint`]), but a run does not resume from it.
const FORMAT: &str = "caaps-checkpoint-2";
const FORMAT_1: &str = "caaps-checkpoint-1";

#[derive(Serialize, Deserialize)]
struct CheckpointFile<S> {
    format: String,
    trainer: String,
    /// Format 1 only.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    fingerprint: Option<String>,
    /// Format 2: [`Trainer::settings`].
    #[serde(default)]
    settings: serde_json::Value,
    seed: u64,
    next_iter: usize,
    state: S,
}

/// Reads the state stored in a checkpoint file (for inspection and
/// tooling). Returns the next iteration index and the state.
///
/// # Errors
///
/// [`CoreError::Io`] if the file cannot be read; [`CoreError::Checkpoint`]
/// as [`parse_checkpoint`] (including a state that is not an `S`).
///
/// # Examples
///
/// ```
/// use caaps_core::Executor;
/// use caaps_core::trainer::read_checkpoint;
/// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
/// # struct Count;
/// # impl Trainer for Count {
/// #     type Problem = ();
/// #     type State = usize;
/// #     type Error = CoreError;
/// #     fn name(&self) -> &'static str { "count" }
/// #     fn max_iters(&self) -> usize { 10 }
/// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
/// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
/// #         *n += 1;
/// #         Ok(Metrics::new().with("n", *n as f64))
/// #     }
/// # }
/// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
/// // iterations in its state, reports the count as `n`, and stops after 10.
/// let dir = tempfile::tempdir().unwrap();
/// let ck = dir.path().join("checkpoint.json");
/// Executor::new(Count, 0).max_iters(3).checkpoint(&ck, 1).run(&())?;
/// let (next, state): (usize, usize) = read_checkpoint(&ck)?;
/// assert_eq!((next, state), (3, 3));
/// assert!(read_checkpoint::<String>(&ck).is_err()); // a state of another type
/// # Ok::<(), CoreError>(())
/// ```
pub fn read_checkpoint<S: DeserializeOwned>(path: &Path) -> Result<(usize, S)> {
    let f: CheckpointFile<S> = load_checkpoint(path)?;
    Ok((f.next_iter, f.state))
}

fn load_checkpoint<S: DeserializeOwned>(path: &Path) -> Result<CheckpointFile<S>> {
    let text = fs::read_to_string(path).map_err(|e| CoreError::io(path, e))?;
    parse_checkpoint_file(&text, &path.display().to_string())
}

/// Parses the text of a checkpoint file (what [`read_checkpoint`] does once
/// the file is read): the next iteration index and the state. `what` names
/// the text in errors. Every malformed input is an error
/// ([`CoreError::Checkpoint`]), never a panic.
///
/// # Errors
///
/// [`CoreError::Checkpoint`], naming `what`, for text that is not a
/// checkpoint whose state is an `S`, or a checkpoint of another format.
///
/// # Examples
///
/// ```
/// use caaps_core::CoreError;
/// use caaps_core::trainer::parse_checkpoint;
/// let text = r#"{"format":"caaps-checkpoint-2","trainer":"count","settings":null,"seed":0,"next_iter":3,"state":3}"#;
/// assert_eq!(parse_checkpoint::<usize>(text, "<memory>")?, (3, 3));
/// let torn = parse_checkpoint::<usize>(&text[..40], "<memory>");
/// assert!(matches!(torn, Err(CoreError::Checkpoint { .. })));
/// // A checkpoint of the previous format still reads (a run does not resume from it).
/// let old = r#"{"format":"caaps-checkpoint-1","trainer":"count","fingerprint":"","seed":0,"next_iter":3,"state":3}"#;
/// assert_eq!(parse_checkpoint::<usize>(old, "<memory>")?, (3, 3));
/// let future = text.replace("checkpoint-2", "checkpoint-3");
/// let e = parse_checkpoint::<usize>(&future, "<memory>").unwrap_err();
/// assert!(e.to_string().contains("unknown format"), "{e}");
/// # Ok::<(), CoreError>(())
/// ```
pub fn parse_checkpoint<S: DeserializeOwned>(text: &str, what: &str) -> Result<(usize, S)> {
    let f: CheckpointFile<S> = parse_checkpoint_file(text, what)?;
    Ok((f.next_iter, f.state))
}

fn parse_checkpoint_file<S: DeserializeOwned>(text: &str, what: &str) -> Result<CheckpointFile<S>> {
    let f: CheckpointFile<S> = serde_json::from_str(text).map_err(|e| CoreError::Checkpoint {
        path: what.to_string(),
        reason: format!("{UNREADABLE}: {e}"),
    })?;
    if f.format != FORMAT && f.format != FORMAT_1 {
        return Err(CoreError::Checkpoint {
            path: what.to_string(),
            reason: format!("unknown format {:?}", f.format),
        });
    }
    Ok(f)
}

/// What [`load_or_set_aside`] found.
enum Loaded<S> {
    /// A checkpoint to resume from.
    File(CheckpointFile<S>),
    /// None could be parsed: it was moved to the path given, for the reason
    /// given, and the run starts over.
    SetAside(PathBuf, String),
}

/// Reads the checkpoint at `path`; one that cannot be parsed at all (a torn
/// or foreign file) is renamed to `<path>.corrupt` and the run starts over.
/// A readable checkpoint of another format is still an error.
fn load_or_set_aside<S: DeserializeOwned>(path: &Path) -> Result<Loaded<S>> {
    match load_checkpoint(path) {
        Ok(f) => Ok(Loaded::File(f)),
        Err(CoreError::Checkpoint { reason, .. }) if reason.starts_with(UNREADABLE) => {
            Ok(Loaded::SetAside(set_aside(path)?, reason))
        }
        Err(e) => Err(e),
    }
}

/// Renames a corrupt `path` to `<path>.corrupt` (replacing an older one)
/// and returns the new name, so that it is kept for inspection but never
/// read again.
///
/// # Errors
///
/// [`CoreError::Io`] if the rename fails (for instance, no file at
/// `path`).
///
/// # Examples
///
/// ```
/// use caaps_core::trainer::set_aside;
/// let dir = tempfile::tempdir().unwrap();
/// let ck = dir.path().join("checkpoint.json");
/// std::fs::write(&ck, "{ torn").unwrap();
/// let moved = set_aside(&ck)?;
/// assert_eq!(moved, dir.path().join("checkpoint.json.corrupt"));
/// assert!(!ck.exists() && moved.exists());
/// assert!(set_aside(&ck).is_err()); // nothing left to move
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn set_aside(path: &Path) -> Result<PathBuf> {
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".corrupt");
    let aside = path.with_file_name(name);
    fs::rename(path, &aside).map_err(|e| CoreError::io(path, e))?;
    Ok(aside)
}

const UNREADABLE: &str = "not a readable caaps checkpoint";

/// Writes `value` as JSON to `path` atomically (a temporary file renamed
/// over the target), so a run killed while writing leaves the previous
/// file intact.
///
/// # Errors
///
/// [`CoreError::Json`] if `value` cannot be serialised (a map whose keys
/// are not strings or numbers, say), and those of [`write_atomic`].
///
/// # Examples
///
/// ```
/// use std::collections::BTreeMap;
/// use caaps_core::{CoreError, write_json_atomic};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("summary.json");
/// write_json_atomic(&path, &serde_json::json!({"w": 0.5}))?;
/// assert_eq!(std::fs::read_to_string(&path).unwrap(), r#"{"w":0.5}"#);
/// let pairs: BTreeMap<(u8, u8), u8> = [((1, 2), 3)].into();
/// assert!(matches!(write_json_atomic(&path, &pairs), Err(CoreError::Json { .. })));
/// # Ok::<(), CoreError>(())
/// ```
pub fn write_json_atomic<T: Serialize>(path: &Path, value: &T) -> Result<()> {
    let text = serde_json::to_vec(value).map_err(|e| CoreError::Json {
        what: path.display().to_string(),
        source: e,
    })?;
    write_atomic(path, &text)
}

/// Writes `bytes` to `path` atomically: into `<path>.tmp`, synced, then
/// renamed over `path`, so a reader (or a resumed run) sees the old file or
/// the new one, never a torn one. Creates the parent folder.
///
/// # Errors
///
/// [`CoreError::Io`], naming `path`, if the folder cannot be created or
/// the temporary file cannot be written (a full disk: the temporary file
/// is removed and the old file kept) or renamed.
///
/// # Examples
///
/// ```
/// use caaps_core::{CoreError, write_atomic};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("study/report.md"); // the folder is created
/// write_atomic(&path, b"old")?;
/// write_atomic(&path, b"new")?;
/// assert_eq!(std::fs::read(&path).unwrap(), b"new");
/// assert!(!dir.path().join("study/report.md.tmp").exists()); // renamed into place
/// let under_a_file = path.join("x.md"); // report.md is not a folder
/// assert!(matches!(write_atomic(&under_a_file, b"x"), Err(CoreError::Io { .. })));
/// # Ok::<(), CoreError>(())
/// ```
pub fn write_atomic(path: &Path, bytes: &[u8]) -> Result<()> {
    use std::io::Write as _;
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        fs::create_dir_all(dir).map_err(|e| CoreError::io(dir, e))?;
    }
    let mut name = path.file_name().unwrap_or_default().to_os_string();
    name.push(".tmp");
    let tmp = path.with_file_name(name);
    let written = fs::File::create(&tmp).and_then(|mut f| {
        f.write_all(bytes)?;
        f.sync_all()
    });
    if let Err(e) = written {
        // A full disk: free what was written, keep the old file.
        let _ = fs::remove_file(&tmp);
        return Err(CoreError::io(path, e));
    }
    fs::rename(&tmp, path).map_err(|e| CoreError::io(path, e))?;
    // The rename itself is made durable by syncing the folder (where the
    // platform allows opening one).
    if let Some(dir) = path.parent()
        && let Ok(d) = fs::File::open(if dir.as_os_str().is_empty() {
            Path::new(".")
        } else {
            dir
        })
    {
        let _ = d.sync_all();
    }
    Ok(())
}

/// What a run gives back, in the manner of argmin's
/// `OptimizationResult`: the trainer itself (so its accessors read the
/// answer out of the state, e.g. `out.trainer.solution(&out.state)` for
/// CEM) and the final state.
///
/// # Examples
///
/// ```
/// use caaps_core::{Executor, Termination};
/// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
/// # struct Count;
/// # impl Trainer for Count {
/// #     type Problem = ();
/// #     type State = usize;
/// #     type Error = CoreError;
/// #     fn name(&self) -> &'static str { "count" }
/// #     fn max_iters(&self) -> usize { 10 }
/// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
/// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
/// #         *n += 1;
/// #         Ok(Metrics::new().with("n", *n as f64))
/// #     }
/// # }
/// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
/// // iterations in its state, reports the count as `n`, and stops after 10.
/// let out = Executor::new(Count, 0).max_iters(4).run(&())?;
/// assert_eq!((out.state, out.iters), (4, 4));
/// assert_eq!(out.last_metrics.get("n"), Some(4.0));
/// assert_eq!(out.termination, Termination::MaxIters);
/// assert_eq!(out.trainer.name(), "count"); // the trainer comes back
/// assert_eq!(out.set_aside, None);
/// # Ok::<(), CoreError>(())
/// ```
pub struct RunOutput<T: Trainer> {
    /// The trainer, as the run left it.
    pub trainer: T,
    /// The final state.
    pub state: T::State,
    /// Iterations done in total (including those before a resume).
    pub iters: usize,
    /// Why the loop stopped.
    pub termination: Termination,
    /// The metrics of the last iteration (empty when the run resumed a
    /// finished checkpoint and took no iteration).
    pub last_metrics: Metrics,
    /// Where an unreadable checkpoint found at the start was moved (the
    /// run then started over), if that happened.
    pub set_aside: Option<PathBuf>,
}

impl<T: Trainer> std::fmt::Debug for RunOutput<T>
where
    T::State: std::fmt::Debug,
{
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("RunOutput")
            .field("trainer", &self.trainer.name())
            .field("state", &self.state)
            .field("iters", &self.iters)
            .field("termination", &self.termination)
            .field("last_metrics", &self.last_metrics)
            .field("set_aside", &self.set_aside)
            .finish()
    }
}

/// How a run shows its progress (see [`RunRecord`]).
///
/// # Examples
///
/// ```
/// use caaps_core::{Progress, RunRecord};
/// assert_eq!(Progress::default(), Progress::Quiet);
/// // Log lines every 10 iterations when runs share rayon's pool, else a bar.
/// let record = RunRecord::new("ppo [64,64]").progress(Progress::Auto { every: 10 });
/// assert_eq!(record.progress, Progress::Auto { every: 10 });
/// ```
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Progress {
    /// Nothing is shown.
    #[default]
    Quiet,
    /// A progress bar ([`ProgressObserver`]).
    Bar,
    /// A log line every `every` iterations ([`LogObserver`]).
    Log {
        /// Iterations between lines.
        every: usize,
    },
    /// A bar when rayon's pool has one thread, log lines every `every`
    /// iterations otherwise (bars of runs in parallel would overwrite one
    /// another). Decided when [`Executor::record`] is called.
    Auto {
        /// Iterations between lines.
        every: usize,
    },
}

/// The files a run keeps and how it shows progress: what every study stage
/// sets up for its trainers, in one value for [`Executor::record`].
///
/// ```
/// use caaps_core::{Progress, RunRecord};
/// let dir = std::path::Path::new("runs/x/selectors/w1");
/// let record = RunRecord::new("cem w=1")
///     .checkpoint(dir.join("checkpoint.json"), 1)
///     .metrics(dir.join("metrics.jsonl"))
///     .progress(Progress::Bar);
/// assert_eq!(record.checkpoint.as_ref().unwrap().1, 1);
/// ```
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct RunRecord {
    /// The progress display's label.
    pub label: String,
    /// The checkpoint file and how often (in iterations) it is written.
    pub checkpoint: Option<(PathBuf, usize)>,
    /// The metrics curve, as JSON lines ([`JsonlObserver`]).
    pub metrics: Option<PathBuf>,
    /// How progress is shown.
    pub progress: Progress,
}

impl RunRecord {
    /// Nothing kept, nothing shown, `label` for the display.
    pub fn new(label: &str) -> Self {
        RunRecord {
            label: label.to_string(),
            ..RunRecord::default()
        }
    }
    /// Keeps a checkpoint at `path`, written every `every` iterations.
    #[must_use]
    pub fn checkpoint(mut self, path: impl Into<PathBuf>, every: usize) -> Self {
        self.checkpoint = Some((path.into(), every));
        self
    }
    /// Writes the metrics curve to `path`.
    #[must_use]
    pub fn metrics(mut self, path: impl Into<PathBuf>) -> Self {
        self.metrics = Some(path.into());
        self
    }
    /// Shows progress as `progress` says.
    #[must_use]
    pub fn progress(mut self, progress: Progress) -> Self {
        self.progress = progress;
        self
    }
}

/// Runs a [`Trainer`]: the loop, its limit, observers and checkpoints.
///
/// # Examples
///
/// A run cut short resumes from its checkpoint:
///
/// ```
/// use caaps_core::{Executor, Termination};
/// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
/// # struct Count;
/// # impl Trainer for Count {
/// #     type Problem = ();
/// #     type State = usize;
/// #     type Error = CoreError;
/// #     fn name(&self) -> &'static str { "count" }
/// #     fn max_iters(&self) -> usize { 10 }
/// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
/// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
/// #         *n += 1;
/// #         Ok(Metrics::new().with("n", *n as f64))
/// #     }
/// # }
/// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
/// // iterations in its state, reports the count as `n`, and stops after 10.
/// let dir = tempfile::tempdir().unwrap();
/// let ck = dir.path().join("checkpoint.json");
/// let first = Executor::new(Count, 7).max_iters(4).checkpoint(&ck, 2).run(&())?;
/// assert_eq!((first.iters, first.state), (4, 4));
/// let rest = Executor::new(Count, 7).checkpoint(&ck, 2).run(&())?; // the same command
/// assert_eq!((rest.iters, rest.state, rest.termination), (10, 10, Termination::MaxIters));
/// // A run of another seed refuses the checkpoint.
/// let other = Executor::new(Count, 8).checkpoint(&ck, 2).run(&());
/// assert!(matches!(other, Err(CoreError::Checkpoint { .. })));
/// # Ok::<(), CoreError>(())
/// ```
pub struct Executor<T: Trainer> {
    trainer: T,
    seed: u64,
    max_iters: Option<usize>,
    checkpoint: Option<(PathBuf, usize)>,
    resume: bool,
    observers: Vec<Box<dyn Observer>>,
    stop: Arc<AtomicUsize>,
}

impl<T: Trainer> Executor<T> {
    /// An executor for `trainer` with run seed `seed`.
    pub fn new(trainer: T, seed: u64) -> Self {
        Executor {
            trainer,
            seed,
            max_iters: None,
            checkpoint: None,
            resume: true,
            observers: Vec::new(),
            stop: crate::stop::flag(),
        }
    }

    /// Overrides the trainer's own iteration budget.
    #[must_use]
    pub fn max_iters(mut self, n: usize) -> Self {
        self.max_iters = Some(n);
        self
    }

    /// Writes a checkpoint to `path` every `every` iterations and at the
    /// end; resumes from it if it exists (unless [`Executor::resume`] is
    /// turned off).
    #[must_use]
    pub fn checkpoint(mut self, path: impl Into<PathBuf>, every: usize) -> Self {
        self.checkpoint = Some((path.into(), every.max(1)));
        self
    }

    /// Whether to resume from an existing checkpoint (default true).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::Executor;
    /// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
    /// # struct Count;
    /// # impl Trainer for Count {
    /// #     type Problem = ();
    /// #     type State = usize;
    /// #     type Error = CoreError;
    /// #     fn name(&self) -> &'static str { "count" }
    /// #     fn max_iters(&self) -> usize { 10 }
    /// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
    /// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
    /// #         *n += 1;
    /// #         Ok(Metrics::new().with("n", *n as f64))
    /// #     }
    /// # }
    /// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
    /// // iterations in its state, reports the count as `n`, and stops after 10.
    /// let dir = tempfile::tempdir().unwrap();
    /// let ck = dir.path().join("checkpoint.json");
    /// Executor::new(Count, 0).max_iters(3).checkpoint(&ck, 1).run(&())?;
    /// let resumed = Executor::new(Count, 0).max_iters(3).checkpoint(&ck, 1).run(&())?;
    /// assert!(resumed.last_metrics.0.is_empty()); // finished already: no iteration
    /// let fresh = Executor::new(Count, 0).max_iters(3).checkpoint(&ck, 1).resume(false).run(&())?;
    /// assert_eq!(fresh.last_metrics.get("n"), Some(3.0)); // all three again
    /// # Ok::<(), CoreError>(())
    /// ```
    #[must_use]
    pub fn resume(mut self, yes: bool) -> Self {
        self.resume = yes;
        self
    }

    /// Watches `flag` instead of the process-wide [`crate::stop::flag`]:
    /// when it is set (to a signal number), the run writes its checkpoint
    /// before the next iteration and returns [`CoreError::Interrupted`].
    ///
    /// # Examples
    ///
    /// ```
    /// use std::sync::{Arc, atomic::AtomicUsize};
    /// use caaps_core::{Executor, trainer::read_checkpoint};
    /// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
    /// # struct Count;
    /// # impl Trainer for Count {
    /// #     type Problem = ();
    /// #     type State = usize;
    /// #     type Error = CoreError;
    /// #     fn name(&self) -> &'static str { "count" }
    /// #     fn max_iters(&self) -> usize { 10 }
    /// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
    /// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
    /// #         *n += 1;
    /// #         Ok(Metrics::new().with("n", *n as f64))
    /// #     }
    /// # }
    /// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
    /// // iterations in its state, reports the count as `n`, and stops after 10.
    /// let dir = tempfile::tempdir().unwrap();
    /// let ck = dir.path().join("checkpoint.json");
    /// let flag = Arc::new(AtomicUsize::new(2)); // as if SIGINT had arrived
    /// let e = Executor::new(Count, 0).checkpoint(&ck, 100).stop_flag(flag).run(&()).unwrap_err();
    /// assert!(matches!(&e, CoreError::Interrupted { signal: 2, checkpoint: Some(_), .. }), "{e}");
    /// assert_eq!(read_checkpoint::<usize>(&ck)?, (0, 0)); // written on the way out
    /// # Ok::<(), CoreError>(())
    /// ```
    #[must_use]
    pub fn stop_flag(mut self, flag: Arc<AtomicUsize>) -> Self {
        self.stop = flag;
        self
    }

    /// Adds an observer.
    #[must_use]
    pub fn observe(mut self, o: impl Observer + 'static) -> Self {
        self.observers.push(Box::new(o));
        self
    }

    /// Keeps the files and shows the progress `record` names: the
    /// checkpoint (resumed from when it exists), the metrics curve, and a
    /// progress bar or log lines.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Executor, Progress, RunRecord};
    /// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
    /// # struct Count;
    /// # impl Trainer for Count {
    /// #     type Problem = ();
    /// #     type State = usize;
    /// #     type Error = CoreError;
    /// #     fn name(&self) -> &'static str { "count" }
    /// #     fn max_iters(&self) -> usize { 10 }
    /// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
    /// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
    /// #         *n += 1;
    /// #         Ok(Metrics::new().with("n", *n as f64))
    /// #     }
    /// # }
    /// // `Count` (its code hidden here; see `Trainer` for one in full) counts its
    /// // iterations in its state, reports the count as `n`, and stops after 10.
    /// let dir = tempfile::tempdir().unwrap();
    /// let record = RunRecord::new("count")
    ///     .checkpoint(dir.path().join("checkpoint.json"), 5)
    ///     .metrics(dir.path().join("metrics.jsonl"))
    ///     .progress(Progress::Quiet);
    /// Executor::new(Count, 0).record(record).run(&())?;
    /// let curve = std::fs::read_to_string(dir.path().join("metrics.jsonl")).unwrap();
    /// assert_eq!(curve.lines().count(), 10);
    /// assert!(dir.path().join("checkpoint.json").exists());
    /// # Ok::<(), CoreError>(())
    /// ```
    #[must_use]
    pub fn record(mut self, record: RunRecord) -> Self {
        if let Some((path, every)) = record.checkpoint {
            self = self.checkpoint(path, every);
        }
        if let Some(path) = record.metrics {
            self = self.observe(JsonlObserver::new(path));
        }
        let progress = match record.progress {
            Progress::Auto { .. } if rayon::current_num_threads() == 1 => Progress::Bar,
            Progress::Auto { every } => Progress::Log { every },
            p => p,
        };
        match progress {
            // `Auto` was resolved above.
            Progress::Quiet | Progress::Auto { .. } => self,
            Progress::Bar => self.observe(ProgressObserver::new(&record.label)),
            Progress::Log { every } => self.observe(LogObserver::new(&record.label, every)),
        }
    }

    /// The trainer (for example to read its configuration back).
    pub fn trainer(&self) -> &T {
        &self.trainer
    }

    /// Runs to the end (or to the trainer's termination) and returns the
    /// trainer with its final state.
    ///
    /// # Errors
    ///
    /// The trainer's own errors, unchanged; and, as core errors inside
    /// it: a checkpoint of another trainer, configuration or seed
    /// ([`CoreError::Checkpoint`]), a failing observer or file, a stop
    /// request ([`CoreError::Interrupted`], after writing the checkpoint)
    /// and a non-finite metric ([`CoreError::Diverged`], naming the last
    /// good checkpoint, which is kept).
    ///
    /// # Examples
    ///
    /// [`Executor`] shows a run resumed; here one diverges:
    ///
    /// ```
    /// use caaps_core::{Executor, trainer::read_checkpoint};
    /// # use caaps_core::{CoreError, Metrics, Rng, Trainer};
    /// # struct Blowup;
    /// # impl Trainer for Blowup {
    /// #     type Problem = ();
    /// #     type State = usize;
    /// #     type Error = CoreError;
    /// #     fn name(&self) -> &'static str { "blowup" }
    /// #     fn max_iters(&self) -> usize { 10 }
    /// #     fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, CoreError> { Ok(0) }
    /// #     fn next_iter(&mut self, _: &(), n: &mut usize, _: &mut Rng) -> Result<Metrics, CoreError> {
    /// #         *n += 1;
    /// #         Ok(Metrics::new().with("loss", if *n == 4 { f64::NAN } else { 1.0 }))
    /// #     }
    /// # }
    /// // `Blowup` (its code hidden here) counts its iterations in its state
    /// // and reports `loss = NaN` at the fourth (index 3).
    /// let dir = tempfile::tempdir().unwrap();
    /// let ck = dir.path().join("checkpoint.json");
    /// let e = Executor::new(Blowup, 0).checkpoint(&ck, 1).run(&()).unwrap_err();
    /// assert!(matches!(&e, CoreError::Diverged { iter: 3, metric, .. } if metric == "loss"), "{e}");
    /// // The bad iteration was not saved: the checkpoint after three stays.
    /// assert_eq!(read_checkpoint::<usize>(&ck)?, (3, 3));
    /// # Ok::<(), CoreError>(())
    /// ```
    pub fn run(mut self, problem: &T::Problem) -> Result<RunOutput<T>, T::Error> {
        let max_iters = self.max_iters.unwrap_or_else(|| self.trainer.max_iters());
        let name = self.trainer.name();
        let settings = self.trainer.settings();
        let mut start = 0;
        let mut state = None;
        let mut set_aside = None;
        let mut found = None;
        if let Some((path, _)) = &self.checkpoint
            && self.resume
            && path.exists()
        {
            match load_or_set_aside::<T::State>(path)? {
                Loaded::File(f) => found = Some((path.clone(), f)),
                Loaded::SetAside(to, reason) => {
                    for o in &mut self.observers {
                        o.set_aside(path, &to, &reason)?;
                    }
                    set_aside = Some(to);
                }
            }
        }
        if let Some((path, f)) = found {
            let bad = |reason: String| CoreError::Checkpoint {
                path: path.display().to_string(),
                reason,
            };
            if f.trainer != name {
                return Err(bad(format!(
                    "written by trainer {:?}, this run is {:?}",
                    f.trainer, name
                ))
                .into());
            }
            if f.format == FORMAT_1 {
                return Err(bad(format!(
                    "written by an older caaps (format {FORMAT_1}, whose settings are an opaque \
                     fingerprint that cannot be compared); delete it to start this trainer over"
                ))
                .into());
            }
            let differ =
                crate::trained_with::diff(&f.settings, &settings, &serde_json::Value::Null);
            if !differ.is_empty() {
                return Err(bad(format!(
                    "written with other settings ({}); delete it to start this trainer over",
                    crate::trained_with::join(&differ)
                ))
                .into());
            }
            if f.seed != self.seed {
                return Err(bad(format!(
                    "written with seed {}, this run has seed {}",
                    f.seed, self.seed
                ))
                .into());
            }
            start = f.next_iter;
            state = Some(f.state);
        }
        let mut state = match state {
            Some(s) => s,
            None => {
                let mut r = rng(derive_seed(self.seed, STREAM_INIT, 0));
                self.trainer.init(problem, &mut r)?
            }
        };
        for o in &mut self.observers {
            o.start(name, start, max_iters)?;
        }
        let mut iter = start;
        let mut last = Metrics::new();
        let mut termination = Termination::MaxIters;
        if let Some(t) = self.trainer.terminate(&state) {
            termination = t;
        } else {
            while iter < max_iters {
                if let Some(signal) = crate::stop::requested_on(&self.stop) {
                    let checkpoint = match &self.checkpoint {
                        Some((path, _)) => {
                            self.save(path, iter, &state, &settings)?;
                            Some(path.display().to_string())
                        }
                        None => None,
                    };
                    return Err(CoreError::Interrupted {
                        signal,
                        during: format!("{name} iteration {iter}"),
                        checkpoint,
                    }
                    .into());
                }
                let mut r = rng(derive_seed(self.seed, STREAM_ITER, iter as u64));
                last = match self.trainer.next_iter(problem, &mut state, &mut r) {
                    Ok(m) => m,
                    Err(mut e) => {
                        // A trainer's own divergence check: name the
                        // checkpoint that stays.
                        if let Some(CoreError::Diverged { checkpoint, .. }) = e.as_core_mut()
                            && checkpoint.is_none()
                        {
                            *checkpoint = self.kept_checkpoint();
                        }
                        return Err(e);
                    }
                };
                for o in &mut self.observers {
                    o.iteration(iter, &last)?;
                }
                if let Some((metric, value)) = last
                    .0
                    .iter()
                    .find(|(n, v)| !v.is_finite() && !self.trainer.metric_may_be_undefined(n))
                {
                    // This iteration's state is not saved: the last good
                    // checkpoint stays.
                    return Err(CoreError::Diverged {
                        trainer: name.to_string(),
                        iter,
                        metric: metric.clone(),
                        value: *value,
                        checkpoint: self.kept_checkpoint(),
                    }
                    .into());
                }
                iter += 1;
                if let Some((path, every)) = &self.checkpoint
                    && (iter % every == 0 || iter == max_iters)
                {
                    self.save(path, iter, &state, &settings)?;
                }
                if let Some(t) = self.trainer.terminate(&state) {
                    termination = t;
                    break;
                }
            }
        }
        if let Some((path, _)) = &self.checkpoint {
            self.save(path, iter, &state, &settings)?;
        }
        for o in &mut self.observers {
            o.finish(&termination)?;
        }
        Ok(RunOutput {
            trainer: self.trainer,
            state,
            iters: iter,
            termination,
            last_metrics: last,
            set_aside,
        })
    }

    /// The checkpoint file on disk, if the run keeps one.
    fn kept_checkpoint(&self) -> Option<String> {
        self.checkpoint
            .as_ref()
            .filter(|(p, _)| p.exists())
            .map(|(p, _)| p.display().to_string())
    }

    fn save(
        &self,
        path: &Path,
        next_iter: usize,
        state: &T::State,
        settings: &serde_json::Value,
    ) -> Result<()> {
        write_json_atomic(
            path,
            &CheckpointFile {
                format: FORMAT.into(),
                trainer: self.trainer.name().into(),
                fingerprint: None,
                settings: settings.clone(),
                seed: self.seed,
                next_iter,
                state,
            },
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::RngExt;

    /// A random walk that keeps its position: resume must reproduce it.
    struct Walk;
    impl Trainer for Walk {
        type Problem = ();
        type State = Vec<f64>;
        type Error = CoreError;
        fn name(&self) -> &'static str {
            "walk"
        }
        fn max_iters(&self) -> usize {
            10
        }
        fn init(&mut self, _: &(), rng: &mut Rng) -> Result<Vec<f64>> {
            Ok(vec![rng.random::<f64>()])
        }
        fn next_iter(&mut self, _: &(), s: &mut Vec<f64>, rng: &mut Rng) -> Result<Metrics> {
            let x = s.last().copied().unwrap_or(0.0) + rng.random::<f64>() - 0.5;
            s.push(x);
            Ok(Metrics::new().with("x", x))
        }
    }

    /// A walk whose iteration `at` reports a NaN loss.
    struct Blowup {
        at: usize,
    }
    impl Trainer for Blowup {
        type Problem = ();
        type State = Vec<f64>;
        type Error = CoreError;
        fn name(&self) -> &'static str {
            "blowup"
        }
        fn max_iters(&self) -> usize {
            10
        }
        fn init(&mut self, _: &(), _: &mut Rng) -> Result<Vec<f64>> {
            Ok(Vec::new())
        }
        fn next_iter(&mut self, _: &(), s: &mut Vec<f64>, _: &mut Rng) -> Result<Metrics> {
            s.push(s.len() as f64);
            let loss = if s.len() == self.at + 1 {
                f64::NAN
            } else {
                1.0
            };
            Ok(Metrics::new()
                .with("undefined", f64::NAN)
                .with("loss", loss))
        }
        fn metric_may_be_undefined(&self, name: &str) -> bool {
            name == "undefined"
        }
    }

    #[test]
    fn a_diverging_run_names_the_iteration_and_keeps_the_last_good_checkpoint() {
        let dir = tempfile::tempdir().unwrap();
        let ck = dir.path().join("ck.json");
        let e = Executor::new(Blowup { at: 5 }, 1)
            .checkpoint(&ck, 2)
            .run(&())
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, CoreError::Diverged { iter: 5, ref metric, .. } if metric == "loss"),
            "{msg}"
        );
        assert!(
            msg.contains("iteration 5") && msg.contains("loss = NaN"),
            "{msg}"
        );
        assert!(msg.contains("ck.json"), "{msg}");
        // The checkpoint of iterations 0..4 stays: the bad state was not saved.
        let (next, state): (usize, Vec<f64>) = read_checkpoint(&ck).unwrap();
        assert_eq!(next, 4);
        assert_eq!(state, vec![0.0, 1.0, 2.0, 3.0]);
    }

    #[test]
    fn a_stop_request_writes_the_checkpoint_and_resumes_exactly() {
        let dir = tempfile::tempdir().unwrap();
        let ck = dir.path().join("ck.json");
        let full = Executor::new(Walk, 3).run(&()).unwrap().state;
        let flag = Arc::new(AtomicUsize::new(0));
        // An observer that raises the flag after iteration 5, as a signal
        // arriving mid-run would.
        struct Raise(Arc<AtomicUsize>);
        impl Observer for Raise {
            fn iteration(&mut self, iter: usize, _: &Metrics) -> Result<()> {
                if iter == 5 {
                    self.0.store(2, std::sync::atomic::Ordering::SeqCst);
                }
                Ok(())
            }
        }
        let e = Executor::new(Walk, 3)
            .checkpoint(&ck, 100)
            .stop_flag(Arc::clone(&flag))
            .observe(Raise(Arc::clone(&flag)))
            .run(&())
            .unwrap_err();
        let msg = e.to_string();
        assert!(
            matches!(e, CoreError::Interrupted { signal: 2, .. }),
            "{msg}"
        );
        assert!(
            msg.contains("SIGINT") && msg.contains("walk iteration 6"),
            "{msg}"
        );
        let (next, _): (usize, Vec<f64>) = read_checkpoint(&ck).unwrap();
        assert_eq!(next, 6);
        let rest = Executor::new(Walk, 3)
            .checkpoint(&ck, 100)
            .stop_flag(Arc::new(AtomicUsize::new(0)))
            .run(&())
            .unwrap();
        assert_eq!(rest.state, full);
    }

    #[test]
    fn a_torn_checkpoint_is_set_aside_and_the_run_starts_over() {
        let dir = tempfile::tempdir().unwrap();
        let ck = dir.path().join("ck.json");
        let full = Executor::new(Walk, 9).run(&()).unwrap().state;
        Executor::new(Walk, 9)
            .max_iters(4)
            .checkpoint(&ck, 1)
            .run(&())
            .unwrap();
        let text = fs::read(&ck).unwrap();
        fs::write(&ck, &text[..text.len() / 2]).unwrap();
        let out = Executor::new(Walk, 9).checkpoint(&ck, 1).run(&()).unwrap();
        assert_eq!(out.state, full);
        assert_eq!(out.set_aside, Some(dir.path().join("ck.json.corrupt")));
        assert_eq!(
            fs::read(dir.path().join("ck.json.corrupt")).unwrap(),
            &text[..text.len() / 2]
        );
    }

    #[test]
    fn resume_gives_the_uninterrupted_result() {
        let dir = tempfile::tempdir().unwrap();
        let full = Executor::new(Walk, 7).run(&()).unwrap().state;
        let ck = dir.path().join("ck.json");
        let jl = dir.path().join("m.jsonl");
        let half = Executor::new(Walk, 7)
            .max_iters(4)
            .checkpoint(&ck, 2)
            .observe(JsonlObserver::new(&jl))
            .run(&())
            .unwrap();
        assert_eq!(half.iters, 4);
        let rest = Executor::new(Walk, 7)
            .checkpoint(&ck, 2)
            .observe(JsonlObserver::new(&jl))
            .run(&())
            .unwrap();
        assert_eq!(rest.iters, 10);
        assert_eq!(rest.state, full);
        let lines = fs::read_to_string(&jl).unwrap();
        assert_eq!(lines.lines().count(), 10);
        // another seed refuses the checkpoint
        assert!(Executor::new(Walk, 8).checkpoint(&ck, 2).run(&()).is_err());
        // a checkpoint of another format is a clear error
        fs::write(&ck, "{\"format\":\"caaps-checkpoint-9\",\"trainer\":\"walk\",\"fingerprint\":\"\",\"seed\":7,\"next_iter\":1,\"state\":[0.5]}").unwrap();
        let e = Executor::new(Walk, 7)
            .checkpoint(&ck, 2)
            .run(&())
            .unwrap_err();
        assert!(e.to_string().contains("unknown format"), "{e}");
    }

    /// A walk with settings: its step scale and a nested option.
    struct Scaled {
        step: f64,
        clip: Option<f64>,
    }
    impl Trainer for Scaled {
        type Problem = ();
        type State = Vec<f64>;
        type Error = CoreError;
        fn name(&self) -> &'static str {
            "scaled"
        }
        fn settings(&self) -> serde_json::Value {
            serde_json::json!({"step": self.step, "bounds": {"clip": self.clip}})
        }
        fn max_iters(&self) -> usize {
            4
        }
        fn init(&mut self, _: &(), _: &mut Rng) -> Result<Vec<f64>> {
            Ok(Vec::new())
        }
        fn next_iter(&mut self, _: &(), s: &mut Vec<f64>, _: &mut Rng) -> Result<Metrics> {
            s.push(self.step * s.len() as f64);
            Ok(Metrics::new())
        }
    }

    #[test]
    fn a_checkpoint_of_other_settings_is_refused_naming_the_fields() {
        let dir = tempfile::tempdir().unwrap();
        let ck = dir.path().join("ck.json");
        let run = |step, clip| {
            Executor::new(Scaled { step, clip }, 1)
                .max_iters(2)
                .checkpoint(&ck, 1)
                .run(&())
        };
        run(1.0, Some(0.5)).unwrap();
        // The same settings resume.
        assert_eq!(run(1.0, Some(0.5)).unwrap().iters, 2);
        let e = run(2.0, None).unwrap_err();
        let msg = e.to_string();
        assert!(matches!(e, CoreError::Checkpoint { .. }), "{msg}");
        assert!(
            msg.contains("bounds.clip: 0.5 -> null") && msg.contains("step: 1.0 -> 2.0"),
            "{msg}"
        );
        // A checkpoint of the previous format (a string fingerprint) is
        // refused, saying why, and left where it is.
        let text = fs::read_to_string(&ck).unwrap();
        let v1 = text
            .replace("caaps-checkpoint-2", "caaps-checkpoint-1")
            .replace("\"settings\":", "\"fingerprint\":\"{}\",\"old_settings\":");
        fs::write(&ck, &v1).unwrap();
        let msg = run(1.0, Some(0.5)).unwrap_err().to_string();
        assert!(
            msg.contains("caaps-checkpoint-1") && msg.contains("delete it"),
            "{msg}"
        );
        assert_eq!(fs::read_to_string(&ck).unwrap(), v1);
        assert_eq!(
            read_checkpoint::<Vec<f64>>(&ck).unwrap(),
            (2, vec![0.0, 1.0])
        );
    }

    /// A trainer crate's own error type.
    #[derive(Debug, thiserror::Error)]
    enum EdgeError {
        #[error("walked off the edge at {0}")]
        Off(usize),
        #[error(transparent)]
        Core(#[from] CoreError),
    }
    impl TrainerError for EdgeError {
        fn as_core_mut(&mut self) -> Option<&mut CoreError> {
            match self {
                EdgeError::Core(c) => Some(c),
                EdgeError::Off(_) => None,
            }
        }
    }

    /// Fails with its own error at iteration `off`, or reports a NaN at
    /// iteration `nan`.
    struct Edge {
        off: usize,
        nan: usize,
    }
    impl Trainer for Edge {
        type Problem = ();
        type State = usize;
        type Error = EdgeError;
        fn name(&self) -> &'static str {
            "edge"
        }
        fn max_iters(&self) -> usize {
            10
        }
        fn init(&mut self, _: &(), _: &mut Rng) -> Result<usize, EdgeError> {
            Ok(0)
        }
        fn next_iter(&mut self, _: &(), s: &mut usize, _: &mut Rng) -> Result<Metrics, EdgeError> {
            if *s == self.off {
                return Err(EdgeError::Off(*s));
            }
            *s += 1;
            let v = if *s == self.nan + 1 { f64::NAN } else { 1.0 };
            Ok(Metrics::new().with("v", v))
        }
        fn terminate(&self, s: &usize) -> Option<Termination> {
            (*s == 7).then(|| Termination::Converged {
                reason: "seven".into(),
            })
        }
    }

    #[test]
    fn a_trainers_own_error_comes_back_unchanged() {
        let e = Executor::new(Edge { off: 3, nan: 99 }, 0)
            .run(&())
            .unwrap_err();
        assert!(matches!(e, EdgeError::Off(3)), "{e}");
        // The executor's own checks arrive inside it, typed.
        let dir = tempfile::tempdir().unwrap();
        let ck = dir.path().join("ck.json");
        let e = Executor::new(Edge { off: 99, nan: 4 }, 0)
            .checkpoint(&ck, 1)
            .run(&())
            .unwrap_err();
        assert!(
            matches!(&e, EdgeError::Core(CoreError::Diverged { iter: 4, checkpoint: Some(c), .. }) if c.ends_with("ck.json")),
            "{e}"
        );
    }

    #[test]
    fn the_output_carries_the_trainer_and_why_it_stopped() {
        let out = Executor::new(Edge { off: 99, nan: 99 }, 0)
            .run(&())
            .unwrap();
        assert_eq!(out.state, 7);
        assert_eq!(out.iters, 7);
        assert_eq!(
            out.termination,
            Termination::Converged {
                reason: "seven".into()
            }
        );
        assert_eq!(out.trainer.off, 99);
        let out = Executor::new(Walk, 1).run(&()).unwrap();
        assert_eq!(out.termination, Termination::MaxIters);
        assert_eq!(out.termination.to_string(), "reached the iteration budget");
    }

    #[test]
    fn a_run_record_keeps_the_checkpoint_and_the_curve_it_names() {
        let dir = tempfile::tempdir().unwrap();
        let record = RunRecord::new("walk")
            .checkpoint(dir.path().join("ck.json"), 3)
            .metrics(dir.path().join("m.jsonl"))
            .progress(Progress::Log { every: 100 });
        let full = Executor::new(Walk, 5).run(&()).unwrap().state;
        let half = Executor::new(Walk, 5)
            .max_iters(4)
            .record(record.clone())
            .run(&())
            .unwrap();
        assert_eq!(half.iters, 4);
        let (next, _): (usize, Vec<f64>) = read_checkpoint(&dir.path().join("ck.json")).unwrap();
        assert_eq!(next, 4);
        let rest = Executor::new(Walk, 5).record(record).run(&()).unwrap();
        assert_eq!(rest.state, full);
        let lines = fs::read_to_string(dir.path().join("m.jsonl")).unwrap();
        assert_eq!(lines.lines().count(), 10);
    }
}
