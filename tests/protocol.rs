//! The evaluation protocol end to end on tiny budgets: validation and test
//! episodes disjoint from each other and from every training stage's
//! episodes, distilled baselines among the single policies, paired
//! differences and Pareto verdicts in report.json, several training seeds
//! with the across-seed report, and the config errors of the protocol.

use std::collections::BTreeSet;
use std::sync::{Arc, Mutex};

use caaps::experiment::{ExperimentConfig, ExperimentError, Quiet, Study};
use caaps_core::{Env, EnvRegistry, Result as CoreResult, Space, Step};

fn tiny(out: &std::path::Path, extra_policies: &str, top: &str) -> String {
    format!(
        r#"
name = "tiny"
env = "Pendulum-v1"
out_dir = "{}"
{top}
[policies]
shapes = [[], [16]]
{extra_policies}
[policies.trainer]
kind = "ppo"
frames_per_update = 1000
updates = 2
n_minibatches = 4
eval_every = 1
eval_episodes = 2
[trainer]
kind = "cem"
samples = 8
elites = 2
epochs = 2
[objective]
w = [0.0, 2.0]
rollouts_per_sample = 2
[evaluation]
validation_episodes = 5
validation_seed = 100
test_episodes = 6
test_seed = 200
timing_steps = 200
"#,
        out.display()
    )
}

const DISTILL: &str = "baselines = [[8]]\n[policies.distill]\nstudents = [[]]\nrounds = 1\nepisodes_per_round = 1\nepochs = 1";

/// Pendulum-v1 that records the seed of every seeded reset.
struct Recording {
    inner: Box<dyn Env>,
    seeds: Arc<Mutex<Vec<u64>>>,
}

impl Env for Recording {
    fn id(&self) -> &str {
        self.inner.id()
    }
    fn state(&self) -> Vec<f64> {
        self.inner.state()
    }
    fn set_state(&mut self, state: &[f64]) -> CoreResult<()> {
        self.inner.set_state(state)
    }
    fn obs(&self) -> &[f64] {
        self.inner.obs()
    }
    fn observation_space(&self) -> &Space {
        self.inner.observation_space()
    }
    fn action_space(&self) -> &Space {
        self.inner.action_space()
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(s) = seed {
            self.seeds.lock().unwrap().push(s);
        }
        self.inner.reset(seed)
    }
    fn step(&mut self, action: &[f64]) -> CoreResult<Step<'_>> {
        self.inner.step(action)
    }
    fn max_episode_steps(&self) -> Option<usize> {
        self.inner.max_episode_steps()
    }
}

fn recording_registry(seeds: Arc<Mutex<Vec<u64>>>) -> EnvRegistry {
    let mut r = EnvRegistry::new();
    r.register("Pendulum-v1", "recording Pendulum-v1", move || {
        Box::new(Recording {
            inner: caaps_envs::registry().make("Pendulum-v1").unwrap(),
            seeds: seeds.clone(),
        }) as Box<dyn Env>
    });
    r
}

fn taken(seeds: &Arc<Mutex<Vec<u64>>>) -> BTreeSet<u64> {
    std::mem::take(&mut *seeds.lock().unwrap())
        .into_iter()
        .collect()
}

/// A study of `cfg`, opened.
fn open(cfg: ExperimentConfig) -> Study {
    let mut s = Study::new(cfg, false).unwrap();
    s.open(&mut Quiet).unwrap();
    s
}

/// An error with its causes, `: `-separated.
fn chain(e: ExperimentError) -> String {
    format!("{:#}", anyhow::Error::from(e))
}

fn report(dir: &std::path::Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("report.json")).unwrap()).unwrap()
}

