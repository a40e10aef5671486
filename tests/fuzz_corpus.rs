//! Replays the fuzzing corpus on stable: every file of `fuzz/seeds/<target>/`
//! (valid inputs taken from the repository and from real runs, which must
//! still parse), `fuzz/corpus/<target>/` (what libFuzzer kept, minimised)
//! and `fuzz/artifacts/<target>/` (every crash found, since fixed) goes
//! through the same target body the fuzzer runs (`fuzz/src/lib.rs`,
//! included here), and none may panic. `scripts/fuzz.sh` does the fuzzing
//! itself (nightly); docs/RELIABILITY.md, "Fuzzing", records what it found.

#[path = "../fuzz/src/lib.rs"]
#[allow(dead_code)]
mod targets;

use std::path::{Path, PathBuf};

fn fuzz_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("fuzz")
}

fn files_in(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .map(|rd| {
            rd.filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| p.is_file())
                .collect()
        })
        .unwrap_or_default();
    v.sort();
    v
}

/// Runs `target` on every file of `dir`; returns (files, accepted) and the
/// files that panicked.
fn replay(target: &str, dir: &Path) -> (usize, usize, Vec<String>) {
    let (mut n, mut ok, mut panics) = (0, 0, Vec::new());
    for f in files_in(dir) {
        let data = std::fs::read(&f).unwrap_or_else(|e| panic!("{}: {e}", f.display()));
        n += 1;
        match std::panic::catch_unwind(|| targets::run(target, &data)) {
            Ok(Some(true)) => ok += 1,
            Ok(Some(false)) => {}
            Ok(None) => panic!("unknown target {target}"),
            Err(_) => panics.push(f.display().to_string()),
        }
    }
    (n, ok, panics)
}

#[test]
fn every_seed_parses_and_no_input_panics() {
    let root = fuzz_dir();
    let mut panics = Vec::new();
    for target in targets::TARGETS {
        let seeds = root.join("seeds").join(target);
        let (n, ok, p) = replay(target, &seeds);
        assert!(n > 0, "no seed in {}", seeds.display());
        // Every seed is a valid file: the parser must accept it.
        let rejected: Vec<String> = files_in(&seeds)
            .into_iter()
            .filter(|f| {
                let data = std::fs::read(f).unwrap_or_default();
                !matches!(
                    std::panic::catch_unwind(|| targets::run(target, &data)),
                    Ok(Some(true))
                )
            })
            .map(|f| f.display().to_string())
            .collect();
        assert!(
            rejected.is_empty(),
            "{target}: valid seeds rejected: {rejected:#?}"
        );
        panics.extend(p);
        let mut line = format!("{target}: {n} seeds ({ok} accepted)");
        for sub in ["corpus", "artifacts"] {
            let (n, ok, p) = replay(target, &root.join(sub).join(target));
            line.push_str(&format!(", {n} {sub} inputs ({ok} accepted)"));
            panics.extend(p);
        }
        println!("{line}");
    }
    assert!(panics.is_empty(), "inputs that panic: {panics:#?}");
}

/// The target bodies reject what they must: empty input, non-UTF-8 text,
/// a file of another kind.
#[test]
fn targets_reject_garbage() {
    for target in targets::TARGETS {
        // An empty rover config is every default, so valid.
        let empty_ok = target == "rover_config";
        assert_eq!(targets::run(target, b""), Some(empty_ok), "{target}");
        assert_eq!(targets::run(target, b"\xff\xfe"), Some(false), "{target}");
    }
    let model = std::fs::read(fuzz_dir().join("seeds/model_file/pendulum_policy_64.safetensors"))
        .expect("seed model file");
    assert_eq!(targets::run("checkpoint", &model), Some(false));
    assert_eq!(
        targets::run("model_file", &model[..model.len() - 1]),
        Some(false)
    );
}

