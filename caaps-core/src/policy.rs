//! The `Policy` trait: anything that maps an observation to an action and
//! knows its cost.

use std::cell::RefCell;

use crate::math::argmax;
use crate::mlp::{BatchBuf, ForwardBuf, Head, Mlp};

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
    /// Writes the actions of a batch: `obs` is `n x obs_dim` and `actions`
    /// `n x action_dim`, both row-major, with `n = actions.len() /
    /// action_dim`. Row `r` must be what [`Policy::act`] writes for row `r`
    /// (the batched rollouts of [`crate::vector`] rely on it to give the
    /// numbers of the one-at-a-time path). The default calls `act` row by
    /// row; [`Mlp`] runs every layer once over the whole batch.
    ///
    /// # Panics
    ///
    /// If `actions` is not a whole number of rows, or `obs` is not as many
    /// rows of `obs_dim`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{Activation, Head, Mlp, Policy, rng::rng};
    /// let mut net = Mlp::new(3, &[64, 64], 1, Activation::Tanh, Head::Gaussian);
    /// net.init_normal(&mut rng(0));
    /// let obs: Vec<f64> = (0..5 * 3).map(|k| (k as f64).cos()).collect();
    /// let mut batch = [0.0; 5];
    /// net.act_batch(&obs, &mut batch);
    /// let mut one = [0.0];
    /// net.act(&obs[6..9], &mut one);
    /// assert_eq!(batch[2].to_bits(), one[0].to_bits()); // row 2, to the bit
    /// ```
    fn act_batch(&self, obs: &[f64], actions: &mut [f64]) {
        let (d, a) = (self.obs_dim(), self.action_dim());
        if batch_rows(obs.len(), d, actions.len(), a).is_none() {
            return;
        }
        for (r, out) in actions.chunks_exact_mut(a).enumerate() {
            self.act(&obs[r * d..(r + 1) * d], out);
        }
    }
}

/// The rows of a batch of `obs_len` observations of `obs_dim` and
/// `actions_len` actions of `action_dim` (`None` without actions: nothing to
/// compute).
///
/// # Panics
///
/// If the actions are not a whole number of rows, or the observations not
/// as many rows.
fn batch_rows(
    obs_len: usize,
    obs_dim: usize,
    actions_len: usize,
    action_dim: usize,
) -> Option<usize> {
    if action_dim == 0 {
        return None;
    }
    assert_eq!(
        actions_len % action_dim,
        0,
        "act_batch: actions is not n x action_dim"
    );
    let n = actions_len / action_dim;
    assert_eq!(obs_len, n * obs_dim, "act_batch: obs is not n x obs_dim");
    Some(n)
}

thread_local! {
    static SCRATCH: RefCell<(ForwardBuf, Vec<f32>)> = RefCell::new((ForwardBuf::default(), Vec::new()));
    static BATCH_SCRATCH: RefCell<(BatchBuf, Vec<f32>)> = RefCell::new((BatchBuf::default(), Vec::new()));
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
    fn act_batch(&self, obs: &[f64], actions: &mut [f64]) {
        let (d, a, o) = (self.obs_dim(), Mlp::action_dim(self), self.out_dim());
        let Some(n) = batch_rows(obs.len(), d, actions.len(), a) else {
            return;
        };
        if o == 0 {
            return;
        }
        BATCH_SCRATCH.with(|s| {
            let (buf, out) = &mut *s.borrow_mut();
            if out.len() < n * o {
                out.resize(n * o, 0.0);
            }
            let out = &mut out[..n * o];
            self.forward_batch(obs, buf, out);
            match self.head() {
                Head::Categorical => {
                    for (act, row) in actions.iter_mut().zip(out.chunks_exact(o)) {
                        *act = argmax(row) as f64;
                    }
                }
                _ => {
                    for (act, row) in actions.chunks_exact_mut(a).zip(out.chunks_exact(o)) {
                        for (x, y) in act.iter_mut().zip(row) {
                            *x = *y as f64;
                        }
                    }
                }
            }
        })
    }
}
