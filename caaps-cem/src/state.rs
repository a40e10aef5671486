//! What a CEM run carries from epoch to epoch: the search distribution and
//! the remembered samples. Everything here is serialised in checkpoints, so
//! a resumed run continues exactly where it stopped.

use serde::{Deserialize, Serialize};

/// One evaluated parameter vector.
///
/// # Examples
///
/// With `keep_best`, the state remembers the best member ever evaluated:
///
/// ```
/// use caaps_cem::{Cem, CemConfig};
///
/// let cem = Cem::new(CemConfig::default().samples(3).elites(1).keep_best(true))?;
/// let mut state = cem.initial_state(1)?;
/// let population = vec![vec![0.5], vec![2.0], vec![-1.0]];
/// cem.update(&mut state, &population, &[1.0, 4.0, -2.0])?;
/// let best = state.best.as_ref().unwrap();
/// assert_eq!((best.params.as_slice(), best.fitness, best.epoch), (&[2.0][..], 4.0, 0));
/// # Ok::<(), caaps_cem::CemError>(())
/// ```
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
///
/// # Examples
///
/// ```
/// use caaps_cem::CemState;
///
/// let state = CemState::new(vec![0.0; 4], vec![1.0, 2.0, 3.0, 6.0]);
/// assert_eq!((state.dim(), state.mean_var(), state.epoch), (4, 3.0, 0));
/// assert!(state.best.is_none() && state.elite.is_none());
/// // all of it goes into checkpoints
/// let json = serde_json::to_string(&state)?;
/// assert_eq!(serde_json::from_str::<CemState>(&json)?, state);
/// # Ok::<(), serde_json::Error>(())
/// ```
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
    /// A state before the first epoch (see the type's example).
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

    /// Number of parameters (see the type's example).
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Mean of the variance over coordinates (a scalar measure of how wide
    /// the search still is; see the type's example).
    pub fn mean_var(&self) -> f64 {
        self.var.iter().sum::<f64>() / self.var.len().max(1) as f64
    }
}
