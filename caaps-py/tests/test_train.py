"""CEM selector training from Python: on a caaps env id (Rust) and on
Python gymnasium.Env objects, which give the same selector for the same
seed when their observations are the same."""

import re

import gymnasium as gym
import numpy as np
import pytest

import caaps
from conftest import CANDIDATES

#: A budget that takes about a second on the Python path.
TINY = dict(samples=12, elites=3, epochs=3, init_var=1.0, rollouts=2, seed=4, progress=False)
#: The linear and the [64,64] candidates.
TWO = [CANDIDATES[0], CANDIDATES[2]]


class Delegate(gym.Env):
    """A plain Python gymnasium.Env of its own, around a caaps env."""

    def __init__(self):
        self.inner = caaps.make("Pendulum-v1")
        self.observation_space = self.inner.observation_space
        self.action_space = self.inner.action_space
        self.calls = 0

    def reset(self, *, seed=None, options=None):
        obs, info = self.inner.reset(seed=seed)
        return np.array(obs), info

    def step(self, action):
        self.calls += 1
        obs, r, te, tr, info = self.inner.step(action)
        return np.array(obs), float(r), bool(te), bool(tr), info


@pytest.fixture(scope="module")
def rust_run():
    return caaps.train_selector("Pendulum-v1", TWO, w=1.0, **TINY)


def test_the_env_id_path_trains_a_selector(rust_run):
    sel, metrics = rust_run
    assert (sel.obs_dim, sel.num_candidates, sel.hidden) == (3, 2, [8])
    assert metrics["path"] == "rust" and metrics["iters"] == 3 and len(metrics["curve"]) == 3
    assert [m["iter"] for m in metrics["curve"]] == [0, 1, 2]
    assert all(np.isfinite(m["best"]) for m in metrics["curve"]), metrics["curve"][0]
    assert sel.candidates == ["[]", "[64,64]"] and sel.env_id == "Pendulum-v1"


def test_the_same_seed_gives_the_same_selector(rust_run):
    again, _ = caaps.train_selector("caaps/Pendulum-v1", TWO, w=1.0, **TINY)
    assert np.array_equal(again.params(), rust_run[0].params())
    serial, _ = caaps.train_selector("Pendulum-v1", TWO, w=1.0, batched=False, threads=1, **TINY)
    assert np.array_equal(serial.params(), rust_run[0].params())
    other, _ = caaps.train_selector("Pendulum-v1", TWO, w=1.0, **{**TINY, "seed": 5})
    assert not np.array_equal(other.params(), rust_run[0].params())


#: Factories of Python envs whose observations are the caaps env's.
FACTORIES = [
    lambda: caaps.make("Pendulum-v1"),
    lambda: gym.make("caaps/Pendulum-v1"),
    Delegate,
]
FACTORY_IDS = ["caaps.make", "gymnasium.make", "python-subclass"]


@pytest.mark.parametrize("workers", [1, 2, 3])
@pytest.mark.parametrize("make", FACTORIES, ids=FACTORY_IDS)
def test_python_envs_give_the_same_selector_as_the_env_id(rust_run, make, workers):
    sel, metrics = caaps.train_selector(make, TWO, w=1.0, threads=workers, **TINY)
    assert metrics["path"] == "python" and metrics["workers"] == workers
    assert np.array_equal(sel.params(), rust_run[0].params())
    assert [m["mean"] for m in metrics["curve"]] == [m["mean"] for m in rust_run[1]["curve"]]


def test_one_env_object_takes_one_worker(rust_run):
    env = Delegate()
    sel, metrics = caaps.train_selector(env, TWO, w=1.0, **TINY)
    assert metrics["path"] == "python" and metrics["workers"] == 1
    assert np.array_equal(sel.params(), rust_run[0].params())
    # 12 samples x 2 rollouts x 200 steps x 3 epochs, all on this object
    assert env.calls == 12 * 2 * 200 * 3


def test_a_factory_is_called_once_per_worker():
    made = []

    def factory():
        made.append(1)
        return Delegate()

    sel, metrics = caaps.train_selector(factory, TWO, w=1.0, threads=2, **{**TINY, "epochs": 1})
    assert len(made) == 2 and metrics["workers"] == 2 and sel.num_candidates == 2
    made.clear()
    _, metrics = caaps.train_selector(factory, TWO, w=1.0, **{**TINY, "epochs": 1})
    assert len(made) == caaps._caaps.default_workers() == metrics["workers"]