/// Writes the seeds that no file of the repository provides, with the
/// library's own writers: model files of the other heads and options, the
/// rover config's defaults, and checkpoints of short real runs of
/// REINFORCE, the hybrid and cascade REINFORCE. Run once by hand
/// (`cargo test --test fuzz_corpus -- --ignored`); the files are committed.
#[test]
#[ignore = "writes fuzz/seeds; run by hand when the formats change"]
fn generate_seeds() {
    use std::sync::Arc;

    use caaps_core::model::{ModelMeta, save_policy, save_selector};
    use caaps_core::testing::{SignEnv, constant_policy, sign_registry};
    use caaps_core::{
        Activation, CostModel, Executor, Head, Mlp, MlpSelector, PolicySet, RolloutSpec,
        RunningNorm, SelectorTask,
    };

    let seeds = fuzz_dir().join("seeds");
    // Model files: a categorical policy with a normaliser, a relu selector
    // with candidate names.
    let mut r = caaps_core::rng::rng(1);
    let mut m = Mlp::new(4, &[8], 2, Activation::Tanh, Head::Categorical);
    m.init_orthogonal(0.01, &mut r);
    m.norm = Some(RunningNorm::from_stats(
        vec![0.1, -0.2, 0.0, 0.3],
        vec![1.0, 2.0, 0.5, 1.5],
        100.0,
    ));
    let meta = ModelMeta {
        env_id: Some("CartPole-v1".into()),
        name: Some("[8]".into()),
        ..Default::default()
    };
    save_policy(
        &seeds.join("model_file/gen_categorical_norm.safetensors"),
        &m,
        &meta,
    )
    .unwrap();
    let mut s = Mlp::new(3, &[4], 2, Activation::Relu, Head::Linear);
    s.init_orthogonal(1.0, &mut r);
    let meta = ModelMeta {
        env_id: Some("Pendulum-v1".into()),
        candidates: Some(vec!["[]".into(), "[64]".into()]),
        ..Default::default()
    };
    let sel = MlpSelector::from_mlp(s).unwrap();
    save_selector(
        &seeds.join("model_file/gen_selector_relu.safetensors"),
        &sel,
        &meta,
    )
    .unwrap();

    // The rover config's defaults, as a run writes them back.
    let text = caaps_obks::config::StudyConfig::default()
        .to_toml_string()
        .unwrap();
    std::fs::write(seeds.join("rover_config/gen_defaults.toml"), text).unwrap();

    // Checkpoints of short runs on the sign task (caaps_core::testing).
    let task = |w: f64| {
        let set = PolicySet::new(vec![
            ("A".into(), constant_policy(&[], 1.0)),
            ("B".into(), constant_policy(&[], -1.0)),
        ])
        .unwrap();
        SelectorTask::new(
            &sign_registry(),
            SignEnv::ID,
            Arc::new(set),
            &CostModel::Thesis,
            RolloutSpec {
                w,
                ..Default::default()
            },
            1,
            None,
        )
        .unwrap()
    };
    let ck = seeds.join("checkpoint");
    // PPO with a tiny policy (the real `[64]` run's checkpoint is a seed too).
    let ppo = caaps_pg::PpoConfig {
        updates: 1,
        frames_per_update: 64,
        n_minibatches: 2,
        n_epochs: 1,
        num_envs: 1,
        value_hidden: vec![2],
        ..Default::default()
    };
    let problem = caaps_pg::PpoProblem::new(&caaps_envs::registry(), "Pendulum-v1").unwrap();
    Executor::new(caaps_pg::Ppo::new(ppo, &[2]).unwrap(), 1)
        .checkpoint(ck.join("gen_ppo_tiny.json"), 1)
        .run(&problem)
        .unwrap();
    let rc = caaps_pg::ReinforceConfig {
        iterations: 2,
        episodes_per_iter: 2,
        ..Default::default()
    };
    Executor::new(caaps_pg::Reinforce::new(rc.clone()).unwrap(), 1)
        .checkpoint(ck.join("gen_reinforce.json"), 1)
        .run(&task(0.0))
        .unwrap();
    Executor::new(
        caaps_pg::Hybrid::new(caaps_pg::HybridConfig::default()).unwrap(),
        1,
    )
    .max_iters(2)
    .checkpoint(ck.join("gen_hybrid.json"), 1)
    .run(&task(0.0))
    .unwrap();
    let cascade = caaps_cascade::CascadeConfig {
        gate_hidden: vec![],
        ..Default::default()
    };
    let ctask = caaps_cascade::CascadeTask::new(&cascade, &task(0.1)).unwrap();
    Executor::new(caaps_cascade::CascadeReinforce::new(rc).unwrap(), 1)
        .checkpoint(ck.join("gen_cascade_reinforce.json"), 1)
        .run(&ctask)
        .unwrap();
}