#[test]
fn training_validation_and_test_episodes_are_disjoint() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ExperimentConfig::from_toml(&tiny(dir.path(), DISTILL, ""), "t.toml").unwrap();
    let seeds = Arc::new(Mutex::new(Vec::new()));
    let mut s = Study::new(cfg, false).unwrap();
    s.registry = recording_registry(seeds.clone());
    s.open(&mut Quiet).unwrap();
    // PPO (its periodic evaluations included), DAgger and CEM.
    s.train_policies(&mut Quiet).unwrap();
    s.train_selectors(&mut Quiet).unwrap();
    let training = taken(&seeds);
    assert!(training.len() > 20, "{} training resets", training.len());
    s.evaluate(&mut Quiet).unwrap();
    let evaluation = taken(&seeds);
    let validation: BTreeSet<u64> = (100..105).collect();
    let test: BTreeSet<u64> = (200..206).collect();
    // The evaluation stage resets on exactly the validation and test seeds
    // (and the timing/similarity episodes, which are validation-side).
    assert!(evaluation.is_superset(&validation) && evaluation.is_superset(&test));
    assert!(
        training.is_disjoint(&validation),
        "training used a validation seed"
    );
    assert!(training.is_disjoint(&test), "training used a test seed");
    let report = {
        s.report(&mut Quiet).unwrap();
        report(dir.path())
    };
    assert_eq!(report["protocol"]["validation_seed"], 100);
    assert_eq!(report["protocol"]["test_episodes"], 6);
    assert_eq!(report["protocol"]["training_seeds"], serde_json::json!([0]));
}

#[test]
fn the_report_has_the_protocol_fields() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = ExperimentConfig::from_toml(&tiny(dir.path(), DISTILL, ""), "t.toml").unwrap();
    let s = open(cfg);
    s.run(&mut Quiet).unwrap();
    let r = report(dir.path());
    // Candidates first (the PPO teacher and the distilled linear student),
    // then the distilled baseline that is not a candidate.
    let b = r["baselines"].as_array().unwrap();
    let sources: Vec<(&str, bool)> = b
        .iter()
        .map(|b| {
            (
                b["source"].as_str().unwrap(),
                b["candidate"].as_bool().unwrap(),
            )
        })
        .collect();
    assert_eq!(
        sources,
        [("distilled", true), ("ppo", true), ("distilled", false)]
    );
    assert_eq!(b[2]["name"], "[8] distilled");
    assert!(dir.path().join(b[2]["file"].as_str().unwrap()).exists());
    assert!(
        dir.path()
            .join("policies/policy_8.baseline.safetensors")
            .exists()
    );
    for c in r["caaps"].as_array().unwrap() {
        let d = &c["paired_vs_best"];
        let (m, ci) = (d["mean"].as_f64().unwrap(), d["ci95"].as_f64().unwrap());
        assert!(ci >= 0.0 && (d["lo"].as_f64().unwrap() - (m - ci)).abs() < 1e-9);
        assert!(["above", "on", "below"].contains(&c["pareto"].as_str().unwrap()));
        assert!(c["validation"]["return_mean"].is_f64());
        assert!(
            dir.path()
                .join(c["selector_file"].as_str().unwrap())
                .exists()
        );
    }
    assert_eq!(r["headline"]["chosen_on"], "validation");
    assert_eq!(r["headline"]["w"], r["best_tradeoff_w"]);
    // The paired difference against the best single policy is the mean of
    // the per-episode differences of the evaluation's test episodes.
    let e: caaps::experiment::Evaluation =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("evaluation.json")).unwrap())
            .unwrap();
    let best = b
        .iter()
        .position(|x| x["name"] == r["best_baseline"])
        .unwrap();
    let d: f64 = e.caaps[1]
        .report
        .episodes
        .iter()
        .zip(&e.baselines[best].report.episodes)
        .map(|(m, s)| m.task_return - s.task_return)
        .sum::<f64>()
        / 6.0;
    assert!((d - r["caaps"][1]["paired_vs_best"]["mean"].as_f64().unwrap()).abs() < 1e-9);
    // The best single policy is the one with the best validation return.
    let val: Vec<f64> = e
        .baselines
        .iter()
        .map(|b| b.validation.task_return.mean)
        .collect();
    assert!(val.iter().all(|v| *v <= val[best]));
    let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
    assert!(md.contains("Protocol") && md.contains("Headline (chosen on validation)"));
}

