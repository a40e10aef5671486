//! Policies and selectors from model files (`caaps-mlp` safetensors).

use std::path::PathBuf;
use std::sync::Arc;

use caaps_core::model::{load_policy as core_load_policy, load_selector as core_load_selector};
use caaps_core::{ForwardBuf, Head, Mlp, MlpSelector, ModelMeta, Policy as _, Selector as _};
use numpy::{IntoPyArray, PyArray1, PyArrayMethods};
use pyo3::prelude::*;

use crate::array;
use crate::error;

/// The action list of one observation as Python sees it: an `int` for a
/// categorical head, else a float64 array.
pub fn action_object<'py>(py: Python<'py>, head: Head, action: Vec<f64>) -> PyResult<Py<PyAny>> {
    Ok(if head == Head::Categorical {
        (action[0] as i64).into_pyobject(py)?.into_any().unbind()
    } else {
        action.into_pyarray(py).into_any().unbind()
    })
}

/// The actions of a batch of `n` observations: an int64 array `(n,)` for a
/// categorical head, else a float64 array `(n, a)`.
pub fn actions_object<'py>(
    py: Python<'py>,
    head: Head,
    actions: Vec<f64>,
    n: usize,
    a: usize,
) -> PyResult<Py<PyAny>> {
    Ok(if head == Head::Categorical {
        let ints: Vec<i64> = actions.iter().map(|x| *x as i64).collect();
        ints.into_pyarray(py).into_any().unbind()
    } else {
        actions
            .into_pyarray(py)
            .reshape([n, a])?
            .into_any()
            .unbind()
    })
}

fn meta_str(v: &Option<String>) -> Option<String> {
    v.clone()
}

/// A candidate policy: an MLP loaded from a caaps model file
/// (`caaps.load_policy`). Its action is deterministic: the Gaussian mean,
/// the argmax of the logits, or the raw outputs, as the head says.
#[pyclass(module = "caaps._caaps", frozen)]
pub struct Policy {
    pub(crate) net: Arc<Mlp>,
    pub(crate) meta: ModelMeta,
    pub(crate) path: String,
}

impl Policy {
    /// The candidate's name: the file's `name`, else its file stem.
    pub fn display_name(&self) -> String {
        self.meta.name.clone().unwrap_or_else(|| {
            std::path::Path::new(&self.path)
                .file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_else(|| self.path.clone())
        })
    }
}

#[pymethods]
impl Policy {
    /// The action for one observation (length `obs_dim`): a float64 array
    /// of length `action_dim`, or an `int` for a discrete action space.
    ///
    /// Raises `ValueError` for another shape or a non-finite entry.
    fn act(&self, py: Python<'_>, obs: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        let mut o = Vec::new();
        array::row(obs, self.net.obs_dim(), "obs", &mut o)?;
        let mut action = vec![0.0; self.net.action_dim()];
        self.net.act(&o, &mut action);
        action_object(py, self.net.head(), action)
    }

    /// The actions for a batch `obs` of shape `(n, obs_dim)`: a float64
    /// array `(n, action_dim)`, or an int64 array `(n,)` for a discrete
    /// action space. Row `r` equals `act(obs[r])` exactly.
    fn act_batch(&self, py: Python<'_>, obs: &Bound<'_, PyAny>) -> PyResult<Py<PyAny>> {
        let mut o = Vec::new();
        let n = array::rows(obs, self.net.obs_dim(), "obs", &mut o)?;
        let a = self.net.action_dim();
        let mut actions = vec![0.0; n * a];
        py.detach(|| self.net.act_batch(&o, &mut actions));
        actions_object(py, self.net.head(), actions, n, a)
    }

    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.net.obs_dim()
    }
    /// Length of the action (1 for a discrete action space).
    #[getter]
    fn action_dim(&self) -> usize {
        self.net.action_dim()
    }
    /// Hidden layer widths (`[]`: a linear map).
    #[getter]
    fn hidden(&self) -> Vec<usize> {
        self.net.hidden().to_vec()
    }
    /// Output head: `"gaussian"`, `"categorical"` or `"linear"`.
    #[getter]
    fn head(&self) -> &'static str {
        self.net.head().as_str()
    }
    /// Hidden activation: `"tanh"` or `"relu"`.
    #[getter]
    fn activation(&self) -> &'static str {
        self.net.activation().as_str()
    }
    /// FLOPs of one forward pass (the thesis' convention, `2 * weights`).
    #[getter]
    fn flops(&self) -> u64 {
        self.net.flops()
    }
    /// Number of trainable parameters.
    #[getter]
    fn num_params(&self) -> usize {
        self.net.num_params()
    }
    /// Whether the policy normalises its input with stored statistics.
    #[getter]
    fn normalizer(&self) -> bool {
        self.net.norm.is_some()
    }
    /// The candidate's name (the file's `name` metadata, else the file stem).
    #[getter]
    fn name(&self) -> String {
        self.display_name()
    }
    /// The environment id the file names, if any.
    #[getter]
    fn env_id(&self) -> Option<String> {
        meta_str(&self.meta.env_id)
    }
    /// The file it was loaded from.
    #[getter]
    fn path(&self) -> String {
        self.path.clone()
    }
    fn __repr__(&self) -> String {
        format!(
            "Policy(name={:?}, obs_dim={}, action_dim={}, hidden={:?}, head={:?}, flops={})",
            self.display_name(),
            self.net.obs_dim(),
            self.net.action_dim(),
            self.net.hidden(),
            self.net.head().as_str(),
            self.net.flops()
        )
    }
}

