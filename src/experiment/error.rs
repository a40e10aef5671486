//! The error type of the experiment pipeline.
//!
//! Every function of [`caaps::experiment`](super) returns an
//! [`ExperimentError`]. The errors of the other crates travel inside it
//! unchanged (their message and their cause), and the pipeline adds what
//! it was doing as an outer layer with the inner error as its
//! [`source`](std::error::Error::source): the stage and training seed
//! ([`ExperimentError::Stage`]), the file being read or written, the config
//! key being checked. Printed with its chain of causes (as `anyhow` does:
//! `{:#}` or `{:?}` of an `anyhow::Error` made from it) it reads
//!
//! ```text
//! stage 1 (policies) of pendulum seed 0: ppo diverged at iteration 0: ...
//! ```

use std::path::PathBuf;

use caaps_cascade::CascadeError;
use caaps_cem::CemError;
use caaps_core::{ConfigError, CoreError};
use caaps_obks::ObksError;
use caaps_pg::PgError;
use thiserror::Error;

use super::study::Stage;

/// Everything that can go wrong in a study.
#[derive(Debug, Error)]
#[non_exhaustive]
pub enum ExperimentError {
    /// From caaps-core (environments, model files, rollouts, the trainer
    /// loop, a requested stop: [`ExperimentError::interrupted`]).
    #[error(transparent)]
    Core(#[from] CoreError),
    /// From the CEM trainer.
    #[error(transparent)]
    Cem(#[from] CemError),
    /// From the policy-gradient crate (PPO, REINFORCE, the hybrid, DAgger).
    #[error(transparent)]
    Pg(#[from] PgError),
    /// From the cascade and budget-conditioned selectors.
    #[error(transparent)]
    Cascade(#[from] CascadeError),
    /// From the rover study.
    #[error(transparent)]
    Obks(#[from] ObksError),
    /// A file or folder operation failed: `action` is what was done to
    /// `path` (`creating`, `reading`, `removing`, `listing`, `writing`).
    #[error("{action} {}", .path.display())]
    Io {
        /// What was being done.
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// A step on a file of the study folder failed: `action` is what was
    /// done to `path` (`loading candidate`, `writing`, ...), the cause is
    /// the inner error.
    #[error("{action} {}", .path.display())]
    File {
        /// What was being done.
        action: &'static str,
        /// The file (as the message names it).
        path: PathBuf,
        /// Why it failed.
        #[source]
        source: Box<ExperimentError>,
    },
    /// A trained selector the evaluation needs is missing or unreadable:
    /// stage 2 has not run.
    #[error("{action} {} (run train-selector first)", .path.display())]
    NotTrained {
        /// What was being done (`loading`, `loading the cascade in`).
        action: &'static str,
        /// The file or folder.
        path: PathBuf,
        /// Why it could not be read.
        #[source]
        source: Box<ExperimentError>,
    },
    /// The evaluation the report needs is missing or unreadable: stage 3
    /// has not run.
    #[error("reading {} (run evaluate first)", .path.display())]
    NotEvaluated {
        /// `evaluation.json`.
        path: PathBuf,
        /// Why it could not be read.
        #[source]
        source: std::io::Error,
    },
    /// A JSON file of the study folder does not parse.
    #[error("parsing {}", .path.display())]
    Parse {
        /// The file.
        path: PathBuf,
        /// The parser's error.
        #[source]
        source: serde_json::Error,
    },
    /// A JSON value could not be written (an unrepresentable value).
    #[error(transparent)]
    Json(#[from] serde_json::Error),
    /// The config could not be serialised (to `config.toml`, or to check
    /// its sizes).
    #[error("serialising the config")]
    Serialise {
        /// The serialiser's error.
        #[source]
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// A config that is not valid TOML for
    /// [`ExperimentConfig`](super::ExperimentConfig) (syntax, a misspelt
    /// key, a wrong type); the message names the key and line.
    #[error("{origin}: {error}")]
    Toml {
        /// The file the text came from.
        origin: String,
        /// The parser's error.
        error: toml::de::Error,
    },
    /// A config whose values are refused; the cause names the key.
    #[error("{origin}: invalid configuration")]
    InvalidConfig {
        /// The file the config came from.
        origin: String,
        /// What is wrong.
        #[source]
        source: Box<ExperimentError>,
    },
    /// A value (or a combination of values) of the config that cannot be
    /// used: the shared config error, naming the key as it is spelt in
    /// the file.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A config section rejected by the crate that reads it: `key` is the
    /// section, the cause the crate's error.
    #[error("`{key}`")]
    Key {
        /// The config key (`env`, `policies.trainer`, `trainer`, ...).
        key: &'static str,
        /// The rejection.
        #[source]
        source: Box<ExperimentError>,
    },
    /// The networks and buffers of a config would take more memory than
    /// [`MEMORY_LIMIT`](super::config::MEMORY_LIMIT), by the estimate made
    /// before anything is allocated.
    #[error(
        "`{key}`: {what} needs about {:.1} GiB, above the limit of {:.0} GiB",
        gib(*.bytes),
        gib(*.limit)
    )]
    Memory {
        /// The config key that asks for it.
        key: &'static str,
        /// What takes the memory.
        what: String,
        /// The estimated bytes.
        bytes: f64,
        /// The limit in bytes.
        limit: f64,
    },
    /// A given model file trained on another environment than the study's.
    #[error("{}: trained on {trained}, but the study's env is {env}", .path.display())]
    WrongEnv {
        /// The model file.
        path: PathBuf,
        /// The environment it was trained on.
        trained: String,
        /// The study's environment.
        env: String,
    },
    /// A model zoo set that cannot be used: its manifest does not load, a
    /// file is not what the manifest says (its sha256), or the set was made
    /// for another environment or training seed ([`super::zoo`]).
    #[error("zoo set {}: {}{message}", .set.display(), .file.as_ref().map(|f| format!("{}: ", f.display())).unwrap_or_default())]
    Zoo {
        /// The set's folder.
        set: PathBuf,
        /// The file concerned, inside the set's folder (none: the set).
        file: Option<PathBuf>,
        /// What is wrong.
        message: String,
    },
    /// A trained selector that would be reused was trained with other
    /// settings than the config's.
    #[error(
        "{} was trained with other settings than the config's (differing: {}); \
         redo the stage (--force) to retrain, or write to another folder (--out)",
        .path.display(),
        caaps_core::trained_with::join(.differing)
    )]
    StaleSelector {
        /// The selector file.
        path: PathBuf,
        /// The fields that differ, each with its value on file and in the
        /// config (paths into the seed and the `cost`, `selector`,
        /// `trainer`, `objective` sections: `selector.hidden`).
        differing: Vec<caaps_core::FieldDiff>,
    },
    /// A student model file whose name does not end in `.safetensors`.
    #[error("a student file name ends in .safetensors")]
    StudentFileName {
        /// The file.
        path: PathBuf,
    },
    /// A plot could not be drawn.
    #[error("{}: {message}", .path.display())]
    Plot {
        /// The plot file.
        path: PathBuf,
        /// The drawing backend's message.
        message: String,
    },
    /// Writing the text of a report failed.
    #[error(transparent)]
    Fmt(#[from] std::fmt::Error),
    /// The across-seed report was asked for without any seed's
    /// evaluation.
    #[error("no training seed evaluated")]
    NoSeedEvaluated,
    /// The per-seed evaluations of a multi-seed study do not line up.
    #[error(
        "the per-seed evaluations differ in their single policies or meta-policies; rerun `caaps evaluate`"
    )]
    SeedsDiffer,
    /// The study folder is held by another live run.
    #[error(
        "{} is in use by another run (pid {pid}, {}); wait for it to end, or remove the lock file if that process is not a caaps run",
        .dir.display(),
        .lock.display()
    )]
    InUse {
        /// The study folder.
        dir: PathBuf,
        /// The lock file.
        lock: PathBuf,
        /// The process holding it.
        pid: u32,
    },
    /// The folder lock changed hands too often to be taken.
    #[error("{}: could not take the lock (contended)", .lock.display())]
    LockContended {
        /// The lock file.
        lock: PathBuf,
    },
    /// A stage was run on a study that was not opened
    /// ([`Study::open`](super::Study::open)).
    #[error(
        "the study in {} is not open: call Study::open before running a stage",
        .dir.display()
    )]
    NotOpen {
        /// The study folder.
        dir: PathBuf,
    },
    /// A stage of one training seed failed; the cause says how.
    #[error("stage {stage} of {study} seed {seed}")]
    Stage {
        /// The stage.
        stage: Stage,
        /// The study's name.
        study: String,
        /// The training seed.
        seed: u64,
        /// What went wrong.
        #[source]
        source: Box<ExperimentError>,
    },
}

