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
///
/// # Examples
///
/// Training a linear policy on the sign task (reward 1 when the action has
/// the sign of the observation, 20 steps) by CEM:
///
/// ```
/// use caaps_cem::{Cem, CemConfig, PolicyFactory};
/// use caaps_core::testing::{SignEnv, sign_registry};
/// use caaps_core::{BlackBox, Executor, Policy, RolloutObjective, RolloutSpec, SerialEvaluator};
/// use std::sync::Arc;
///
/// let maker = sign_registry().maker(SignEnv::ID)?;
/// let factory = PolicyFactory::for_env(maker()?.as_ref(), &[]); // a = w x + b
/// assert_eq!(factory.template().num_params(), 2);
///
/// let spec = RolloutSpec { gamma: 1.0, ..Default::default() }; // fitness: the task return
/// let objective = RolloutObjective::new(maker, Arc::new(factory.clone()), spec, 2)?;
/// let cem = Cem::new(CemConfig::default().samples(20).elites(4).epochs(5))?;
/// let out = Executor::new(cem, 0).run(&BlackBox::new(&objective, &SerialEvaluator))?;
/// assert!(out.last_metrics.get("best").unwrap() >= 19.0); // of 20
///
/// let policy = factory.policy(out.trainer.solution(&out.state))?;
/// let mut a = [0.0];
/// policy.act(&[0.5], &mut a);
/// assert!(a[0] > 0.0);
/// policy.act(&[-0.5], &mut a);
/// assert!(a[0] < 0.0);
/// # Ok::<(), Box<dyn std::error::Error>>(())
/// ```
#[derive(Clone, Debug)]
pub struct PolicyFactory {
    template: Mlp,
}

impl PolicyFactory {
    /// Policies shaped like `template` (its weights are replaced; its
    /// normaliser and log std are kept).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::PolicyFactory;
    /// use caaps_core::{Activation, AgentFactory, Head, Mlp};
    ///
    /// let factory = PolicyFactory::new(Mlp::new(3, &[4], 1, Activation::Tanh, Head::Gaussian));
    /// assert_eq!(factory.num_params(), 3 * 4 + 4 + 4 + 1);
    /// ```
    pub fn new(template: Mlp) -> Self {
        PolicyFactory { template }
    }

    /// Tanh policies with hidden widths `hidden` (empty: linear) for `env`:
    /// a Gaussian head (the mean acts) for a box action space, a categorical
    /// one (the argmax acts) for a discrete one.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::PolicyFactory;
    /// use caaps_core::Head;
    ///
    /// let registry = caaps_envs::registry();
    /// let cartpole = PolicyFactory::for_env(registry.make("CartPole-v1")?.as_ref(), &[8]);
    /// let t = cartpole.template();
    /// assert_eq!((t.obs_dim(), t.out_dim(), t.head()), (4, 2, Head::Categorical));
    /// let pendulum = PolicyFactory::for_env(registry.make("Pendulum-v1")?.as_ref(), &[]);
    /// assert_eq!(pendulum.template().head(), Head::Gaussian);
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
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

    /// The shape (see [`PolicyFactory::for_env`]'s example).
    pub fn template(&self) -> &Mlp {
        &self.template
    }

    /// The policy with parameters `params`.
    ///
    /// # Errors
    ///
    /// [`caaps_core::CoreError::Dimension`] when `params` is not
    /// [`Mlp::num_params`] long.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_cem::PolicyFactory;
    /// use caaps_core::{Activation, Head, Mlp, Policy};
    ///
    /// let factory = PolicyFactory::new(Mlp::new(1, &[], 1, Activation::Tanh, Head::Gaussian));
    /// let policy = factory.policy(&[2.0, 0.5])?; // a = 2 x + 0.5
    /// let mut a = [0.0];
    /// policy.act(&[1.0], &mut a);
    /// assert_eq!(a, [2.5]);
    /// assert!(factory.policy(&[1.0]).is_err());
    /// # Ok::<(), caaps_core::CoreError>(())
    /// ```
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