/// A selector: the MLP that scores the candidates from an observation
/// (`caaps.load_selector`, or what `caaps.train_selector` returns).
#[pyclass(module = "caaps._caaps", frozen)]
pub struct Selector {
    pub(crate) sel: MlpSelector,
    pub(crate) meta: ModelMeta,
}

#[pymethods]
impl Selector {
    /// The candidates' scores for one observation (float64 array of length
    /// `num_candidates`; the argmax meta-policy runs the highest).
    fn scores(&self, py: Python<'_>, obs: &Bound<'_, PyAny>) -> PyResult<Py<PyArray1<f64>>> {
        let mut o = Vec::new();
        array::row(obs, self.sel.obs_dim(), "obs", &mut o)?;
        let mut s = vec![0.0f32; self.sel.num_candidates()];
        self.sel.scores(&o, &mut ForwardBuf::default(), &mut s);
        let s: Vec<f64> = s.into_iter().map(f64::from).collect();
        Ok(s.into_pyarray(py).unbind())
    }

    /// Writes the selector as a caaps model file (safetensors) at `path`.
    fn save(&self, path: PathBuf) -> PyResult<()> {
        caaps_core::model::save_selector(&path, &self.sel, &self.meta).map_err(error::core)
    }

    /// The flat parameter vector (float64), in the order CEM searches it.
    fn params(&self, py: Python<'_>) -> Py<PyArray1<f64>> {
        self.sel.params_flat().into_pyarray(py).unbind()
    }

    /// Observation length.
    #[getter]
    fn obs_dim(&self) -> usize {
        self.sel.obs_dim()
    }
    /// Number of candidates it scores.
    #[getter]
    fn num_candidates(&self) -> usize {
        self.sel.num_candidates()
    }
    /// Hidden layer widths (the thesis selector: `[4 K]`).
    #[getter]
    fn hidden(&self) -> Vec<usize> {
        self.sel.net().hidden().to_vec()
    }
    /// FLOPs of one evaluation.
    #[getter]
    fn flops(&self) -> u64 {
        self.sel.flops()
    }
    /// Number of trainable parameters.
    #[getter]
    fn num_params(&self) -> usize {
        self.sel.num_params()
    }
    /// The candidates' names the file records, in order, if any.
    #[getter]
    fn candidates(&self) -> Option<Vec<String>> {
        self.meta.candidates.clone()
    }
    /// The environment id the file names, if any.
    #[getter]
    fn env_id(&self) -> Option<String> {
        meta_str(&self.meta.env_id)
    }
    fn __repr__(&self) -> String {
        format!(
            "Selector(obs_dim={}, num_candidates={}, hidden={:?}, flops={})",
            self.sel.obs_dim(),
            self.sel.num_candidates(),
            self.sel.net().hidden(),
            self.sel.flops()
        )
    }
}

/// Loads a candidate policy from a caaps model file.
///
/// Raises `FileNotFoundError` for a missing file and `ValueError` for a
/// file that is not a policy model (with the reason: a missing tensor, a
/// wrong shape, a NaN, a selector file).
#[pyfunction]
pub fn load_policy(path: PathBuf) -> PyResult<Policy> {
    let (net, meta) = core_load_policy(&path).map_err(error::core)?;
    Ok(Policy {
        net: Arc::new(net),
        meta,
        path: path.display().to_string(),
    })
}

/// Loads a selector from a caaps model file.
///
/// Raises `FileNotFoundError` for a missing file and `ValueError` for a
/// file that is not a selector model.
#[pyfunction]
pub fn load_selector(path: PathBuf) -> PyResult<Selector> {
    let (sel, meta) = core_load_selector(&path).map_err(error::core)?;
    Ok(Selector { sel, meta })
}
