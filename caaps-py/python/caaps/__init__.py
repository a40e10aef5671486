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
  (all in Rust) or on Python ``gymnasium.Env``s (one per worker);
- ``run_study``: the ``caaps run`` study, returning its report;
- ``from_sb3``, ``from_torch``: Stable-Baselines3 and PyTorch policies as
  caaps model files.

Errors of the Rust code are raised as ``ValueError`` (bad shapes, bad files,
bad configs), ``FileNotFoundError``/``OSError`` and ``KeyboardInterrupt``,
with the Rust message.
"""

from __future__ import annotations

import copy
import json
import operator
import os
from typing import Any, Dict, Iterable, List, Mapping, Optional, Tuple, Union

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


def _is_factory(env) -> bool:
    """Whether ``env`` is a factory of envs (a class, or a callable that is
    not itself an env) rather than an env."""
    return isinstance(env, type) or (callable(env) and not hasattr(env, "step"))


def _copies(env, workers: int) -> List[Any]:
    """``env`` and ``workers - 1`` deep copies of it, one per worker."""
    envs = [env]
    for _ in range(1, workers):
        try:
            envs.append(copy.deepcopy(env))
        except Exception as e:
            raise ValueError(
                f"threads={workers}: workers 1 to {workers - 1} step copies of the given env made by "
                f"copy.deepcopy, which failed ({type(e).__name__}: {e}); pass a factory instead "
                "(a callable returning a new env, e.g. lambda: gymnasium.make(...)), or threads=1"
            ) from e
    return envs


def _python_envs(env, threads: Optional[int]) -> List[Any]:
    """The Python envs of the general path, one per worker."""
    if threads is not None:
        try:
            threads = operator.index(threads)
        except TypeError:
            raise ValueError(f"threads must be an int, got {threads!r}") from None
        if threads < 1:
            raise ValueError(f"threads must be at least 1, got {threads}")
    if isinstance(env, str):
        env_id = env
        env = lambda: _gym.make(env_id)  # noqa: E731
    if _is_factory(env):
        workers = threads if threads is not None else _caaps.default_workers()
        return [env() for _ in range(workers)]
    return _copies(env, threads if threads is not None else 1)


def train_selector(env, candidates: Iterable, w: float, trainer: str = "cem", **settings) -> Tuple[Selector, Dict[str, Any]]:
    """Trains an argmax selector over ``candidates`` at cost weight ``w``
    and returns ``(selector, metrics)``.

    ``env`` is one of:

    - a caaps environment id (``"Pendulum-v1"`` or ``"caaps/Pendulum-v1"``):
      the fast path, all in Rust with the GIL released, on ``threads``
      workers (all cores by default);
    - a factory: a callable returning a new ``gymnasium.Env`` (a class, a
      function, ``functools.partial(gymnasium.make, id)``), called once per
      worker, ``threads`` workers (all cores by default);
    - another Gymnasium id: the factory ``gymnasium.make(id)``;
    - a ``gymnasium.Env``: one worker steps it; with ``threads=n``, workers
      1 to n-1 step deep copies of it (``copy.deepcopy``; ``ValueError`` if
      the env cannot be copied: pass a factory then).

    The last three take the general path: the Rust CEM steps the Python
    envs, one per worker, each member's episodes on one env, one episode at
    a time, resetting it with the episode's seed before every episode.
    Every env needs a Box observation space and a Box or Discrete action
    space, all the same (and the same time limit) as worker 0's, and each
    worker an object of its own (``ValueError`` otherwise, naming what
    differs). A ``reset`` or ``step`` takes the GIL for that call only, so a
    worker runs its Rust forward passes while another steps its env; the
    Python steps themselves do not run at once, so with small policies and
    a Python-heavy env one worker can be the faster (docs/RESULTS.md, "From
    Python"). As every episode depends
    on its seed alone (as Gymnasium's envs do), the selector is the same
    whatever the number of workers.

    ``candidates``: ``Policy`` objects or model file paths.

    Task keywords: ``cost`` (``"ln"`` by default, ``"thesis"``,
    ``"linear"``, or one value per candidate), ``rollouts`` (episodes per
    sample, 10), ``gamma`` (0.99), ``switch_penalty`` (0), ``hidden`` (the
    selector's hidden widths, ``[4 K]`` by default), ``seed`` (0),
    ``min_dwell`` (1), ``threads`` (the workers, see above), ``progress``
    (on by default: the progress bar of the ``caaps train-selector``
    command, then its line ``[selector w=...] trained with cem in ... s`` on
    ``sys.stdout``), ``batched`` (the env-id path's batched rollouts, on by
    default: the same numbers either way). Every other keyword is a CEM
    setting (``samples``, ``elites``, ``epochs``, ``init_var``,
    ``init_mean``, ``antithetic``, ``elitism``, ``keep_best``,
    ``var_floor``, ``common_random_numbers``, ``weights``, ``noise``);
    unknown ones raise ``ValueError``.

    ``metrics``: ``{"curve": [one dict per iteration], "termination",
    "iters", "seconds", "path" ("rust" or "python"), "workers", "env_id",
    "w", "seed"}``. The same seed and settings give the same selector on a
    caaps id and on Python envs whose observations are the same, whatever
    the number of workers.
    """
    if trainer != "cem":
        raise ValueError(f"trainer={trainer!r}: only 'cem' is available from Python")
    task = {k: settings.pop(k) for k in list(settings) if k in _TASK_KEYS}
    if isinstance(env, str):
        env = env[len("caaps/"):] if env.startswith("caaps/") else env
        if env not in {i for i, _ in env_ids()} and env in _gym.registry:
            env = _python_envs(env, task.pop("threads", None))
    else:
        env = _python_envs(env, task.pop("threads", None))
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
    shows the progress of ``caaps run``: the command's line per stage
    event (``[policies] ...``, ``[selector w=...] ...``, ``[evaluate]
    ...``, ``[report] ...``, ``study ... done``) on ``sys.stdout`` (a lock
    taken over or a torn file set aside on ``sys.stderr``), and the
    trainers' progress bars on a terminal; off, nothing is printed. Raises
    ``ValueError`` with the command's message for a bad config."""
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