#[test]
fn several_training_seeds_give_per_seed_folders_and_an_aggregate() {
    let dir = tempfile::tempdir().unwrap();
    let text = tiny(dir.path(), "", "seeds = [3, 4]");
    let cfg = ExperimentConfig::from_toml(&text, "t.toml").unwrap();
    let s = open(cfg.clone());
    s.run(&mut Quiet).unwrap();
    for k in [3, 4] {
        let sub = dir.path().join(format!("seed{k}"));
        assert!(sub.join("report.json").exists() && sub.join("config.toml").exists());
        assert_eq!(
            report(&sub)["protocol"]["training_seeds"],
            serde_json::json!([k])
        );
    }
    // The seeds trained different candidates.
    let a = std::fs::read(dir.path().join("seed3/policies/policy_16.safetensors")).unwrap();
    let b = std::fs::read(dir.path().join("seed4/policies/policy_16.safetensors")).unwrap();
    assert_ne!(a, b);
    let r = report(dir.path());
    assert_eq!(r["seeds"].as_array().unwrap().len(), 2);
    assert_eq!(r["protocol"]["training_seeds"], serde_json::json!([3, 4]));
    let agg = &r["aggregate"];
    for c in agg["caaps"].as_array().unwrap() {
        let t = &c["test_return"];
        let per_seed: Vec<f64> = t["per_seed"]
            .as_array()
            .unwrap()
            .iter()
            .map(|v| v.as_f64().unwrap())
            .collect();
        assert_eq!(per_seed.len(), 2);
        assert!((t["mean"].as_f64().unwrap() - (per_seed[0] + per_seed[1]) / 2.0).abs() < 1e-9);
        let (lo, hi) = (t["lo"].as_f64().unwrap(), t["hi"].as_f64().unwrap());
        assert!(lo <= t["mean"].as_f64().unwrap() && t["mean"].as_f64().unwrap() <= hi);
        assert!(t["iqm"].is_null(), "no IQM below five seeds");
        assert!(["above", "on", "below"].contains(&c["pareto"].as_str().unwrap()));
    }
    assert_eq!(r["headline"]["chosen_on"], "validation");
    // Resumed: nothing is retrained and the report is the same file.
    let before = std::fs::read_to_string(dir.path().join("report.json")).unwrap();
    let again = open(cfg);
    again.run(&mut Quiet).unwrap();
    assert_eq!(
        before,
        std::fs::read_to_string(dir.path().join("report.json")).unwrap()
    );
}

#[test]
fn protocol_errors_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let base = tiny(dir.path(), "", "");
    let err = |text: &str| chain(ExperimentConfig::from_toml(text, "t.toml").unwrap_err());
    let e = err(&base.replace("test_seed = 200", "test_seed = 103"));
    assert!(
        e.contains("evaluation.test_seed") && e.contains("overlap"),
        "{e}"
    );
    let e = err(&base.replace("name = \"tiny\"", "name = \"tiny\"\nseeds = [1]"));
    assert!(e.contains("`seeds`") && e.contains("at least two"), "{e}");
    let e = err(&base.replace("name = \"tiny\"", "name = \"tiny\"\nseeds = [1, 1]"));
    assert!(e.contains("given twice"), "{e}");
    let e = err(&base.replace("timing_steps", "headline_on = \"test\"\ntiming_steps"));
    assert!(e.contains("evaluation.headline_on"), "{e}");
    let e = err(&base.replace("validation_episodes = 5", "episodes = 5"));
    assert!(
        e.contains("evaluation.episodes") && e.contains("test_episodes"),
        "{e}"
    );
    let e = err(&base.replace("validation_episodes = 5", "validation_episodes = 1"));
    assert!(e.contains("evaluation.validation_episodes"), "{e}");
    let e = err(&base.replace(
        "[policies.trainer]",
        "baselines = [[8]]\n[policies.trainer]",
    ));
    assert!(
        e.contains("policies.baselines") && e.contains("policies.distill"),
        "{e}"
    );
}
