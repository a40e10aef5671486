//! Model files: policies and selectors as safetensors with metadata.
//!
//! # The format (`caaps-mlp`, version 1)
//!
//! A [safetensors](https://huggingface.co/docs/safetensors) file whose
//! `__metadata__` holds strings:
//!
//! | key | value |
//! |---|---|
//! | `format` | `caaps-mlp` |
//! | `format_version` | `1` |
//! | `kind` | `policy` or `selector` |
//! | `obs_dim`, `out_dim` | integers |
//! | `hidden` | JSON list of hidden widths, `[]` for a linear map |
//! | `activation` | `tanh` or `relu` |
//! | `head` | `gaussian`, `categorical` or `linear` |
//! | `normalizer` | `true` or `false` |
//! | `env_id`, `name` | optional strings |
//! | `candidates` | selectors only, optional: JSON list of candidate names |
//! | `trained_with` | optional: what it was trained with, JSON ([`TrainedWith`]) |
//!
//! Files written before `trained_with` existed kept that record in the keys
//! `trainer`, `seed`, `teacher` and one of `ppo_config`, `distill_config`,
//! `settings`; such a file loads into the same record
//! ([`TrainedWith::from_legacy`]). Any other key is kept as is
//! ([`ModelMeta::extra`]).
//!
//! and the tensors (F32 or F64, little-endian, row-major):
//!
//! | tensor | shape |
//! |---|---|
//! | `layers.{k}.weight` | `[fan_out, fan_in]` (PyTorch's `nn.Linear` layout) |
//! | `layers.{k}.bias` | `[fan_out]` |
//! | `log_std` | `[out_dim]`, Gaussian head only |
//! | `obs_norm.mean`, `obs_norm.var` | `[obs_dim]`, if `normalizer` |
//! | `obs_norm.count` | `[1]`, if `normalizer` |
//!
//! The policy computes `obs_n = clip((obs - mean) / sqrt(var + 1e-8), -10, 10)`,
//! then `h = tanh(W_k h + b_k)` for every layer but the last, which is linear.
//!
//! ## Exporting from PyTorch
//!
//! ```python
//! import json, torch
//! from safetensors.torch import save_file
//! net = torch.nn.Sequential(torch.nn.Linear(3, 64), torch.nn.Tanh(), torch.nn.Linear(64, 1))
//! linears = [m for m in net if isinstance(m, torch.nn.Linear)]
//! tensors = {}
//! for k, m in enumerate(linears):
//!     tensors[f"layers.{k}.weight"] = m.weight.detach().float().contiguous()
//!     tensors[f"layers.{k}.bias"] = m.bias.detach().float().contiguous()
//! tensors["log_std"] = torch.zeros(1)
//! meta = {"format": "caaps-mlp", "format_version": "1", "kind": "policy",
//!         "obs_dim": "3", "out_dim": "1", "hidden": json.dumps([64]),
//!         "activation": "tanh", "head": "gaussian", "normalizer": "false",
//!         "env_id": "Pendulum-v1"}
//! save_file(tensors, "pendulum_64.safetensors", metadata=meta)
//! ```
//!
//! Loading checks every shape against the metadata, and rejects missing
//! tensors, NaN or infinite values and truncated files with an error that
//! names the file and the tensor.

use std::collections::{BTreeMap, HashMap};
use std::path::Path;

use safetensors::tensor::{Dtype, SafeTensors, TensorView};
use serde::{Deserialize, Serialize};

use crate::error::{CoreError, Result};
use crate::mlp::{Activation, Head, Layer, Mlp};
use crate::normalizer::RunningNorm;
use crate::policy_set::PolicySet;
use crate::selector::MlpSelector;
use crate::trained_with::{self, TrainedWith};

