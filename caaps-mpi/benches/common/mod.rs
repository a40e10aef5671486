//! What the MPI benches share: the task they time and the clock they time
//! it by.

use std::cell::RefCell;
use std::rc::Rc;
use std::sync::Arc;
use std::time::Instant;

use caaps_core::{
    Activation, CostModel, Head, Metrics, Mlp, Observer, PolicySet, RolloutSpec, SelectorTask,
    rng::rng,
};

/// The thesis' four candidate shapes for `env`, seeded random weights.
pub fn task(env: &str, rollouts: usize) -> SelectorTask {
    let reg = caaps_envs::registry();
    let probe = reg.maker(env).and_then(|m| m()).expect("environment");
    let (obs, act) = (
        probe.observation_space().flat_dim(),
        probe.action_space().flat_dim(),
    );
    let shapes: [&[usize]; 4] = [&[], &[64], &[64, 64], &[64, 64, 64]];
    let members = shapes
        .iter()
        .enumerate()
        .map(|(i, h)| {
            let mut m = Mlp::new(obs, h, act, Activation::Tanh, Head::Gaussian);
            m.init_normal(&mut rng(i as u64));
            (format!("{h:?}"), m)
        })
        .collect();
    let set = Arc::new(PolicySet::new(members).expect("set"));
    let spec = RolloutSpec {
        w: 1.0,
        ..Default::default()
    };
    SelectorTask::new(&reg, env, set, &CostModel::Ln, spec, rollouts, None).expect("task")
}

/// An observer that records the end time of every iteration.
pub struct Clock(pub Rc<RefCell<Vec<Instant>>>);
impl Observer for Clock {
    fn iteration(&mut self, _: usize, _: &Metrics) -> caaps_core::Result<()> {
        self.0.borrow_mut().push(Instant::now());
        Ok(())
    }
}

/// The upper median (NaN for no values).
pub fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    if v.is_empty() {
        f64::NAN
    } else {
        v[v.len() / 2]
    }
}

/// The seconds between `start` and the first end, then between each end
/// and the next: the time of every iteration.
pub fn intervals(start: Instant, ends: &[Instant]) -> Vec<f64> {
    let mut last = start;
    ends.iter()
        .map(|t| {
            let d = t.duration_since(last).as_secs_f64();
            last = *t;
            d
        })
        .collect()
}
