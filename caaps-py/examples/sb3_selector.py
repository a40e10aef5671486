"""Three Stable-Baselines3 policies of different size -> a caaps selector ->
a meta-policy in a Gymnasium loop.

1. Trains PPO on Pendulum-v1 with three actor sizes ([16], [64], [64, 64];
   ``--timesteps`` each) and exports each actor with ``caaps.from_sb3``.
2. Trains the selector over them by CEM on the caaps environment id (all in
   Rust), at cost weight ``--w``.
3. Runs the meta-policy in ``gymnasium.make("caaps/Pendulum-v1")`` for a few
   episodes and prints the return, which candidate ran how often, and the
   FLOPs per step against the largest policy alone.

Needs stable-baselines3 (and torch) besides caaps:
``scripts/setup-peers.sh --sb3`` puts both in a venv.

usage: python caaps-py/examples/sb3_selector.py [--timesteps N] [--w W] [--out DIR]
"""

import argparse
import os

import gymnasium as gym
import numpy as np

import caaps


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--timesteps", type=int, default=30_000, help="PPO steps per policy (default 30 000)")
    ap.add_argument("--w", type=float, default=1.0, help="cost weight of the selector (default 1)")
    ap.add_argument("--out", default=os.path.join("target", "sb3-selector"), help="where the model files go")
    args = ap.parse_args()
    from stable_baselines3 import PPO

    paths = []
    for arch in ([16], [64], [64, 64]):
        path = os.path.join(args.out, f"ppo_{'x'.join(map(str, arch))}_{args.timesteps}.safetensors")
        if not os.path.exists(path):
            model = PPO("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=arch), gamma=0.9,
                        learning_rate=1e-3, n_steps=1024, seed=0, verbose=0)
            model.learn(args.timesteps)
            caaps.from_sb3(model, path, env_id="Pendulum-v1", name=str(arch))
        paths.append(path)
        print(f"candidate {caaps.load_policy(path)}")

    selector, metrics = caaps.train_selector("Pendulum-v1", paths, w=args.w, samples=200, epochs=20, init_var=1.0, rollouts=5)
    print(f"selector trained in {metrics['seconds']:.1f} s ({metrics['iters']} CEM epochs, "
          f"best fitness {metrics['curve'][-1]['best']:.1f})")

    meta = caaps.MetaPolicy(selector, paths)
    env = gym.make("caaps/Pendulum-v1")
    returns = []
    for seed in range(10):
        obs, _ = env.reset(seed=seed)
        meta.reset()
        total, done = 0.0, False
        while not done:
            action, _ = meta.act(obs)
            obs, reward, terminated, truncated, _ = env.step(action)
            total += reward
            done = terminated or truncated
        returns.append(total)
    usage = np.array(meta.usage) / meta.steps
    largest = max(meta.candidate_flops)
    print(f"meta-policy return {np.mean(returns):.1f} over {len(returns)} episodes; usage "
          + ", ".join(f"{n} {u:.0%}" for n, u in zip(meta.candidate_names, usage))
          + f"; {meta.flops_per_step:.0f} FLOPs/step, {meta.flops_per_step / largest:.0%} of the largest policy's {largest}")


if __name__ == "__main__":
    main()