/// What a model file holds.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Head, Mlp, ModelKind, ModelMeta};
/// use caaps_core::model::{load_mlp, save_mlp};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("scores.safetensors");
/// let net = Mlp::new(3, &[8], 2, Activation::Tanh, Head::Linear);
/// save_mlp(&path, &net, ModelKind::Selector, &ModelMeta::default())?;
/// assert_eq!(load_mlp(&path)?.1, ModelKind::Selector);
/// assert_eq!(serde_json::to_string(&ModelKind::Policy).unwrap(), r#""policy""#);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ModelKind {
    /// A candidate policy.
    Policy,
    /// A selector.
    Selector,
}

/// The descriptive metadata of a model file.
///
/// # Examples
///
/// ```
/// use caaps_core::ModelMeta;
/// use caaps_core::model::{load_policy, save_policy};
/// use caaps_core::testing::constant_policy;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("plus.safetensors");
/// use caaps_core::trained_with::TrainedWith;
/// let mut meta = ModelMeta { env_id: Some("Sign-v0".into()), name: Some("+1".into()), ..ModelMeta::default() };
/// meta.trained_with = Some(TrainedWith::new("ppo").env("Sign-v0").seed(7));
/// meta.extra.insert("frames".into(), "2048".into()); // any other string survives as is
/// save_policy(&path, &constant_policy(&[], 1.0), &meta)?;
/// assert_eq!(load_policy(&path)?.1, meta);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct ModelMeta {
    /// The environment it was trained on.
    pub env_id: Option<String>,
    /// A name (for example `"[64,64]"`).
    pub name: Option<String>,
    /// For selectors: the candidates' names in order.
    pub candidates: Option<Vec<String>>,
    /// What it was trained with (metadata key
    /// [`trained_with::METADATA_KEY`]; read from the older keys of
    /// [`trained_with::LEGACY_KEYS`] in files written before it).
    #[serde(default)]
    pub trained_with: Option<TrainedWith>,
    /// Any other string metadata, kept as is.
    pub extra: BTreeMap<String, String>,
}

/// A summary of a model file (for `caaps info`).
///
/// # Examples
///
/// ```
/// use caaps_core::{MlpSelector, ModelMeta};
/// use caaps_core::model::{inspect, save_selector};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("selector.safetensors");
/// let meta = ModelMeta { env_id: Some("Pendulum-v1".into()), ..ModelMeta::default() };
/// save_selector(&path, &MlpSelector::thesis(3, 2), &meta)?;
/// let info = inspect(&path)?;
/// assert_eq!((info.num_params, info.flops), (3 * 8 + 8 + 8 * 2 + 2, 2 * (3 * 8 + 8 * 2)));
/// assert_eq!(info.meta.env_id.as_deref(), Some("Pendulum-v1"));
/// let json = serde_json::to_value(&info).unwrap(); // what `caaps info` prints
/// assert_eq!((json["kind"].as_str(), json["head"].as_str()), (Some("selector"), Some("linear")));
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct ModelInfo {
    /// Policy or selector.
    pub kind: ModelKind,
    /// Input size.
    pub obs_dim: usize,
    /// Output size.
    pub out_dim: usize,
    /// Hidden widths.
    pub hidden: Vec<usize>,
    /// Activation name.
    pub activation: String,
    /// Head name.
    pub head: String,
    /// Whether it normalises its input.
    pub normalizer: bool,
    /// Trainable parameters.
    pub num_params: usize,
    /// FLOPs per forward pass (thesis convention).
    pub flops: u64,
    /// Metadata.
    pub meta: ModelMeta,
}

fn err(path: &Path, reason: impl Into<String>) -> CoreError {
    CoreError::Model {
        path: path.display().to_string(),
        reason: reason.into(),
    }
}

fn f32_bytes(v: &[f32]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}
fn f64_bytes(v: &[f64]) -> Vec<u8> {
    v.iter().flat_map(|x| x.to_le_bytes()).collect()
}

