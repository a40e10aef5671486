//! Rollout accounting, evaluation and objective determinism on a toy task.

use std::sync::Arc;

use caaps_core::{
    Activation, Agent, CostModel, Env, EnvRegistry, Evaluator, Head, Layer, MetaPolicy, Mlp,
    MlpSelector, Objective, PolicySet, RayonEvaluator, RolloutSpec, SelectMode, SelectorTask,
    SerialEvaluator, Space, Step, evaluate, rng::rng, run_episode,
};
use rand::RngExt;

/// x in [-1, 1], action pushes it; reward -x^2; 20 steps.
struct Line {
    x: f64,
    obs: [f64; 1],
    t: usize,
    rng: caaps_core::Rng,
    os: Space,
    acs: Space,
}

impl Line {
    fn new() -> Self {
        Line {
            x: 0.0,
            obs: [0.0],
            t: 0,
            rng: rng(0),
            os: Space::uniform_box(1, -1.0, 1.0),
            acs: Space::uniform_box(1, -1.0, 1.0),
        }
    }
}

impl Env for Line {
    fn id(&self) -> &str {
        "Line-v0"
    }
    fn observation_space(&self) -> &Space {
        &self.os
    }
    fn action_space(&self) -> &Space {
        &self.acs
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(20)
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        if let Some(s) = seed {
            self.rng = rng(s);
        }
        self.x = self.rng.random_range(-1.0..1.0);
        self.t = 0;
        self.obs = [self.x];
        &self.obs
    }
    fn step(&mut self, action: &[f64]) -> caaps_core::Result<Step<'_>> {
        self.acs.check_action(action)?;
        let a = action[0].clamp(-1.0, 1.0);
        self.x = (self.x + 0.1 * a).clamp(-1.0, 1.0);
        self.t += 1;
        self.obs = [self.x];
        Ok(Step {
            obs: &self.obs,
            reward: -self.x * self.x,
            terminated: false,
            truncated: self.t >= 20,
        })
    }
    fn state(&self) -> Vec<f64> {
        vec![self.x]
    }
    fn set_state(&mut self, s: &[f64]) -> caaps_core::Result<()> {
        self.x = s[0];
        self.obs = [self.x];
        Ok(())
    }
    fn obs(&self) -> &[f64] {
        &self.obs
    }
}

/// A linear policy a = g x.
fn gain(g: f32) -> Mlp {
    let mut l = Layer::zeros(1, 1);
    l.w[0] = g;
    Mlp::from_layers(vec![l], Activation::Tanh, Head::Gaussian, vec![0.0], None).unwrap()
}

fn registry() -> EnvRegistry {
    let mut r = EnvRegistry::new();
    r.register("Line-v0", "toy", || Box::new(Line::new()));
    r
}

#[test]
fn accounting_of_a_meta_policy() {
    let big = Mlp::new(1, &[4], 1, Activation::Tanh, Head::Gaussian);
    let set =
        Arc::new(PolicySet::new(vec![("g".into(), gain(-1.0)), ("big".into(), big)]).unwrap());
    // Selector with zero hidden weights and output bias favouring candidate 1.
    let mut sel = MlpSelector::with_hidden(1, &[], 2);
    let n = sel.num_params();
    let mut p = vec![0.0; n];
    p[n - 1] = 1.0;
    sel.set_params_flat(&p).unwrap();
    let costs = set.costs(&CostModel::Linear).unwrap();
    let mut meta = MetaPolicy::new(sel, set.clone(), costs.p.clone().into(), SelectMode::Argmax);
    let spec = RolloutSpec {
        w: 0.5,
        gamma: 1.0,
        ..Default::default()
    };
    let mut env = Line::new();
    let st = run_episode(&mut env, &mut meta, 3, &spec, None).unwrap();
    assert_eq!(st.length, 20);
    assert_eq!(st.usage, vec![0, 20]);
    assert_eq!(st.switches, 0);
    assert_eq!(st.policy_flops, 20.0 * set.get(1).flops() as f64);
    assert_eq!(st.selector_flops, 20.0 * 4.0);
    assert!((st.augmented_return - (st.task_return - 0.5 * 20.0)).abs() < 1e-9);
    // min dwell skips the selector while a choice is held: it runs at step
    // 0, is skipped for steps 1-4, then runs at every step (no switch).
    let mut held = meta.clone().with_min_dwell(5);
    let st2 = run_episode(&mut env, &mut held, 3, &spec, None).unwrap();
    assert_eq!(st2.selector_flops, 16.0 * 4.0);
    let _ = held.num_candidates();
}

#[test]
fn objective_is_thread_count_independent() {
    let set =
        Arc::new(PolicySet::new(vec![("a".into(), gain(-1.0)), ("b".into(), gain(1.0))]).unwrap());
    let task = SelectorTask::new(
        &registry(),
        "Line-v0",
        set,
        &CostModel::Thesis,
        RolloutSpec::default(),
        3,
        None,
    )
    .unwrap();
    let obj = task.objective(SelectMode::Softmax { temperature: 1.0 });
    let mut r = rng(9);
    let pop: Vec<Vec<f64>> = (0..16)
        .map(|_| (0..obj.dim()).map(|_| r.random_range(-1.0..1.0)).collect())
        .collect();
    let seeds: Vec<u64> = (0..16).collect();
    let a = SerialEvaluator.evaluate(&obj, &pop, &seeds).unwrap();
    let b = RayonEvaluator::with_threads(1)
        .unwrap()
        .evaluate(&obj, &pop, &seeds)
        .unwrap();
    let c = RayonEvaluator::with_threads(2)
        .unwrap()
        .evaluate(&obj, &pop, &seeds)
        .unwrap();
    assert_eq!(a, b);
    assert_eq!(a, c);
    assert!(SerialEvaluator.evaluate(&obj, &pop[..2], &seeds).is_err());
    assert!(
        SerialEvaluator
            .evaluate(&obj, &[vec![0.0; 3]], &[0])
            .is_err()
    );
    // the better candidate (gain -1 drives x to 0) wins under evaluation
    let maker = registry().maker("Line-v0").unwrap();
    let spec = RolloutSpec::default();
    let seeds: Vec<u64> = (100..140).collect();
    let ga = Arc::new(gain(-1.0));
    let gb = Arc::new(gain(1.0));
    let ra = evaluate(
        &maker,
        || Ok(Box::new(caaps_core::SinglePolicyAgent::new(ga.clone(), 0, 1.0)) as Box<dyn Agent>),
        &seeds,
        &spec,
    )
    .unwrap();
    let rb = evaluate(
        &maker,
        || Ok(Box::new(caaps_core::SinglePolicyAgent::new(gb.clone(), 1, 1.0)) as Box<dyn Agent>),
        &seeds,
        &spec,
    )
    .unwrap();
    assert!(ra.task_return.mean > rb.task_return.mean);
    assert_eq!(ra.episodes.len(), 40);
    assert!(ra.task_return.ci95 > 0.0);
    // bad settings are named
    let bad = RolloutSpec {
        gamma: 1.5,
        ..Default::default()
    };
    assert!(bad.validate().unwrap_err().to_string().contains("gamma"));
}
