//! A policy as a flat parameter vector, for training policies directly with
//! CEM (no selector).

use std::sync::Arc;

use caaps_core::{Activation, Agent, AgentFactory, Env, Head, Mlp, Result, SinglePolicyAgent};

/// Makes single-policy agents from flat parameters: the weights and biases
/// of an [`Mlp`] of a fixed shape ([`Mlp::params_flat`] order). With
/// [`caaps_core::RolloutObjective::new`] it turns any environment into a
/// black-box objective over policy weights.
///
/// The agent reports candidate 0 at cost 0, so the rollout's augmented
/// return is the discounted task return (the cost weight `w` has no
/// effect; set `gamma = 1` for the plain return).
#[derive(Clone, Debug)]
pub struct PolicyFactory {
    template: Mlp,
}

impl PolicyFactory {
    /// Policies shaped like `template` (its weights are replaced; its
    /// normaliser and log std are kept).
    pub fn new(template: Mlp) -> Self {
        PolicyFactory { template }
    }

    /// Tanh policies with hidden widths `hidden` (empty: linear) for `env`:
    /// a Gaussian head (the mean acts) for a box action space, a categorical
    /// one (the argmax acts) for a discrete one.
    pub fn for_env(env: &dyn Env, hidden: &[usize]) -> Self {
        let act = env.action_space();
        let head = if act.is_discrete() {
            Head::Categorical
        } else {
            Head::Gaussian
        };
        PolicyFactory::new(Mlp::new(
            env.observation_space().flat_dim(),
            hidden,
            act.policy_output_dim(),
            Activation::Tanh,
            head,
        ))
    }

    /// The shape.
    pub fn template(&self) -> &Mlp {
        &self.template
    }

    /// The policy with parameters `params`.
    pub fn policy(&self, params: &[f64]) -> Result<Mlp> {
        let mut m = self.template.clone();
        m.set_params_flat(params)?;
        Ok(m)
    }
}

impl AgentFactory for PolicyFactory {
    fn num_params(&self) -> usize {
        self.template.num_params()
    }
    fn build(&self, params: &[f64]) -> Result<Box<dyn Agent>> {
        Ok(Box::new(SinglePolicyAgent::new(
            Arc::new(self.policy(params)?),
            0,
            0.0,
        )))
    }
}
