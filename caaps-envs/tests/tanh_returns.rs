//! The rational tanh of `caaps_core::math::fast_tanh` changes no evaluation
//! return measurably: a trained Pendulum-v1 `[64, 64, 64]` policy (the main
//! job's largest candidate, `tests/data/pendulum_64x64x64.safetensors`, 192
//! tanh per step) run through `Mlp` (the rational tanh, `f32` layers) and
//! through a reference forward pass in `f64` with `f64::tanh`, on the same
//! 200 episodes: the paired difference of the returns is far inside the
//! episodes' own spread and within noise of zero.

use std::path::Path;

use caaps_core::model::load_policy;
use caaps_core::{Mlp, Policy, RolloutSpec, SinglePolicyAgent, run_episode};

/// The same network in `f64` with the exact tanh.
struct Exact(Mlp);

impl Policy for Exact {
    fn obs_dim(&self) -> usize {
        self.0.obs_dim()
    }
    fn action_dim(&self) -> usize {
        Policy::action_dim(&self.0)
    }
    fn flops(&self) -> u64 {
        self.0.flops()
    }
    fn act(&self, obs: &[f64], action: &mut [f64]) {
        let mut x32 = vec![0.0f32; self.0.obs_dim()];
        self.0.prepare_input(obs, &mut x32);
        let mut x: Vec<f64> = x32.iter().map(|v| *v as f64).collect();
        let n = self.0.layers().len();
        for (k, l) in self.0.layers().iter().enumerate() {
            let mut y: Vec<f64> = l.b.iter().map(|b| *b as f64).collect();
            for (i, xi) in x.iter().enumerate() {
                for (o, yo) in y.iter_mut().enumerate() {
                    *yo += xi * l.w[i * l.fan_out + o] as f64;
                }
            }
            if k + 1 < n {
                y.iter_mut().for_each(|v| *v = v.tanh());
            }
            x = y;
        }
        action.copy_from_slice(&x);
    }
}

#[test]
fn the_rational_tanh_changes_no_return_measurably() {
    let path =
        Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/data/pendulum_64x64x64.safetensors");
    let (net, _) = load_policy(&path).expect("the committed policy loads");
    assert_eq!(net.hidden(), [64, 64, 64]);
    let reg = caaps_envs::registry();
    let spec = RolloutSpec::default();
    let fast = std::sync::Arc::new(net.clone());
    let exact = std::sync::Arc::new(Exact(net));
    let (mut diffs, mut returns) = (Vec::new(), Vec::new());
    let mut env = reg.make("Pendulum-v1").expect("env");
    for seed in 0..200u64 {
        let a = run_episode(
            env.as_mut(),
            &mut SinglePolicyAgent::new(fast.clone(), 0, 1.0),
            seed,
            &spec,
            None,
        )
        .expect("episode")
        .task_return;
        let b = run_episode(
            env.as_mut(),
            &mut SinglePolicyAgent::new(exact.clone(), 0, 1.0),
            seed,
            &spec,
            None,
        )
        .expect("episode")
        .task_return;
        diffs.push(a - b);
        returns.push(b);
    }
    let n = diffs.len() as f64;
    let mean = |v: &[f64]| v.iter().sum::<f64>() / v.len() as f64;
    let sd = |v: &[f64]| {
        let m = mean(v);
        (v.iter().map(|x| (x - m).powi(2)).sum::<f64>() / (v.len() as f64 - 1.0)).sqrt()
    };
    let (md, sdd, sdr) = (mean(&diffs), sd(&diffs), sd(&returns));
    let worst = diffs.iter().fold(0.0f64, |m, d| m.max(d.abs()));
    eprintln!(
        "mean return {:.2} (sd {sdr:.2}); paired difference rational - exact: mean {md:.2e}, sd {sdd:.2e}, largest {worst:.2e}",
        mean(&returns)
    );
    // The policy is a good one: the comparison is made where it matters.
    assert!(mean(&returns) > -250.0, "{}", mean(&returns));
    // Nothing measurable: the mean paired difference is within three of its
    // standard errors of zero (plus 0.01, for the case where every episode
    // agrees to the last digits), and the differences are tiny against the
    // spread of the returns.
    assert!(md.abs() <= 3.0 * sdd / n.sqrt() + 0.01, "{md} (sd {sdd})");
    assert!(sdd < 0.01 * sdr, "{sdd} against {sdr}");
}
