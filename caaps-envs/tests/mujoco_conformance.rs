//! Replays Gymnasium 1.4.0 + MuJoCo 3.17.0 reference trajectories
//! (`$CAAPS_TRACES/mujoco/*.jsonl`, default `shared/traces` beside the
//! workspace) and checks the initial observation and, at every step, the
//! observation, reward, terminated, truncated, qpos and qvel to 1e-8
//! (absolute, or relative for values above 1), over whole episodes.
#![cfg(feature = "mujoco")]

use std::path::PathBuf;

use serde_json::Value;

const TOL: f64 = 1e-8;

fn traces_dir() -> PathBuf {
    let root = std::env::var_os("CAAPS_TRACES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/traces")));
    root.join("mujoco")
}

fn floats(v: &Value, what: &str) -> Result<Vec<f64>, String> {
    v.as_array()
        .ok_or_else(|| format!("{what} is not an array"))?
        .iter()
        .map(|x| {
            x.as_f64()
                .ok_or_else(|| format!("{what} holds a non-number"))
        })
        .collect()
}

fn field<'a>(v: &'a Value, key: &str, at: &str) -> Result<&'a Value, String> {
    v.get(key).ok_or_else(|| format!("{at}: missing `{key}`"))
}

/// Worst absolute difference seen, per field, for the summary.
#[derive(Default)]
struct Worst {
    obs: f64,
    reward: f64,
    qpos: f64,
    qvel: f64,
}

fn close(got: f64, want: f64) -> bool {
    (got - want).abs() <= TOL * want.abs().max(1.0)
}

/// Compares two vectors; `Err` names the first element out of tolerance.
fn compare(at: &str, name: &str, got: &[f64], want: &[f64], worst: &mut f64) -> Result<(), String> {
    if got.len() != want.len() {
        return Err(format!(
            "{at}: {name} has length {}, trace has {}",
            got.len(),
            want.len()
        ));
    }
    for (i, (g, w)) in got.iter().zip(want).enumerate() {
        *worst = worst.max((g - w).abs());
        if !close(*g, *w) {
            return Err(format!(
                "{at}: {name}[{i}] = {g:.17e}, trace {w:.17e} (diff {:.3e})",
                g - w
            ));
        }
    }
    Ok(())
}

/// Replays one episode (one line of a trace file).
fn replay(line: &str, at: &str, worst: &mut Worst) -> Result<usize, String> {
    let ep: Value = serde_json::from_str(line).map_err(|e| format!("{at}: bad JSON: {e}"))?;
    let id = field(&ep, "env", at)?
        .as_str()
        .ok_or(format!("{at}: `env` is not a string"))?;
    let seed = field(&ep, "seed", at)?.as_u64().unwrap_or(0);
    let at = format!("{at} ({id}, seed {seed})");
    let mut env = caaps_envs::registry()
        .make(id)
        .map_err(|e| format!("{at}: {e}"))?;
    env.reset(Some(seed));
    let mut state = floats(field(&ep, "init_qpos", &at)?, "init_qpos")?;
    state.extend(floats(field(&ep, "init_qvel", &at)?, "init_qvel")?);
    env.set_state(&state)
        .map_err(|e| format!("{at}: set_state: {e}"))?;
    let init_obs = floats(field(&ep, "init_obs", &at)?, "init_obs")?;
    compare(
        &format!("{at} init"),
        "obs",
        env.obs(),
        &init_obs,
        &mut worst.obs,
    )?;

    let steps = field(&ep, "steps", &at)?
        .as_array()
        .ok_or(format!("{at}: `steps` is not an array"))?;
    if steps.is_empty() {
        return Err(format!("{at}: no steps"));
    }
    let nq = floats(field(&ep, "init_qpos", &at)?, "init_qpos")?.len();
    for (t, s) in steps.iter().enumerate() {
        let at = format!("{at} step {t}");
        let action = floats(field(s, "action", &at)?, "action")?;
        let want_obs = floats(field(s, "obs", &at)?, "obs")?;
        let want_reward = field(s, "reward", &at)?
            .as_f64()
            .ok_or(format!("{at}: bad reward"))?;
        let want_term = field(s, "terminated", &at)?
            .as_bool()
            .ok_or(format!("{at}: bad terminated"))?;
        let want_trunc = field(s, "truncated", &at)?
            .as_bool()
            .ok_or(format!("{at}: bad truncated"))?;
        let want_qpos = floats(field(s, "qpos", &at)?, "qpos")?;
        let want_qvel = floats(field(s, "qvel", &at)?, "qvel")?;

        let step = env
            .step(&action)
            .map_err(|e| format!("{at}: step failed: {e}"))?;
        let (reward, terminated, truncated) = (step.reward, step.terminated, step.truncated);
        compare(&at, "obs", step.obs, &want_obs, &mut worst.obs)?;
        worst.reward = worst.reward.max((reward - want_reward).abs());
        if !close(reward, want_reward) {
            return Err(format!(
                "{at}: reward = {reward:.17e}, trace {want_reward:.17e} (diff {:.3e})",
                reward - want_reward
            ));
        }
        if terminated != want_term {
            return Err(format!(
                "{at}: terminated = {terminated}, trace {want_term}"
            ));
        }
        if truncated != want_trunc {
            return Err(format!("{at}: truncated = {truncated}, trace {want_trunc}"));
        }
        let state = env.state();
        compare(&at, "qpos", &state[..nq], &want_qpos, &mut worst.qpos)?;
        compare(&at, "qvel", &state[nq..], &want_qvel, &mut worst.qvel)?;
    }
    Ok(steps.len())
}

#[test]
fn mujoco_traces_match_gymnasium() {
    let dir = traces_dir();
    let mut files: Vec<PathBuf> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| {
            panic!(
                "cannot read the trace folder {}: {e} (set CAAPS_TRACES)",
                dir.display()
            )
        })
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "jsonl"))
        .collect();
    files.sort();
    assert!(
        !files.is_empty(),
        "no *.jsonl trace in {} (set CAAPS_TRACES)",
        dir.display()
    );

    let mut failures = Vec::new();
    let mut episodes = 0;
    for file in &files {
        let name = file
            .file_name()
            .unwrap_or_default()
            .to_string_lossy()
            .into_owned();
        let text =
            std::fs::read_to_string(file).unwrap_or_else(|e| panic!("{}: {e}", file.display()));
        let mut worst = Worst::default();
        let mut steps = 0;
        for (n, line) in text
            .lines()
            .enumerate()
            .filter(|(_, l)| !l.trim().is_empty())
        {
            let at = format!("{name} line {}", n + 1);
            episodes += 1;
            match replay(line, &at, &mut worst) {
                Ok(k) => steps += k,
                Err(e) => failures.push(e),
            }
        }
        println!(
            "{name}: {steps} steps; max |diff| obs {:.1e}, reward {:.1e}, qpos {:.1e}, qvel {:.1e}",
            worst.obs, worst.reward, worst.qpos, worst.qvel
        );
    }
    assert!(
        episodes > 0,
        "the trace files in {} hold no episode",
        dir.display()
    );
    assert!(
        failures.is_empty(),
        "{} of {episodes} episodes differ from Gymnasium:\n{}",
        failures.len(),
        failures.join("\n")
    );
}
