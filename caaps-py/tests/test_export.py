"""from_torch and from_sb3: exported policies act as the originals.

Torch and Stable-Baselines3 are too heavy for CI: these tests skip without
them (``scripts/setup-peers.sh --sb3`` installs both in a venv)."""

import numpy as np
import pytest

import caaps
from conftest import read_safetensors


def test_the_safetensors_writer_round_trips(tmp_path):
    from caaps.export import write_safetensors

    t = {"b": np.arange(3, dtype=np.float64), "a": np.ones((2, 2), np.float32)}
    write_safetensors(str(tmp_path / "x.safetensors"), t, {"k": "v"})
    back, meta = read_safetensors(str(tmp_path / "x.safetensors"))
    assert meta == {"k": "v"} and np.array_equal(back["a"], t["a"]) and np.array_equal(back["b"], t["b"])
    with pytest.raises(ValueError, match="int64"):
        write_safetensors(str(tmp_path / "y.safetensors"), {"i": np.arange(2)}, {})


def test_from_torch_acts_as_the_module(tmp_path):
    torch = pytest.importorskip("torch")
    torch.manual_seed(0)
    for act in (torch.nn.Tanh, torch.nn.ReLU):
        net = torch.nn.Sequential(torch.nn.Linear(3, 32), act(), torch.nn.Linear(32, 16), act(), torch.nn.Linear(16, 2))
        path = tmp_path / f"{act.__name__}.safetensors"
        mean, var = np.array([0.1, -0.2, 0.3]), np.array([2.0, 0.5, 1.5])
        caaps.from_torch(net, str(path), obs_mean=mean, obs_var=var, env_id="Pendulum-v1", name="torch")
        p = caaps.load_policy(str(path))
        assert (p.hidden, p.activation, p.normalizer, p.name) == ([32, 16], act.__name__.lower(), True, "torch")
        obs = np.random.default_rng(1).normal(size=(500, 3))
        x = np.clip((obs - mean) / np.sqrt(var + 1e-8), -10, 10)
        with torch.no_grad():
            want = net(torch.as_tensor(x, dtype=torch.float32)).numpy()
        np.testing.assert_allclose(p.act_batch(obs), want, rtol=1e-5, atol=1e-5)


def test_from_torch_refuses_what_the_format_cannot_hold(tmp_path):
    torch = pytest.importorskip("torch")
    nn = torch.nn
    out = str(tmp_path / "x.safetensors")
    with pytest.raises(ValueError, match=r"module\[1\]: Sigmoid is not supported"):
        caaps.from_torch(nn.Sequential(nn.Linear(3, 4), nn.Sigmoid(), nn.Linear(4, 1)), out)
    with pytest.raises(ValueError, match="mixed activations"):
        caaps.from_torch(nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(4, 4), nn.ReLU(), nn.Linear(4, 1)), out)
    with pytest.raises(ValueError, match="two Linear layers in a row"):
        caaps.from_torch(nn.Sequential(nn.Linear(3, 4), nn.Linear(4, 1)), out)
    with pytest.raises(ValueError, match="takes 5 inputs but the layer before gives 4"):
        caaps.from_torch(nn.Sequential(nn.Linear(3, 4), nn.Tanh(), nn.Linear(5, 1)), out)
    with pytest.raises(ValueError, match="head='beta'"):
        caaps.from_torch(nn.Sequential(nn.Linear(3, 1)), out, head="beta")


def _sb3_pendulum(with_normalize):
    pytest.importorskip("torch")
    sb3 = pytest.importorskip("stable_baselines3")
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    venv = make_vec_env("Pendulum-v1", n_envs=1, seed=0)
    norm = None
    if with_normalize:
        norm = venv = VecNormalize(venv, norm_reward=False)
    model = sb3.PPO("MlpPolicy", venv, n_steps=256, batch_size=64, n_epochs=1, seed=0, verbose=0)
    model.learn(512)
    return model, norm


@pytest.mark.parametrize("with_normalize", [False, True], ids=["plain", "vecnormalize"])
def test_from_sb3_gives_sb3s_deterministic_actions(tmp_path, with_normalize):
    model, norm = _sb3_pendulum(with_normalize)
    path = tmp_path / "ppo.safetensors"
    caaps.from_sb3(model, str(path), norm, env_id="Pendulum-v1")
    p = caaps.load_policy(str(path))
    assert p.normalizer == with_normalize and p.hidden == [64, 64]
    rng = np.random.default_rng(0)
    th = rng.uniform(-np.pi, np.pi, 2000)
    obs = np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, 2000)], axis=1).astype(np.float32)
    sb3_in = norm.normalize_obs(obs) if norm is not None else obs
    want, _ = model.predict(sb3_in, deterministic=True)
    got = np.clip(p.act_batch(obs.astype(np.float64)), -2.0, 2.0)
    np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-5)


def test_from_sb3_refuses_other_models(tmp_path):
    pytest.importorskip("torch")
    sb3 = pytest.importorskip("stable_baselines3")
    model = sb3.PPO("MlpPolicy", "Pendulum-v1", seed=0, use_sde=True)
    with pytest.raises(ValueError, match="use_sde"):
        caaps.from_sb3(model, str(tmp_path / "x.safetensors"))
    with pytest.raises(ValueError, match="ActorCriticPolicy"):
        caaps.from_sb3(object(), str(tmp_path / "x.safetensors"))
