//! The `Policy` trait: anything that maps an observation to an action and
//! knows its cost.

use std::cell::RefCell;

use crate::mlp::{ForwardBuf, Mlp};

/// A deterministic control policy.
///
/// # Examples
///
/// ```
/// use caaps_core::Policy;
/// /// Pushes against the sign of the first observation.
/// struct BangBang;
/// impl Policy for BangBang {
///     fn obs_dim(&self) -> usize { 1 }
///     fn action_dim(&self) -> usize { 1 }
///     fn flops(&self) -> u64 { 1 }
///     fn act(&self, obs: &[f64], action: &mut [f64]) { action[0] = -obs[0].signum(); }
/// }
/// let mut a = [0.0];
/// BangBang.act(&[0.3], &mut a);
/// assert_eq!(a, [-1.0]);
/// // An `Mlp` is a policy too: this one answers its output bias.
/// let net = caaps_core::testing::constant_policy(&[4], 0.5);
/// net.act(&[0.3], &mut a);
/// assert_eq!((a[0], Policy::flops(&net)), (0.5, 2 * (1 * 4 + 4 * 1)));
/// ```
pub trait Policy: Send + Sync {
    /// Observation length it expects.
    fn obs_dim(&self) -> usize;
    /// Length of the action slice it writes (1 for a discrete action).
    fn action_dim(&self) -> usize;
    /// FLOPs of one forward pass (thesis convention).
    fn flops(&self) -> u64;
    /// Writes the action for `obs` into `action`.
    fn act(&self, obs: &[f64], action: &mut [f64]);
}

thread_local! {
    static SCRATCH: RefCell<(ForwardBuf, Vec<f32>)> = RefCell::new((ForwardBuf::default(), Vec::new()));
}

impl Policy for Mlp {
    fn obs_dim(&self) -> usize {
        Mlp::obs_dim(self)
    }
    fn action_dim(&self) -> usize {
        Mlp::action_dim(self)
    }
    fn flops(&self) -> u64 {
        Mlp::flops(self)
    }
    fn act(&self, obs: &[f64], action: &mut [f64]) {
        SCRATCH.with(|s| {
            let (buf, out) = &mut *s.borrow_mut();
            if out.len() < self.out_dim() {
                out.resize(self.out_dim(), 0.0);
            }
            self.act_with(obs, buf, &mut out[..self.out_dim()], action);
        })
    }
}