/// Writes `mlp` as a model file of kind `kind`.
///
/// The parent folder is created if needed, and the file is written
/// atomically ([`crate::write_atomic`]). Equal models give equal bytes.
///
/// # Errors
///
/// [`CoreError::Io`] if the folder cannot be created or the file not
/// written; [`CoreError::Model`] if the tensors cannot be serialised.
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Head, Mlp, ModelKind, ModelMeta, rng::rng};
/// use caaps_core::model::{load_mlp, save_mlp};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("policies/pi.safetensors"); // the folder is created
/// let mut net = Mlp::new(3, &[16], 1, Activation::Tanh, Head::Gaussian);
/// net.init_normal(&mut rng(1));
/// let meta = ModelMeta { env_id: Some("Pendulum-v1".into()), ..ModelMeta::default() };
/// save_mlp(&path, &net, ModelKind::Policy, &meta)?;
/// assert_eq!(load_mlp(&path)?, (net, ModelKind::Policy, meta));
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn save_mlp(path: &Path, mlp: &Mlp, kind: ModelKind, meta: &ModelMeta) -> Result<()> {
    let mut md: HashMap<String, String> = meta.extra.clone().into_iter().collect();
    md.insert("format".into(), "caaps-mlp".into());
    md.insert("format_version".into(), "1".into());
    md.insert(
        "kind".into(),
        match kind {
            ModelKind::Policy => "policy",
            ModelKind::Selector => "selector",
        }
        .into(),
    );
    md.insert("obs_dim".into(), mlp.obs_dim().to_string());
    md.insert("out_dim".into(), mlp.out_dim().to_string());
    md.insert(
        "hidden".into(),
        serde_json::to_string(mlp.hidden()).unwrap_or_default(),
    );
    md.insert("activation".into(), mlp.activation().as_str().into());
    md.insert("head".into(), mlp.head().as_str().into());
    md.insert("normalizer".into(), mlp.norm.is_some().to_string());
    if let Some(e) = &meta.env_id {
        md.insert("env_id".into(), e.clone());
    }
    if let Some(n) = &meta.name {
        md.insert("name".into(), n.clone());
    }
    if let Some(c) = &meta.candidates {
        md.insert(
            "candidates".into(),
            serde_json::to_string(c).unwrap_or_default(),
        );
    }
    if let Some(t) = &meta.trained_with {
        md.insert(
            trained_with::METADATA_KEY.into(),
            serde_json::to_string(t).map_err(|e| err(path, e.to_string()))?,
        );
    }
    let mut bufs: Vec<(String, Dtype, Vec<usize>, Vec<u8>)> = Vec::new();
    for (k, l) in mlp.layers().iter().enumerate() {
        // PyTorch layout [out, in]: transpose from input-major.
        let mut w = Vec::with_capacity(l.w.len());
        for o in 0..l.fan_out {
            for i in 0..l.fan_in {
                w.push(l.weight(o, i));
            }
        }
        bufs.push((
            format!("layers.{k}.weight"),
            Dtype::F32,
            vec![l.fan_out, l.fan_in],
            f32_bytes(&w),
        ));
        bufs.push((
            format!("layers.{k}.bias"),
            Dtype::F32,
            vec![l.fan_out],
            f32_bytes(&l.b),
        ));
    }
    if mlp.head() == Head::Gaussian {
        bufs.push((
            "log_std".into(),
            Dtype::F32,
            vec![mlp.out_dim()],
            f32_bytes(&mlp.log_std),
        ));
    }
    if let Some(n) = &mlp.norm {
        bufs.push((
            "obs_norm.mean".into(),
            Dtype::F64,
            vec![n.dim()],
            f64_bytes(&n.mean),
        ));
        bufs.push((
            "obs_norm.var".into(),
            Dtype::F64,
            vec![n.dim()],
            f64_bytes(&n.var),
        ));
        bufs.push((
            "obs_norm.count".into(),
            Dtype::F64,
            vec![1],
            f64_bytes(&[n.count]),
        ));
    }
    let views = bufs
        .iter()
        .map(|(name, dt, shape, data)| {
            TensorView::new(*dt, shape.clone(), data)
                .map(|v| (name.clone(), v))
                .map_err(|e| err(path, e.to_string()))
        })
        .collect::<Result<Vec<_>>>()?;
    let bytes = safetensors::serialize(views, Some(md)).map_err(|e| err(path, e.to_string()))?;
    let bytes = with_sorted_header(bytes);
    if let Some(dir) = path.parent()
        && !dir.as_os_str().is_empty()
    {
        std::fs::create_dir_all(dir).map_err(|e| CoreError::io(dir, e))?;
    }
    // Temporary file, fsync, rename, folder fsync: a killed run or a full
    // disk leaves the previous file or none, never a torn one.
    crate::trainer::write_atomic(path, &bytes)
}

