//! Adam (Kingma & Ba 2015), exactly as PyTorch's `torch.optim.Adam` with
//! default flags:
//!
//! ```text
//! m <- b1 m + (1 - b1) g
//! v <- b2 v + (1 - b2) g^2
//! p <- p - lr * (m / (1 - b1^t)) / (sqrt(v / (1 - b2^t)) + eps)
//! ```
//!
//! The moments are part of the trainers' serialisable state, so a resumed
//! run continues with the same moments.

use serde::{Deserialize, Serialize};

/// Adam's hyperparameters.
///
/// [`Default`] is PyTorch's, except `eps = 1e-5` (Stable-Baselines3's PPO).
///
/// # Examples
///
/// ```
/// use caaps_nn::AdamConfig;
///
/// let cfg = AdamConfig { lr: 1e-2, ..AdamConfig::default() };
/// assert_eq!((cfg.beta1, cfg.beta2, cfg.eps), (0.9, 0.999, 1e-5));
/// assert_eq!(AdamConfig::default().lr, 3e-4);
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct AdamConfig {
    /// Step size.
    pub lr: f64,
    /// Decay of the first moment.
    pub beta1: f64,
    /// Decay of the second moment.
    pub beta2: f64,
    /// Added to the root of the second moment (SB3's PPO uses 1e-5).
    pub eps: f64,
}

impl Default for AdamConfig {
    fn default() -> Self {
        AdamConfig {
            lr: 3e-4,
            beta1: 0.9,
            beta2: 0.999,
            eps: 1e-5,
        }
    }
}

/// Adam's moments and step count for one parameter vector.
///
/// # Examples
///
/// Minimising `|p|^2` from `(1, -2)`:
///
/// ```
/// use caaps_nn::{Adam, AdamConfig};
///
/// let cfg = AdamConfig { lr: 0.1, ..AdamConfig::default() };
/// let mut p = vec![1.0f32, -2.0];
/// let mut adam = Adam::new(p.len());
/// for _ in 0..300 {
///     let g: Vec<f32> = p.iter().map(|x| 2.0 * x).collect();
///     adam.step(&cfg, cfg.lr, &mut p, &g);
/// }
/// assert_eq!(adam.t, 300);
/// assert!(p.iter().all(|x| x.abs() < 0.05), "{p:?}");
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Adam {
    /// First moments.
    pub m: Vec<f32>,
    /// Second moments.
    pub v: Vec<f32>,
    /// Steps taken.
    pub t: u64,
}

impl Adam {
    /// Zero moments for `n` parameters.
    ///
    /// # Examples
    ///
    /// ```
    /// let adam = caaps_nn::Adam::new(3);
    /// assert_eq!((adam.m, adam.v, adam.t), (vec![0.0; 3], vec![0.0; 3], 0));
    /// ```
    pub fn new(n: usize) -> Self {
        Adam {
            m: vec![0.0; n],
            v: vec![0.0; n],
            t: 0,
        }
    }

    /// One step on `params` (descending `grad`) with step size `lr`
    /// (overriding `cfg.lr`, for schedules).
    ///
    /// # Examples
    ///
    /// With the bias correction, the first step moves every parameter by
    /// about `lr` against the sign of its gradient, whatever the
    /// gradient's scale:
    ///
    /// ```
    /// use caaps_nn::{Adam, AdamConfig};
    ///
    /// let cfg = AdamConfig { eps: 1e-8, ..AdamConfig::default() };
    /// let mut adam = Adam::new(2);
    /// let mut p = [1.0f32, 1.0];
    /// adam.step(&cfg, 0.1, &mut p, &[1000.0, -0.001]);
    /// assert!((p[0] - 0.9).abs() < 1e-5 && (p[1] - 1.1).abs() < 1e-4, "{p:?}");
    /// assert_eq!(adam.t, 1);
    /// ```
    ///
    /// # Panics
    ///
    /// If `params` or `grad` is not as long as the moments
    /// ([`Adam::new`]'s `n`).
    pub fn step(&mut self, cfg: &AdamConfig, lr: f64, params: &mut [f32], grad: &[f32]) {
        assert_eq!(params.len(), self.m.len());
        assert_eq!(grad.len(), self.m.len());
        self.t += 1;
        let (b1, b2) = (cfg.beta1 as f32, cfg.beta2 as f32);
        let bc1 = 1.0 - cfg.beta1.powi(self.t as i32);
        let bc2 = 1.0 - cfg.beta2.powi(self.t as i32);
        let step = (lr / bc1) as f32;
        let inv_sqrt_bc2 = (1.0 / bc2.sqrt()) as f32;
        let eps = cfg.eps as f32;
        for (((p, g), m), v) in params
            .iter_mut()
            .zip(grad)
            .zip(self.m.iter_mut())
            .zip(self.v.iter_mut())
        {
            *m = b1 * *m + (1.0 - b1) * g;
            *v = b2 * *v + (1.0 - b2) * g * g;
            *p -= step * *m / (v.sqrt() * inv_sqrt_bc2 + eps);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn first_step_moves_by_lr_and_minimises_a_quadratic() {
        let cfg = AdamConfig {
            lr: 0.1,
            eps: 1e-8,
            ..Default::default()
        };
        let mut a = Adam::new(2);
        let mut p = vec![1.0f32, -2.0];
        // the first step is lr * sign(g) whatever the gradient's scale
        a.step(&cfg, cfg.lr, &mut p, &[10.0, -0.001]);
        assert!(
            (p[0] - 0.9).abs() < 1e-5 && (p[1] + 1.9).abs() < 1e-4,
            "{p:?}"
        );
        for _ in 0..500 {
            let g: Vec<f32> = p.iter().map(|x| 2.0 * x).collect();
            a.step(&cfg, cfg.lr, &mut p, &g);
        }
        assert!(p.iter().all(|x| x.abs() < 1e-2), "{p:?}");
    }
}
