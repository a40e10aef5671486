//! Killed runs, signals, torn files, full disks and read-only folders, on a
//! small study run through the `caaps` binary (every stage: PPO candidates,
//! distilled students and a baseline, CEM selectors, evaluation, report).
//!
//! Every check compares the finished run's `report.json` with an
//! uninterrupted run's, leaving out the two measured wall-clock fields
//! (`ns_per_step`, `train_seconds`), which no two runs share.

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use serde_json::Value;

const BIN: &str = env!("CARGO_BIN_EXE_caaps");

/// The measured fields of `report.json`: wall-clock times.
const MEASURED: &[&str] = &["ns_per_step", "train_seconds"];

fn config(out: &Path, epochs: usize) -> String {
    format!(
        r#"
name = "crash"
env = "Pendulum-v1"
out_dir = "{}"
[policies]
shapes = [[], [16]]
baselines = [[8]]
[policies.trainer]
kind = "ppo"
frames_per_update = 2048
updates = 12
n_minibatches = 4
[policies.distill]
rounds = 2
[trainer]
kind = "cem"
samples = 32
elites = 4
epochs = {epochs}
[objective]
w = [0.0, 2.0]
rollouts_per_sample = 2
[evaluation]
validation_episodes = 8
test_episodes = 8
timing_steps = 200
"#,
        out.display()
    )
}

/// Writes the config for `out` beside it and returns its path.
fn write_config(out: &Path, epochs: usize) -> PathBuf {
    let file = out.with_extension("toml");
    std::fs::write(&file, config(out, epochs)).unwrap();
    file
}

fn caaps(cfg: &Path) -> Command {
    let mut c = Command::new(BIN);
    c.args(["run", "--quiet"]).arg(cfg);
    c
}

/// `caaps run` in the background, its output discarded.
fn spawn_quiet(cfg: &Path) -> std::process::Child {
    caaps(cfg)
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap()
}

fn run(cfg: &Path) -> Output {
    caaps(cfg).output().unwrap()
}

fn text(o: &Output) -> String {
    format!(
        "status {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn run_ok(cfg: &Path) -> Output {
    let o = run(cfg);
    assert!(o.status.success(), "{}", text(&o));
    o
}

fn strip(v: &mut Value) {
    match v {
        Value::Object(m) => {
            m.retain(|k, _| !MEASURED.contains(&k.as_str()));
            m.values_mut().for_each(strip);
        }
        Value::Array(a) => a.iter_mut().for_each(strip),
        _ => {}
    }
}

/// `report.json` of the study in `out`, without the measured fields.
fn report(out: &Path) -> Value {
    let text = std::fs::read_to_string(out.join("report.json")).unwrap();
    let mut v: Value = serde_json::from_str(&text).unwrap();
    strip(&mut v);
    v
}

fn files(dir: &Path) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut todo = vec![dir.to_path_buf()];
    while let Some(d) = todo.pop() {
        for e in std::fs::read_dir(&d).unwrap() {
            let p = e.unwrap().path();
            if p.is_dir() {
                todo.push(p);
            } else {
                out.push(p);
            }
        }
    }
    out.sort();
    out
}

/// Every model file and JSON result in `dir` reads back (no torn file),
/// and none was set aside as corrupt.
fn assert_whole(dir: &Path) {
    for f in files(dir) {
        let name = f.display().to_string();
        assert!(!name.ends_with(".corrupt"), "a torn file was found: {name}");
        match f.extension().and_then(|e| e.to_str()) {
            Some("safetensors") => {
                caaps::core::model::load_mlp(&f).unwrap_or_else(|e| panic!("{name}: {e}"));
            }
            Some("json") => {
                let b = std::fs::read(&f).unwrap();
                serde_json::from_slice::<Value>(&b).unwrap_or_else(|e| panic!("{name}: {e}"));
            }
            _ => {}
        }
    }
}