/// The same safetensors file with its JSON header's keys sorted, so that
/// equal models give equal bytes: the crate takes the metadata as a
/// `HashMap`, whose iteration order changes from run to run. Sorting keeps
/// the header's length (the same entries, compact JSON), so it is padded back
/// to the original size and the tensor data does not move; anything
/// unexpected leaves the bytes as they were.
fn with_sorted_header(mut bytes: Vec<u8>) -> Vec<u8> {
    let Some(n) = bytes
        .get(..8)
        .and_then(|b| <[u8; 8]>::try_from(b).ok())
        .map(|b| u64::from_le_bytes(b) as usize)
    else {
        return bytes;
    };
    let Some(header) = bytes.get(8..8 + n) else {
        return bytes;
    };
    let Ok(mut top) = serde_json::from_slice::<BTreeMap<String, serde_json::Value>>(header) else {
        return bytes;
    };
    if let Some(md) = top.get_mut("__metadata__") {
        let Ok(sorted) = serde_json::from_value::<BTreeMap<String, String>>(md.clone()) else {
            return bytes;
        };
        let Ok(v) = serde_json::to_value(sorted) else {
            return bytes;
        };
        *md = v;
    }
    let Ok(mut text) = serde_json::to_vec(&top) else {
        return bytes;
    };
    if text.len() > n {
        return bytes;
    }
    text.resize(n, b' ');
    bytes[8..8 + n].copy_from_slice(&text);
    bytes
}

fn read_floats(path: &Path, st: &SafeTensors<'_>, name: &str, shape: &[usize]) -> Result<Vec<f64>> {
    let t = st
        .tensor(name)
        .map_err(|_| err(path, format!("missing tensor `{name}`")))?;
    if t.shape() != shape {
        return Err(err(
            path,
            format!(
                "tensor `{name}` has shape {:?}, expected {shape:?}",
                t.shape()
            ),
        ));
    }
    let v: Vec<f64> = match t.dtype() {
        Dtype::F32 => t
            .data()
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]) as f64)
            .collect(),
        Dtype::F64 => t
            .data()
            .chunks_exact(8)
            .map(|c| f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
            .collect(),
        other => {
            return Err(err(
                path,
                format!("tensor `{name}` has dtype {other:?}; F32 or F64 expected"),
            ));
        }
    };
    if let Some(i) = v.iter().position(|x| !x.is_finite()) {
        return Err(err(
            path,
            format!("tensor `{name}` holds a non-finite value at flat index {i}"),
        ));
    }
    Ok(v)
}

fn meta_get<'a>(path: &Path, md: &'a HashMap<String, String>, key: &str) -> Result<&'a str> {
    md.get(key)
        .map(String::as_str)
        .ok_or_else(|| err(path, format!("metadata key `{key}` is missing")))
}

fn meta_usize(path: &Path, md: &HashMap<String, String>, key: &str) -> Result<usize> {
    meta_get(path, md, key)?.parse().map_err(|_| {
        err(
            path,
            format!("metadata `{key}` is not a non-negative integer"),
        )
    })
}

