//! The Gymnasium reference-trace format (`caaps-envs/tests/traces/`, its
//! README says how the files were recorded), read by the conformance tests
//! and by anything else that replays a trace.
//!
//! A trace file holds one JSON object per line, one episode each; blank
//! lines are skipped. Two layouts:
//!
//! - classic control ([`Episode`]): `{"env", "seed", "init_state": [...],
//!   "steps": [{"action", "state", "obs", "reward", "terminated",
//!   "truncated"}, ...]}`, `action` an integer for discrete spaces and a
//!   list for Box spaces;
//! - MuJoCo ([`MujocoEpisode`]): `{"env", "seed", "init_qpos", "init_qvel",
//!   "init_obs", "steps": [{"action", "obs", "reward", "terminated",
//!   "truncated", "qpos", "qvel"}, ...]}`.
//!
//! Other keys (`gymnasium`, `mujoco`: the versions recorded) are ignored.
//! Parsing checks what the replay relies on: at least one step, and every
//! step's vectors as long as the first ones (`state` as `init_state`, `obs`
//! as the first `obs` or `init_obs`, `qpos` as `init_qpos`, `qvel` as
//! `init_qvel`). Every malformed line is a [`TraceError`] naming its line,
//! never a panic.
//!
//! ```
//! use caaps_envs::trace::{Episode, episodes};
//!
//! let step = r#"{"action": 1, "state": [0, 0.2, 0, -0.3], "obs": [0, 0.2, 0, -0.3], "reward": 1.0, "terminated": false, "truncated": false}"#;
//! let good = format!(r#"{{"env": "CartPole-v1", "init_state": [0, 0, 0, 0], "steps": [{step}]}}"#);
//! let empty = r#"{"env": "CartPole-v1", "init_state": [0, 0, 0, 0], "steps": []}"#;
//! let text = format!("{good}\n\n{empty}\n");
//! let parsed = episodes::<Episode>(&text);
//! assert_eq!(parsed.len(), 2);
//! let (line, first) = &parsed[0];
//! assert_eq!((*line, first.as_ref().unwrap().steps.len()), (1, 1));
//! let (line, second) = &parsed[1];
//! assert_eq!(*line, 3);
//! let e = second.as_ref().unwrap_err().to_string();
//! assert_eq!(e, "line 3: episode without steps");
//! ```

use serde::Deserialize;
use serde::de::DeserializeOwned;

/// A line of a trace file that is not a valid episode.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct TraceError {
    /// The line, counted from 1.
    pub line: usize,
    /// What is wrong with it.
    pub message: String,
}

impl std::fmt::Display for TraceError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "line {}: {}", self.line, self.message)
    }
}

impl std::error::Error for TraceError {}

/// An episode layout of a trace file: parsed from one line, then checked.
pub trait TraceEpisode: DeserializeOwned {
    /// Checks what the JSON layout cannot: at least one step, vectors of
    /// consistent lengths. The message says what is wrong.
    fn check(&self) -> Result<(), String>;
}

/// An action: an index for discrete spaces, a list for Box spaces.
#[derive(Debug, Clone, PartialEq, Deserialize)]
#[serde(untagged)]
pub enum Action {
    /// A discrete action (the index, as Gymnasium's integer).
    Index(f64),
    /// A Box action.
    Vector(Vec<f64>),
}

impl Action {
    /// The action as the slice [`caaps_core::Env::step`] takes (an index is
    /// a one-element slice).
    pub fn to_vec(&self) -> Vec<f64> {
        match self {
            Action::Index(i) => vec![*i],
            Action::Vector(v) => v.clone(),
        }
    }
}

/// One classic-control episode (one line of `classic/*.jsonl`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct Episode {
    /// The environment id (made through [`crate::registry`]).
    pub env: String,
    /// The seed of Gymnasium's `reset`, if recorded.
    #[serde(default)]
    pub seed: Option<u64>,
    /// The internal state after `reset(seed)`.
    pub init_state: Vec<f64>,
    /// The steps, in order.
    pub steps: Vec<TraceStep>,
}

