//! # caaps-core
//!
//! The vocabulary every caaps crate speaks: environments and spaces,
//! policies ([`Mlp`]) and policy sets with their cost models, selectors and
//! the meta-policy, rollouts and evaluation, objectives for black-box
//! trainers with parallel evaluators, the [`Trainer`] trait with the
//! [`Executor`] that runs every trainer (observers, checkpoints, resume),
//! and model files.
//!
//! ```
//! use std::sync::Arc;
//! use caaps_core::{Activation, CostModel, Head, MetaPolicy, Mlp, MlpSelector, PolicySet, SelectMode, Agent};
//!
//! // Two candidates for a 3-dimensional observation and 1-dimensional action.
//! let small = Mlp::new(3, &[], 1, Activation::Tanh, Head::Gaussian);
//! let large = Mlp::new(3, &[64, 64], 1, Activation::Tanh, Head::Gaussian);
//! let set = Arc::new(PolicySet::new(vec![("linear".into(), small), ("[64,64]".into(), large)]).unwrap());
//! assert_eq!(set.flops(), vec![6, 8704]);
//! let costs = set.costs(&CostModel::Thesis).unwrap();
//! let selector = MlpSelector::thesis(3, 2);
//! assert_eq!(selector.num_params(), 3 * 8 + 8 + 8 * 2 + 2);
//! let mut meta = MetaPolicy::new(selector, set, costs.p.into(), SelectMode::Argmax);
//! let mut action = [0.0];
//! let d = meta.act(&[1.0, 0.0, 0.0], &mut action, &mut caaps_core::rng::rng(0));
//! assert_eq!(d.candidate, 0); // all scores equal: the first wins
//! ```
//!
//! See ARCHITECTURE.md at the workspace root for the data flow.

pub mod agent;
pub mod bench;
pub mod config;
pub mod cost;
pub mod digest;
pub mod env;
pub mod error;
pub mod math;
pub mod mlp;
pub mod model;
pub mod normalizer;
pub mod objective;
pub mod policy;
pub mod policy_set;
pub mod rng;
pub mod rollout;
pub mod selector;
pub mod space;
pub mod stats;
pub mod stop;
pub mod streams;
pub mod testing;
pub mod trained_with;
pub mod trainer;
pub mod vector;
pub mod wire;

pub use agent::{Agent, Decision, MetaPolicy, SinglePolicyAgent};
pub use config::{ConfigError, ConfigReason};
pub use cost::{CostModel, Costs};
pub use env::{Env, EnvMaker, EnvRegistry, EnvSpec, Step};
pub use error::{CoreError, Result, TrainerError};
pub use math::Summary;
pub use mlp::{Activation, BatchBuf, ForwardBuf, Head, Layer, Mlp};
pub use model::{ModelKind, ModelMeta};
pub use normalizer::RunningNorm;
pub use objective::{
    AgentFactory, BlackBox, EpisodeBlock, Evaluator, FnObjective, ItemBlock, Objective,
    RayonEvaluator, RolloutObjective, SelectorFactory, SelectorTask, SerialEvaluator, gather_on,
};
pub use policy::Policy;
pub use policy_set::PolicySet;
pub use rng::{Rng, derive_seed};
pub use rollout::{
    EpisodeRecorder, EpisodeStats, EvalReport, RecordedStep, RolloutSpec, StepRecord, evaluate,
    run_episode,
};
pub use selector::{MlpSelector, SelectMode, Selector};
pub use space::Space;
pub use trained_with::{FieldDiff, TrainedWith};
pub use trainer::{
    Executor, JsonlObserver, LogObserver, Metrics, Observer, Progress, ProgressObserver, RunOutput,
    RunRecord, Termination, Trainer, write_atomic, write_json_atomic,
};
pub use vector::{
    BatchAgent, BatchEpisode, Execution, MetaBatch, VecEnv, evaluate_on, evaluate_with, run_batch,
};