fn gib(bytes: f64) -> f64 {
    bytes / (1024.0 * 1024.0 * 1024.0)
}

impl ExperimentError {
    /// An [`ExperimentError::Io`].
    pub fn io(action: &'static str, path: impl Into<PathBuf>, source: std::io::Error) -> Self {
        ExperimentError::Io {
            action,
            path: path.into(),
            source,
        }
    }

    /// `self` as the cause of an [`ExperimentError::File`].
    pub fn on_file(self, action: &'static str, path: impl Into<PathBuf>) -> Self {
        ExperimentError::File {
            action,
            path: path.into(),
            source: Box::new(self),
        }
    }

    /// `self` as the cause of an [`ExperimentError::Key`].
    pub fn at_key(self, key: &'static str) -> Self {
        ExperimentError::Key {
            key,
            source: Box::new(self),
        }
    }

    /// The caaps-core error at the bottom of the chain, if there is one
    /// (through the pipeline's own layers and the other crates' wrappers).
    pub fn core(&self) -> Option<&CoreError> {
        use ExperimentError as E;
        match self {
            E::Core(c) => Some(c),
            E::Cem(CemError::Core(c)) => Some(c),
            E::Pg(PgError::Core(c)) => Some(c),
            E::Cascade(c) => cascade_core(c),
            E::Obks(ObksError::Core(c)) => Some(c),
            E::Obks(ObksError::Cem(CemError::Core(c))) => Some(c),
            E::File { source, .. }
            | E::NotTrained { source, .. }
            | E::InvalidConfig { source, .. }
            | E::Key { source, .. }
            | E::Stage { source, .. } => source.core(),
            _ => None,
        }
    }