/// Reads a model file: the network, what it is, and its metadata.
///
/// # Errors
///
/// [`CoreError::Io`] if the file cannot be read; [`CoreError::Model`],
/// naming the file, for anything [`parse_mlp`] refuses.
///
/// # Examples
///
/// ```
/// use caaps_core::CoreError;
/// use caaps_core::model::load_mlp;
/// let dir = tempfile::tempdir().unwrap();
/// let e = load_mlp(&dir.path().join("missing.safetensors")).unwrap_err();
/// assert!(matches!(e, CoreError::Io { .. }), "{e}");
/// std::fs::write(dir.path().join("notes.txt"), "not a model").unwrap();
/// let e = load_mlp(&dir.path().join("notes.txt")).unwrap_err();
/// assert!(matches!(e, CoreError::Model { .. }) && e.to_string().contains("notes.txt"), "{e}");
/// ```
pub fn load_mlp(path: &Path) -> Result<(Mlp, ModelKind, ModelMeta)> {
    let bytes = std::fs::read(path).map_err(|e| CoreError::io(path, e))?;
    parse_mlp(&bytes, &path.display().to_string())
}

/// Parses the bytes of a model file (what [`load_mlp`] does once the file
/// is read): the network, what it is, and its metadata. `what` names the
/// bytes in errors (a path, or `"<memory>"`). Every malformed input is an
/// error ([`CoreError::Model`]) naming what is wrong, never a panic.
///
/// # Errors
///
/// [`CoreError::Model`] for bytes that are not a safetensors file
/// (truncated, corrupt), metadata that is missing or not of this format
/// and version, tensors that are missing, of the wrong shape or dtype, or
/// hold NaN or infinite values, a negative variance, and shapes that do
/// not make a network ([`Mlp::from_layers`]).
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, CoreError, Head, Mlp, ModelKind, ModelMeta};
/// use caaps_core::model::{parse_mlp, save_mlp};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("pi.safetensors");
/// let net = Mlp::new(2, &[4], 1, Activation::Tanh, Head::Gaussian);
/// save_mlp(&path, &net, ModelKind::Policy, &ModelMeta::default())?;
/// let bytes = std::fs::read(&path).unwrap();
/// assert_eq!(parse_mlp(&bytes, "<memory>")?.0, net);
/// let e = parse_mlp(&bytes[..bytes.len() - 4], "<memory>").unwrap_err(); // torn
/// assert!(matches!(&e, CoreError::Model { path, .. } if path == "<memory>"), "{e}");
/// # Ok::<(), CoreError>(())
/// ```
pub fn parse_mlp(bytes: &[u8], what: &str) -> Result<(Mlp, ModelKind, ModelMeta)> {
    let path = Path::new(what);
    let (_, header) = SafeTensors::read_metadata(bytes).map_err(|e| {
        err(
            path,
            format!("not a readable safetensors file ({e}); truncated or corrupt?"),
        )
    })?;
    let st = SafeTensors::deserialize(bytes).map_err(|e| {
        err(
            path,
            format!("not a readable safetensors file ({e}); truncated or corrupt?"),
        )
    })?;
    let md = header
        .metadata()
        .clone()
        .ok_or_else(|| err(path, "no __metadata__: not a caaps model file"))?;
    if meta_get(path, &md, "format")? != "caaps-mlp" {
        return Err(err(path, "metadata `format` is not `caaps-mlp`"));
    }
    if meta_get(path, &md, "format_version")? != "1" {
        return Err(err(
            path,
            "unsupported `format_version` (this build reads 1)",
        ));
    }
    let kind = match meta_get(path, &md, "kind")? {
        "policy" => ModelKind::Policy,
        "selector" => ModelKind::Selector,
        k => {
            return Err(err(
                path,
                format!("metadata `kind` is {k:?}; `policy` or `selector` expected"),
            ));
        }
    };
    let obs_dim = meta_usize(path, &md, "obs_dim")?;
    let out_dim = meta_usize(path, &md, "out_dim")?;
    let hidden: Vec<usize> = serde_json::from_str(meta_get(path, &md, "hidden")?)
        .map_err(|_| err(path, "metadata `hidden` is not a JSON list of integers"))?;
    let activation = match meta_get(path, &md, "activation")? {
        "tanh" => Activation::Tanh,
        "relu" => Activation::Relu,
        a => return Err(err(path, format!("unknown activation {a:?}"))),
    };
    let head = match meta_get(path, &md, "head")? {
        "gaussian" => Head::Gaussian,
        "categorical" => Head::Categorical,
        "linear" => Head::Linear,
        h => return Err(err(path, format!("unknown head {h:?}"))),
    };
    let normalizer = match meta_get(path, &md, "normalizer")? {
        "true" => true,
        "false" => false,
        v => {
            return Err(err(
                path,
                format!("metadata `normalizer` is {v:?}; true or false expected"),
            ));
        }
    };
    let mut sizes = vec![obs_dim];
    sizes.extend(&hidden);
    sizes.push(out_dim);
    let mut layers = Vec::new();
    for (k, s) in sizes.windows(2).enumerate() {
        let (fi, fo) = (s[0], s[1]);
        let w = read_floats(path, &st, &format!("layers.{k}.weight"), &[fo, fi])?;
        let b = read_floats(path, &st, &format!("layers.{k}.bias"), &[fo])?;
        let mut l = Layer::zeros(fi, fo);
        for o in 0..fo {
            for i in 0..fi {
                l.w[i * fo + o] = w[o * fi + i] as f32;
            }
        }
        l.b = b.iter().map(|x| *x as f32).collect();
        layers.push(l);
    }
    let extra_layer = format!("layers.{}.weight", sizes.len() - 1);
    if st.tensor(&extra_layer).is_ok() {
        return Err(err(
            path,
            format!(
                "tensor `{extra_layer}` is present but `hidden` declares {} layers",
                sizes.len() - 1
            ),
        ));
    }
    let log_std = if head == Head::Gaussian {
        read_floats(path, &st, "log_std", &[out_dim])?
            .into_iter()
            .map(|x| x as f32)
            .collect()
    } else {
        Vec::new()
    };
    let norm = if normalizer {
        let mean = read_floats(path, &st, "obs_norm.mean", &[obs_dim])?;
        let var = read_floats(path, &st, "obs_norm.var", &[obs_dim])?;
        let count = read_floats(path, &st, "obs_norm.count", &[1])?[0];
        if let Some(v) = var.iter().find(|v| **v < 0.0) {
            return Err(err(
                path,
                format!("tensor `obs_norm.var` holds a negative variance {v}"),
            ));
        }
        Some(RunningNorm::from_stats(mean, var, count))
    } else {
        None
    };
    let mlp = Mlp::from_layers(layers, activation, head, log_std, norm)
        .map_err(|e| err(path, e.to_string()))?;
    let mut extra: BTreeMap<String, String> = md.clone().into_iter().collect();
    for k in [
        "format",
        "format_version",
        "kind",
        "obs_dim",
        "out_dim",
        "hidden",
        "activation",
        "head",
        "normalizer",
        "env_id",
        "name",
        "candidates",
        trained_with::METADATA_KEY,
    ] {
        extra.remove(k);
    }
    let record = match md.get(trained_with::METADATA_KEY) {
        Some(t) => Some(serde_json::from_str::<TrainedWith>(t).map_err(|e| {
            err(
                path,
                format!(
                    "metadata `{}` does not parse: {e}",
                    trained_with::METADATA_KEY
                ),
            )
        })?),
        // A file written before the record: its older keys.
        None => {
            let rec = TrainedWith::from_legacy(
                |k| md.get(k).cloned(),
                md.get("env_id").map(String::as_str),
            )
            .map_err(|e| err(path, format!("metadata {e}")))?;
            if rec.is_some() {
                for k in trained_with::LEGACY_KEYS {
                    // A seed that is not an integer stays where it was.
                    if k != "seed" || rec.as_ref().is_some_and(|r| r.seed.is_some()) {
                        extra.remove(k);
                    }
                }
            }
            rec
        }
    };
    let candidates = match md.get("candidates") {
        Some(c) => Some(
            serde_json::from_str(c)
                .map_err(|_| err(path, "metadata `candidates` is not a JSON list of strings"))?,
        ),
        None => None,
    };
    let meta = ModelMeta {
        env_id: md.get("env_id").cloned(),
        name: md.get("name").cloned(),
        candidates,
        trained_with: record,
        extra,
    };
    Ok((mlp, kind, meta))
}

