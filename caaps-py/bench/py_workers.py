"""The Python-env path of `caaps.train_selector` on 1 and on 2 workers: the
same small CEM run (20 samples x 2 epochs x 2 episodes of 200 steps, 16 000
steps, over the four committed candidates of models/pendulum_seeds/seed0,
w = 2) on Python wrappers of Pendulum, one env per worker, made by a
factory:

- `gymnasium`: Gymnasium's own Pendulum-v1 (`gymnasium.make`, its dynamics
  in Python and numpy);
- `wrapper`: a plain `gymnasium.Env` subclass around caaps' Pendulum (the
  dynamics in Rust, the wrapper's `reset`/`step` in Python).

Each worker count runs `--repeats` times per env, alternating 1 and 2; the
median wall-clock times and their ratio are printed, with the median CPU
time of the process (all threads: `time.process_time`), and the selectors
of 1 and 2 workers are checked equal to the bit. On a loaded machine the
wall-clock ratio also measures the scheduler: two runnable threads get a
larger share of the cores than one.

usage: python caaps-py/bench/py_workers.py [--repeats N]
"""

import argparse
import os
import statistics
import time

import gymnasium as gym
import numpy as np

import caaps

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SEED0 = os.path.join(REPO, "models", "pendulum_seeds", "seed0")
CANDIDATES = [
    os.path.join(SEED0, "policies", f)
    for f in ("policy_linear.safetensors", "policy_64.safetensors", "policy_64x64.safetensors", "policy_64x64x64.safetensors")
]
RUN = dict(samples=20, elites=4, epochs=2, rollouts=2, seed=1, progress=False)


class Wrapper(gym.Env):
    """caaps' Pendulum behind a Python `reset` and `step`."""

    def __init__(self):
        self.inner = caaps.make("Pendulum-v1")
        self.observation_space = self.inner.observation_space
        self.action_space = self.inner.action_space

    def reset(self, *, seed=None, options=None):
        return self.inner.reset(seed=seed)

    def step(self, action):
        return self.inner.step(action)


ENVS = {"gymnasium": lambda: gym.make("Pendulum-v1"), "wrapper": Wrapper}


def run(factory, workers):
    t, cpu = time.perf_counter(), time.process_time()
    sel, metrics = caaps.train_selector(factory, CANDIDATES, w=2.0, threads=workers, **RUN)
    seconds, cpu = time.perf_counter() - t, time.process_time() - cpu
    assert metrics["workers"] == workers and metrics["path"] == "python"
    return seconds, cpu, sel.params()


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    print(f"load average at the start: {os.getloadavg()}")
    for name, factory in ENVS.items():
        times = {1: [], 2: []}
        cpus = {1: [], 2: []}
        params = {}
        for _ in range(args.repeats):
            for workers in (1, 2):
                s, c, p = run(factory, workers)
                times[workers].append(s)
                cpus[workers].append(c)
                params.setdefault(workers, p)
                assert np.array_equal(p, params[workers])
        assert np.array_equal(params[1], params[2]), "1 and 2 workers gave different selectors"
        m1, m2 = statistics.median(times[1]), statistics.median(times[2])
        c1, c2 = statistics.median(cpus[1]), statistics.median(cpus[2])
        print(
            f"{name:9}  wall: 1 worker {m1:6.2f} s, 2 workers {m2:6.2f} s, speed-up {m1 / m2:.2f}x  "
            f"cpu: 1 worker {c1:5.2f} s, 2 workers {c2:5.2f} s  "
            f"(wall of the runs: 1 worker {[round(t, 2) for t in times[1]]}, 2 workers {[round(t, 2) for t in times[2]]}); "
            "same selector"
        )
    print(f"load average at the end: {os.getloadavg()}")


if __name__ == "__main__":
    main()