def test_every_worker_steps_its_own_env():
    envs = []

    def factory():
        envs.append(Delegate())
        return envs[-1]

    caaps.train_selector(factory, TWO, w=1.0, threads=3, **TINY)
    # every step of the run on one of the three, whole episodes each
    assert len(envs) == 3
    assert sum(e.calls for e in envs) == 12 * 2 * 200 * 3
    assert all(e.calls % 200 == 0 for e in envs)


def test_copies_of_one_env_give_the_same_selector_for_any_workers():
    runs = []
    for workers in (1, 2, 3):
        env = gym.make("Pendulum-v1")
        sel, metrics = caaps.train_selector(env, TWO, w=0.5, threads=workers, **{**TINY, "epochs": 2})
        assert metrics["workers"] == workers
        # the given object is worker 0's env, not a copy
        assert env.unwrapped.last_u is not None
        runs.append(sel.params())
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


def test_gymnasiums_own_pendulum_trains():
    env = gym.make("Pendulum-v1")
    sel, metrics = caaps.train_selector(env, TWO, w=0.5, **{**TINY, "epochs": 2})
    assert metrics["path"] == "python" and metrics["env_id"] == "Pendulum-v1"
    # random actions score about -1200 per 200 steps; the candidates do better
    assert -2000 < metrics["curve"][-1]["best"] < 0


def test_a_gymnasium_id_that_caaps_lacks_takes_the_python_path():
    class Small(gym.Env):
        observation_space = gym.spaces.Box(-1.0, 1.0, (3,), np.float32)
        action_space = gym.spaces.Box(-2.0, 2.0, (1,), np.float32)

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return self.np_random.uniform(-1, 1, 3).astype(np.float32), {}

        def step(self, action):
            self.t += 1
            obs = self.np_random.uniform(-1, 1, 3).astype(np.float32)
            return obs, -float(np.abs(action[0] - obs[0])), False, self.t >= 20, {}

    gym.register("test/Small-v0", entry_point=lambda: Small())
    sel, metrics = caaps.train_selector("test/Small-v0", TWO, w=0.0, **TINY)
    assert metrics["path"] == "python" and metrics["env_id"] == "test/Small-v0"
    assert sel.num_candidates == 2


def test_a_python_exception_in_step_comes_back_unchanged():
    class Broken(Delegate):
        def step(self, action):
            if self.calls >= 30:
                raise RuntimeError("the simulator fell over")
            return super().step(action)

    with pytest.raises(RuntimeError, match="the simulator fell over"):
        caaps.train_selector(Broken(), TWO, w=1.0, **TINY)
    with pytest.raises(RuntimeError, match="the simulator fell over"):
        caaps.train_selector(Broken, TWO, w=1.0, threads=2, **TINY)


def test_a_nan_observation_from_python_stops_the_run():
    class Nan(Delegate):
        def step(self, action):
            obs, r, te, tr, info = super().step(action)
            if self.calls == 10:
                obs[1] = np.nan
            return obs, r, te, tr, info

    with pytest.raises(ValueError, match="non-finite observation at step 10"):
        caaps.train_selector(Nan(), TWO, w=1.0, **TINY)


def test_bad_settings_raise_value_error():
    with pytest.raises(ValueError, match="unknown field `sample`"):
        caaps.train_selector("Pendulum-v1", TWO, w=1.0, sample=10)
    with pytest.raises(ValueError, match="elites"):
        caaps.train_selector("Pendulum-v1", TWO, w=1.0, samples=4, elites=8)
    with pytest.raises(ValueError, match="w"):
        caaps.train_selector("Pendulum-v1", TWO, w=-1.0, **TINY)
    with pytest.raises(ValueError, match="rollouts_per_sample"):
        caaps.train_selector("Pendulum-v1", TWO, w=1.0, **{**TINY, "rollouts": 0})
    with pytest.raises(ValueError, match="unknown environment id"):
        caaps.train_selector("Pendulum-v9", TWO, w=1.0, **TINY)
    with pytest.raises(ValueError, match="policy observation size for CartPole-v1: expected 4, got 3"):
        caaps.train_selector("CartPole-v1", TWO, w=1.0, **TINY)
    with pytest.raises(ValueError, match="only 'cem'"):
        caaps.train_selector("Pendulum-v1", TWO, w=1.0, trainer="ppo")
    with pytest.raises(ValueError, match="Discrete observation space"):
        caaps.train_selector(gym.make("FrozenLake-v1"), TWO, w=1.0, **TINY)


