//! Meta-policy overhead on the MuJoCo tasks: the time of the selector and the
//! chosen candidate per step against the time of `Env::step` (the
//! simulation), measured in the same loop over the same steps.
//!
//!     scripts/setup-mujoco.sh && export MUJOCO_DYNAMIC_LINK_DIR=$PWD/.mujoco/lib
//!     cargo bench --features mujoco --bench mujoco_overhead
//!
//! The candidates are the thesis shapes with random weights (the time of a
//! forward pass depends on the shape, not the weights), and two agents are
//! timed: the thesis selector over the four candidates, and the worst case
//! for the meta-policy, the selector plus the largest candidate at every step.
//! Resets are outside both timers. The figure of merit is the ratio
//! (policy time / simulation time), which the load of a shared machine moves
//! much less than either time.

use std::sync::Arc;
use std::time::{Duration, Instant};

use caaps::core::rng::rng;
use caaps::core::{
    Activation, Agent, CostModel, Decision, Env, Head, MetaPolicy, Mlp, MlpSelector, Policy,
    PolicySet, SelectMode,
};

/// The selector plus the largest candidate at every step.
struct WorstCase {
    selector: MetaPolicy<MlpSelector>,
    large: Arc<Mlp>,
}

impl Agent for WorstCase {
    fn num_candidates(&self) -> usize {
        1
    }
    fn act(&mut self, obs: &[f64], action: &mut [f64], r: &mut caaps::core::rng::Rng) -> Decision {
        let (i, _) = self.selector.choose(obs, r);
        self.large.act(obs, action);
        Decision {
            candidate: i,
            ..Decision::default()
        }
    }
}

fn timed(env: &mut dyn Env, agent: &mut dyn Agent, steps: usize) -> (Duration, Duration) {
    let mut r = rng(7);
    let mut obs = env.reset(Some(0)).to_vec();
    let mut action = vec![0.0; env.action_space().flat_dim()];
    let (mut t_sim, mut t_pol) = (Duration::ZERO, Duration::ZERO);
    let mut seed = 1;
    for _ in 0..steps {
        let t0 = Instant::now();
        agent.act(&obs, &mut action, &mut r);
        let t1 = Instant::now();
        let step = env.step(&action).expect("finite step");
        t_sim += t1.elapsed();
        t_pol += t1 - t0;
        if step.terminated || step.truncated {
            seed += 1;
            obs = env.reset(Some(seed)).to_vec();
        } else {
            obs.clear();
            obs.extend_from_slice(step.obs);
        }
    }
    (t_sim, t_pol)
}

fn main() {
    let reg = caaps::envs::registry();
    let steps: usize = std::env::var("CAAPS_BENCH_STEPS")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(200_000);
    println!("meta-policy overhead, {steps} steps per row (CAAPS_BENCH_STEPS)");
    println!(
        "{:<16} {:<28} {:>10} {:>10} {:>9}",
        "env", "agent", "sim ns", "policy ns", "overhead"
    );
    for id in ["Hopper-v5", "HalfCheetah-v5", "Humanoid-v5"] {
        let mut env = reg.make(id).expect("registered with the mujoco feature");
        let od = env.observation_space().flat_dim();
        let ad = env.action_space().policy_output_dim();
        let shapes: &[&[usize]] = if id == "Humanoid-v5" {
            &[&[64], &[64, 64], &[64, 64, 64]]
        } else {
            &[&[], &[64], &[64, 64], &[64, 64, 64]]
        };
        let mut r = rng(0);
        let members = shapes
            .iter()
            .map(|h| {
                let mut m = Mlp::new(od, h, ad, Activation::Tanh, Head::Gaussian);
                m.init_normal(&mut r);
                (format!("{h:?}"), m)
            })
            .collect();
        let set = Arc::new(PolicySet::new(members).expect("valid set"));
        let costs: Arc<[f64]> = set.costs(&CostModel::Ln).expect("costs").p.into();
        let mut net = MlpSelector::thesis(od, set.len()).net().clone();
        net.init_normal(&mut r);
        let sel = MlpSelector::from_mlp(net).expect("selector");
        let mut meta = MetaPolicy::new(sel.clone(), set.clone(), costs.clone(), SelectMode::Argmax);
        let mut worst = WorstCase {
            selector: MetaPolicy::new(sel, set.clone(), costs, SelectMode::Argmax),
            large: set.get_arc(set.len() - 1),
        };
        let agents: [(&str, &mut dyn Agent); 2] = [
            ("selector + chosen candidate", &mut meta),
            ("selector + [64,64,64]", &mut worst),
        ];
        for (name, agent) in agents {
            let (sim, pol) = timed(env.as_mut(), agent, steps);
            let per = |d: Duration| d.as_nanos() as f64 / steps as f64;
            println!(
                "{id:<16} {name:<28} {:>10.0} {:>10.0} {:>8.2}%",
                per(sim),
                per(pol),
                100.0 * pol.as_secs_f64() / sim.as_secs_f64()
            );
        }
    }
}
