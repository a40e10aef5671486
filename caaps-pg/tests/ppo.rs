//! PPO: learning progress, exact resume, thread-independence, policy-set
//! files.

use caaps_core::model::load_policy;
use caaps_core::{Executor, Head, JsonlObserver};
use caaps_pg::{Ppo, PpoConfig, PpoProblem, evaluate_policy, train_policy_set};

fn tiny(updates: usize) -> PpoConfig {
    PpoConfig {
        updates,
        frames_per_update: 4000,
        n_minibatches: 8,
        clip_range_vf: None,
        ..Default::default()
    }
}

#[test]
fn learns_cartpole_in_seconds() {
    let reg = caaps_envs::registry();
    let problem = PpoProblem::new(&reg, "CartPole-v1").unwrap();
    let out = Executor::new(Ppo::new(tiny(10), &[64]).unwrap(), 1)
        .run(&problem)
        .unwrap();
    assert_eq!(out.state.frames, 40_000);
    let rep = evaluate_policy(&problem.maker, &out.state.policy, 20, 7).unwrap();
    eprintln!("CartPole after 40k frames: {:.1}", rep.task_return.mean);
    // a random policy scores about 22
    assert!(rep.task_return.mean > 150.0, "{}", rep.task_return.mean);
}

#[test]
fn resume_gives_the_uninterrupted_result() {
    let reg = caaps_envs::registry();
    let problem = PpoProblem::new(&reg, "Pendulum-v1").unwrap();
    let cfg = PpoConfig {
        updates: 4,
        frames_per_update: 400,
        n_minibatches: 4,
        n_epochs: 2,
        num_envs: 2,
        ..Default::default()
    };
    let full = Executor::new(Ppo::new(cfg.clone(), &[8]).unwrap(), 3)
        .run(&problem)
        .unwrap()
        .state;
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck.json");
    let jl = dir.path().join("curve.jsonl");
    Executor::new(Ppo::new(cfg.clone(), &[8]).unwrap(), 3)
        .max_iters(2)
        .checkpoint(&ck, 1)
        .observe(JsonlObserver::new(&jl))
        .run(&problem)
        .unwrap();
    let rest = Executor::new(Ppo::new(cfg, &[8]).unwrap(), 3)
        .checkpoint(&ck, 1)
        .observe(JsonlObserver::new(&jl))
        .run(&problem)
        .unwrap()
        .state;
    assert_eq!(
        serde_json::to_string(&rest).unwrap(),
        serde_json::to_string(&full).unwrap()
    );
    assert_eq!(std::fs::read_to_string(&jl).unwrap().lines().count(), 4);
}

#[test]
fn policy_set_files_do_not_depend_on_threads_and_are_not_retrained() {
    let reg = caaps_envs::registry();
    let cfg = PpoConfig {
        updates: 2,
        frames_per_update: 600,
        n_minibatches: 4,
        n_epochs: 2,
        ..Default::default()
    };
    let shapes = vec![vec![], vec![16]];
    let mut models = Vec::new();
    for threads in [1, 2] {
        let dir = tempfile::tempdir().unwrap();
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .unwrap();
        let paths = pool
            .install(|| train_policy_set(&cfg, &reg, "Pendulum-v1", &shapes, dir.path(), 5, false))
            .unwrap();
        assert_eq!(paths.len(), 2);
        assert!(paths[0].ends_with("policy_linear.safetensors"));
        assert!(paths[1].ends_with("policy_16.safetensors"));
        let (m, meta) = load_policy(&paths[1]).unwrap();
        assert_eq!(meta.env_id.as_deref(), Some("Pendulum-v1"));
        assert_eq!(meta.name.as_deref(), Some("[16]"));
        let record = meta
            .trained_with
            .as_ref()
            .expect("a PPO file records its training");
        assert_eq!(
            (record.trainer.as_deref(), record.env_id.as_deref()),
            (Some("ppo"), Some("Pendulum-v1"))
        );
        assert_eq!(record.seed, Some(caaps_pg::shape_seed(5, &[16])));
        assert_eq!(record.settings, serde_json::to_value(&cfg).unwrap());
        assert_eq!(m.head(), Head::Gaussian);
        assert!(m.norm.is_some());
        let curve = dir.path().join("policy_16.jsonl");
        assert_eq!(std::fs::read_to_string(&curve).unwrap().lines().count(), 2);
        // existing models are skipped: the curve is not rewritten
        std::fs::remove_file(&curve).unwrap();
        train_policy_set(&cfg, &reg, "Pendulum-v1", &shapes, dir.path(), 5, false).unwrap();
        assert!(!curve.exists());
        models.push(
            paths
                .iter()
                .map(|p| load_policy(p).unwrap().0)
                .collect::<Vec<_>>(),
        );
    }
    // safetensors metadata order is not fixed; the networks are equal
    assert!(
        models[0] == models[1],
        "policies differ between 1 and 2 threads"
    );
}