/// Reads a policy file (refusing a selector file).
///
/// # Errors
///
/// Those of [`load_mlp`]; [`CoreError::Model`] for a selector file or a
/// network with a linear head.
///
/// # Examples
///
/// ```
/// use caaps_core::{MlpSelector, ModelMeta};
/// use caaps_core::model::{load_policy, save_policy, save_selector};
/// use caaps_core::testing::constant_policy;
/// let dir = tempfile::tempdir().unwrap();
/// let (pi, sel) = (dir.path().join("pi.safetensors"), dir.path().join("sel.safetensors"));
/// save_policy(&pi, &constant_policy(&[8], 1.0), &ModelMeta::default())?;
/// assert_eq!(load_policy(&pi)?.0.hidden(), [8]);
/// save_selector(&sel, &MlpSelector::thesis(1, 2), &ModelMeta::default())?;
/// assert!(load_policy(&sel).is_err()); // a selector file
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn load_policy(path: &Path) -> Result<(Mlp, ModelMeta)> {
    let (m, kind, meta) = load_mlp(path)?;
    if kind != ModelKind::Policy {
        return Err(err(path, "this is a selector file, a policy was expected"));
    }
    if m.head() == Head::Linear {
        return Err(err(path, "a policy needs a gaussian or categorical head"));
    }
    Ok((m, meta))
}