def test_the_trained_selector_acts_in_a_meta_policy(rust_run, tmp_path):
    sel = rust_run[0]
    path = tmp_path / "sel.safetensors"
    sel.save(str(path))
    meta = caaps.MetaPolicy(caaps.load_selector(str(path)), TWO)
    env = caaps.make("Pendulum-v1")
    obs, _ = env.reset(seed=0)
    for _ in range(200):
        action, _ = meta.act(obs)
        obs, _, term, trunc, _ = env.step(action)
        if term or trunc:
            break
    assert trunc and meta.steps == 200


class Wide(Delegate):
    """The Pendulum of Delegate with a fourth, constant observation."""

    def __init__(self):
        super().__init__()
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, (4,), np.float32)

    def reset(self, *, seed=None, options=None):
        obs, info = super().reset(seed=seed)
        return np.append(obs, 0.0), info

    def step(self, action):
        obs, r, te, tr, info = super().step(action)
        return np.append(obs, 0.0), r, te, tr, info


def test_bad_python_envs_raise_value_error_naming_what_is_wrong():
    kinds = iter([Delegate, Wide, Delegate])
    with pytest.raises(ValueError, match="worker 1 has an observation space of a Box of 4 values, worker 0's has a Box of 3 values"):
        caaps.train_selector(lambda: next(kinds)(), TWO, w=1.0, threads=3, **TINY)
    one = Delegate()
    with pytest.raises(ValueError, match="workers 0 and 1 are one object"):
        caaps.train_selector(lambda: one, TWO, w=1.0, threads=2, **TINY)
    narrow = Delegate()
    narrow.action_space = gym.spaces.Box(-1.0, 1.0, (1,), np.float32)
    made = iter([Delegate(), narrow])
    with pytest.raises(ValueError, match="worker 1 has an action space of a Box of 1 values with other bounds"):
        caaps.train_selector(lambda: next(made), TWO, w=1.0, threads=2, **TINY)
    made = iter([Delegate(), gym.make("caaps/Pendulum-v1")])
    with pytest.raises(ValueError, match="worker 1 has a time limit of 200 steps, worker 0's no time limit"):
        caaps.train_selector(lambda: next(made), TWO, w=1.0, threads=2, **TINY)
    with pytest.raises(ValueError, match="not a gymnasium.Env"):
        caaps.train_selector(lambda: None, TWO, w=1.0, threads=2, **TINY)
    # caaps' own envs hold a Rust object that copy.deepcopy cannot copy
    with pytest.raises(ValueError, match="copy.deepcopy, which failed .*pass a factory"):
        caaps.train_selector(caaps.make("Pendulum-v1"), TWO, w=1.0, threads=2, **TINY)
    with pytest.raises(ValueError, match="threads must be at least 1"):
        caaps.train_selector(Delegate, TWO, w=1.0, threads=0, **TINY)
    with pytest.raises(ValueError, match="threads must be at least 1"):
        caaps.train_selector("Pendulum-v1", TWO, w=1.0, threads=0, **TINY)
    with pytest.raises(ValueError, match="threads=3, but 2 Python envs"):
        caaps._caaps.train_selector_cem([Delegate(), Delegate()], TWO, 1.0, threads=3)


def test_progress_prints_the_commands_line(capfd):
    caaps.train_selector("Pendulum-v1", TWO, w=1.0, **{**TINY, "progress": True, "epochs": 1})
    out, err = capfd.readouterr()
    assert re.fullmatch(r"\[selector w=1\] trained with cem in \d+\.\d s\n", out), out
    caaps.train_selector(Delegate, TWO, w=2.5, **{**TINY, "progress": True, "epochs": 1, "threads": 2})
    out, err = capfd.readouterr()
    assert re.fullmatch(r"\[selector w=2\.5\] trained with cem in \d+\.\d s\n", out), out
    caaps.train_selector("Pendulum-v1", TWO, w=1.0, **{**TINY, "epochs": 1})
    caaps.train_selector(Delegate, TWO, w=1.0, **{**TINY, "epochs": 1, "threads": 2})
    assert capfd.readouterr() == ("", "")
