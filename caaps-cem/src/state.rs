//! What a CEM run carries from epoch to epoch: the search distribution and
//! the remembered samples. Everything here is serialised in checkpoints, so
//! a resumed run continues exactly where it stopped.

use serde::{Deserialize, Serialize};

/// One evaluated parameter vector.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Member {
    /// The parameters.
    pub params: Vec<f64>,
    /// The fitness it was given.
    pub fitness: f64,
    /// The epoch (0-based) in which it was evaluated.
    pub epoch: usize,
}

/// The state of a CEM run: a diagonal Gaussian `N(mean, diag(var))` over
/// the flat parameters, and the samples the options remember.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct CemState {
    /// Epochs completed.
    pub epoch: usize,
    /// Mean of the search distribution.
    pub mean: Vec<f64>,
    /// Per-coordinate variance of the search distribution.
    pub var: Vec<f64>,
    /// The best sample of the last epoch, carried into the next one when
    /// `elitism` is on (`None` otherwise, and before the first epoch).
    pub elite: Option<Member>,
    /// The best sample evaluated so far when `keep_best` is on (`None`
    /// otherwise, and before the first epoch).
    pub best: Option<Member>,
    /// Fitness evaluations done in total.
    pub evaluations: u64,
}

impl CemState {
    /// A state before the first epoch.
    pub fn new(mean: Vec<f64>, var: Vec<f64>) -> Self {
        CemState {
            epoch: 0,
            mean,
            var,
            elite: None,
            best: None,
            evaluations: 0,
        }
    }

    /// Number of parameters.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Mean of the variance over coordinates (a scalar measure of how wide
    /// the search still is).
    pub fn mean_var(&self) -> f64 {
        self.var.iter().sum::<f64>() / self.var.len().max(1) as f64
    }
}
