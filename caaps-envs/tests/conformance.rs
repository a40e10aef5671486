//! Conformance with Gymnasium: replays the reference traces recorded with
//! Gymnasium 1.4.0 (`$CAAPS_TRACES/classic/*.jsonl`, by default
//! `caaps-envs/tests/traces/classic/` in the repository; format in its
//! README).
//!
//! Each line of a trace file is one episode: the environment's internal
//! state after `reset(seed)`, then per step the action and the resulting
//! state, observation, reward and flags. The environment is made through
//! [`caaps_envs::registry`] from the episode's `env` field, so any trace of
//! the same format for a registered id is checked the same way.
//!
//! Two replays per episode:
//!
//! - **open loop** (every environment but the chaotic Acrobot): `reset`,
//!   `set_state(init_state)`, then all actions in order, comparing every step
//!   with the trace. Errors accumulate, so this checks that the dynamics
//!   follow Gymnasium's operation by operation.
//! - **one step** (every environment): before step `k` the state is set to
//!   the trace's state after step `k - 1` (or `init_state`). This is the only
//!   meaningful replay of Acrobot, and for the others it also checks
//!   `set_state`. The step counter is not reset by `set_state`, so
//!   truncation is checked in both replays.
//!
//! Tolerances (a value passes if `|got - want| <= rtol |want| + atol`):
//!
//! | field | rtol | atol | why |
//! |---|---|---|---|
//! | `obs` | 1e-5 | 1e-7 | `float32` values; the README's "about 1e-5 relative" |
//! | `reward` | 1e-8 | 1e-8 | `f64`; a few ulps of the inputs, with room |
//! | `state` | 1e-9 | 1e-10 | `f64` internal state; the ports follow Gymnasium's operation order |
//! | `terminated`, `truncated` | exact | | |
//!
//! On failure the test names the file, line, replay, step and field of each
//! mismatch (the first few per episode and replay). The format is parsed by
//! [`caaps_envs::trace`].

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use caaps_core::{Env, EnvRegistry};
use caaps_envs::trace::{Action, Episode, TraceStep};

const OBS_RTOL: f64 = 1e-5;
const OBS_ATOL: f64 = 1e-7;
const REWARD_RTOL: f64 = 1e-8;
const REWARD_ATOL: f64 = 1e-8;
const STATE_RTOL: f64 = 1e-9;
const STATE_ATOL: f64 = 1e-10;

/// Environments too chaotic for an open-loop replay (the traces' README).
const ONE_STEP_ONLY: &[&str] = &["Acrobot-v1"];

/// Mismatches reported per episode and replay before the rest are counted.
const REPORT_PER_EPISODE: usize = 3;

#[derive(Clone, Copy, Debug, PartialEq)]
enum Replay {
    OpenLoop,
    OneStep,
}

impl std::fmt::Display for Replay {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Replay::OpenLoop => "open-loop",
            Replay::OneStep => "one-step",
        })
    }
}

/// Largest errors seen, as multiples of the tolerance and absolute.
#[derive(Default, Debug, Clone, Copy)]
struct MaxErr {
    obs: f64,
    reward: f64,
    state: f64,
}

impl MaxErr {
    fn merge(&mut self, o: MaxErr) {
        self.obs = self.obs.max(o.obs);
        self.reward = self.reward.max(o.reward);
        self.state = self.state.max(o.state);
    }
}

/// Where a comparison happens, for the messages.
struct At<'a> {
    file: &'a str,
    line: usize,
    replay: Replay,
    step: usize,
}

impl std::fmt::Display for At<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "{}:{}: {} replay, step {}",
            self.file, self.line, self.replay, self.step
        )
    }
}

/// Compares vectors elementwise; returns the largest `|diff|` and pushes a
/// message per failing element.
fn compare_vec(
    at: &At<'_>,
    field: &str,
    got: &[f64],
    want: &[f64],
    (rtol, atol): (f64, f64),
    errors: &mut Vec<String>,
) -> f64 {
    if got.len() != want.len() {
        errors.push(format!(
            "{at}: {field} has length {} but the trace has {}",
            got.len(),
            want.len()
        ));
        return f64::INFINITY;
    }
    let mut max = 0.0_f64;
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        let d = (g - w).abs();
        max = max.max(d);
        if d.is_nan() || d > rtol * w.abs() + atol {
            errors.push(format!(
                "{at}: {field}[{i}] = {g:e}, trace {w:e} (|diff| {d:.3e} > {rtol:e} * |trace| + {atol:e})"
            ));
        }
    }
    max
}