/// One step of a classic-control episode.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct TraceStep {
    /// The action applied.
    pub action: Action,
    /// The internal state after the step.
    pub state: Vec<f64>,
    /// The observation after the step (Gymnasium's `float32` as `f64`).
    pub obs: Vec<f64>,
    /// The reward.
    pub reward: f64,
    /// Whether the episode terminated.
    pub terminated: bool,
    /// Whether the time limit truncated it.
    pub truncated: bool,
}

impl TraceEpisode for Episode {
    fn check(&self) -> Result<(), String> {
        let Some(first) = self.steps.first() else {
            return Err("episode without steps".into());
        };
        for (k, s) in self.steps.iter().enumerate() {
            same_len(
                "state",
                k,
                s.state.len(),
                "init_state",
                self.init_state.len(),
            )?;
            same_len("obs", k, s.obs.len(), "step 0's obs", first.obs.len())?;
        }
        Ok(())
    }
}

/// One MuJoCo episode (one line of `mujoco/*.jsonl`).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct MujocoEpisode {
    /// The environment id (made through [`crate::registry`]).
    pub env: String,
    /// The seed of Gymnasium's `reset` (0 if not recorded).
    #[serde(default)]
    pub seed: u64,
    /// `qpos` after reset.
    pub init_qpos: Vec<f64>,
    /// `qvel` after reset.
    pub init_qvel: Vec<f64>,
    /// The observation after reset.
    pub init_obs: Vec<f64>,
    /// The steps, in order.
    pub steps: Vec<MujocoStep>,
}

/// One step of a MuJoCo episode.
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct MujocoStep {
    /// The action applied.
    pub action: Vec<f64>,
    /// The observation after the step.
    pub obs: Vec<f64>,
    /// The reward.
    pub reward: f64,
    /// Whether the episode terminated.
    pub terminated: bool,
    /// Whether the time limit truncated it.
    pub truncated: bool,
    /// `qpos` after the step.
    pub qpos: Vec<f64>,
    /// `qvel` after the step.
    pub qvel: Vec<f64>,
}

impl MujocoEpisode {
    /// The state [`caaps_core::Env::set_state`] takes: `init_qpos` then
    /// `init_qvel`.
    pub fn init_state(&self) -> Vec<f64> {
        let mut s = self.init_qpos.clone();
        s.extend(&self.init_qvel);
        s
    }
}

impl TraceEpisode for MujocoEpisode {
    fn check(&self) -> Result<(), String> {
        if self.steps.is_empty() {
            return Err("episode without steps".into());
        }
        for (k, s) in self.steps.iter().enumerate() {
            same_len("obs", k, s.obs.len(), "init_obs", self.init_obs.len())?;
            same_len("qpos", k, s.qpos.len(), "init_qpos", self.init_qpos.len())?;
            same_len("qvel", k, s.qvel.len(), "init_qvel", self.init_qvel.len())?;
        }
        Ok(())
    }
}

fn same_len(field: &str, step: usize, got: usize, other: &str, want: usize) -> Result<(), String> {
    if got == want {
        Ok(())
    } else {
        Err(format!(
            "step {step}: `{field}` has {got} entries, `{other}` has {want}"
        ))
    }
}

/// Parses one line as an episode of layout `T` and checks it; `line` (from
/// 1) names it in the error.
pub fn parse_line<T: TraceEpisode>(text: &str, line: usize) -> Result<T, TraceError> {
    let ep: T = serde_json::from_str(text).map_err(|e| TraceError {
        line,
        message: format!("not a trace episode: {e}"),
    })?;
    ep.check().map_err(|message| TraceError { line, message })?;
    Ok(ep)
}

/// Parses a classic-control episode from a single line (errors name line 1).
pub fn parse_episode(line: &str) -> Result<Episode, TraceError> {
    parse_line(line, 1)
}

/// Parses a MuJoCo episode from a single line (errors name line 1).
pub fn parse_mujoco_episode(line: &str) -> Result<MujocoEpisode, TraceError> {
    parse_line(line, 1)
}

/// Every episode of a trace file's text, with its line number (from 1);
/// blank lines are skipped.
pub fn episodes<T: TraceEpisode>(text: &str) -> Vec<(usize, Result<T, TraceError>)> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, parse_line(l, i + 1)))
        .collect()
}
