//! Meta-policy rollout throughput on Pendulum-v1: a randomly initialised
//! thesis selector over the four candidate shapes `[]`, `[64]`, `[64, 64]`,
//! `[64, 64, 64]` (the same setting as `scripts/peers/caaps_numpy_peer.py`),
//! and the inference time per step of the meta-policy against the largest
//! policy alone.
//!
//! `cargo bench --bench rollout`; the numpy peer to run beside it is
//! `scripts/peers/caaps_numpy_peer.py Pendulum-v1` (docs/RESULTS.md, "Meta-policy
//! rollout against the numpy peer", has both and the ratio).

use std::hint::black_box;
use std::sync::Arc;

use caaps::core::rng::rng;
use caaps::core::{
    Activation, Agent, CostModel, Head, MetaPolicy, Mlp, MlpSelector, Policy, PolicySet,
    RolloutSpec, SelectMode, run_episode,
};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn set() -> Arc<PolicySet> {
    let shapes: [&[usize]; 4] = [&[], &[64], &[64, 64], &[64, 64, 64]];
    let mut r = rng(0);
    let members = shapes
        .iter()
        .map(|h| {
            let mut m = Mlp::new(3, h, 1, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut r);
            (format!("{h:?}"), m)
        })
        .collect();
    Arc::new(PolicySet::new(members).unwrap())
}

fn bench(c: &mut Criterion) {
    let set = set();
    let costs: Arc<[f64]> = set.costs(&CostModel::Thesis).unwrap().p.into();
    let mut sel = MlpSelector::thesis(3, 4);
    let mut r = rng(1);
    let mut net = sel.net().clone();
    net.init_normal(&mut r);
    sel = MlpSelector::from_mlp(net).unwrap();
    let reg = caaps::envs::registry();
    let spec = RolloutSpec::default();

    let mut g = c.benchmark_group("pendulum rollout");
    g.throughput(Throughput::Elements(200));
    let mut env = reg.make("Pendulum-v1").unwrap();
    let mut meta = MetaPolicy::new(sel.clone(), set.clone(), costs.clone(), SelectMode::Argmax);
    let mut seed = 0u64;
    g.bench_function("meta-policy episode (200 steps)", |b| {
        b.iter(|| {
            seed += 1;
            black_box(
                run_episode(env.as_mut(), &mut meta, seed, &spec, None)
                    .unwrap()
                    .task_return,
            )
        })
    });
    g.finish();

    // Inference only: the meta-policy (selector + chosen candidate) against
    // the largest candidate on the same observations.
    let mut g = c.benchmark_group("inference per step");
    let obs: Vec<[f64; 3]> = (0..256)
        .map(|i| {
            let t = i as f64 * 0.1;
            [t.cos(), t.sin(), (t * 0.7).sin() * 8.0]
        })
        .collect();
    g.throughput(Throughput::Elements(obs.len() as u64));
    let mut meta = MetaPolicy::new(sel, set.clone(), costs, SelectMode::Argmax);
    let mut a = [0.0];
    let mut rr = rng(2);
    g.bench_function("meta-policy", |b| {
        b.iter(|| {
            for o in &obs {
                black_box(meta.act(o, &mut a, &mut rr));
            }
        })
    });
    let large = set.get(3);
    g.bench_function("largest policy [64,64,64]", |b| {
        b.iter(|| {
            for o in &obs {
                large.act(o, &mut a);
                black_box(a[0]);
            }
        })
    });
    g.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
