//! Cost models: how the FLOPs of each candidate become the per-step penalty
//! `p_i` that the objective multiplies by `w`.
//!
//! Every model normalises by the largest candidate, so `p_max = 1` and `w`
//! has the same scale whatever the model.
//!
//! | model | `p_i` |
//! |---|---|
//! | [`CostModel::Thesis`] (default, thesis Algorithm 1) | `ceil(ln F_i) / max_j ceil(ln F_j)` |
//! | [`CostModel::Ln`] | `ln F_i / max_j ln F_j` |
//! | [`CostModel::Linear`] | `F_i / max_j F_j` |
//! | [`CostModel::Table`] | `t_i / max_j t_j` for user values `t` (latency, energy) |
//!
//! The ceiling of Algorithm 1 collapses costs: with 26 observations and 6
//! actions `[64, 64]` and `[64, 64, 64]` both get `p = 1`, and the selector
//! has no reason to prefer the cheaper one (`docs/THESIS.md#cost-model`).
//! [`CostModel::costs`] reports such collisions as warnings.

use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};

/// A cost model (config: `{ kind = "thesis" }`, `{ kind = "table", values = [...] }`).
///
/// # Examples
///
/// ```
/// use caaps_core::CostModel;
/// // The thesis' Hopper candidates: linear, [64], [64, 64], [64, 64, 64].
/// let flops = [90, 2304, 10496, 18688];
/// let c = CostModel::Thesis.costs(&flops)?;
/// assert_eq!(c.raw, [5.0, 8.0, 10.0, 10.0]); // ceil(ln F)
/// assert_eq!(c.p, [0.5, 0.8, 1.0, 1.0]);
/// assert_eq!(c.warnings.len(), 1); // the two largest collide
/// assert!(CostModel::Ln.costs(&flops)?.warnings.is_empty());
/// // As a config gives it.
/// let table: CostModel = serde_json::from_str(r#"{"kind": "table", "values": [2.0, 8.0]}"#).unwrap();
/// assert_eq!(table.costs(&[1, 2])?.p, [0.25, 1.0]);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum CostModel {
    /// Thesis Algorithm 1: `c_i = ceil(ln FLOPs_i)`, `p_i = c_i / max c`.
    #[default]
    Thesis,
    /// Natural log of the FLOPs, without the ceiling.
    Ln,
    /// FLOPs themselves.
    Linear,
    /// A user table, one value per candidate in candidate order.
    Table {
        /// Non-negative cost per candidate (for example measured latency).
        values: Vec<f64>,
    },
}

/// The normalised costs of a candidate set, and warnings about them.
///
/// # Examples
///
/// ```
/// use caaps_core::{CostModel, Costs};
/// let c: Costs = CostModel::Linear.costs(&[100, 400])?;
/// assert_eq!(c.raw, [100.0, 400.0]);
/// assert_eq!(c.p, [0.25, 1.0]); // the largest candidate costs 1
/// assert!(c.warnings.is_empty());
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Costs {
    /// `p_i` per candidate, in `[0, 1]`, largest 1.
    pub p: Vec<f64>,
    /// The raw values before normalisation (`c_i`).
    pub raw: Vec<f64>,
    /// Human-readable warnings (for example two candidates with equal cost).
    pub warnings: Vec<String>,
}

impl CostModel {
    /// Short name for reports.
    pub fn name(&self) -> &'static str {
        match self {
            CostModel::Thesis => "thesis (ceil ln FLOPs)",
            CostModel::Ln => "ln FLOPs",
            CostModel::Linear => "linear FLOPs",
            CostModel::Table { .. } => "user table",
        }
    }

    /// Costs of candidates with the given FLOPs per forward pass.
    ///
    /// # Errors
    ///
    /// [`CoreError::Config`] for an empty `flops` (field `policies`), a
    /// table whose length differs from `flops` or that holds a negative or
    /// non-finite value (`cost.values`), and costs that are all zero
    /// (`cost`; with [`CostModel::Thesis`] and [`CostModel::Ln`], candidates
    /// of 1 FLOP).
    ///
    /// # Examples
    ///
    /// ```
    /// use caaps_core::{CoreError, CostModel};
    /// let c = CostModel::Ln.costs(&[10, 100])?;
    /// assert!((c.p[0] - 0.5).abs() < 1e-12); // ln 10 / ln 100
    /// let short = CostModel::Table { values: vec![1.0] };
    /// let e = short.costs(&[10, 100]).unwrap_err();
    /// assert!(matches!(&e, CoreError::Config(c) if c.field == "cost.values"), "{e}");
    /// assert!(CostModel::Thesis.costs(&[]).is_err());
    /// # Ok::<(), CoreError>(())
    /// ```
    pub fn costs(&self, flops: &[u64]) -> Result<Costs> {
        if flops.is_empty() {
            return Err(CoreError::config("policies", "the policy set is empty"));
        }
        let raw: Vec<f64> = match self {
            CostModel::Thesis => flops
                .iter()
                .map(|f| (*f.max(&1) as f64).ln().ceil())
                .collect(),
            CostModel::Ln => flops.iter().map(|f| (*f.max(&1) as f64).ln()).collect(),
            CostModel::Linear => flops.iter().map(|f| *f as f64).collect(),
            CostModel::Table { values } => {
                if values.len() != flops.len() {
                    return Err(CoreError::config(
                        "cost.values",
                        format!(
                            "the table has {} values for {} candidates",
                            values.len(),
                            flops.len()
                        ),
                    ));
                }
                for v in values {
                    crate::config::non_negative("cost.values", *v)?;
                }
                values.clone()
            }
        };
        let max = raw.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        if max <= 0.0 {
            return Err(CoreError::config("cost", "every candidate has zero cost"));
        }
        let p: Vec<f64> = raw.iter().map(|c| (c / max).max(0.0)).collect();
        let mut warnings = Vec::new();
        for i in 0..p.len() {
            for j in i + 1..p.len() {
                if p[i] == p[j] && flops[i] != flops[j] {
                    warnings.push(format!(
                        "candidates {i} ({} FLOPs) and {j} ({} FLOPs) get the same cost {:.4} under the {} model: the selector cannot prefer the cheaper one",
                        flops[i], flops[j], p[i], self.name()
                    ));
                }
            }
        }
        Ok(Costs { p, raw, warnings })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_algorithm_1() {
        // Hopper in the thesis: 90, 2304, 10496, 18688 FLOPs.
        let c = CostModel::Thesis.costs(&[90, 2304, 10496, 18688]).unwrap();
        assert_eq!(c.raw, vec![5.0, 8.0, 10.0, 10.0]);
        assert_eq!(c.p, vec![0.5, 0.8, 1.0, 1.0]);
        assert_eq!(c.warnings.len(), 1);
        let l = CostModel::Ln.costs(&[90, 2304, 10496, 18688]).unwrap();
        assert!(l.warnings.is_empty());
        assert!((l.p[2] - (10496f64).ln() / (18688f64).ln()).abs() < 1e-12);
        let lin = CostModel::Linear.costs(&[90, 18688]).unwrap();
        assert_eq!(lin.p[1], 1.0);
        assert!(
            CostModel::Table { values: vec![1.0] }
                .costs(&[1, 2])
                .is_err()
        );
        assert!(
            CostModel::Table {
                values: vec![1.0, f64::NAN]
            }
            .costs(&[1, 2])
            .is_err()
        );
    }
}