    /// The signal number if the run stopped because a stop was requested
    /// ([`CoreError::Interrupted`], Ctrl-C or SIGTERM: the trainer in
    /// progress wrote its checkpoint, and the same command resumes).
    pub fn interrupted(&self) -> Option<usize> {
        match self.core() {
            Some(CoreError::Interrupted { signal, .. }) => Some(*signal),
            _ => None,
        }
    }
}

fn cascade_core(e: &CascadeError) -> Option<&CoreError> {
    match e {
        CascadeError::Core(c) => Some(c),
        CascadeError::Cem(CemError::Core(c)) => Some(c),
        CascadeError::Pg(PgError::Core(c)) => Some(c),
        _ => None,
    }
}

/// Result with [`ExperimentError`].
pub type Result<T, E = ExperimentError> = std::result::Result<T, E>;

#[cfg(test)]
mod tests {
    use super::*;

    /// The message with its causes, as `anyhow`'s `{:#}` prints it.
    fn chain(e: &dyn std::error::Error) -> String {
        let mut s = e.to_string();
        let mut c = e.source();
        while let Some(e) = c {
            s.push_str(": ");
            s.push_str(&e.to_string());
            c = e.source();
        }
        s
    }

    #[test]
    fn a_stage_error_reads_as_the_context_chain_did() {
        let inner = ExperimentError::from(CoreError::Diverged {
            trainer: "ppo".into(),
            iter: 0,
            metric: "loss".into(),
            value: f64::NAN,
            checkpoint: None,
        });
        let e = ExperimentError::Stage {
            stage: Stage::Policies,
            study: "tiny".into(),
            seed: 3,
            source: Box::new(inner.on_file("loading candidate", "p.safetensors")),
        };
        assert_eq!(
            chain(&e),
            "stage 1 (policies) of tiny seed 3: loading candidate p.safetensors: \
             ppo diverged at iteration 0: loss = NaN"
        );
        assert_eq!(e.interrupted(), None);
    }

    #[test]
    fn the_interrupt_is_found_under_every_layer() {
        let stop = CoreError::Interrupted {
            signal: 15,
            during: "x".into(),
            checkpoint: None,
        };
        let e = ExperimentError::Stage {
            stage: Stage::Selectors,
            study: "s".into(),
            seed: 0,
            source: Box::new(ExperimentError::Cascade(CascadeError::Cem(CemError::Core(
                stop,
            )))),
        };
        assert_eq!(e.interrupted(), Some(15));
        assert!(chain(&e).starts_with("stage 2 (selectors) of s seed 0: interrupted by SIGTERM"));
    }

    #[test]
    fn the_memory_refusal_names_the_key_and_the_sizes() {
        let e = ExperimentError::Memory {
            key: "trainer.samples",
            what: "9 samples".into(),
            bytes: 3.0 * 1024.0 * 1024.0 * 1024.0,
            limit: 16.0 * 1024.0 * 1024.0 * 1024.0,
        };
        assert_eq!(
            e.to_string(),
            "`trainer.samples`: 9 samples needs about 3.0 GiB, above the limit of 16 GiB"
        );
    }
}
