"""caaps: Context-Aware Adaptive Policy Selection, from Python.

At every step a small learned selector picks which of several pre-trained
policies of different cost acts. This package runs the Rust implementation
on numpy arrays:

- ``load_policy``, ``load_selector``: caaps model files (safetensors);
- ``MetaPolicy``: selector + candidates, ``act`` / ``act_batch``, with FLOPs
  and usage counters;
- ``make`` and the Gymnasium ids ``caaps/<id>``: the project's environments
  (exact ports of Gymnasium's classic control);
- ``train_selector``: CEM training of a selector, on a caaps environment id
  (all in Rust) or on any ``gymnasium.Env``;
- ``run_study``: the ``caaps run`` study, returning its report;
- ``from_sb3``, ``from_torch``: Stable-Baselines3 and PyTorch policies as
  caaps model files.

Errors of the Rust code are raised as ``ValueError`` (bad shapes, bad files,
bad configs), ``FileNotFoundError``/``OSError`` and ``KeyboardInterrupt``,
with the Rust message.
"""

from __future__ import annotations

import json
import os
from typing import Any, Dict, Iterable, Mapping, Optional, Tuple, Union

import gymnasium as _gym

from ._caaps import (
    MetaPolicy,
    Policy,
    RustEnv,
    Selector,
    __version__,
    load_policy,
    load_selector,
)
from . import _caaps
from .envs import CaapsEnv, env_ids, make, register_envs
from .export import from_sb3, from_torch

__all__ = [
    "CaapsEnv",
    "MetaPolicy",
    "Policy",
    "RustEnv",
    "Selector",
    "env_ids",
    "from_sb3",
    "from_torch",
    "load_policy",
    "load_selector",
    "make",
    "register_envs",
    "run_study",
    "train_selector",
    "__version__",
]

#: ``train_selector`` keywords that shape the task (the rest are CEM's).
_TASK_KEYS = (
    "cost",
    "rollouts",
    "gamma",
    "switch_penalty",
    "hidden",
    "seed",
    "min_dwell",
    "threads",
    "progress",
    "batched",
)


def train_selector(env, candidates: Iterable, w: float, trainer: str = "cem", **settings) -> Tuple[Selector, Dict[str, Any]]:
    """Trains an argmax selector over ``candidates`` at cost weight ``w``
    and returns ``(selector, metrics)``.

    ``env``: a caaps environment id (``"Pendulum-v1"`` or
    ``"caaps/Pendulum-v1"``: the fast path, all in Rust with the GIL
    released, on every core; another Gymnasium id is made with
    ``gymnasium.make`` and takes the general path) or any ``gymnasium.Env`` with a Box observation
    space and a Box or Discrete action space (the general path: the Rust CEM
    steps that one Python object on one worker, resetting it with a seed
    before every episode); a callable returning such an env is called once.
    ``candidates``: ``Policy`` objects or model file paths.

    Task keywords: ``cost`` (``"ln"`` by default, ``"thesis"``,
    ``"linear"``, or one value per candidate), ``rollouts`` (episodes per
    sample, 10), ``gamma`` (0.99), ``switch_penalty`` (0), ``hidden`` (the
    selector's hidden widths, ``[4 K]`` by default), ``seed`` (0),
    ``min_dwell`` (1), ``threads`` (the env-id path's worker threads; all
    cores by default), ``progress`` (a progress bar as the ``caaps``
    command draws, on by default), ``batched`` (the env-id path's batched
    rollouts, on by default: the same numbers either way). Every other
    keyword is a CEM setting (``samples``, ``elites``, ``epochs``,
    ``init_var``, ``init_mean``, ``antithetic``, ``elitism``, ``keep_best``,
    ``var_floor``, ``common_random_numbers``, ``weights``, ``noise``);
    unknown ones raise ``ValueError``.

    ``metrics``: ``{"curve": [one dict per iteration], "termination",
    "iters", "seconds", "path" ("rust" or "python"), "env_id", "w",
    "seed"}``. The same seed and settings give the same selector on a
    caaps id and on a Python env whose observations are the same.
    """
    if trainer != "cem":
        raise ValueError(f"trainer={trainer!r}: only 'cem' is available from Python")
    task = {k: settings.pop(k) for k in list(settings) if k in _TASK_KEYS}
    if isinstance(env, str):
        env = env[len("caaps/"):] if env.startswith("caaps/") else env
        if env not in {i for i, _ in env_ids()} and env in _gym.registry:
            env = _gym.make(env)
    elif callable(env) and not hasattr(env, "step"):
        env = env()
    sel, curve, info = _caaps.train_selector_cem(env, list(candidates), float(w), json.dumps(settings), **task)
    metrics = dict(info)
    metrics["curve"] = list(curve)
    return sel, metrics


def run_study(
    config: Union[str, "os.PathLike[str]", Mapping[str, Any]],
    *,
    out_dir: Optional[Union[str, "os.PathLike[str]"]] = None,
    force: bool = False,
    progress: bool = False,
) -> Dict[str, Any]:
    """Runs the study of the ``caaps run`` command and returns its report
    (``report.json``'s schema) as a dict.

    ``config``: a study config file (TOML; relative model paths are read
    from its folder) or the same config as a dict. ``out_dir`` overrides
    the config's folder (``runs/<name>`` by default); finished stages are
    reused as by the command, ``force=True`` redoes them. ``progress``
    draws the trainers' progress bars. Raises ``ValueError`` with the
    command's message for a bad config."""
    out = None if out_dir is None else os.fspath(out_dir)
    if isinstance(config, Mapping):
        text, _ = _caaps.run_study(json.dumps(dict(config)), "the config dict", True, None, out, force, progress)
    else:
        path = os.fspath(config)
        with open(path, encoding="utf-8") as f:
            toml = f.read()
        base = os.path.dirname(os.path.abspath(path))
        text, _ = _caaps.run_study(toml, path, False, base, out, force, progress)
    return json.loads(text)


register_envs()