/// Replays one episode; returns the largest errors and the mismatches.
fn replay_episode(
    reg: &EnvRegistry,
    file: &str,
    line: usize,
    ep: &Episode,
    replay: Replay,
) -> (MaxErr, Vec<String>) {
    let mut errors = Vec::new();
    let mut max = MaxErr::default();
    let mut env: Box<dyn Env> = match reg.make(&ep.env) {
        Ok(e) => e,
        Err(e) => return (max, vec![format!("{file}:{line}: {e}")]),
    };
    env.reset(Some(0));
    if let Err(e) = env.set_state(&ep.init_state) {
        return (
            max,
            vec![format!("{file}:{line}: set_state(init_state): {e}")],
        );
    }
    if env.state() != ep.init_state {
        errors.push(format!(
            "{file}:{line}: state() after set_state(init_state) is {:?}, not {:?}",
            env.state(),
            ep.init_state
        ));
    }
    let mut reported = 0;
    for (k, ts) in ep.steps.iter().enumerate() {
        let at = At {
            file,
            line,
            replay,
            step: k,
        };
        if replay == Replay::OneStep
            && k > 0
            && let Err(e) = env.set_state(&ep.steps[k - 1].state)
        {
            errors.push(format!("{at}: set_state: {e}"));
            break;
        }
        let mut step_errors = Vec::new();
        let state_before = env.state();
        let action = ts.action.to_vec();
        let step = match env.step(&action) {
            Ok(s) => s,
            Err(e) => {
                errors.push(format!(
                    "{at}: step({action:?}) from state {state_before:?} failed: {e}"
                ));
                break;
            }
        };
        let (obs, reward, terminated, truncated) = (
            step.obs.to_vec(),
            step.reward,
            step.terminated,
            step.truncated,
        );
        max.obs = max.obs.max(compare_vec(
            &at,
            "obs",
            &obs,
            &ts.obs,
            (OBS_RTOL, OBS_ATOL),
            &mut step_errors,
        ));
        max.reward = max.reward.max(compare_vec(
            &at,
            "reward",
            &[reward],
            &[ts.reward],
            (REWARD_RTOL, REWARD_ATOL),
            &mut step_errors,
        ));
        max.state = max.state.max(compare_vec(
            &at,
            "state",
            &env.state(),
            &ts.state,
            (STATE_RTOL, STATE_ATOL),
            &mut step_errors,
        ));
        if terminated != ts.terminated {
            step_errors.push(format!(
                "{at}: terminated = {terminated}, trace {}",
                ts.terminated
            ));
        }
        if truncated != ts.truncated {
            step_errors.push(format!(
                "{at}: truncated = {truncated}, trace {}",
                ts.truncated
            ));
        }
        if !step_errors.is_empty() {
            if reported < REPORT_PER_EPISODE {
                let _ = write!(
                    step_errors[0],
                    " [action {action:?}, state before {state_before:?}]"
                );
                errors.extend(step_errors);
            }
            reported += 1;
        }
    }
    if reported > REPORT_PER_EPISODE {
        errors.push(format!(
            "{file}:{line}: {replay} replay: {} more steps with mismatches",
            reported - REPORT_PER_EPISODE
        ));
    }
    (max, errors)
}

