//! CEM on the CAAPS selector objective, on a task whose right choice per
//! state is known: on a line, candidate 0 pushes left and is right only
//! for `x > 0`, candidate 1 pushes right and is right only for `x < 0`.

use std::sync::Arc;

use caaps_cem::{Cem, CemConfig};
use caaps_core::{
    Activation, BlackBox, CoreError, CostModel, Env, EnvRegistry, Executor, Head, Mlp, PolicySet,
    RayonEvaluator, RolloutSpec, SelectMode, SelectorTask, Space, Step, rng::rng, run_episode,
};
use rand::RngExt;

/// `x' = x + 0.2 clip(a, -1, 1)`, reward `-|x'|`, 15 steps from
/// `x ~ U(-1.5, 1.5)`.
struct Line {
    x: [f64; 1],
    steps: usize,
    obs_space: Space,
    act_space: Space,
}

impl Line {
    const ID: &'static str = "Line-v0";
    fn new() -> Self {
        let mut l = Line {
            x: [0.0],
            steps: 0,
            obs_space: Space::uniform_box(1, -2.0, 2.0),
            act_space: Space::uniform_box(1, -1.0, 1.0),
        };
        l.reset(Some(0));
        l
    }
}

impl Env for Line {
    fn id(&self) -> &str {
        Self::ID
    }
    fn observation_space(&self) -> &Space {
        &self.obs_space
    }
    fn action_space(&self) -> &Space {
        &self.act_space
    }
    fn max_episode_steps(&self) -> Option<usize> {
        Some(15)
    }
    fn reset(&mut self, seed: Option<u64>) -> &[f64] {
        let mut r = rng(seed.unwrap_or(0));
        self.x = [r.random_range(-1.5..1.5)];
        self.steps = 0;
        &self.x
    }
    fn step(&mut self, action: &[f64]) -> caaps_core::Result<Step<'_>> {
        if action.len() != 1 || action[0].is_nan() {
            return Err(CoreError::InvalidAction(format!("{action:?}")));
        }
        self.x[0] += 0.2 * action[0].clamp(-1.0, 1.0);
        self.steps += 1;
        Ok(Step {
            obs: &self.x,
            reward: -self.x[0].abs(),
            terminated: false,
            truncated: self.steps >= 15,
        })
    }
    fn state(&self) -> Vec<f64> {
        self.x.to_vec()
    }
    fn set_state(&mut self, state: &[f64]) -> caaps_core::Result<()> {
        self.x = [state[0]];
        Ok(())
    }
    fn obs(&self) -> &[f64] {
        &self.x
    }
}

/// A constant policy `a = bias`.
fn constant(bias: f64) -> Mlp {
    let mut m = Mlp::new(1, &[], 1, Activation::Tanh, Head::Gaussian);
    m.set_params_flat(&[0.0, bias]).unwrap();
    m
}

#[test]
fn cem_learns_the_right_choice_per_state() {
    let mut reg = EnvRegistry::new();
    reg.register(Line::ID, "a point on a line", || Box::new(Line::new()));
    let set = Arc::new(
        PolicySet::new(vec![
            ("left".into(), constant(-1.0)),
            ("right".into(), constant(1.0)),
        ])
        .unwrap(),
    );
    let task = SelectorTask::new(
        &reg,
        Line::ID,
        set,
        &CostModel::Thesis,
        RolloutSpec::default(),
        10,
        None,
    )
    .unwrap();
    let objective = task.objective(SelectMode::Argmax);
    let evaluator = RayonEvaluator::global();
    // 100 samples x 10 rollouts x 15 steps x 15 epochs = 225k steps.
    // Common random numbers: every sample of an epoch starts from the same
    // ten states, so the ranking sees the selectors' differences and not
    // the luck of the starts. It matters here: the boundary has to land
    // within a few hundredths of 0, and with independent seeds (the
    // default) seeds 1-5 reach 93-100% accuracy, with CRN 98-100%.
    let cfg = CemConfig::default()
        .samples(100)
        .elites(10)
        .epochs(15)
        .common_random_numbers(true);
    let cem = Cem::new(cfg).unwrap();
    let keep = cem.clone();
    let out = Executor::new(cem, 2024)
        .run(&BlackBox::new(&objective, &evaluator))
        .unwrap();
    let params = keep.solution(&out.state).to_vec();

    // Score the selector on fresh episodes: which candidate acted where.
    let mut env = Line::new();
    let mut agent = task.factory.meta_policy(&params).unwrap();
    let (mut right, mut total) = (0usize, 0usize);
    let mut trained_return = 0.0;
    for s in 0..200u64 {
        let mut rec = Vec::new();
        let st = run_episode(
            &mut env,
            &mut agent,
            1_000_000 + s,
            &RolloutSpec::default(),
            Some(&mut rec),
        )
        .unwrap();
        trained_return += st.task_return;
        for r in &rec {
            let want = if r.obs[0] > 0.0 { 0 } else { 1 };
            right += (r.candidate == want) as usize;
            total += 1;
        }
    }
    let accuracy = right as f64 / total as f64;
    assert!(
        accuracy >= 0.95,
        "picked the right candidate in {:.1}% of {total} states",
        100.0 * accuracy
    );

    // and it beats either candidate alone by far
    for k in 0..2 {
        let mut single = caaps_core::SinglePolicyAgent::new(task.factory.set.get_arc(k), k, 0.0);
        let single_return: f64 = (0..200u64)
            .map(|s| {
                run_episode(
                    &mut env,
                    &mut single,
                    1_000_000 + s,
                    &RolloutSpec::default(),
                    None,
                )
                .unwrap()
                .task_return
            })
            .sum();
        assert!(
            trained_return > single_return + 200.0,
            "{trained_return} vs {single_return}"
        );
    }
}
