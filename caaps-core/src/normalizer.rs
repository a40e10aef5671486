//! Running observation normalisation (as PPO2 / Stable-Baselines'
//! `VecNormalize`): `clip((x - mean) / sqrt(var + eps), -clip, clip)`.

use serde::{Deserialize, Serialize};

/// Running mean and variance of observations, merged with Chan et al.'s
/// parallel update, and the normalising map they define.
///
/// Deserialising one (from a checkpoint) checks that `mean` and `var` have
/// the same length, that `clip` is a non-negative number and `eps` a finite
/// non-negative one, and computes the coefficients [`RunningNorm::apply`]
/// uses.
///
/// # Examples
///
/// ```
/// use caaps_core::RunningNorm;
/// let mut norm = RunningNorm::new(2);
/// norm.update(&[1.0, 10.0, 3.0, 30.0]); // two observations, row by row
/// assert!((norm.mean[0] - 2.0).abs() < 1e-3 && (norm.mean[1] - 20.0).abs() < 1e-2);
/// let mut out = [0.0f32; 2];
/// norm.apply(&[2.0, 1e9], &mut out);
/// assert!(out[0].abs() < 1e-3); // the mean maps to 0
/// assert_eq!(out[1], 10.0); // clipped to `clip`
/// // A checkpoint's statistics are checked on the way in.
/// let torn = r#"{"mean": [0.0], "var": [], "count": 1.0, "clip": 10.0, "eps": 1e-8}"#;
/// assert!(serde_json::from_str::<RunningNorm>(torn).is_err());
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(try_from = "NormFields")]
pub struct RunningNorm {
    /// Running mean per dimension.
    pub mean: Vec<f64>,
    /// Running (population) variance per dimension.
    pub var: Vec<f64>,
    /// Number of observations seen (starts at `1e-4`, as in baselines).
    pub count: f64,
    /// Normalised values are clipped to `[-clip, clip]`.
    pub clip: f64,
    /// Added to the variance before the square root.
    pub eps: f64,
    #[serde(skip)]
    cache: Option<NormCache>,
}

#[derive(Clone, Debug, PartialEq)]
struct NormCache {
    mean: Vec<f32>,
    inv_std: Vec<f32>,
    clip: f32,
}

/// The serialised fields of a [`RunningNorm`], checked on the way in.
#[derive(Deserialize)]
struct NormFields {
    mean: Vec<f64>,
    var: Vec<f64>,
    count: f64,
    clip: f64,
    eps: f64,
}

impl TryFrom<NormFields> for RunningNorm {
    type Error = crate::error::CoreError;

    fn try_from(f: NormFields) -> std::result::Result<Self, Self::Error> {
        let bad = |reason: String| crate::error::CoreError::config("obs_norm", reason);
        if f.mean.len() != f.var.len() {
            return Err(bad(format!(
                "`mean` has {} entries but `var` has {}",
                f.mean.len(),
                f.var.len()
            )));
        }
        if f.clip.is_nan() || f.clip < 0.0 {
            return Err(bad(format!("`clip` is {}; a number >= 0 expected", f.clip)));
        }
        if !f.eps.is_finite() || f.eps < 0.0 {
            return Err(bad(format!(
                "`eps` is {}; a finite number >= 0 expected",
                f.eps
            )));
        }
        let mut n = RunningNorm {
            mean: f.mean,
            var: f.var,
            count: f.count,
            clip: f.clip,
            eps: f.eps,
            cache: None,
        };
        n.refresh();
        Ok(n)
    }
}

impl RunningNorm {
    /// A fresh normaliser for `dim` dimensions: mean 0, variance 1.
    pub fn new(dim: usize) -> Self {
        let mut n = RunningNorm {
            mean: vec![0.0; dim],
            var: vec![1.0; dim],
            count: 1e-4,
            clip: 10.0,
            eps: 1e-8,
            cache: None,
        };
        n.refresh();
        n
    }

    /// Builds one from stored statistics.
    pub fn from_stats(mean: Vec<f64>, var: Vec<f64>, count: f64) -> Self {
        let mut n = RunningNorm {
            mean,
            var,
            count,
            clip: 10.0,
            eps: 1e-8,
            cache: None,
        };
        n.refresh();
        n
    }

    /// Dimension.
    pub fn dim(&self) -> usize {
        self.mean.len()
    }