#[test]
fn eval_every_keeps_the_best_policy_without_changing_training() {
    let reg = caaps_envs::registry();
    let problem = PpoProblem::new(&reg, "CartPole-v1").unwrap();
    let plain = tiny(6);
    let select = PpoConfig {
        eval_every: 2,
        eval_episodes: 3,
        ..plain.clone()
    };
    let dir = tempfile::tempdir().unwrap();
    let jl = dir.path().join("curve.jsonl");
    let a = Executor::new(Ppo::new(plain.clone(), &[16]).unwrap(), 4)
        .run(&problem)
        .unwrap()
        .state;
    let b = Executor::new(Ppo::new(select.clone(), &[16]).unwrap(), 4)
        .observe(JsonlObserver::new(&jl))
        .run(&problem)
        .unwrap()
        .state;
    // the evaluations change nothing in the training itself
    assert_eq!(a.policy, b.policy);
    assert!(a.best.is_none());
    // evaluated after updates 2, 4 and 6; the kept one is the best of them
    let evals: Vec<(usize, f64)> = std::fs::read_to_string(&jl)
        .unwrap()
        .lines()
        .filter_map(|l| {
            let v: serde_json::Value = serde_json::from_str(l).unwrap();
            v.get("eval_return").map(|r| {
                (
                    v["iter"].as_u64().unwrap() as usize + 1,
                    r.as_f64().unwrap(),
                )
            })
        })
        .collect();
    assert_eq!(evals.iter().map(|e| e.0).collect::<Vec<_>>(), vec![2, 4, 6]);
    let best = b.best.as_ref().unwrap();
    let max = evals.iter().map(|e| e.1).fold(f64::MIN, f64::max);
    assert_eq!(best.mean_return, max);
    let first_max = evals.iter().find(|e| e.1 == max).unwrap().0;
    assert_eq!(best.update, first_max);
    // the kept policy really scores what was recorded for it
    let rep = evaluate_policy(&problem.maker, &best.policy, 3, 0x5E1E_C7ED_BE57).unwrap();
    assert_eq!(rep.task_return.mean, best.mean_return);
    assert_eq!(b.selected_policy(), &best.policy);

    // the policy-set file is the kept policy, with its update in the metadata
    let paths = train_policy_set(
        &select,
        &reg,
        "CartPole-v1",
        &[vec![16]],
        dir.path(),
        4,
        false,
    )
    .unwrap();
    let (m, meta) = load_policy(&paths[0]).unwrap();
    let u: usize = meta.extra["selected_update"].parse().unwrap();
    assert!([2, 4, 6].contains(&u));
    let r: f64 = meta.extra["selected_eval_return"].parse().unwrap();
    assert_eq!(
        evaluate_policy(&problem.maker, &m, 3, 0x5E1E_C7ED_BE57)
            .unwrap()
            .task_return
            .mean,
        r
    );

    // impossible settings are refused by name
    let bad = PpoConfig {
        eval_every: 5,
        eval_episodes: 0,
        ..plain
    };
    let e = Ppo::new(bad, &[16]).err().unwrap().to_string();
    assert!(e.contains("eval_episodes"), "{e}");
}

#[test]
fn a_model_file_trained_with_other_settings_is_not_reused() {
    let reg = caaps_envs::registry();
    let cfg = PpoConfig {
        updates: 1,
        frames_per_update: 200,
        n_minibatches: 2,
        n_epochs: 1,
        ..Default::default()
    };
    let dir = tempfile::tempdir().unwrap();
    let shapes = vec![vec![8]];
    train_policy_set(&cfg, &reg, "Pendulum-v1", &shapes, dir.path(), 5, false).unwrap();
    // the same settings: reused
    train_policy_set(&cfg, &reg, "Pendulum-v1", &shapes, dir.path(), 5, false).unwrap();
    let longer = PpoConfig {
        updates: 2,
        ..cfg.clone()
    };
    let e = train_policy_set(&longer, &reg, "Pendulum-v1", &shapes, dir.path(), 5, false)
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("policy_8.safetensors") && e.contains("updates: 1 -> 2"),
        "{e}"
    );
    let e = train_policy_set(&cfg, &reg, "Pendulum-v1", &shapes, dir.path(), 6, false)
        .unwrap_err()
        .to_string();
    assert!(e.contains("seed: "), "{e}");
}