/// The uninterrupted study, and how long it took.
fn reference(root: &Path) -> (Value, Duration) {
    let out = root.join("reference");
    let cfg = write_config(&out, 6);
    let t = Instant::now();
    run_ok(&cfg);
    (report(&out), t.elapsed())
}

/// The files that mark the end of stages 1 to 3 (the last file each
/// writes).
const MARKERS: [&str; 3] = [
    "policies/policy_8.baseline.safetensors",
    "selectors/w2/selector.safetensors",
    "evaluation.json",
];

/// How many stages a killed study had finished, from its files.
fn stages_done(out: &Path) -> usize {
    MARKERS.iter().take_while(|m| out.join(m).exists()).count()
}

/// Polls a running study's folder until the marker of stage `done` appears
/// (or the process ends); returns when it did.
fn wait_stage(child: &mut std::process::Child, out: &Path, done: usize) {
    if done == 0 {
        return;
    }
    while !out.join(MARKERS[done - 1]).exists() && child.try_wait().unwrap().is_none() {
        std::thread::sleep(Duration::from_millis(1));
    }
}

#[test]
fn killed_at_twenty_random_moments_each_resumed_run_gives_the_same_report() {
    let root = tempfile::tempdir().unwrap();
    // The uninterrupted run, timing its four stages by their files.
    let out = root.path().join("reference");
    let cfg = write_config(&out, 6);
    let mut child = spawn_quiet(&cfg);
    let t = Instant::now();
    let mut ends = Vec::new();
    for done in 1..=3 {
        wait_stage(&mut child, &out, done);
        ends.push(t.elapsed());
    }
    assert!(child.wait().unwrap().success());
    ends.push(t.elapsed());
    let want = report(&out);
    let lengths: Vec<Duration> = (0..4)
        .map(|s| ends[s] - if s == 0 { Duration::ZERO } else { ends[s - 1] })
        .collect();
    // Five moments in each stage, at fractions of the stage's length drawn
    // from a fixed generator (xorshift): the same kills every time.
    let mut x: u64 = 0x9E37_79B9_7F4A_7C15;
    let mut killed = 0;
    let mut reached = [0usize; 4];
    for k in 0..20 {
        x ^= x << 13;
        x ^= x >> 7;
        x ^= x << 17;
        let frac = 0.05 + 0.9 * (x % 10_000) as f64 / 10_000.0;
        let stage = k % 4;
        let out = root.path().join(format!("kill{k}"));
        let cfg = write_config(&out, 6);
        let mut child = spawn_quiet(&cfg);
        wait_stage(&mut child, &out, stage);
        std::thread::sleep(lengths[stage].mul_f64(frac));
        if child.try_wait().unwrap().is_none() {
            child.kill().unwrap(); // SIGKILL
            killed += 1;
        }
        child.wait().unwrap();
        reached[stages_done(&out)] += 1;
        run_ok(&cfg);
        assert_whole(&out);
        assert_eq!(
            report(&out),
            want,
            "killed at {:.0}% of stage {}, the resumed report differs",
            frac * 100.0,
            stage + 1
        );
    }
    eprintln!(
        "{killed} of 20 runs killed; stages finished when killed (0 to 3): {reached:?}; \
         stage lengths {lengths:?}"
    );
    assert!(killed >= 10, "only {killed} of 20 runs were still running");
}

/// Waits (up to a minute) for `file` to exist.
fn wait_for(file: &Path) {
    let t = Instant::now();
    while !file.exists() {
        assert!(
            t.elapsed() < Duration::from_secs(60),
            "{} never appeared",
            file.display()
        );
        std::thread::sleep(Duration::from_millis(2));
    }
}

fn signal(child: &std::process::Child, sig: &str) {
    let ok = Command::new("kill")
        .args([sig, &child.id().to_string()])
        .status()
        .unwrap();
    assert!(ok.success());
}

