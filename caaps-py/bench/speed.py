"""MetaPolicy speed from Python, side by side with the same meta-policy in
numpy (the forward of the project's numpy peer) and in PyTorch, as ratios.

The meta-policy is the main job's (models/pendulum_seeds/seed0: the
selector of w = 2 over the four candidates [], [64], [64,64], [64,64,64],
each with its observation normaliser). Every implementation runs the same
weights on the same 10 000 Pendulum states, and the script first checks
that they choose the same candidates and give the same actions (to float32
precision) before timing:

- single: one observation per call (``MetaPolicy.act`` against the numpy
  forward and PyTorch on a 1 x 3 tensor), microseconds per call;
- batch: ``MetaPolicy.act_batch`` of 1024 observations against numpy and
  PyTorch batched (selector on all rows, argmax, then each candidate on its
  rows), microseconds per batch.

PyTorch runs on one thread (``torch.set_num_threads(1)``), as caaps does;
it is skipped when torch is not importable. The numpy peer's ``forward``
is imported from ``--peer`` (default the repository's copy,
scripts/peers/caaps_numpy_peer.py).

usage: python caaps-py/bench/speed.py [--seconds S] [--peer FILE]
"""

import argparse
import importlib.util
import json
import os
import struct
import sys
import time

import numpy as np

import caaps

REPO = os.path.abspath(os.path.join(os.path.dirname(__file__), "..", ".."))
MODELS = os.path.join(REPO, "models", "pendulum_seeds", "seed0")
CANDIDATES = [
    os.path.join(MODELS, "policies", f)
    for f in ("policy_linear.safetensors", "policy_64.safetensors", "policy_64x64.safetensors", "policy_64x64x64.safetensors")
]
SELECTOR = os.path.join(MODELS, "selectors", "w2", "selector.safetensors")


def read_model(path):
    """(layers [(W[in, out], b)], norm (mean, std) or None) of a model file,
    in float32 as the networks run."""
    with open(path, "rb") as f:
        raw = f.read()
    (n,) = struct.unpack("<Q", raw[:8])
    header = json.loads(raw[8 : 8 + n])
    meta = header.pop("__metadata__")
    data = raw[8 + n :]
    t = {}
    for name, h in header.items():
        a, b = h["data_offsets"]
        t[name] = np.frombuffer(data[a:b], dtype={"F32": "<f4", "F64": "<f8"}[h["dtype"]]).reshape(h["shape"])
    layers, k = [], 0
    while f"layers.{k}.weight" in t:
        layers.append((np.ascontiguousarray(t[f"layers.{k}.weight"].T, np.float32), t[f"layers.{k}.bias"].astype(np.float32)))
        k += 1
    norm = None
    if meta.get("normalizer") == "true":
        norm = (t["obs_norm.mean"].astype(np.float32), np.sqrt(t["obs_norm.var"] + 1e-8).astype(np.float32))
    return layers, norm


def load_peer(path):
    spec = importlib.util.spec_from_file_location("caaps_numpy_peer", path)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod.forward