#[test]
fn a_finetuning_starts_from_the_policy_and_warms_up_the_value_first() {
    let reg = caaps_envs::registry();
    let problem = PpoProblem::new(&reg, "CartPole-v1").unwrap();
    let trained = Executor::new(Ppo::new(tiny(3), &[16]).unwrap(), 1)
        .run(&problem)
        .unwrap()
        .state
        .policy;
    let cfg = PpoConfig {
        value_warmup: 2,
        ..tiny(3)
    };
    let ft = || {
        Ppo::new(cfg.clone(), &[16])
            .unwrap()
            .starting_from(trained.clone())
            .unwrap()
    };
    // During the warm-up only the value network moves.
    let warm = Executor::new(ft(), 5)
        .max_iters(2)
        .run(&problem)
        .unwrap()
        .state;
    let params = |m: &caaps_core::Mlp| (m.params_flat(), m.log_std.clone());
    assert_eq!(params(&warm.policy), params(&trained));
    assert_eq!(warm.frames, 8000);
    // After it, the policy trains from where it was.
    let done = Executor::new(ft(), 5).run(&problem).unwrap().state;
    assert_ne!(params(&done.policy), params(&trained));
    let rep = evaluate_policy(&problem.maker, &done.policy, 10, 7).unwrap();
    assert!(rep.task_return.mean > 100.0, "{}", rep.task_return.mean);
    // A checkpoint of a run from another starting policy is refused.
    let dir = tempfile::tempdir().unwrap();
    let ck = dir.path().join("ck.json");
    Executor::new(ft(), 5)
        .max_iters(1)
        .checkpoint(&ck, 1)
        .run(&problem)
        .unwrap();
    let mut other = trained.clone();
    let mut w = other.params_flat();
    w[0] += 0.5;
    other.set_params_flat(&w).unwrap();
    let fresh = Ppo::new(cfg.clone(), &[16]).unwrap().starting_from(other);
    let res = Executor::new(fresh.unwrap(), 5)
        .checkpoint(&ck, 1)
        .run(&problem);
    assert!(res.is_err(), "a checkpoint of another start was resumed");
}

#[test]
fn a_starting_policy_that_does_not_fit_is_refused() {
    let reg = caaps_envs::registry();
    let problem = PpoProblem::new(&reg, "CartPole-v1").unwrap();
    let p = Executor::new(Ppo::new(tiny(1), &[16]).unwrap(), 1)
        .run(&problem)
        .unwrap()
        .state
        .policy;
    // another shape
    let e = Ppo::new(tiny(1), &[8])
        .unwrap()
        .starting_from(p.clone())
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("[16]") && e.to_string().contains("[8]"),
        "{e}"
    );
    // another environment (CartPole's policy on Pendulum)
    let pend = PpoProblem::new(&reg, "Pendulum-v1").unwrap();
    let t = Ppo::new(tiny(1), &[16])
        .unwrap()
        .starting_from(p.clone())
        .unwrap();
    let e = Executor::new(t, 1).run(&pend).err().unwrap();
    assert!(e.to_string().contains("starting policy"), "{e}");
    // a normaliser mismatch
    let no_norm = PpoConfig {
        normalize_obs: false,
        ..tiny(1)
    };
    let e = Ppo::new(no_norm, &[16])
        .unwrap()
        .starting_from(p)
        .err()
        .unwrap();
    assert!(e.to_string().contains("normalize_obs"), "{e}");
    // a warm-up as long as the run
    let e = Ppo::new(
        PpoConfig {
            value_warmup: 1,
            ..tiny(1)
        },
        &[16],
    )
    .err()
    .unwrap();
    assert!(e.to_string().contains("value_warmup"), "{e}");
}

/// A policy file written before the record (its `trainer`, `seed` and
/// `ppo_config` keys in the metadata) is checked as it was: reused under
/// the same settings, also when it lacks a field the config leaves at its
/// default, and refused under others, naming the fields.
#[test]
fn an_old_policy_file_is_checked_field_by_field() {
    use caaps_core::model::{ModelMeta, save_policy};
    use caaps_pg::{PgError, check_policy_file, shape_seed, shape_stem};
    let dir = tempfile::tempdir().unwrap();
    let cfg = PpoConfig {
        updates: 3,
        learning_rate: 1e-3,
        ..Default::default()
    };
    // The config as an older build wrote it: without `eval_every`.
    let mut recorded = serde_json::to_value(&cfg).unwrap();
    recorded.as_object_mut().unwrap().remove("eval_every");
    let mut meta = ModelMeta {
        env_id: Some("Pendulum-v1".into()),
        ..Default::default()
    };
    for (k, v) in [
        ("trainer", "ppo".to_string()),
        ("seed", shape_seed(9, &[]).to_string()),
        ("ppo_config", recorded.to_string()),
        ("frames", "6144".to_string()),
    ] {
        meta.extra.insert(k.into(), v);
    }
    let pi = caaps_core::Mlp::new(3, &[], 1, caaps_core::Activation::Tanh, Head::Gaussian);
    save_policy(
        &dir.path().join(format!("{}.safetensors", shape_stem(&[]))),
        &pi,
        &meta,
    )
    .unwrap();
    check_policy_file(&cfg, "Pendulum-v1", &[], dir.path(), 9).unwrap();
    let other = PpoConfig {
        eval_every: 2,
        gamma: 0.9,
        ..cfg.clone()
    };
    let e = check_policy_file(&other, "Pendulum-v1", &[], dir.path(), 10).unwrap_err();
    let PgError::StaleModel { diff, .. } = &e else {
        panic!("{e}");
    };
    let fields: Vec<&str> = diff.iter().map(|d| d.field.as_str()).collect();
    assert_eq!(fields, ["seed", "eval_every", "gamma"], "{e}");
    let text = e.to_string();
    assert!(
        // (`eval_every` is serialised only when set: off is "unset")
        text.contains("eval_every: (unset) -> 2") && text.contains("gamma: 0.99 -> 0.9"),
        "{text}"
    );
}