#[test]
fn sigint_and_sigterm_write_the_checkpoint_exit_non_zero_and_resume_exactly() {
    let root = tempfile::tempdir().unwrap();
    // Long CEM runs, so that the signals land inside a trainer.
    let want = {
        let out = root.path().join("reference");
        run_ok(&write_config(&out, 60));
        report(&out)
    };
    let out = root.path().join("signalled");
    let cfg = write_config(&out, 60);
    for (sig, code, during) in [
        ("-INT", 130, "selectors/w0/checkpoint.json"),
        ("-TERM", 143, "selectors/w2/checkpoint.json"),
    ] {
        let child = caaps(&cfg)
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_for(&out.join(during));
        signal(&child, sig);
        let o = child.wait_with_output().unwrap();
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(code), "{err}");
        assert!(
            err.contains("Run the same command again to resume")
                && err.contains("checkpoint written")
                && err.contains("stage 2 (selectors)"),
            "{err}"
        );
        assert_whole(&out);
    }
    run_ok(&cfg);
    assert_eq!(report(&out), want);
}

#[test]
fn a_signal_during_distillation_keeps_its_rounds_and_the_run_resumes_exactly() {
    let root = tempfile::tempdir().unwrap();
    // Eight DAgger rounds of eight episodes for the baseline, so that the
    // signal lands between two rounds.
    let long = |out: &Path| {
        let file = out.with_extension("toml");
        let text = config(out, 6).replace("rounds = 2", "rounds = 8\nepisodes_per_round = 8");
        std::fs::write(&file, text).unwrap();
        file
    };
    let want = {
        let out = root.path().join("reference");
        run_ok(&long(&out));
        assert!(
            !out.join("policies/policy_8.baseline.dagger.ckpt.json")
                .exists(),
            "a finished distillation leaves its checkpoint"
        );
        report(&out)
    };
    let out = root.path().join("signalled");
    let cfg = long(&out);
    let ck = out.join("policies/policy_8.baseline.dagger.ckpt.json");
    let child = caaps(&cfg)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for(&ck);
    signal(&child, "-TERM");
    let o = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(143), "{err}");
    assert!(
        err.contains("checkpoint written") && err.contains("stage 1 (policies)"),
        "{err}"
    );
    let (next, _): (usize, Value) = caaps::core::trainer::read_checkpoint(&ck).unwrap();
    assert!((1..8).contains(&next), "stopped after round {next} of 8");
    assert_whole(&out);
    run_ok(&cfg);
    assert!(!ck.exists());
    assert_eq!(report(&out), want);
}

#[test]
fn torn_files_are_set_aside_and_their_stages_redone() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("torn");
    let cfg = write_config(&out, 6);
    run_ok(&cfg);
    let want = report(&out);
    // Torn writes "from elsewhere": half a model file, half a selector,
    // half a PPO checkpoint, and garbage in the evaluation.
    for f in [
        "policies/policy_16.safetensors",
        "selectors/w2/selector.safetensors",
        "policies/policy_16.ckpt.json",
    ] {
        let p = out.join(f);
        let b = std::fs::read(&p).unwrap();
        std::fs::write(&p, &b[..b.len() / 2]).unwrap();
    }
    std::fs::write(out.join("evaluation.json"), "{\"baselines\": [").unwrap();
    std::fs::write(out.join("report.json.tmp"), "{").unwrap();
    let o = run_ok(&cfg);
    let err = String::from_utf8_lossy(&o.stderr);
    for f in [
        "policy_16.safetensors",
        "selector.safetensors",
        "policy_16.ckpt.json",
        "evaluation.json",
    ] {
        assert!(
            err.contains(&format!("{f} is corrupt")),
            "{f} not reported:\n{err}"
        );
        assert!(
            files(&out)
                .iter()
                .any(|p| p.display().to_string().ends_with(&format!("{f}.corrupt")))
        );
    }
    assert!(!out.join("report.json.tmp").exists());
    assert_eq!(report(&out), want);
}

