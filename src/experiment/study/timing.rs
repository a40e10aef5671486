//! What an agent costs: FLOPs per step and wall-clock inference time.
//!
//! FLOPs are counted (the candidates' and the selector's forward passes,
//! thesis FLOPs, by caaps-core); inference time is measured on the states
//! the largest candidate visits on validation-side episodes, without the
//! environment, as the median of repeats. Wall-clock times are the only
//! numbers of a study that differ between two runs.

use std::time::Instant;

use caaps_core::{
    Agent, EnvMaker, EvalReport, PolicySet, RolloutSpec, SinglePolicyAgent, derive_seed,
    run_episode,
};

use super::Study;
use crate::experiment::config::SelectorConfig;
use crate::experiment::error::Result;

// Seed stream of the timing episodes (from the validation seed).
use caaps_core::streams::STUDY_TIMING as STREAM_TIMING;

/// Repeats of a timing; the median is kept.
const REPEATS: usize = 7;

/// `n` observations to time agents on: the states the largest candidate of
/// `set` visits on episodes seeded from `validation_seed`.
pub fn timing_observations(
    maker: &EnvMaker,
    set: &PolicySet,
    validation_seed: u64,
    n: usize,
    spec: &RolloutSpec,
) -> Result<Vec<Vec<f64>>> {
    let largest = set.largest();
    let mut obs: Vec<Vec<f64>> = Vec::new();
    let mut env = maker()?;
    let mut agent = SinglePolicyAgent::new(set.get_arc(largest), largest, 1.0);
    let mut k = 0u64;
    while obs.len() < n {
        let mut rec = Vec::new();
        run_episode(
            env.as_mut(),
            &mut agent,
            derive_seed(validation_seed, STREAM_TIMING, k),
            spec,
            Some(&mut rec),
        )?;
        obs.extend(rec.into_iter().map(|r| r.obs));
        k += 1;
    }
    obs.truncate(n);
    Ok(obs)
}

/// Median over repeats of the wall-clock time per step of `agent` acting on
/// `obs` (inference only: no environment), in nanoseconds.
pub fn time_agent(agent: &mut dyn Agent, obs: &[Vec<f64>], action_dim: usize) -> f64 {
    let mut a = vec![0.0; action_dim];
    let mut rng = caaps_core::rng::rng(0);
    let mut times = Vec::new();
    for _ in 0..REPEATS {
        agent.begin_episode(&mut rng);
        let t = Instant::now();
        for o in obs {
            let d = agent.act(o, &mut a, &mut rng);
            std::hint::black_box(d);
        }
        times.push(t.elapsed().as_nanos() as f64 / obs.len().max(1) as f64);
    }
    times.sort_by(|a, b| a.total_cmp(b));
    times[times.len() / 2]
}

impl Study {
    /// The selector's FLOPs per evaluation, from the meta-policy of `w`
    /// evaluated in `rep`: the plain selector's forward pass, else (a
    /// cascade's gates, the budget selector) the measured mean per step.
    pub(super) fn selector_flops(&self, w: f64, rep: &EvalReport) -> Result<u64> {
        Ok(match &self.cfg.selector {
            SelectorConfig::Mlp { .. } => caaps_core::Selector::flops(&self.selector(w)?),
            _ => rep.selector_flops_per_step.round() as u64,
        })
    }
}
