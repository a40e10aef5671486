//! Observation and action spaces, with Gymnasium's meaning.

use serde::{Deserialize, Serialize};

use crate::error::CoreError;

/// A space of observations or actions.
///
/// Actions of a [`Space::Discrete`] space travel through the `&[f64]` action
/// slices of [`crate::Env::step`] as a single element holding the index
/// (`0.0`, `1.0`, ...), so every environment has the same signature.
///
/// # Examples
///
/// ```
/// use caaps_core::Space;
/// let torque = Space::uniform_box(1, -2.0, 2.0);
/// assert_eq!(torque.flat_dim(), 1);
/// assert_eq!(torque.to_string(), "Box(1, low=[-2.0000], high=[2.0000])");
/// // A discrete action travels as one `f64` holding the index; a policy
/// // for it has one logit per choice.
/// let push = Space::Discrete { n: 3 };
/// assert!(push.is_discrete());
/// assert_eq!((push.flat_dim(), push.policy_output_dim()), (1, 3));
/// assert_eq!(serde_json::to_string(&push).unwrap(), r#"{"kind":"discrete","n":3}"#);
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum Space {
    /// A box `low <= x <= high`, elementwise; bounds may be infinite.
    Box {
        /// Lower bounds, one per dimension.
        low: Vec<f64>,
        /// Upper bounds, one per dimension.
        high: Vec<f64>,
    },
    /// The integers `0..n`.
    Discrete {
        /// Number of elements.
        n: usize,
    },
}

impl Space {
    /// A box with the same bounds in every dimension.
    pub fn uniform_box(dim: usize, low: f64, high: f64) -> Self {
        Space::Box {
            low: vec![low; dim],
            high: vec![high; dim],
        }
    }

    /// Length of the `f64` slice that carries one element of the space
    /// (the dimension for a box, 1 for a discrete space).
    pub fn flat_dim(&self) -> usize {
        match self {
            Space::Box { low, .. } => low.len(),
            Space::Discrete { .. } => 1,
        }
    }

    /// Size of a policy's output layer for this action space: the dimension
    /// of a box (Gaussian mean), the number of choices of a discrete space
    /// (logits).
    pub fn policy_output_dim(&self) -> usize {
        match self {
            Space::Box { low, .. } => low.len(),
            Space::Discrete { n } => *n,
        }
    }

    /// Whether this is a discrete space.
    pub fn is_discrete(&self) -> bool {
        matches!(self, Space::Discrete { .. })
    }

    /// Clips `x` into the space in place (Gymnasium's `np.clip` to the
    /// action bounds; for a discrete space, rounds and clamps the index).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::Space;
    /// let mut a = [3.0, -0.5];
    /// Space::uniform_box(2, -2.0, 2.0).clip(&mut a);
    /// assert_eq!(a, [2.0, -0.5]);
    /// let mut k = [7.2];
    /// Space::Discrete { n: 3 }.clip(&mut k);
    /// assert_eq!(k, [2.0]); // the last index
    /// ```
    pub fn clip(&self, x: &mut [f64]) {
        match self {
            Space::Box { low, high } => {
                for ((v, lo), hi) in x.iter_mut().zip(low).zip(high) {
                    *v = v.clamp(*lo, *hi);
                }
            }
            Space::Discrete { n } => {
                if let Some(v) = x.first_mut() {
                    *v = v.round().clamp(0.0, (*n as f64) - 1.0);
                }
            }
        }
    }

    /// Checks that `x` is an element of the space (right length, finite,
    /// within bounds for a discrete space). Box bounds are not checked:
    /// environments clip actions as Gymnasium does.
    ///
    /// # Errors
    ///
    /// [`CoreError::Dimension`] if `x` is not [`Space::flat_dim`] long,
    /// [`CoreError::NonFinite`] if an entry is NaN or infinite, and
    /// [`CoreError::InvalidAction`] if a discrete action is not an index
    /// `0..n`.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{CoreError, Space};
    /// let d = Space::Discrete { n: 2 };
    /// assert!(d.check_action(&[1.0]).is_ok());
    /// assert!(matches!(d.check_action(&[2.0]), Err(CoreError::InvalidAction(_))));
    /// assert!(matches!(d.check_action(&[0.5]), Err(CoreError::InvalidAction(_))));
    /// let b = Space::uniform_box(2, -1.0, 1.0);
    /// assert!(b.check_action(&[5.0, 0.0]).is_ok()); // out of bounds: clipped later
    /// assert!(matches!(b.check_action(&[0.0]), Err(CoreError::Dimension { expected: 2, got: 1, .. })));
    /// assert!(matches!(b.check_action(&[f64::NAN, 0.0]), Err(CoreError::NonFinite { .. })));
    /// ```
    pub fn check_action(&self, x: &[f64]) -> Result<(), CoreError> {
        if x.len() != self.flat_dim() {
            return Err(CoreError::Dimension {
                what: "action".into(),
                expected: self.flat_dim(),
                got: x.len(),
            });
        }
        if let Some(i) = x.iter().position(|v| !v.is_finite()) {
            return Err(CoreError::NonFinite {
                what: format!("action element {i}"),
            });
        }
        if let Space::Discrete { n } = self {
            let a = x[0];
            if a < 0.0 || a >= *n as f64 || a.fract() != 0.0 {
                return Err(CoreError::InvalidAction(format!(
                    "{a} is not an index of Discrete({n})"
                )));
            }
        }
        Ok(())
    }
}

impl std::fmt::Display for Space {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Space::Discrete { n } => write!(f, "Discrete({n})"),
            Space::Box { low, high } => {
                let fmt_v = |v: &[f64]| {
                    v.iter()
                        .map(|x| {
                            if x.is_infinite() {
                                if *x > 0.0 {
                                    "inf".into()
                                } else {
                                    "-inf".into()
                                }
                            } else {
                                format!("{x:.4}")
                            }
                        })
                        .collect::<Vec<String>>()
                        .join(", ")
                };
                write!(
                    f,
                    "Box({}, low=[{}], high=[{}])",
                    low.len(),
                    fmt_v(low),
                    fmt_v(high)
                )
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn clip_box_and_discrete() {
        let s = Space::uniform_box(2, -2.0, 2.0);
        let mut a = [3.0, -5.0];
        s.clip(&mut a);
        assert_eq!(a, [2.0, -2.0]);
        let d = Space::Discrete { n: 3 };
        let mut b = [7.2];
        d.clip(&mut b);
        assert_eq!(b, [2.0]);
        assert!(d.check_action(&[1.0]).is_ok());
        assert!(d.check_action(&[3.0]).is_err());
        assert!(s.check_action(&[f64::NAN, 0.0]).is_err());
        assert!(s.check_action(&[0.0]).is_err());
    }
}