    /// Recomputes the `f32` coefficients used by [`RunningNorm::apply`];
    /// call after changing the public fields by hand.
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::RunningNorm;
    /// let mut n = RunningNorm::from_stats(vec![1.0], vec![4.0], 100.0);
    /// let mut out = [0.0f32];
    /// n.apply(&[5.0], &mut out);
    /// assert!((out[0] - 2.0).abs() < 1e-6); // (5 - 1) / sqrt(4)
    /// n.clip = 1.0;
    /// n.refresh(); // without it, `apply` keeps the old clip
    /// n.apply(&[5.0], &mut out);
    /// assert_eq!(out[0], 1.0);
    /// ```
    pub fn refresh(&mut self) {
        self.cache = Some(NormCache {
            mean: self.mean.iter().map(|m| *m as f32).collect(),
            inv_std: self
                .var
                .iter()
                .map(|v| (1.0 / (v + self.eps).sqrt()) as f32)
                .collect(),
            clip: self.clip as f32,
        });
    }

    /// Merges a batch of observations (rows of `batch`, each `dim` long).
    ///
    /// # Panics
    ///
    /// If `batch` is not a whole number of rows (a partial row would be
    /// counted in some columns and not in others).
    ///
    /// # Examples
    ///
    /// Two batches give the statistics of their union:
    ///
    /// ```
    /// use caaps_core::RunningNorm;
    /// let (mut parts, mut whole) = (RunningNorm::new(1), RunningNorm::new(1));
    /// parts.update(&[1.0, 2.0]);
    /// parts.update(&[3.0, 4.0, 5.0]);
    /// whole.update(&[1.0, 2.0, 3.0, 4.0, 5.0]);
    /// assert!((parts.mean[0] - whole.mean[0]).abs() < 1e-9 && (whole.mean[0] - 3.0).abs() < 1e-3);
    /// assert!((parts.var[0] - whole.var[0]).abs() < 1e-9 && (whole.var[0] - 2.0).abs() < 1e-3);
    /// assert_eq!(whole.count, 5.0 + 1e-4); // the prior count of baselines
    /// ```
    pub fn update(&mut self, batch: &[f64]) {
        let d = self.dim();
        if d == 0 || batch.is_empty() {
            return;
        }
        assert_eq!(
            batch.len() % d,
            0,
            "RunningNorm::update: {} values are not whole rows of {d}",
            batch.len()
        );
        let n = (batch.len() / d) as f64;
        for j in 0..d {
            let col = batch.iter().skip(j).step_by(d);
            let bm = col.clone().sum::<f64>() / n;
            let bv = col.map(|x| (x - bm).powi(2)).sum::<f64>() / n;
            let delta = bm - self.mean[j];
            let tot = self.count + n;
            self.mean[j] += delta * n / tot;
            let m2 = self.var[j] * self.count + bv * n + delta * delta * self.count * n / tot;
            self.var[j] = m2 / tot;
        }
        self.count += n;
        self.refresh();
    }

    /// Normalises `x` into `out` (the hot path: `f32`, no allocation).
    #[inline]
    pub fn apply(&self, x: &[f64], out: &mut [f32]) {
        match &self.cache {
            Some(c) => {
                for (((o, xi), m), s) in out.iter_mut().zip(x).zip(&c.mean).zip(&c.inv_std) {
                    *o = ((*xi as f32 - m) * s).clamp(-c.clip, c.clip);
                }
            }
            None => {
                for (j, (o, xi)) in out.iter_mut().zip(x).enumerate() {
                    let v = (xi - self.mean[j]) / (self.var[j] + self.eps).sqrt();
                    *o = v.clamp(-self.clip, self.clip) as f32;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn running_stats_match_batch_stats() {
        let mut n = RunningNorm::new(2);
        let data: Vec<f64> = (0..200)
            .map(|i| (i as f64 * 0.7).sin() * 3.0 + 1.0)
            .collect();
        n.update(&data[..100]);
        n.update(&data[100..]);
        for j in 0..2 {
            let col: Vec<f64> = data.iter().skip(j).step_by(2).copied().collect();
            let m = col.iter().sum::<f64>() / 100.0;
            let v = col.iter().map(|x| (x - m).powi(2)).sum::<f64>() / 100.0;
            assert!((n.mean[j] - m).abs() < 1e-5);
            assert!((n.var[j] - v).abs() < 1e-3);
        }
        let mut out = [0.0f32; 2];
        n.apply(&[n.mean[0], 1e9], &mut out);
        assert!(out[0].abs() < 1e-6);
        assert_eq!(out[1], 10.0);
    }
}
