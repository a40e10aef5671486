"""Stable-Baselines3 interop, measured: a PPO policy trained on Pendulum-v1
(with VecNormalize), exported by ``caaps.from_sb3``, against SB3's own
``predict(deterministic=True)``.

1. Actions on 10 000 states (5 000 visited by the SB3 policy in Gymnasium's
   Pendulum-v1, 5 000 uniform over the observation space): the largest
   absolute difference, against float32 precision.
2. Returns: the same 20 seeded episodes of Gymnasium's Pendulum-v1 driven
   by SB3 and by the exported caaps policy; per-episode differences.

The model is trained once (``--timesteps``, default 100 000, RL Zoo's
Pendulum settings without gSDE) and cached in ``--cache``.

usage: python caaps-py/bench/sb3_interop.py [--timesteps N] [--cache DIR]
"""

import argparse
import os
import time

import gymnasium as gym
import numpy as np

import caaps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--timesteps", type=int, default=100_000)
    ap.add_argument("--cache", default=os.path.join("target", "sb3-interop"))
    args = ap.parse_args()
    import stable_baselines3 as sb3
    import torch
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import VecNormalize

    torch.set_num_threads(1)
    os.makedirs(args.cache, exist_ok=True)
    zip_path = os.path.join(args.cache, f"ppo_pendulum_{args.timesteps}.zip")
    stats_path = os.path.join(args.cache, f"vecnormalize_{args.timesteps}.pkl")
    venv = make_vec_env("Pendulum-v1", n_envs=4, seed=0)
    if os.path.exists(zip_path):
        norm = VecNormalize.load(stats_path, venv)
        model = sb3.PPO.load(zip_path, env=norm)
        print(f"loaded {zip_path}")
    else:
        norm = VecNormalize(venv, norm_reward=True)
        model = sb3.PPO(
            "MlpPolicy", norm, n_steps=1024, gae_lambda=0.95, gamma=0.9, n_epochs=10,
            ent_coef=0.0, learning_rate=1e-3, clip_range=0.2, seed=0, verbose=0,
        )
        t0 = time.perf_counter()
        model.learn(args.timesteps)
        print(f"trained PPO on Pendulum-v1 for {args.timesteps} steps in {time.perf_counter() - t0:.0f} s")
        model.save(zip_path)
        norm.save(stats_path)
    norm.training = False

    path = os.path.join(args.cache, "ppo_pendulum.safetensors")
    caaps.from_sb3(model, path, norm, env_id="Pendulum-v1", name="sb3-ppo")
    policy = caaps.load_policy(path)
    print(f"exported: {policy}")

    def sb3_act(obs):
        a, _ = model.predict(norm.normalize_obs(np.asarray(obs, np.float32)), deterministic=True)
        return a

    def caaps_act(obs):
        return np.clip(policy.act(np.asarray(obs, np.float64)), -2.0, 2.0)

    # 1. actions on 10 000 states
    env = gym.make("Pendulum-v1")
    visited = []
    obs, _ = env.reset(seed=100)
    while len(visited) < 5000:
        visited.append(obs)
        obs, _, te, tr, _ = env.step(sb3_act(obs))
        if te or tr:
            obs, _ = env.reset()
    rng = np.random.default_rng(0)
    th = rng.uniform(-np.pi, np.pi, 5000)
    uniform = np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, 5000)], axis=1)
    states = np.concatenate([np.array(visited, np.float32), uniform.astype(np.float32)])
    want = sb3_act(states)
    got = np.clip(policy.act_batch(states.astype(np.float64)), -2.0, 2.0)
    diff = np.abs(got - want)
    scale = np.maximum(np.abs(want), 1.0)
    eps32 = np.finfo(np.float32).eps
    print(
        f"actions on {len(states)} states: max |caaps - sb3| = {diff.max():.3e} "
        f"({(diff / scale).max() / eps32:.1f} float32 eps relative), "
        f"{100 * np.mean(diff == 0):.1f}% identical, {100 * np.mean(diff <= 8 * eps32 * scale):.2f}% within 8 eps"
    )

    # 2. returns of the same episodes
    def episode(act, seed):
        e = gym.make("Pendulum-v1")
        o, _ = e.reset(seed=seed)
        ret = 0.0
        while True:
            o, r, te, tr, _ = e.step(act(o))
            ret += r
            if te or tr:
                return ret

    seeds = list(range(20))
    r_sb3 = np.array([episode(sb3_act, s) for s in seeds])
    r_caaps = np.array([episode(caaps_act, s) for s in seeds])
    d = np.abs(r_sb3 - r_caaps)
    print(
        f"returns over {len(seeds)} episodes: SB3 {r_sb3.mean():.4f}, caaps {r_caaps.mean():.4f}; "
        f"max per-episode |difference| {d.max():.3e} (relative {np.max(d / np.abs(r_sb3)):.2e})"
    )


if __name__ == "__main__":
    main()
