"""Selector training from Python on a caaps env id against the `caaps`
command, the same training: the main job's selector of w = 2 (CEM, 1000
samples x 40 epochs x 10 episodes over the four committed candidates of
models/pendulum_seeds/seed0).

The command: a copy of the committed study folder without its w = 2
selector, then `caaps train-selector CONFIG --quiet` (it trains that one
selector, reusing the rest), timed as a whole process. Python:
`caaps.train_selector("Pendulum-v1", ...)` with the study's settings and its
seed for that selector, timed around the call. Both selectors are compared
with the committed one, parameter for parameter. Each side runs `--repeats`
times, alternating; the medians are compared, by wall-clock time and by CPU
time (the command's as a child process's user + system time, Python's as
the process time of the call, every thread included), which other work on a
shared machine disturbs much less than wall-clock time.

usage: python caaps-py/bench/train_time.py [--caaps target/release/caaps] [--repeats N]
"""

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import tempfile
import time

import numpy as np

import caaps

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
SEED0 = os.path.join(REPO, "models", "pendulum_seeds", "seed0")
CANDIDATES = [
    os.path.join(SEED0, "policies", f)
    for f in ("policy_linear.safetensors", "policy_64.safetensors", "policy_64x64.safetensors", "policy_64x64x64.safetensors")
]
#: w = 2 is the third of the study's w = [0.5, 1, 2, 3, 4.5].
W, W_INDEX = 2.0, 2


def cli_run(binary, tmp):
    study = os.path.join(tmp, "study")
    shutil.rmtree(study, ignore_errors=True)
    shutil.copytree(SEED0, study)
    shutil.rmtree(os.path.join(study, "selectors", "w2"))
    with open(os.path.join(study, "config.toml")) as f:
        text = f.read().replace('out_dir = "runs/pendulum_seeds/seed0"', f'out_dir = "{study}"')
    cfg = os.path.join(tmp, "config.toml")
    with open(cfg, "w") as f:
        f.write(text)
    def children_cpu():
        u = resource.getrusage(resource.RUSAGE_CHILDREN)
        return u.ru_utime + u.ru_stime

    c0, t0 = children_cpu(), time.perf_counter()
    subprocess.run([binary, "train-selector", cfg, "--quiet"], check=True, stdout=subprocess.DEVNULL)
    dt, cpu = time.perf_counter() - t0, children_cpu() - c0
    return dt, cpu, caaps.load_selector(os.path.join(study, "selectors", "w2", "selector.safetensors"))


def py_run():
    c0, t0 = time.process_time(), time.perf_counter()
    sel, metrics = caaps.train_selector(
        "Pendulum-v1", CANDIDATES, w=W, samples=1000, elites=20, epochs=40, init_var=1.0,
        rollouts=10, gamma=0.99, cost="ln", seed=caaps._caaps.study_selector_seed(0, W_INDEX), progress=False,
    )
    return time.perf_counter() - t0, time.process_time() - c0, sel


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--caaps", default=os.path.join(REPO, "target", "release", "caaps"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    committed = caaps.load_selector(os.path.join(SEED0, "selectors", "w2", "selector.safetensors"))
    cli, py, cli_cpu, py_cpu = [], [], [], []
    with tempfile.TemporaryDirectory() as tmp:
        for r in range(args.repeats):
            t, c, s_cli = cli_run(args.caaps, tmp)
            cli.append(t)
            cli_cpu.append(c)
            t, c, s_py = py_run()
            py.append(t)
            py_cpu.append(c)
            same = np.array_equal(s_cli.params(), committed.params()), np.array_equal(s_py.params(), committed.params())
            print(f"run {r}: caaps {cli[-1]:.1f} s ({cli_cpu[-1]:.1f} s CPU), Python {py[-1]:.1f} s ({py_cpu[-1]:.1f} s CPU); "
                  f"identical to the committed selector: command {same[0]}, Python {same[1]}")
    mc, mp = statistics.median(cli), statistics.median(py)
    cc, cp = statistics.median(cli_cpu), statistics.median(py_cpu)
    print(f"median wall: caaps train-selector {mc:.2f} s, caaps.train_selector {mp:.2f} s, Python / command = {mp / mc:.3f}")
    print(f"median CPU:  caaps train-selector {cc:.2f} s, caaps.train_selector {cp:.2f} s, Python / command = {cp / cc:.3f}")
    print(f"(load: {' '.join(open('/proc/loadavg').read().split()[:3])})")


if __name__ == "__main__":
    main()
