//! The cascade: its accounting, CEM and REINFORCE on a task whose right
//! cascade is known, determinism, resume and model files.

mod common;

use std::sync::Arc;

use caaps_cascade::{
    Cascade, CascadeConfig, CascadeReinforce, CascadeTask, CascadeTrainer, GateMode, load_cascade,
    train_cascade,
};
use caaps_cem::CemConfig;
use caaps_core::model::ModelMeta;
use caaps_core::rng::rng;
use caaps_core::{Activation, Agent, Executor, Head, Mlp, PolicySet, RolloutSpec, SelectorTask};
use caaps_pg::ReinforceConfig;
use common::{STEPS, seeds, sign_task};

fn gate(d: usize, bias: f32) -> Mlp {
    let mut g = Mlp::new(d, &[], 1, Activation::Tanh, Head::Linear);
    g.layers_mut()[0].b[0] = bias;
    g
}

/// Three stages; a step that escalates twice pays for three stages and two
/// gates, one that stops at stage 0 for one stage and one gate.
#[test]
fn a_step_pays_for_every_stage_and_gate_it_ran() {
    let mut r = rng(1);
    let shapes: [&[usize]; 3] = [&[], &[16], &[16, 16]];
    let members = shapes
        .iter()
        .map(|h| {
            let mut m = Mlp::new(3, h, 1, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut r);
            (format!("{h:?}"), m)
        })
        .collect();
    let set = Arc::new(PolicySet::new(members).unwrap());
    let f = set.flops();
    assert_eq!(f, vec![6, 2 * (48 + 16), 2 * (48 + 256 + 16)]);
    let costs: Arc<[f64]> = vec![0.1, 0.4, 1.0].into();
    let gflops = gate(4, 0.0).flops();
    assert_eq!(gflops, 8);
    let obs = [0.3, -0.2, 0.5];
    let mut a = [0.0];
    for (bias, exit, stages_run, gates_run) in [(1.0, 2, 3, 2), (-1.0, 0, 1, 1)] {
        let gates: Arc<[Mlp]> = vec![gate(4, bias), gate(4, bias)].into();
        let mut c = Cascade::new(
            set.clone(),
            vec![0, 1, 2].into(),
            gates,
            costs.clone(),
            0.05,
            GateMode::Deterministic,
        )
        .unwrap();
        let d = c.act(&obs, &mut a, &mut rng(0));
        assert_eq!(d.candidate, exit);
        assert_eq!(d.policy_flops, f[..stages_run].iter().sum::<u64>());
        assert_eq!(d.selector_flops, gates_run as u64 * gflops);
        let want = costs[..stages_run].iter().sum::<f64>() + 0.05 * gates_run as f64;
        assert!((d.cost - want).abs() < 1e-12, "{} vs {want}", d.cost);
        // the action applied is the exit stage's own
        let mut b = [0.0];
        caaps_core::Policy::act(set.get(exit), &obs, &mut b);
        assert_eq!(a, b);
    }
    // wrong number of gates, wrong gate input
    let one: Arc<[Mlp]> = vec![gate(4, 0.0)].into();
    assert!(
        Cascade::new(
            set.clone(),
            vec![0, 1, 2].into(),
            one,
            costs.clone(),
            0.0,
            GateMode::Deterministic
        )
        .is_err()
    );
    let wrong: Arc<[Mlp]> = vec![gate(3, 0.0), gate(3, 0.0)].into();
    assert!(
        Cascade::new(
            set,
            vec![0, 1, 2].into(),
            wrong,
            costs,
            0.0,
            GateMode::Deterministic
        )
        .is_err()
    );
}

fn cfg() -> CascadeConfig {
    CascadeConfig {
        gate_hidden: vec![],
        ..Default::default()
    }
}

fn spec() -> RolloutSpec {
    RolloutSpec {
        w: 0.1,
        ..Default::default()
    }
}

