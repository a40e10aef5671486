//! Sizes a config may ask for are bounded before anything is allocated, a
//! study folder in use is refused, and a closed stdout ends the command
//! line quietly.

use caaps::experiment::{ExperimentConfig, Quiet, Study};

fn config(out: &std::path::Path, shapes: &str, trainer: &str) -> String {
    format!(
        r#"
name = "limits"
env = "Pendulum-v1"
out_dir = "{}"
[policies]
shapes = {shapes}
[policies.trainer]
kind = "ppo"
frames_per_update = 1000
updates = 1
n_minibatches = 4
[trainer]
{trainer}
[objective]
w = [1.0]
rollouts_per_sample = 1
[evaluation]
validation_episodes = 2
test_episodes = 2
timing_steps = 10
"#,
        out.display()
    )
}

const CEM: &str = "kind = \"cem\"\nsamples = 4\nelites = 2\nepochs = 1";

fn refusal(text: &str) -> String {
    let opened = ExperimentConfig::from_toml(text, "limits.toml")
        .and_then(|c| Study::new(c, false))
        .and_then(|mut s| s.open(&mut Quiet).map(|()| s));
    match opened {
        Ok(_) => panic!("accepted:\n{text}"),
        Err(e) => format!("{:#}", anyhow::Error::from(e)),
    }
}

#[test]
fn sizes_are_bounded_before_allocation() {
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    // A width of 1e11 was an abort ("memory allocation of 1200000000000
    // bytes failed"); it is an error naming the key, the value and the limit.
    let e = refusal(&config(d, "[[], [100000000000]]", CEM));
    assert!(
        e.contains("policies.shapes") && e.contains("100000000000") && e.contains("65536"),
        "{e}"
    );
    let e = refusal(&config(
        d,
        "[[], [8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8, 8]]",
        CEM,
    ));
    assert!(e.contains("hidden layers") && e.contains("64"), "{e}");
    let e = refusal(&config(
        d,
        "[[]]",
        "kind = \"cem\"\nsamples = 5000000000000\nelites = 2\nepochs = 1",
    ));
    assert!(
        e.contains("trainer.samples") && e.contains("5000000000000"),
        "{e}"
    );
    // Within the per-value limits, the memory estimate catches the rest.
    let e = refusal(&config(d, "[[], [60000, 60000]]", CEM));
    assert!(e.contains("policies.shapes") && e.contains("GiB"), "{e}");
    let e = refusal(&config(
        d,
        "[[]]",
        "kind = \"cem\"\nsamples = 900000000\nelites = 2\nepochs = 1",
    ));
    assert!(e.contains("trainer.samples") && e.contains("GiB"), "{e}");
    let e = refusal(
        &config(d, "[[]]", CEM)
            .replace("frames_per_update = 1000", "frames_per_update = 900000000"),
    );
    assert!(e.contains("policies.shapes") && e.contains("GiB"), "{e}");
    // Nothing was written for the refused configs.
    assert!(!d.join("config.toml").exists());
}

#[test]
fn a_folder_in_use_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join(".lock"), "1\n").unwrap();
    let e = refusal(&config(dir.path(), "[[]]", CEM));
    assert!(e.contains("in use") && e.contains("pid 1"), "{e}");
    // A stale lock (its process is gone) is taken over, and released.
    std::fs::write(dir.path().join(".lock"), "4294967294\n").unwrap();
    let cfg = ExperimentConfig::from_toml(&config(dir.path(), "[[]]", CEM), "l.toml").unwrap();
    let mut s = Study::new(cfg, false).unwrap();
    s.open(&mut Quiet).unwrap();
    assert!(dir.path().join(".lock").exists());
    drop(s);
    assert!(!dir.path().join(".lock").exists());
}

#[test]
fn a_closed_stdout_ends_the_command_line_quietly() {
    use std::process::{Command, Stdio};
    for _ in 0..5 {
        let mut child = Command::new(env!("CARGO_BIN_EXE_caaps"))
            .arg("envs")
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        // Close the reading end before the child writes.
        drop(child.stdout.take());
        let out = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!err.contains("panicked"), "{err}");
        assert_ne!(out.status.code(), Some(101), "{err}");
    }
}