/// Reads candidate policy files into a [`PolicySet`], in order, each named
/// by its `name` metadata (or its file stem).
///
/// # Errors
///
/// Those of [`load_policy`] for the first file that fails, and those of
/// [`PolicySet::new`] (no paths, or policies of different sizes).
///
/// # Examples
///
/// ```
/// use caaps_core::ModelMeta;
/// use caaps_core::model::{load_policy_set, save_policy};
/// use caaps_core::testing::constant_policy;
/// let dir = tempfile::tempdir().unwrap();
/// let (a, b) = (dir.path().join("small.safetensors"), dir.path().join("big.safetensors"));
/// save_policy(&a, &constant_policy(&[], 1.0), &ModelMeta::default())?;
/// let named = ModelMeta { name: Some("[64,64]".into()), ..ModelMeta::default() };
/// save_policy(&b, &constant_policy(&[64, 64], 1.0), &named)?;
/// let set = load_policy_set(&[&a, &b])?;
/// assert_eq!(set.names(), ["small", "[64,64]"]); // the stem, or the `name`
/// assert_eq!(set.largest(), 1);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn load_policy_set<P: AsRef<Path>>(paths: &[P]) -> Result<PolicySet> {
    let members = paths
        .iter()
        .map(|p| {
            let p = p.as_ref();
            let (m, meta) = load_policy(p)?;
            let name = meta.name.unwrap_or_else(|| {
                p.file_stem()
                    .map(|s| s.to_string_lossy().into_owned())
                    .unwrap_or_default()
            });
            Ok((name, m))
        })
        .collect::<Result<Vec<_>>>()?;
    PolicySet::new(members)
}

/// Writes a policy file ([`save_mlp`] with [`ModelKind::Policy`]).
///
/// # Errors
///
/// As [`save_mlp`].
///
/// # Examples
///
/// ```
/// use caaps_core::{Activation, Head, Mlp, ModelMeta, rng::rng};
/// use caaps_core::model::{load_policy, save_policy};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("cartpole_64.safetensors");
/// let mut pi = Mlp::new(4, &[64], 2, Activation::Tanh, Head::Categorical); // two actions
/// pi.init_orthogonal(0.01, &mut rng(0));
/// save_policy(&path, &pi, &ModelMeta::default())?;
/// assert_eq!(load_policy(&path)?.0, pi);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn save_policy(path: &Path, mlp: &Mlp, meta: &ModelMeta) -> Result<()> {
    save_mlp(path, mlp, ModelKind::Policy, meta)
}

