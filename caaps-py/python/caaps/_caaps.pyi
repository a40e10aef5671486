"""Type stubs of the native module ``caaps._caaps`` (Rust, PyO3)."""

from os import PathLike
from typing import Any, List, Optional, Sequence, Tuple, Union

import numpy as np
import numpy.typing as npt

_Path = Union[str, "PathLike[str]"]
_Obs = npt.ArrayLike
_Action = Union[npt.NDArray[np.float64], int]

__version__: str

class Policy:
    """A candidate policy loaded from a caaps model file."""

    def act(self, obs: _Obs) -> _Action:
        """The deterministic action for one observation (an ``int`` for a
        discrete action space). Raises ``ValueError`` for a bad shape or a
        non-finite entry."""
    def act_batch(self, obs: _Obs) -> npt.NDArray[Any]:
        """The actions of a batch ``(n, obs_dim)``: float64 ``(n,
        action_dim)`` or int64 ``(n,)``."""
    @property
    def obs_dim(self) -> int:
        """Observation length."""
    @property
    def action_dim(self) -> int:
        """Action length (1 for a discrete action space)."""
    @property
    def hidden(self) -> List[int]:
        """Hidden layer widths."""
    @property
    def head(self) -> str:
        """``"gaussian"``, ``"categorical"`` or ``"linear"``."""
    @property
    def activation(self) -> str:
        """``"tanh"`` or ``"relu"``."""
    @property
    def flops(self) -> int:
        """FLOPs of one forward pass."""
    @property
    def num_params(self) -> int:
        """Number of trainable parameters."""
    @property
    def normalizer(self) -> bool:
        """Whether the policy normalises its input."""
    @property
    def name(self) -> str:
        """The candidate's name."""
    @property
    def env_id(self) -> Optional[str]:
        """The environment id the file names."""
    @property
    def path(self) -> str:
        """The file it was loaded from."""

class Selector:
    """The MLP that scores the candidates from an observation."""

    def scores(self, obs: _Obs) -> npt.NDArray[np.float64]:
        """The candidates' scores for one observation."""
    def save(self, path: _Path) -> None:
        """Writes the selector as a caaps model file."""
    def params(self) -> npt.NDArray[np.float64]:
        """The flat parameter vector."""
    @property
    def obs_dim(self) -> int:
        """Observation length."""
    @property
    def num_candidates(self) -> int:
        """Number of candidates it scores."""
    @property
    def hidden(self) -> List[int]:
        """Hidden layer widths."""
    @property
    def flops(self) -> int:
        """FLOPs of one evaluation."""
    @property
    def num_params(self) -> int:
        """Number of trainable parameters."""
    @property
    def candidates(self) -> Optional[List[str]]:
        """The candidates' names the file records."""
    @property
    def env_id(self) -> Optional[str]:
        """The environment id the file names."""

class MetaPolicy:
    """A selector over candidate policies, with FLOPs and usage counters."""

    def __init__(
        self,
        selector: Selector,
        candidates: Sequence[Union[Policy, _Path]],
        mode: str = "argmax",
        min_dwell: int = 1,
        temperature: float = 1.0,
        cost: Union[str, Sequence[float], None] = None,
        seed: int = 0,
    ) -> None:
        """``mode``: ``"argmax"`` or ``"softmax"`` (at ``temperature``, seeded
        by ``seed``); ``min_dwell``: steps a choice is kept; ``cost``: the
        cost model of the reported costs (``"ln"`` by default)."""
    def act(self, obs: _Obs) -> Tuple[_Action, int]:
        """``(action, candidate)`` for one observation."""
    def act_batch(self, obs: _Obs) -> Tuple[npt.NDArray[Any], npt.NDArray[np.int64]]:
        """``(actions, candidates)`` for a batch ``(n, obs_dim)``; row ``r``
        is lane ``r`` with its own dwell."""
    def reset(self, seed: Optional[int] = None) -> None:
        """Starts a new episode (forgets every dwell)."""
    def reset_counters(self) -> None:
        """Sets every counter to zero."""
    @property
    def last_flops(self) -> int:
        """FLOPs of the last call."""
    @property
    def policy_flops(self) -> int:
        """FLOPs spent by the candidates."""
    @property
    def selector_flops_total(self) -> int:
        """FLOPs spent by the selector."""
    @property
    def flops_total(self) -> int:
        """FLOPs spent in total."""
    @property
    def flops_per_step(self) -> float:
        """Mean FLOPs per step."""
    @property
    def calls(self) -> int:
        """Calls of ``act`` and ``act_batch``."""
    @property
    def steps(self) -> int:
        """Observations acted on."""
    @property
    def usage(self) -> List[int]:
        """Steps per candidate."""
    @property
    def num_candidates(self) -> int:
        """Number of candidates."""
    @property
    def candidate_names(self) -> List[str]:
        """The candidates' names."""
    @property
    def candidate_flops(self) -> List[int]:
        """FLOPs of one forward pass of each candidate."""
    @property
    def selector_flops(self) -> int:
        """FLOPs of one selector evaluation."""
    @property
    def costs(self) -> List[float]:
        """The candidates' normalised costs."""
    @property
    def mode(self) -> str:
        """``"argmax"`` or ``"softmax"``."""
    @property
    def min_dwell(self) -> int:
        """The minimum dwell."""
    @property
    def obs_dim(self) -> int:
        """Observation length."""
    @property
    def action_dim(self) -> int:
        """Action length."""

