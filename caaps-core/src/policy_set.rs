//! A set of candidate policies and their costs.

use std::sync::Arc;

use crate::cost::{CostModel, Costs};
use crate::error::{CoreError, Result};
use crate::mlp::Mlp;
use crate::policy::Policy;

/// The candidates a selector chooses from, in a fixed order.
///
/// Generic over the policy type; the default is [`Mlp`], which is what the
/// trainers produce and the model files hold.
#[derive(Clone, Debug)]
pub struct PolicySet<P = Mlp> {
    names: Vec<String>,
    policies: Vec<Arc<P>>,
}

impl<P: Policy> PolicySet<P> {
    /// A set from named policies. All must agree on observation and action
    /// sizes.
    pub fn new(members: Vec<(String, P)>) -> Result<Self> {
        Self::from_arcs(members.into_iter().map(|(n, p)| (n, Arc::new(p))).collect())
    }

    /// A set from shared policies.
    pub fn from_arcs(members: Vec<(String, Arc<P>)>) -> Result<Self> {
        if members.is_empty() {
            return Err(CoreError::config(
                "policies",
                "a policy set needs at least one policy",
            ));
        }
        let (o, a) = (members[0].1.obs_dim(), members[0].1.action_dim());
        for (name, p) in &members {
            if p.obs_dim() != o {
                return Err(CoreError::Dimension {
                    what: format!("observation size of policy {name}"),
                    expected: o,
                    got: p.obs_dim(),
                });
            }
            if p.action_dim() != a {
                return Err(CoreError::Dimension {
                    what: format!("action size of policy {name}"),
                    expected: a,
                    got: p.action_dim(),
                });
            }
        }
        let (names, policies) = members.into_iter().unzip();
        Ok(PolicySet { names, policies })
    }

    /// Number of candidates.
    pub fn len(&self) -> usize {
        self.policies.len()
    }
    /// Always false: a set has at least one member.
    pub fn is_empty(&self) -> bool {
        self.policies.is_empty()
    }
    /// Observation size.
    pub fn obs_dim(&self) -> usize {
        self.policies[0].obs_dim()
    }
    /// Action slice length.
    pub fn action_dim(&self) -> usize {
        self.policies[0].action_dim()
    }
    /// Candidate `i`.
    pub fn get(&self, i: usize) -> &P {
        &self.policies[i]
    }
    /// Candidate `i`, shared.
    pub fn get_arc(&self, i: usize) -> Arc<P> {
        self.policies[i].clone()
    }
    /// Name of candidate `i`.
    pub fn name(&self, i: usize) -> &str {
        &self.names[i]
    }
    /// All names.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// FLOPs per forward pass of each candidate.
    pub fn flops(&self) -> Vec<u64> {
        self.policies.iter().map(|p| p.flops()).collect()
    }
    /// Costs of the candidates under `model`.
    pub fn costs(&self, model: &CostModel) -> Result<Costs> {
        model.costs(&self.flops())
    }
    /// Index of the most expensive candidate (the last one on ties).
    pub fn largest(&self) -> usize {
        let f = self.flops();
        (0..f.len()).rev().max_by_key(|i| f[*i]).unwrap_or(0)
    }
}