/// A tmpfs mounted for the test (unmounted on drop); `None` where the test
/// may not mount one (not root), with a message.
struct Tmpfs(PathBuf);

impl Tmpfs {
    fn mount(at: &Path, size: &str) -> Option<Tmpfs> {
        std::fs::create_dir_all(at).unwrap();
        let ok = Command::new("mount")
            .args(["-t", "tmpfs", "-o", &format!("size={size}"), "tmpfs"])
            .arg(at)
            .stderr(Stdio::null())
            .status()
            .is_ok_and(|s| s.success());
        if !ok {
            eprintln!(
                "skipped: cannot mount a tmpfs at {} (needs root)",
                at.display()
            );
            return None;
        }
        Some(Tmpfs(at.to_path_buf()))
    }
    fn remount(&self, opts: &str) {
        let s = Command::new("mount")
            .args(["-o", &format!("remount,{opts}")])
            .arg(&self.0)
            .status()
            .unwrap();
        assert!(s.success(), "remount {opts}");
    }
}

impl Drop for Tmpfs {
    fn drop(&mut self) {
        let _ = Command::new("umount").arg(&self.0).status();
    }
}

/// Every file under `dir` with its content.
fn snapshot(dir: &Path) -> Vec<(PathBuf, Vec<u8>)> {
    files(dir)
        .into_iter()
        .map(|f| {
            let b = std::fs::read(&f).unwrap();
            (f, b)
        })
        .collect()
}

#[test]
fn a_full_disk_or_a_read_only_folder_stops_naming_the_file_and_the_run_resumes() {
    let root = tempfile::tempdir().unwrap();
    let (want, _) = reference(root.path());
    // Disks that fill up in different stages (the whole study takes about
    // 1 MB, most of it the PNG plots).
    for (i, size) in ["40k", "120k", "240k", "600k"].iter().enumerate() {
        let Some(disk) = Tmpfs::mount(&root.path().join(format!("disk{i}")), size) else {
            return;
        };
        let out = disk.0.join("study");
        // The config lives outside the small disk.
        let cfg = root.path().join(format!("disk{i}.toml"));
        std::fs::write(&cfg, config(&out, 6)).unwrap();
        let o = run(&cfg);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(
            !o.status.success(),
            "a {size} disk was enough:\n{}",
            text(&o)
        );
        assert!(
            err.contains("No space left on device") && err.contains(&disk.0.display().to_string()),
            "{err}"
        );
        assert_whole(&out);
        // Read-only: refused naming the file, nothing written or lost.
        let before = snapshot(&out);
        disk.remount("ro");
        let o = run(&cfg);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(!o.status.success(), "{}", text(&o));
        assert!(
            err.contains("Read-only file system") && err.contains(&disk.0.display().to_string()),
            "{err}"
        );
        assert_eq!(snapshot(&out), before, "a read-only run changed the folder");
        // Space back: the run resumes to the uninterrupted result.
        disk.remount("rw,size=64m");
        run_ok(&cfg);
        assert_whole(&out);
        assert_eq!(report(&out), want, "after a full disk of {size}");
    }
}

#[test]
fn a_diverging_trainer_stops_naming_the_stage_the_iteration_and_the_value() {
    let root = tempfile::tempdir().unwrap();
    let out = root.path().join("diverging");
    let cfg = out.with_extension("toml");
    // A learning rate of 1e12: PPO's first update blows up.
    std::fs::write(
        &cfg,
        config(&out, 6).replace(
            "n_minibatches = 4",
            "n_minibatches = 4\nlearning_rate = 1e12",
        ),
    )
    .unwrap();
    let o = run(&cfg);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{}", text(&o));
    assert!(
        err.contains("stage 1 (policies)")
            && err.contains("ppo diverged at iteration 0")
            && (err.contains("= NaN") || err.contains("= inf") || err.contains("= -inf")),
        "{err}"
    );
    // Nothing half-trained was kept as a model file.
    assert!(!out.join("policies/policy_16.safetensors").exists());
}
