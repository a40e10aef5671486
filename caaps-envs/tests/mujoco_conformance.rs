//! Replays Gymnasium 1.4.0 + MuJoCo 3.17.0 reference trajectories
//! (`$CAAPS_TRACES/mujoco/*.jsonl`, default `caaps-envs/tests/traces` in
//! the repository) and checks the initial observation and, at every step, the
//! observation, reward, terminated, truncated, qpos and qvel to 1e-8
//! (absolute, or relative for values above 1), over whole episodes. The
//! format is parsed by [`caaps_envs::trace`].
#![cfg(feature = "mujoco")]

use std::path::PathBuf;

use caaps_envs::trace::MujocoEpisode;

const TOL: f64 = 1e-8;

fn traces_dir() -> PathBuf {
    let root = std::env::var_os("CAAPS_TRACES")
        .map(PathBuf::from)
        .unwrap_or_else(|| PathBuf::from(concat!(env!("CARGO_MANIFEST_DIR"), "/tests/traces")));
    root.join("mujoco")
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
fn replay(ep: &MujocoEpisode, at: &str, worst: &mut Worst) -> Result<usize, String> {
    let (id, seed) = (&ep.env, ep.seed);
    let at = format!("{at} ({id}, seed {seed})");
    let mut env = caaps_envs::registry()
        .make(id)
        .map_err(|e| format!("{at}: {e}"))?;
    env.reset(Some(seed));
    env.set_state(&ep.init_state())
        .map_err(|e| format!("{at}: set_state: {e}"))?;
    compare(
        &format!("{at} init"),
        "obs",
        env.obs(),
        &ep.init_obs,
        &mut worst.obs,
    )?;
    let nq = ep.init_qpos.len();
    for (t, s) in ep.steps.iter().enumerate() {
        let at = format!("{at} step {t}");
        let step = env
            .step(&s.action)
            .map_err(|e| format!("{at}: step failed: {e}"))?;
        let (reward, terminated, truncated) = (step.reward, step.terminated, step.truncated);
        compare(&at, "obs", step.obs, &s.obs, &mut worst.obs)?;
        worst.reward = worst.reward.max((reward - s.reward).abs());
        if !close(reward, s.reward) {
            return Err(format!(
                "{at}: reward = {reward:.17e}, trace {:.17e} (diff {:.3e})",
                s.reward,
                reward - s.reward
            ));
        }
        if terminated != s.terminated {
            return Err(format!(
                "{at}: terminated = {terminated}, trace {}",
                s.terminated
            ));
        }
        if truncated != s.truncated {
            return Err(format!(
                "{at}: truncated = {truncated}, trace {}",
                s.truncated
            ));
        }
        let state = env.state();
        if state.len() != nq + ep.init_qvel.len() {
            return Err(format!(
                "{at}: state() has {} entries, the trace's qpos and qvel {}",
                state.len(),
                nq + ep.init_qvel.len()
            ));
        }
        compare(&at, "qpos", &state[..nq], &s.qpos, &mut worst.qpos)?;
        compare(&at, "qvel", &state[nq..], &s.qvel, &mut worst.qvel)?;
    }
    Ok(ep.steps.len())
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
        for (n, ep) in caaps_envs::trace::episodes::<MujocoEpisode>(&text) {
            let at = format!("{name} line {n}");
            episodes += 1;
            match ep
                .map_err(|e| format!("{at}: {}", e.message))
                .and_then(|ep| replay(&ep, &at, &mut worst))
            {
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
