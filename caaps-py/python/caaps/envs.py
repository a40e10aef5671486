"""The project's environments as ``gymnasium.Env`` objects.

``CaapsEnv(env_id)`` wraps the Rust port of a Gymnasium environment
(caaps-envs): the same dynamics, rewards, termination, truncation and
clipping, operation for operation, with float32 observations. Every id is
registered with Gymnasium as ``caaps/<id>`` when ``caaps`` is imported, so
``gymnasium.make("caaps/Pendulum-v1")`` works.

One difference from Gymnasium's own classes: the reset noise is drawn from
caaps' generator (ChaCha8), not NumPy's PCG64, so ``reset(seed=s)`` starts
from another state than Gymnasium's environment with the same seed. From
the same state (``env.unwrapped.state = ...``) the steps are Gymnasium's.
"""

from __future__ import annotations

import json
from typing import Any, Dict, List, Optional, Tuple

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import _caaps

#: The namespace of the Gymnasium ids (``caaps/Pendulum-v1``).
NAMESPACE = "caaps"


def _space(text: str) -> spaces.Space:
    """A Gymnasium space from the JSON a ``RustEnv`` gives (``null`` bounds
    are infinite)."""
    d = json.loads(text)
    if d["kind"] == "discrete":
        return spaces.Discrete(int(d["n"]))
    low = np.array([-np.inf if v is None else v for v in d["low"]], dtype=np.float32)
    high = np.array([np.inf if v is None else v for v in d["high"]], dtype=np.float32)
    return spaces.Box(low=low, high=high, dtype=np.float32)


def _strip(env_id: str) -> str:
    prefix = NAMESPACE + "/"
    return env_id[len(prefix):] if env_id.startswith(prefix) else env_id


class CaapsEnv(gym.Env):
    """A caaps environment (Rust) as a ``gymnasium.Env``.

    ``CaapsEnv("Pendulum-v1")``; the id may carry the ``caaps/`` prefix.
    Rendering is not supported (``render_mode`` must be ``None``). The time
    limit is the environment's own (``truncated`` at Gymnasium's
    ``max_episode_steps``). ``state`` reads and writes the internal state
    that Gymnasium keeps in ``env.unwrapped.state``.
    """

    metadata: Dict[str, Any] = {"render_modes": []}

    def __init__(self, env_id: str, render_mode: Optional[str] = None):
        if render_mode is not None:
            raise ValueError(f"render_mode={render_mode!r}: caaps environments do not render")
        self.render_mode = None
        self._env = _caaps.RustEnv(_strip(env_id))
        self.env_id: str = self._env.id
        self.observation_space = _space(self._env.observation_space)
        self.action_space = _space(self._env.action_space)
        self.max_episode_steps: Optional[int] = self._env.max_episode_steps
        self._seeded = False
        full = f"{NAMESPACE}/{self.env_id}"
        if full in gym.registry:
            self.spec = gym.spec(full)

    def reset(self, *, seed: Optional[int] = None, options: Optional[dict] = None):
        """Starts an episode: ``(obs, info)``. With ``seed`` the generator is
        seeded first; the first reset without one seeds it from entropy, as
        Gymnasium does."""
        super().reset(seed=seed)
        if seed is None and not self._seeded:
            seed = int(self.np_random.integers(0, 2**63 - 1))
        if seed is not None:
            self._seeded = True
        return self._env.reset(seed), {}

    def step(self, action):
        """One step: ``(obs, reward, terminated, truncated, info)``. Raises
        ``ValueError`` for an action of the wrong length or a NaN action."""
        obs, reward, terminated, truncated = self._env.step(action)
        return obs, reward, terminated, truncated, {}

    def render(self):
        """Rendering is not supported: returns ``None``."""
        return None

    @property
    def state(self) -> np.ndarray:
        """The internal state (float64), as Gymnasium's ``env.unwrapped.state``."""
        return self._env.state()

    @state.setter
    def state(self, value) -> None:
        self._env.set_state(np.asarray(value, dtype=np.float64))

    def __repr__(self) -> str:
        return f"CaapsEnv({self.env_id!r})"


def env_ids() -> List[Tuple[str, str]]:
    """The caaps environment ids this build can make, with descriptions."""
    return list(_caaps.env_ids())


def register_envs() -> None:
    """Registers every caaps environment with Gymnasium as ``caaps/<id>``
    (ids already registered are left alone). ``import caaps`` calls it."""
    for env_id, _ in _caaps.env_ids():
        full = f"{NAMESPACE}/{env_id}"
        if full in gym.registry:
            continue
        gym.register(
            id=full,
            entry_point="caaps.envs:CaapsEnv",
            kwargs={"env_id": env_id},
            max_episode_steps=_caaps.RustEnv(env_id).max_episode_steps,
        )


def make(env_id: str) -> CaapsEnv:
    """The caaps environment ``env_id`` (``"Pendulum-v1"`` or
    ``"caaps/Pendulum-v1"``) as a ``gymnasium.Env``.

    Raises ``ValueError`` for an unknown id (the message lists the known
    ones). ``gymnasium.make("caaps/<id>")`` gives the same environment
    inside Gymnasium's usual wrappers."""
    return CaapsEnv(env_id)