fn cem() -> CascadeTrainer {
    CascadeTrainer::Cem(
        CemConfig::default()
            .samples(30)
            .elites(6)
            .epochs(8)
            .init_var(1.0),
    )
}

fn reinforce(iters: usize) -> CascadeTrainer {
    CascadeTrainer::Reinforce(ReinforceConfig {
        iterations: iters,
        episodes_per_iter: 8,
        learning_rate: 0.05,
        ..Default::default()
    })
}

fn check_learnt(task: &SelectorTask, trained: &caaps_cascade::TrainedCascade, min_return: f64) {
    let rep = trained
        .evaluate(&task.maker, &seeds(50), &task.spec)
        .unwrap();
    eprintln!(
        "{}: return {:.2}, policy FLOPs/step {:.1}, gate FLOPs/step {:.1}, usage {:?}",
        trained.trainer,
        rep.task_return.mean,
        rep.policy_flops_per_step,
        rep.selector_flops_per_step,
        rep.usage
    );
    assert!(
        rep.task_return.mean >= min_return,
        "{}",
        rep.task_return.mean
    );
    // escalating about half of the time: 2 + 0.5 * 32 FLOPs, one gate always
    assert!((rep.policy_flops_per_step - 18.0).abs() < 3.0);
    assert_eq!(rep.selector_flops_per_step, 2.0 * 2.0);
    assert!((rep.usage[1] - 0.5).abs() < 0.1, "{:?}", rep.usage);
}

#[test]
fn cem_learns_to_escalate_exactly_when_the_cheap_stage_is_wrong() {
    let task = sign_task(spec(), 4);
    let t = train_cascade(&cfg(), &task, &cem(), 3, None, None).unwrap();
    check_learnt(&task, &t, 0.97 * STEPS as f64);
}

#[test]
fn reinforce_learns_to_escalate_exactly_when_the_cheap_stage_is_wrong() {
    let task = sign_task(spec(), 1);
    let t = train_cascade(&cfg(), &task, &reinforce(80), 3, None, None).unwrap();
    check_learnt(&task, &t, 0.9 * STEPS as f64);
    assert!(t.last_metrics.get("escalation_rate").is_some());
}

/// A large cost weight makes escalation not worth it: the cascade stays at
/// the cheap stage.
#[test]
fn a_large_cost_weight_stops_escalation() {
    let spec = RolloutSpec {
        w: 3.0,
        ..Default::default()
    };
    let task = sign_task(spec, 4);
    let t = train_cascade(&cfg(), &task, &cem(), 5, None, None).unwrap();
    let rep = t.evaluate(&task.maker, &seeds(20), &spec).unwrap();
    assert!(rep.usage[1] < 0.05, "{:?}", rep.usage);
}

fn in_pool<T: Send>(threads: usize, f: impl FnOnce() -> T + Send) -> T {
    rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .unwrap()
        .install(f)
}

#[test]
fn results_do_not_depend_on_the_thread_count() {
    let task = sign_task(spec(), 2);
    for trainer in [
        CascadeTrainer::Cem(CemConfig::default().samples(10).elites(3).epochs(2)),
        reinforce(3),
    ] {
        let one = in_pool(1, || {
            train_cascade(&cfg(), &task, &trainer, 11, None, None).unwrap()
        });
        let two = in_pool(2, || {
            train_cascade(&cfg(), &task, &trainer, 11, None, None).unwrap()
        });
        assert_eq!(one.params, two.params, "{}", trainer.kind());
        let other = train_cascade(&cfg(), &task, &trainer, 12, None, None).unwrap();
        assert_ne!(one.params, other.params);
    }
}

