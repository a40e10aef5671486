"""The environments as Gymnasium environments: registration, the API
checker, and bit-exactness against Gymnasium's traces and its own
classes."""

import glob
import json
import os

import gymnasium as gym
import numpy as np
import pytest

import caaps
from conftest import TRACES

IDS = ["CartPole-v1", "Pendulum-v1", "MountainCar-v0", "MountainCarContinuous-v0", "Acrobot-v1"]
#: Too chaotic for an open-loop replay (the traces' README): one step at a time.
ONE_STEP_ONLY = {"Acrobot-v1"}


def episodes():
    for path in sorted(glob.glob(os.path.join(TRACES, "*.jsonl"))):
        with open(path) as f:
            for line_no, line in enumerate(f, 1):
                if line.strip():
                    yield pytest.param(json.loads(line), id=f"{os.path.basename(path)}:{line_no}")


def test_every_id_is_registered_and_made():
    assert [i for i, _ in caaps.env_ids()] == IDS
    for env_id in IDS:
        env = gym.make(f"caaps/{env_id}")
        assert isinstance(env.unwrapped, caaps.CaapsEnv)
        assert env.spec.max_episode_steps == env.unwrapped.max_episode_steps
        own = gym.make(env_id)
        assert env.observation_space.shape == own.observation_space.shape
        assert env.action_space == own.action_space


@pytest.mark.parametrize("env_id", IDS)
def test_gymnasium_env_checker_passes(env_id):
    from gymnasium.utils.env_checker import check_env

    check_env(caaps.make(env_id), skip_render_check=True)


def test_unknown_ids_and_bad_actions_raise():
    with pytest.raises(ValueError, match='unknown environment id "Pendulum-v9"; known ids:.*Pendulum-v1'):
        caaps.make("Pendulum-v9")
    env = caaps.make("Pendulum-v1")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="dimension mismatch for action: expected 1, got 2"):
        env.step(np.zeros(2))
    with pytest.raises(ValueError, match="non-finite value in action"):
        env.step(np.array([np.nan]))
    cart = caaps.make("CartPole-v1")
    cart.reset(seed=0)
    with pytest.raises(ValueError, match="invalid action"):
        cart.step(2)
    with pytest.raises(ValueError, match="render_mode"):
        caaps.CaapsEnv("Pendulum-v1", render_mode="human")


def test_seeded_resets_repeat():
    env = caaps.make("Pendulum-v1")
    a, _ = env.reset(seed=11)
    b, _ = env.reset(seed=11)
    c, _ = env.reset(seed=12)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    assert a.dtype == np.float32 and env.observation_space.contains(a)


@pytest.mark.parametrize("episode", list(episodes()))
def test_gymnasium_traces_bit_for_bit(episode):
    """The traces recorded with Gymnasium 1.4.0: from the recorded initial
    state, every observation is the recorded float32 and every state the
    recorded float64, exactly (open loop; Acrobot one step at a time).
    Rewards agree to 1e-10 relative: Pendulum's torque cost is Gymnasium's
    float32 ``u**2``, which NumPy does not always round as the port's
    ``u * u`` (trace line 1, step 95: a difference of 2**-34)."""
    env = caaps.make(episode["env"])
    env.reset(seed=episode["seed"])
    env.state = episode["init_state"]
    one_step = episode["env"] in ONE_STEP_ONLY
    prev = episode["init_state"]
    for t, s in enumerate(episode["steps"]):
        if one_step:
            env.state = prev
        obs, reward, terminated, truncated, _ = env.step(s["action"])
        want_obs = np.array(s["obs"], dtype=np.float64).astype(np.float32)
        if one_step:
            np.testing.assert_allclose(obs, want_obs, rtol=1e-5, atol=1e-7, err_msg=f"step {t}")
        else:
            assert np.array_equal(obs, want_obs), f"step {t}: obs {obs} != {want_obs}"
            assert np.array_equal(env.state, np.array(s["state"])), f"step {t}: state"
        assert reward == pytest.approx(s["reward"], rel=1e-10, abs=1e-12), f"step {t}"
        assert (terminated, truncated) == (s["terminated"], s["truncated"]), f"step {t}"
        prev = s["state"]


@pytest.mark.parametrize("env_id", IDS)
def test_the_same_steps_as_gymnasiums_own_class(env_id):
    """Gymnasium's own environment and ours, put in the same state and given
    the same random actions (1.5 x the bounds: clipping included), step to
    the same observations and states bit for bit and the same rewards to
    1e-10 relative (see the traces' test)."""
    ours = caaps.make(env_id)
    theirs = gym.make(env_id)
    rng = np.random.default_rng(5)
    one_step = env_id in ONE_STEP_ONLY
    for episode in range(3):
        theirs.reset(seed=episode)
        ours.reset(seed=episode)
        ours.state = np.array(theirs.unwrapped.state, dtype=np.float64)
        for t in range(ours.max_episode_steps):
            space = theirs.action_space
            if isinstance(space, gym.spaces.Discrete):
                action = int(rng.integers(space.n))
            else:
                action = (rng.uniform(space.low, space.high) * 1.5).astype(np.float32)
            if one_step:
                ours.state = np.array(theirs.unwrapped.state, dtype=np.float64)
            o1, r1, te1, tr1, _ = ours.step(action)
            o2, r2, te2, tr2, _ = theirs.step(action)
            if one_step:
                np.testing.assert_allclose(o1, o2, rtol=1e-6, atol=1e-7)
            else:
                assert np.array_equal(o1, o2), f"{env_id} episode {episode} step {t}: {o1} != {o2}"
                assert np.array_equal(ours.state, np.asarray(theirs.unwrapped.state, dtype=np.float64))
            assert r1 == pytest.approx(r2, rel=1e-10, abs=1e-12), f"{env_id} episode {episode} step {t}"
            assert (te1, tr1) == (te2, tr2)
            if te1 or tr1:
                break
