//! A `caaps` built without the `mpi` feature refuses every way of asking
//! for the MPI evaluator (`--mpi`, `[execution] evaluator = "mpi"`, a start
//! by `mpirun` with more than one rank) with an error that says how to get
//! it, before it touches the study folder.
//!
//! The build with the feature runs the study over MPI instead
//! (scripts/test-mpi.sh), so these tests exist only without it:
//! scripts/test.sh runs them with `cargo test -p caaps --features mujoco
//! --test without_mpi`.
#![cfg(not(feature = "mpi"))]

use std::path::Path;
use std::process::{Command, Output};

const BIN: &str = env!("CARGO_BIN_EXE_caaps");

/// A small study whose out_dir is `out` (any stage would take seconds:
/// the refusal must come before the first).
fn config(out: &Path, execution: &str) -> String {
    format!(
        r#"
name = "no-mpi"
env = "Pendulum-v1"
out_dir = "{}"
[policies]
shapes = [[], [16]]
[policies.trainer]
kind = "ppo"
frames_per_update = 1024
updates = 2
n_minibatches = 4
[trainer]
kind = "cem"
samples = 8
elites = 2
epochs = 1
[objective]
w = [0.0]
rollouts_per_sample = 1
[evaluation]
validation_episodes = 2
test_episodes = 2
timing_steps = 100
{execution}
"#,
        out.display()
    )
}

/// `caaps ARGS` with `env` set; its output.
fn caaps(args: &[&str], env: &[(&str, &str)]) -> Output {
    let mut c = Command::new(BIN);
    c.args(args);
    for v in ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"] {
        c.env_remove(v);
    }
    for (k, v) in env {
        c.env(k, v);
    }
    c.output().expect("running caaps")
}

/// The run failed with the refusal naming `why`, and wrote nothing.
fn refused(out: &Output, why: &str, study: &Path) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(1), "exit status; stderr: {err}");
    for needle in [
        why,
        "asks for the MPI evaluator",
        "built without the `mpi` feature",
        "cargo build --release --features mpi",
        "scripts/setup-mpi.sh",
    ] {
        assert!(err.contains(needle), "{needle:?} not in: {err}");
    }
    assert!(
        !study.exists(),
        "the refused run created {}",
        study.display()
    );
}

#[test]
fn mpi_flag_is_refused_with_how_to_rebuild() {
    let dir = tempfile::tempdir().unwrap();
    let (toml, study) = (dir.path().join("s.toml"), dir.path().join("study"));
    std::fs::write(&toml, config(&study, "")).unwrap();
    let toml = toml.to_str().unwrap();
    for command in ["run", "train-selector", "evaluate"] {
        let out = caaps(&[command, "--quiet", "--mpi", toml], &[]);
        refused(&out, "--mpi", &study);
    }
}

#[test]
fn mpi_evaluator_in_the_config_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (toml, study) = (dir.path().join("s.toml"), dir.path().join("study"));
    std::fs::write(&toml, config(&study, "[execution]\nevaluator = \"mpi\"")).unwrap();
    let out = caaps(&["run", "--quiet", toml.to_str().unwrap()], &[]);
    refused(&out, "[execution] evaluator = \"mpi\"", &study);
}

#[test]
fn a_start_by_mpirun_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let (toml, study) = (dir.path().join("s.toml"), dir.path().join("study"));
    std::fs::write(&toml, config(&study, "")).unwrap();
    for var in ["OMPI_COMM_WORLD_SIZE", "PMI_SIZE"] {
        let out = caaps(&["run", "--quiet", toml.to_str().unwrap()], &[(var, "3")]);
        refused(&out, "a start by mpirun with more than one rank", &study);
    }
}
