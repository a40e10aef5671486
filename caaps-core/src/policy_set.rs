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
///
/// # Examples
///
/// ```
/// use caaps_core::{CostModel, PolicySet};
/// use caaps_core::testing::constant_policy;
/// let set = PolicySet::new(vec![
///     ("plus".into(), constant_policy(&[], 1.0)),
///     ("minus".into(), constant_policy(&[8, 8], -1.0)),
/// ])?;
/// assert_eq!((set.len(), set.obs_dim(), set.action_dim()), (2, 1, 1));
/// assert_eq!(set.flops(), [2, 2 * (8 + 8 * 8 + 8)]);
/// assert_eq!(set.name(set.largest()), "minus");
/// assert_eq!(set.costs(&CostModel::Linear)?.p, [2.0 / 160.0, 1.0]);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug)]
pub struct PolicySet<P = Mlp> {
    names: Vec<String>,
    policies: Vec<Arc<P>>,
}

impl<P: Policy> PolicySet<P> {
    /// A set from named policies. All must agree on observation and action
    /// sizes.
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] for no members, [`CoreError::Dimension`] when
    /// a member's observation or action size differs from the first one's.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, CoreError, Head, Mlp, PolicySet};
    /// let three = Mlp::new(3, &[], 1, Activation::Tanh, Head::Gaussian);
    /// let four = Mlp::new(4, &[], 1, Activation::Tanh, Head::Gaussian);
    /// let e = PolicySet::new(vec![("a".into(), three), ("b".into(), four)]).unwrap_err();
    /// assert!(matches!(e, CoreError::Dimension { expected: 3, got: 4, .. }), "{e}");
    /// assert!(PolicySet::<Mlp>::new(vec![]).is_err());
    /// ```
    pub fn new(members: Vec<(String, P)>) -> Result<Self> {
        Self::from_arcs(members.into_iter().map(|(n, p)| (n, Arc::new(p))).collect())
    }

    /// A set from shared policies.
    ///
    /// # Errors
    ///
    /// As [`PolicySet::new`].
    ///
    /// # Examples
    ///
    /// ```
    /// use std::sync::Arc;
    /// use caaps_core::PolicySet;
    /// use caaps_core::testing::constant_policy;
    /// let shared = Arc::new(constant_policy(&[16], 1.0));
    /// let a = PolicySet::from_arcs(vec![("p".into(), shared.clone())])?;
    /// let b = PolicySet::from_arcs(vec![("p".into(), shared.clone())])?;
    /// assert!(Arc::ptr_eq(&a.get_arc(0), &b.get_arc(0))); // one copy of the weights
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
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
    ///
    /// # Panics
    ///
    /// If `i >= self.len()`.
    pub fn get(&self, i: usize) -> &P {
        &self.policies[i]
    }
    /// Candidate `i`, shared.
    ///
    /// # Panics
    ///
    /// If `i >= self.len()`.
    pub fn get_arc(&self, i: usize) -> Arc<P> {
        self.policies[i].clone()
    }
    /// Name of candidate `i`.
    ///
    /// # Panics
    ///
    /// If `i >= self.len()`.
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
    ///
    /// # Errors
    ///
    /// As [`CostModel::costs`] (for instance a table of the wrong length).
    pub fn costs(&self, model: &CostModel) -> Result<Costs> {
        model.costs(&self.flops())
    }
    /// Index of the most expensive candidate (the last one on ties).
    pub fn largest(&self) -> usize {
        let f = self.flops();
        (0..f.len()).rev().max_by_key(|i| f[*i]).unwrap_or(0)
    }
}