class RustEnv:
    """A caaps environment (Rust), the native object behind ``CaapsEnv``."""

    def __init__(self, env_id: str) -> None:
        """Makes ``env_id``; ``ValueError`` for an unknown id."""
    def reset(self, seed: Optional[int] = None) -> npt.NDArray[np.float32]:
        """Starts an episode and returns the first observation."""
    def step(self, action: Union[int, npt.ArrayLike]) -> Tuple[npt.NDArray[np.float32], float, bool, bool]:
        """``(obs, reward, terminated, truncated)``."""
    def obs(self) -> npt.NDArray[np.float32]:
        """The current observation."""
    def state(self) -> npt.NDArray[np.float64]:
        """The internal state."""
    def set_state(self, state: npt.ArrayLike) -> None:
        """Overwrites the internal state."""
    @property
    def id(self) -> str:
        """The registry id."""
    @property
    def observation_space(self) -> str:
        """The observation space, as JSON."""
    @property
    def action_space(self) -> str:
        """The action space, as JSON."""
    @property
    def max_episode_steps(self) -> Optional[int]:
        """The time limit in steps."""

def load_policy(path: _Path) -> Policy:
    """Loads a candidate policy from a caaps model file."""

def load_selector(path: _Path) -> Selector:
    """Loads a selector from a caaps model file."""

def env_ids() -> List[Tuple[str, str]]:
    """The environment ids this build can make, with descriptions."""

def train_selector_cem(
    env: Union[str, Any, Sequence[Any]],
    candidates: Sequence[Union[Policy, _Path]],
    w: float,
    settings: str = "{}",
    cost: Union[str, Sequence[float], None] = None,
    rollouts: int = 10,
    gamma: float = 0.99,
    switch_penalty: float = 0.0,
    hidden: Optional[Sequence[int]] = None,
    seed: int = 0,
    min_dwell: int = 1,
    threads: Optional[int] = None,
    progress: bool = True,
    batched: bool = True,
) -> Tuple[Selector, List[dict], dict]:
    """CEM training of a selector (``caaps.train_selector`` calls this).

    ``env``: a caaps environment id (the Rust path, on ``threads``
    workers), a list of ``gymnasium.Env`` objects, one per worker (the
    Python path; ``threads``, if given, must be their number; they must
    have the same spaces and time limit and be distinct objects), or one
    ``gymnasium.Env`` (one worker). ``progress``: the progress bar, then
    the line ``[selector w=...] trained with cem in ... s`` on
    ``sys.stdout``."""

def default_workers() -> int:
    """The workers ``threads=None`` means: the threads of rayon's global
    pool (the cores, or ``RAYON_NUM_THREADS``)."""

def run_study(
    text: str,
    origin: str,
    is_json: bool = False,
    base: Optional[_Path] = None,
    out_dir: Optional[_Path] = None,
    force: bool = False,
    progress: bool = False,
) -> Tuple[str, str]:
    """Runs a study; ``(report.json text, folder)`` (``caaps.run_study``
    calls this). ``progress``: the ``caaps run`` command's line per event
    on ``sys.stdout`` (``sys.stderr`` for a lock taken over or a torn file)
    and the trainers' progress bars; off, nothing is printed."""

def study_selector_seed(seed: int, index: int) -> int:
    """The seed the study trains the selector of its ``index``-th ``w``
    with, from the study's ``seed``."""
