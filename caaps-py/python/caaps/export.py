"""Writing caaps model files from PyTorch and Stable-Baselines3, in pure
Python (numpy only; torch is imported only by the callers' objects).

A caaps model file is a safetensors file (8-byte little-endian header
length, a JSON header, the raw little-endian tensors) with the metadata of
the ``caaps-mlp`` format (version 1): see caaps-core's ``model`` module.
"""

from __future__ import annotations

import json
import os
import struct
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

#: SB3's ``VecNormalize`` values that caaps' normaliser has built in.
CLIP_OBS = 10.0
EPSILON = 1e-8


def write_safetensors(path, tensors: Dict[str, np.ndarray], metadata: Dict[str, str]) -> None:
    """Writes ``tensors`` (float32 or float64 arrays) and string
    ``metadata`` as a safetensors file at ``path`` (the folder is created)."""
    header: Dict[str, object] = {"__metadata__": {str(k): str(v) for k, v in sorted(metadata.items())}}
    blobs: List[bytes] = []
    offset = 0
    for name in sorted(tensors):
        a = np.asarray(tensors[name])
        if a.dtype == np.float32:
            dtype = "F32"
        elif a.dtype == np.float64:
            dtype = "F64"
        else:
            raise ValueError(f"tensor {name}: dtype {a.dtype} is not float32 or float64")
        data = np.ascontiguousarray(a, dtype=a.dtype.newbyteorder("<")).tobytes()
        header[name] = {"dtype": dtype, "shape": list(a.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    text = json.dumps(header, separators=(",", ":")).encode("utf-8")
    text += b" " * (-len(text) % 8)
    folder = os.path.dirname(os.fspath(path))
    if folder:
        os.makedirs(folder, exist_ok=True)
    with open(path, "wb") as f:
        f.write(struct.pack("<Q", len(text)))
        f.write(text)
        for b in blobs:
            f.write(b)


def _np(t) -> np.ndarray:
    """A torch tensor (or array) as a numpy array."""
    if hasattr(t, "detach"):
        t = t.detach().cpu().numpy()
    return np.asarray(t)


def _linears(modules: Sequence, what: str) -> Tuple[List[Tuple[np.ndarray, np.ndarray]], Optional[str]]:
    """The Linear layers of a Linear / activation / ... / Linear sequence
    and its activation (``"tanh"``, ``"relu"``, or ``None`` for a single
    Linear)."""
    import torch.nn as nn

    layers: List[Tuple[np.ndarray, np.ndarray]] = []
    activation: Optional[str] = None
    expect_linear = True
    for i, m in enumerate(modules):
        if isinstance(m, nn.Linear):
            if not expect_linear:
                raise ValueError(f"{what}[{i}]: two Linear layers in a row (an activation between them is needed)")
            w = _np(m.weight).astype(np.float32)
            b = _np(m.bias).astype(np.float32) if m.bias is not None else np.zeros(w.shape[0], np.float32)
            if layers and layers[-1][0].shape[0] != w.shape[1]:
                raise ValueError(
                    f"{what}[{i}]: Linear takes {w.shape[1]} inputs but the layer before gives {layers[-1][0].shape[0]}"
                )
            layers.append((w, b))
            expect_linear = False
        elif isinstance(m, (nn.Tanh, nn.ReLU)):
            name = "tanh" if isinstance(m, nn.Tanh) else "relu"
            if expect_linear:
                raise ValueError(f"{what}[{i}]: an activation must follow a Linear layer")
            if activation is not None and activation != name:
                raise ValueError(f"{what}[{i}]: mixed activations ({activation} and {name}); caaps uses one")
            activation = name
            expect_linear = True
        else:
            raise ValueError(f"{what}[{i}]: {type(m).__name__} is not supported (only Linear, Tanh and ReLU)")
    if not layers:
        raise ValueError(f"{what}: no Linear layer")
    return layers, activation


def _write_mlp(
    path,
    layers: List[Tuple[np.ndarray, np.ndarray]],
    activation: Optional[str],
    head: str,
    log_std: Optional[np.ndarray],
    norm: Optional[Tuple[np.ndarray, np.ndarray, float]],
    env_id: Optional[str],
    name: Optional[str],
    extra: Optional[Dict[str, str]] = None,
) -> None:
    if head not in ("gaussian", "categorical", "linear"):
        raise ValueError(f"head={head!r}: expected 'gaussian', 'categorical' or 'linear'")
    obs_dim = layers[0][0].shape[1]
    out_dim = layers[-1][0].shape[0]
    tensors: Dict[str, np.ndarray] = {}
    for k, (w, b) in enumerate(layers):
        tensors[f"layers.{k}.weight"] = w
        tensors[f"layers.{k}.bias"] = b
    if head == "gaussian":
        ls = np.zeros(out_dim, np.float32) if log_std is None else np.asarray(log_std, np.float32).reshape(-1)
        if ls.shape != (out_dim,):
            raise ValueError(f"log_std has {ls.size} values, the network has {out_dim} outputs")
        tensors["log_std"] = ls
    if norm is not None:
        mean, var, count = norm
        mean = np.asarray(mean, np.float64).reshape(-1)
        var = np.asarray(var, np.float64).reshape(-1)
        if mean.shape != (obs_dim,) or var.shape != (obs_dim,):
            raise ValueError(
                f"observation statistics have {mean.size} means and {var.size} variances, the network takes {obs_dim} inputs"
            )
        tensors["obs_norm.mean"] = mean
        tensors["obs_norm.var"] = var
        tensors["obs_norm.count"] = np.array([float(count)], np.float64)
    for n, t in tensors.items():
        if not np.all(np.isfinite(t)):
            raise ValueError(f"tensor {n} has a non-finite value")
    meta = {
        "format": "caaps-mlp",
        "format_version": "1",
        "kind": "policy",
        "obs_dim": str(obs_dim),
        "out_dim": str(out_dim),
        "hidden": json.dumps([int(w.shape[0]) for w, _ in layers[:-1]]),
        "activation": activation or "tanh",
        "head": head,
        "normalizer": "true" if norm is not None else "false",
    }
    if env_id is not None:
        meta["env_id"] = env_id
    if name is not None:
        meta["name"] = name
    meta.update(extra or {})
    write_safetensors(path, tensors, meta)


def from_torch(
    module,
    path,
    *,
    head: str = "gaussian",
    log_std=None,
    obs_mean=None,
    obs_var=None,
    obs_count: float = 1.0,
    env_id: Optional[str] = None,
    name: Optional[str] = None,
) -> None:
    """Writes a plain ``torch.nn.Sequential`` of ``Linear`` layers with
    ``Tanh`` or ``ReLU`` between them (one kind) as a caaps policy file.

    ``head``: ``"gaussian"`` (the outputs are the action mean; ``log_std``
    one value per output, zeros by default), ``"categorical"`` (the outputs
    are logits, the action their argmax) or ``"linear"`` (raw outputs).
    ``obs_mean``/``obs_var`` (with ``obs_count``) store an observation
    normaliser, ``clip((obs - mean) / sqrt(var + 1e-8), -10, 10)``.

    Raises ``ValueError`` naming the layer for anything else (another
    module, mixed activations, mismatched sizes)."""
    import torch.nn as nn

    if isinstance(module, nn.Linear):
        modules = [module]
    elif isinstance(module, nn.Sequential):
        modules = list(module)
    else:
        raise ValueError(f"module: expected an nn.Sequential (or one nn.Linear), got {type(module).__name__}")
    layers, activation = _linears(modules, "module")
    if (obs_mean is None) != (obs_var is None):
        raise ValueError("obs_mean and obs_var go together")
    norm = None if obs_mean is None else (_np(obs_mean), _np(obs_var), obs_count)
    _write_mlp(path, layers, activation, head, None if log_std is None else _np(log_std), norm, env_id, name)


def from_sb3(model, path, vec_normalize=None, *, env_id: Optional[str] = None, name: Optional[str] = None) -> None:
    """Writes the actor of a Stable-Baselines3 ``PPO`` or ``A2C`` model with
    an ``MlpPolicy`` as a caaps policy file: ``mlp_extractor.policy_net``
    then ``action_net``, with ``log_std`` for a Box action space (Gaussian
    head: the deterministic action is the mean, which SB3's
    ``predict(deterministic=True)`` clips to the bounds as the environment
    does) or the logits' argmax for a Discrete one.

    ``vec_normalize``: the ``VecNormalize`` the model was trained in; its
    observation statistics become the file's normaliser (it must use
    ``clip_obs=10`` and ``epsilon=1e-8``, caaps' values).

    Raises ``ValueError`` for what the format cannot hold (a CNN or a
    non-flat extractor, state-dependent exploration, squashed outputs,
    another action distribution)."""
    import torch.nn as nn

    policy = getattr(model, "policy", model)
    for attr in ("mlp_extractor", "action_net"):
        if not hasattr(policy, attr):
            raise ValueError(f"model: {type(policy).__name__} has no {attr}; expected an SB3 ActorCriticPolicy (PPO/A2C MlpPolicy)")
    extractor = getattr(policy, "pi_features_extractor", getattr(policy, "features_extractor", None))
    if extractor is not None and type(extractor).__name__ != "FlattenExtractor":
        raise ValueError(f"model: features extractor {type(extractor).__name__} is not supported (only FlattenExtractor)")
    if getattr(policy, "use_sde", False):
        raise ValueError("model: state-dependent exploration (use_sde=True) is not supported")
    if getattr(policy, "squash_output", False):
        raise ValueError("model: squashed outputs (squash_output=True) are not supported")
    obs_space = policy.observation_space
    if len(getattr(obs_space, "shape", ()) or ()) != 1:
        raise ValueError(f"model: observation space {obs_space} is not a flat Box")
    dist = type(policy.action_dist).__name__
    if dist == "DiagGaussianDistribution":
        head, log_std = "gaussian", _np(policy.log_std)
    elif dist == "CategoricalDistribution":
        head, log_std = "categorical", None
    else:
        raise ValueError(f"model: action distribution {dist} is not supported (only diagonal Gaussian and categorical)")
    pnet = policy.mlp_extractor.policy_net
    modules = list(pnet) if isinstance(pnet, nn.Sequential) else [pnet]
    modules.append(policy.action_net)
    layers, activation = _linears(modules, "policy_net + action_net")
    if layers[0][0].shape[1] != obs_space.shape[0]:
        raise ValueError(f"model: the actor takes {layers[0][0].shape[1]} inputs, the observation space has {obs_space.shape[0]}")
    norm = None
    if vec_normalize is not None:
        if getattr(vec_normalize, "norm_obs", True):
            if abs(float(vec_normalize.clip_obs) - CLIP_OBS) > 0 or abs(float(vec_normalize.epsilon) - EPSILON) > 0:
                raise ValueError(
                    f"vec_normalize: clip_obs={vec_normalize.clip_obs}, epsilon={vec_normalize.epsilon}; "
                    f"caaps' normaliser uses clip_obs={CLIP_OBS} and epsilon={EPSILON}"
                )
            rms = vec_normalize.obs_rms
            norm = (rms.mean, rms.var, float(rms.count))
    algo = type(model).__name__ if hasattr(model, "policy") else "policy"
    _write_mlp(path, layers, activation, head, log_std, norm, env_id, name, {"exported_from": f"stable-baselines3 {algo}"})