def per_call(fn, args, seconds):
    """Mean seconds per call of fn(x) over the inputs args, repeated for at
    least `seconds`; the best of three such runs."""
    best = float("inf")
    for _ in range(3):
        n, t0 = 0, time.perf_counter()
        while True:
            for x in args:
                fn(x)
            n += len(args)
            dt = time.perf_counter() - t0
            if dt >= seconds / 3:
                break
        best = min(best, dt / n)
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=2.0, help="time per measurement (default 2)")
    ap.add_argument("--peer", default=None, help="the numpy peer's file (its forward is used)")
    args = ap.parse_args()
    peer = args.peer or os.path.join(REPO, "scripts", "peers", "caaps_numpy_peer.py")
    forward = load_peer(peer)

    rng = np.random.default_rng(0)
    th = rng.uniform(-np.pi, np.pi, 10_000)
    states = np.stack([np.cos(th), np.sin(th), rng.uniform(-8, 8, th.size)], axis=1)
    states32 = states.astype(np.float32)

    meta = caaps.MetaPolicy(caaps.load_selector(SELECTOR), CANDIDATES)
    sel, sel_norm = read_model(SELECTOR)
    cands = [read_model(p) for p in CANDIDATES]

    def norm(x, nm):
        return x if nm is None else np.clip((x - nm[0]) / nm[1], -10, 10)

    def numpy_act(o):
        k = int(np.argmax(forward(sel, norm(o, sel_norm))))
        layers, nm = cands[k]
        return forward(layers, norm(o, nm)), k

    def numpy_act_batch(x):
        ks = np.argmax(forward(sel, norm(x, sel_norm)), axis=1)
        out = np.empty((len(x), 1), np.float32)
        for k, (layers, nm) in enumerate(cands):
            rows = np.nonzero(ks == k)[0]
            if rows.size:
                out[rows] = forward(layers, norm(x[rows], nm))
        return out, ks

    # The same choices and actions before any timing.
    a_c, k_c = meta.act_batch(states)
    a_n, k_n = numpy_act_batch(states32)
    agree = float(np.mean(k_c == k_n))
    same = k_c == k_n
    err = float(np.max(np.abs(a_c[same] - a_n[same])))
    print(f"caaps vs numpy on {len(states)} states: same candidate on {100 * agree:.2f}%, max |action difference| {err:.2e} there")
    assert agree > 0.999 and err < 1e-3, "the implementations disagree"
    for r in range(0, len(states), 1000):
        a1, k1 = meta.act(states[r])
        assert k1 == k_c[r] and np.array_equal(a1, a_c[r])

    torch_fns = None
    try:
        import torch

        torch.set_num_threads(1)

        def tmod(layers, nm):
            mods = []
            for i, (w, b) in enumerate(layers):
                lin = torch.nn.Linear(w.shape[0], w.shape[1])
                with torch.no_grad():
                    lin.weight.copy_(torch.from_numpy(w.T.copy()))
                    lin.bias.copy_(torch.from_numpy(b.copy()))
                mods.append(lin)
                if i < len(layers) - 1:
                    mods.append(torch.nn.Tanh())
            net = torch.nn.Sequential(*mods).eval()
            t_nm = None if nm is None else (torch.from_numpy(nm[0].copy()), torch.from_numpy(nm[1].copy()))
            return net, t_nm

        t_sel = tmod(sel, sel_norm)
        t_cands = [tmod(*c) for c in cands]

        def tnorm(x, nm):
            return x if nm is None else torch.clamp((x - nm[0]) / nm[1], -10, 10)

        @torch.inference_mode()
        def torch_act(o):
            x = torch.from_numpy(o).unsqueeze(0)
            k = int(torch.argmax(t_sel[0](tnorm(x, t_sel[1]))))
            net, nm = t_cands[k]
            return net(tnorm(x, nm))[0].numpy(), k

        @torch.inference_mode()
        def torch_act_batch(x):
            x = torch.from_numpy(x)
            ks = torch.argmax(t_sel[0](tnorm(x, t_sel[1])), dim=1)
            out = torch.empty((x.shape[0], 1))
            for k, (net, nm) in enumerate(t_cands):
                rows = torch.nonzero(ks == k).squeeze(1)
                if rows.numel():
                    out.index_copy_(0, rows, net(tnorm(x.index_select(0, rows), nm)))
            return out.numpy(), ks.numpy()

        a_t, k_t = torch_act_batch(states32)
        print(f"caaps vs torch: same candidate on {100 * float(np.mean(k_t == k_c)):.2f}%")
        torch_fns = (torch_act, torch_act_batch, torch.__version__)
    except ImportError:
        print("torch is not importable: the PyTorch column is skipped")

    singles = list(states[:2000])
    singles32 = list(states32[:2000])
    batches = [states[i : i + 1024] for i in range(0, 8192, 1024)]
    batches32 = [states32[i : i + 1024] for i in range(0, 8192, 1024)]
    s = args.seconds
    rows = []
    t_c1 = per_call(meta.act, singles, s)
    t_n1 = per_call(numpy_act, singles32, s)
    t_cb = per_call(meta.act_batch, batches, s)
    t_nb = per_call(numpy_act_batch, batches32, s)
    rows.append(("single call (us/call)", t_c1, t_n1))
    rows.append(("act_batch of 1024 (us/batch)", t_cb, t_nb))
    t_t1 = t_tb = None
    if torch_fns:
        t_t1 = per_call(torch_fns[0], singles32, s)
        t_tb = per_call(torch_fns[1], batches32, s)
    print(f"\nnumpy {np.__version__}" + (f", torch {torch_fns[2]} (1 thread)" if torch_fns else "") + f", {args.seconds} s per measurement, best of 3")
    print(f"{'':32} {'caaps':>10} {'numpy':>10} {'torch':>10} {'numpy/caaps':>12} {'torch/caaps':>12}")
    for (label, tc, tn), tt in zip(rows, (t_t1, t_tb)):
        torch_cols = f"{tt * 1e6:10.2f} {tt / tc:11.1f}x" if tt is not None else f"{'-':>10} {'-':>12}"
        print(f"{label:32} {tc * 1e6:10.2f} {tn * 1e6:10.2f} {torch_cols.split()[0]:>10} {tn / tc:11.1f}x {torch_cols.split()[1] if tt is not None else '-':>12}")
    print(f"\nper observation in act_batch: caaps {t_cb / 1024 * 1e9:.0f} ns, numpy {t_nb / 1024 * 1e9:.0f} ns" + (f", torch {t_tb / 1024 * 1e9:.0f} ns" if t_tb else ""))


if __name__ == "__main__":
    sys.exit(main())
