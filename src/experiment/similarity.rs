//! How similar the candidates are (thesis future work 1): how much their
//! actions disagree on the states each one visits.
//!
//! `disagreement[i][j]` is measured on the states visited by candidate `i`
//! acting alone: for a box action space, the mean over those states of
//! `|a_i(s) - a_j(s)|` (clipped to the bounds) divided by the bounds' width
//! and averaged over action dimensions (0: identical, 1: opposite
//! extremes); for a discrete space, the fraction of states on which the
//! chosen actions differ. Candidates that agree where one of them leads
//! are safe to swap there; a selector over dissimilar candidates must
//! avoid switching in the middle of a manoeuvre.

use serde::{Deserialize, Serialize};

use super::error::Result;
use caaps_core::{EnvMaker, Policy, PolicySet, RolloutSpec, SinglePolicyAgent, Space, run_episode};

/// The disagreement matrix of a candidate set.
#[derive(Clone, Debug, Default, Serialize, Deserialize)]
pub struct Similarity {
    /// Candidate names.
    pub names: Vec<String>,
    /// `disagreement[i][j]`: on the states visited by `i`, how much `j`'s
    /// action differs from `i`'s (see the module docs).
    pub disagreement: Vec<Vec<f64>>,
    /// Number of states visited by each candidate.
    pub states: Vec<usize>,
}

/// Measures the disagreement of every pair on the episodes of `seeds`.
pub fn similarity(
    maker: &EnvMaker,
    set: &PolicySet,
    seeds: &[u64],
    spec: &RolloutSpec,
) -> Result<Similarity> {
    let k = set.len();
    let env0 = maker()?;
    let space = env0.action_space().clone();
    let mut m = vec![vec![0.0; k]; k];
    let mut counts = vec![0; k];
    let ad = set.action_dim();
    let (mut ai, mut aj) = (vec![0.0; ad], vec![0.0; ad]);
    for i in 0..k {
        let mut env = maker()?;
        let mut agent = SinglePolicyAgent::new(set.get_arc(i), i, 1.0);
        let mut states = Vec::new();
        for s in seeds {
            let mut rec = Vec::new();
            run_episode(env.as_mut(), &mut agent, *s, spec, Some(&mut rec))?;
            states.extend(rec.into_iter().map(|r| r.obs));
        }
        counts[i] = states.len();
        for (j, cell) in m[i].iter_mut().enumerate() {
            let mut total = 0.0;
            for st in &states {
                set.get(i).act(st, &mut ai);
                set.get(j).act(st, &mut aj);
                space.clip(&mut ai);
                space.clip(&mut aj);
                total += match &space {
                    Space::Discrete { .. } => f64::from(u8::from(ai[0] != aj[0])),
                    Space::Box { low, high } => {
                        let mut d = 0.0;
                        for q in 0..ad {
                            let width = high[q] - low[q];
                            let width = if width.is_finite() && width > 0.0 {
                                width
                            } else {
                                1.0
                            };
                            d += (ai[q] - aj[q]).abs() / width;
                        }
                        d / ad as f64
                    }
                };
            }
            *cell = total / states.len().max(1) as f64;
        }
    }
    Ok(Similarity {
        names: set.names().to_vec(),
        disagreement: m,
        states: counts,
    })
}