/// Checks one trace file; returns a summary line and the mismatches.
fn check_file(reg: &EnvRegistry, path: &Path) -> (String, Vec<String>) {
    let name = path.display().to_string();
    let text = match std::fs::read_to_string(path) {
        Ok(t) => t,
        Err(e) => return (String::new(), vec![format!("{name}: cannot read: {e}")]),
    };
    let mut errors = Vec::new();
    let (mut episodes, mut steps) = (0, 0);
    let mut env_ids: Vec<String> = Vec::new();
    let mut max_open = MaxErr::default();
    let mut max_one = MaxErr::default();
    for (line, ep) in caaps_envs::trace::episodes::<Episode>(&text) {
        let ep = match ep {
            Ok(ep) => ep,
            Err(e) => {
                errors.push(format!("{name}:{line}: {}", e.message));
                continue;
            }
        };
        episodes += 1;
        steps += ep.steps.len();
        if !env_ids.contains(&ep.env) {
            env_ids.push(ep.env.clone());
        }
        if !ONE_STEP_ONLY.contains(&ep.env.as_str()) {
            let (m, e) = replay_episode(reg, &name, line, &ep, Replay::OpenLoop);
            max_open.merge(m);
            errors.extend(e);
        }
        let (m, e) = replay_episode(reg, &name, line, &ep, Replay::OneStep);
        max_one.merge(m);
        errors.extend(e);
    }
    if episodes == 0 {
        errors.push(format!("{name}: no episodes"));
    }
    let open = if env_ids
        .iter()
        .all(|id| ONE_STEP_ONLY.contains(&id.as_str()))
    {
        "open-loop n/a".to_string()
    } else {
        format!(
            "open-loop max |diff| obs {:.1e} reward {:.1e} state {:.1e}",
            max_open.obs, max_open.reward, max_open.state
        )
    };
    let summary = format!(
        "{name}: {} — {episodes} episodes, {steps} steps; {open}; one-step max |diff| obs {:.1e} reward {:.1e} state {:.1e}",
        env_ids.join(", "),
        max_one.obs,
        max_one.reward,
        max_one.state
    );
    (summary, errors)
}

fn traces_dir() -> PathBuf {
    std::env::var_os("CAAPS_TRACES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/traces")))
}

fn trace_files(dir: &Path) -> Vec<PathBuf> {
    let mut files: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
                .collect()
        })
        .unwrap_or_default();
    files.sort();
    files
}

#[test]
fn classic_traces_match_gymnasium() {
    let dir = traces_dir().join("classic");
    let files = trace_files(&dir);
    assert!(
        !files.is_empty(),
        "no *.jsonl trace file in {} (set CAAPS_TRACES to the folder holding classic/)",
        dir.display()
    );
    let reg = caaps_envs::registry();
    let mut errors = Vec::new();
    for f in &files {
        let (summary, e) = check_file(&reg, f);
        println!("{summary}");
        errors.extend(e);
    }
    if !errors.is_empty() {
        let shown = errors.len().min(60);
        panic!(
            "{} mismatches against the Gymnasium traces (first {shown}):\n{}",
            errors.len(),
            errors[..shown].join("\n")
        );
    }
}

/// The harness itself: a corrupted episode must be reported with its file,
/// line, step and field. The episode is recorded from the port, so this does
/// not depend on any trace file.
#[test]
fn mismatches_name_file_line_step_and_field() {
    let reg = caaps_envs::registry();
    let mut env = reg.make("Pendulum-v1").unwrap();
    env.reset(Some(1));
    let init_state = env.state();
    let steps = (0..10)
        .map(|k| {
            let action = vec![(k as f64 - 4.5) * 0.6];
            let s = env.step(&action).unwrap();
            let (obs, reward, terminated, truncated) =
                (s.obs.to_vec(), s.reward, s.terminated, s.truncated);
            TraceStep {
                action: Action::Vector(action),
                state: env.state(),
                obs,
                reward,
                terminated,
                truncated,
            }
        })
        .collect();
    let mut ep = Episode {
        env: "Pendulum-v1".into(),
        seed: Some(1),
        init_state,
        steps,
    };
    for replay in [Replay::OpenLoop, Replay::OneStep] {
        let (max, errors) = replay_episode(&reg, "x.jsonl", 7, &ep, replay);
        assert!(errors.is_empty(), "{errors:#?}");
        assert_eq!((max.obs, max.reward, max.state), (0.0, 0.0, 0.0));
    }
    ep.steps[3].obs[1] += 1e-3;
    ep.steps[5].truncated = true;
    let (_, errors) = replay_episode(&reg, "x.jsonl", 7, &ep, Replay::OneStep);
    assert_eq!(errors.len(), 2, "{errors:#?}");
    assert!(
        errors[0].starts_with("x.jsonl:7: one-step replay, step 3: obs[1]"),
        "{}",
        errors[0]
    );
    assert!(
        errors[1].starts_with("x.jsonl:7: one-step replay, step 5: truncated = false"),
        "{}",
        errors[1]
    );
    ep.env = "NoSuchEnv-v0".into();
    let (_, errors) = replay_episode(&reg, "x.jsonl", 7, &ep, Replay::OneStep);
    assert!(errors[0].contains("unknown environment id"), "{errors:?}");
}