/// Reads a selector file.
///
/// # Errors
///
/// Those of [`load_mlp`]; [`CoreError::Model`] for a policy file or a
/// network whose head is not linear.
///
/// # Examples
///
/// ```
/// use caaps_core::{MlpSelector, ModelMeta, Selector};
/// use caaps_core::model::{load_selector, save_selector};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("selector.safetensors");
/// let mut sel = MlpSelector::thesis(3, 2);
/// sel.set_params_flat(&vec![0.25; sel.num_params()])?;
/// let meta = ModelMeta { candidates: Some(vec!["small".into(), "big".into()]), ..ModelMeta::default() };
/// save_selector(&path, &sel, &meta)?;
/// let (back, back_meta) = load_selector(&path)?;
/// assert_eq!((back.num_candidates(), back.params_flat()), (2, sel.params_flat()));
/// assert_eq!(back_meta.candidates, meta.candidates);
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn load_selector(path: &Path) -> Result<(MlpSelector, ModelMeta)> {
    let (m, kind, meta) = load_mlp(path)?;
    if kind != ModelKind::Selector {
        return Err(err(path, "this is a policy file, a selector was expected"));
    }
    Ok((
        MlpSelector::from_mlp(m).map_err(|e| err(path, e.to_string()))?,
        meta,
    ))
}

/// Writes a selector file ([`save_mlp`] with [`ModelKind::Selector`]).
///
/// # Errors
///
/// As [`save_mlp`].
///
/// # Examples
///
/// ```
/// use caaps_core::{MlpSelector, ModelKind, ModelMeta};
/// use caaps_core::model::{inspect, load_policy, save_selector};
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("selector.safetensors");
/// save_selector(&path, &MlpSelector::thesis(4, 3), &ModelMeta::default())?;
/// assert_eq!(inspect(&path)?.kind, ModelKind::Selector);
/// assert!(load_policy(&path).is_err()); // the kind is recorded and checked
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn save_selector(path: &Path, sel: &MlpSelector, meta: &ModelMeta) -> Result<()> {
    save_mlp(path, sel.net(), ModelKind::Selector, meta)
}

/// Summarises a model file.
///
/// # Errors
///
/// As [`load_mlp`].
///
/// # Examples
///
/// ```
/// use caaps_core::{ModelKind, ModelMeta};
/// use caaps_core::model::{inspect, save_policy};
/// use caaps_core::testing::constant_policy;
/// let dir = tempfile::tempdir().unwrap();
/// let path = dir.path().join("pi.safetensors");
/// save_policy(&path, &constant_policy(&[64, 64], 0.0), &ModelMeta::default())?;
/// let info = inspect(&path)?;
/// assert_eq!((info.kind, info.obs_dim, info.hidden.as_slice()), (ModelKind::Policy, 1, &[64, 64][..]));
/// assert_eq!((info.head.as_str(), info.normalizer), ("gaussian", false));
/// assert_eq!(info.flops, 2 * (64 + 64 * 64 + 64));
/// # Ok::<(), caaps_core::CoreError>(())
/// ```
pub fn inspect(path: &Path) -> Result<ModelInfo> {
    let (m, kind, meta) = load_mlp(path)?;
    Ok(ModelInfo {
        kind,
        obs_dim: m.obs_dim(),
        out_dim: m.out_dim(),
        hidden: m.hidden().to_vec(),
        activation: m.activation().as_str().into(),
        head: m.head().as_str().into(),
        normalizer: m.norm.is_some(),
        num_params: m.num_params(),
        flops: m.flops(),
        meta,
    })
}