#[test]
fn reinforce_resumes_to_the_uninterrupted_result() {
    let dir = tempfile::tempdir().unwrap();
    let task = CascadeTask::new(&cfg(), &sign_task(spec(), 1)).unwrap();
    let rc = ReinforceConfig {
        iterations: 6,
        ..Default::default()
    };
    let full = Executor::new(CascadeReinforce::new(rc.clone()).unwrap(), 9)
        .run(&task)
        .unwrap()
        .state;
    let ck = dir.path().join("ck.json");
    Executor::new(CascadeReinforce::new(rc.clone()).unwrap(), 9)
        .max_iters(3)
        .checkpoint(&ck, 1)
        .run(&task)
        .unwrap();
    let rest = Executor::new(CascadeReinforce::new(rc).unwrap(), 9)
        .checkpoint(&ck, 1)
        .run(&task)
        .unwrap()
        .state;
    assert_eq!(rest.params(), full.params());
    assert_eq!(rest.iters, 6);
}

#[test]
fn checkpoints_and_metrics_files_are_written() {
    let dir = tempfile::tempdir().unwrap();
    let task = sign_task(spec(), 1);
    let trainer = CascadeTrainer::Cem(CemConfig::default().samples(6).elites(2).epochs(3));
    let ck = dir.path().join("ck.json");
    let m = dir.path().join("m.jsonl");
    let a = train_cascade(&cfg(), &task, &trainer, 1, Some(&ck), Some(&m)).unwrap();
    assert!(ck.exists());
    assert_eq!(std::fs::read_to_string(&m).unwrap().lines().count(), 3);
    // resuming a finished run gives the same gates
    let b = train_cascade(&cfg(), &task, &trainer, 1, Some(&ck), None).unwrap();
    assert_eq!(a.params, b.params);
}

#[test]
fn gates_round_trip_through_model_files() {
    let dir = tempfile::tempdir().unwrap();
    let task = sign_task(spec(), 2);
    let c = CascadeConfig {
        gate_hidden: vec![3],
        min_dwell: 2,
        ..Default::default()
    };
    let trainer = CascadeTrainer::Cem(CemConfig::default().samples(8).elites(2).epochs(2));
    let t = train_cascade(&c, &task, &trainer, 2, None, None).unwrap();
    let folder = dir.path().join("cascade");
    let meta = ModelMeta {
        env_id: Some(task.env_id.clone()),
        ..Default::default()
    };
    t.save(&folder, &meta).unwrap();
    let back = load_cascade(&folder, &task).unwrap();
    assert_eq!(back.params, t.params);
    assert_eq!(back.factory.min_dwell, 2);
    assert_eq!(&*back.factory.stages, &*t.factory.stages);
    assert_eq!(back.trainer, "cem");
    let s = seeds(5);
    let r1 = t.evaluate(&task.maker, &s, &task.spec).unwrap();
    let r2 = back.evaluate(&task.maker, &s, &task.spec).unwrap();
    assert_eq!(r1, r2);
    // a selector-shaped file is not a cascade
    let (m, _) = (Mlp::new(1, &[], 2, Activation::Tanh, Head::Linear), ());
    let other = dir.path().join("other");
    std::fs::create_dir_all(&other).unwrap();
    caaps_core::model::save_mlp(
        &caaps_cascade::gate_path(&other, 0),
        &m,
        caaps_core::ModelKind::Selector,
        &ModelMeta::default(),
    )
    .unwrap();
    let e = load_cascade(&other, &task).unwrap_err();
    assert!(e.to_string().contains("missing"), "{e}");
}

/// The factory is a core `AgentFactory`: `RolloutObjective` scores it, and
/// its fitness is the mean augmented return of core's rollout.
#[test]
fn the_factory_is_a_core_agent_factory() {
    let task = CascadeTask::new(&cfg(), &sign_task(spec(), 3)).unwrap();
    let obj = task.objective().unwrap();
    use caaps_core::{AgentFactory, Objective};
    assert_eq!(obj.dim(), task.factory.num_params());
    assert_eq!(obj.dim(), 3);
    // escalate when x < 0: z = -10 x
    let good = obj.fitness(&[-10.0, 0.0, 0.0], 5).unwrap();
    let never = obj.fitness(&[0.0, 0.0, -1.0], 5).unwrap();
    assert!(good > never + 3.0, "{good} vs {never}");
}
