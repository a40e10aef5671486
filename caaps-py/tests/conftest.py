"""Shared paths and helpers of the caaps Python tests."""

import json
import os
import struct

import numpy as np
import pytest

#: The repository root (caaps-py/tests/ -> ../..).
REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
#: The committed models of the main job (training seed 0).
MODELS = os.path.join(REPO, "models", "pendulum_seeds", "seed0")
POLICIES = os.path.join(MODELS, "policies")
#: The candidates of the main job, in the selectors' order.
CANDIDATES = [
    os.path.join(POLICIES, f)
    for f in ("policy_linear.safetensors", "policy_64.safetensors", "policy_64x64.safetensors", "policy_64x64x64.safetensors")
]
SELECTOR_W2 = os.path.join(MODELS, "selectors", "w2", "selector.safetensors")
#: Gymnasium 1.4.0 reference traces (caaps-envs/tests/traces/).
TRACES = os.path.join(REPO, "caaps-envs", "tests", "traces", "classic")


def read_safetensors(path):
    """(tensors, metadata) of a safetensors file, read with numpy alone."""
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__", {})
    data = raw[8 + n :]
    dt = {"F32": "<f4", "F64": "<f8"}
    tensors = {}
    for name, h in header.items():
        a, b = h["data_offsets"]
        tensors[name] = np.frombuffer(data[a:b], dtype=dt[h["dtype"]]).reshape(h["shape"])
    return tensors, meta


def numpy_forward(path, obs):
    """The forward pass of a caaps model file in float64 numpy (the format's
    definition: normalise, tanh/relu hidden layers, linear last layer)."""
    t, meta = read_safetensors(path)
    x = np.asarray(obs, np.float64)
    if meta.get("normalizer") == "true":
        x = np.clip((x - t["obs_norm.mean"]) / np.sqrt(t["obs_norm.var"] + 1e-8), -10, 10)
    k = 0
    layers = []
    while f"layers.{k}.weight" in t:
        layers.append((t[f"layers.{k}.weight"].astype(np.float64), t[f"layers.{k}.bias"].astype(np.float64)))
        k += 1
    act = np.tanh if meta["activation"] == "tanh" else (lambda v: np.maximum(v, 0.0))
    for i, (w, b) in enumerate(layers):
        x = x @ w.T + b
        if i < len(layers) - 1:
            x = act(x)
    return x


@pytest.fixture
def pendulum_obs():
    """2000 Pendulum-like observations (cos, sin, angular velocity)."""
    rng = np.random.default_rng(7)
    th = rng.uniform(-np.pi, np.pi, 2000)
    return np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, 2000)], axis=1)
