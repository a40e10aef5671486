"""Peer baseline: the CAAPS meta-policy batched in PyTorch (CPU, one thread,
float32, inference mode), as a PyTorch user would batch it.

One meta-step on a batch of B Pendulum-v1-sized observations (B x 3):
selector 3 -> 16 tanh -> 4 scores, argmax per row; for each of the four
candidates (hidden widths [], [64], [64, 64], [64, 64, 64], tanh, linear output
of width 1) the rows that chose it are gathered (index_select), forwarded and
scattered back (index_copy_) into the B x 1 action; then the observations are
updated so that the next step sees new inputs:

    obs = cos(2 * acos(obs) + 0.5 * action)    (action broadcast over the 3 columns)

the Chebyshev map x -> 2x^2 - 1 (chaotic on [-1, 1]) turned by the action. It
keeps every candidate in use, in the same mix at every batch size and on both
sides although their trajectories part (f32 here, f64 in Rust); the gentler
sin(1.3 * obs + action) settles on fixed points, and at small batches on a
single candidate. The Rust bench computes the same map as
(2x^2 - 1) cos(a/2) - 2x sqrt(1 - x^2) sin(a/2), its cheapest form there; here
acos and cos are the cheapest (that form measured 1.7 to 3.4 times slower).
The first observations are row r: [cos 0.1r, sin 0.1r, sin 0.07r].

Weights are N(0, 1/fan_in), zero biases, from a torch.Generator seeded 0; or, with
--weights FILE, the networks the Rust bench `cargo bench --bench meta_forward`
wrote (JSON: "selector" and "candidates", each layer [weight[out][in], bias]),
so both sides run the same networks and see the same mix of candidates.

For each batch size: warm up, then time whole meta-steps for at least
--seconds, and print one JSON line
{"impl": "torch", "batch": B, "rows_per_s": ..., "usage": [fraction of rows per candidate]}.

usage: torch_meta_peer.py [--seconds S] [--weights FILE] [BATCH ...]
       (default batches 1 4 16 64 256 1024 4096, 0.5 s each)
"""
import argparse, json, time
import torch
import torch.nn.functional as F

HIDDEN = ([], [64], [64, 64], [64, 64, 64])


def mlp(sizes, gen):
    return [(torch.randn(o, i, generator=gen) / i ** 0.5, torch.zeros(o)) for i, o in zip(sizes[:-1], sizes[1:])]


def forward(layers, x):
    for w, b in layers[:-1]:
        x = torch.tanh(F.linear(x, w, b))
    w, b = layers[-1]
    return F.linear(x, w, b)


def networks(path):
    if path is None:
        gen = torch.Generator().manual_seed(0)
        cands = [mlp([3] + h + [1], gen) for h in HIDDEN]
        return mlp([3, 16, 4], gen), cands
    with open(path) as f:
        spec = json.load(f)
    load = lambda layers: [(torch.tensor(w), torch.tensor(b)) for w, b in layers]
    return load(spec["selector"]), [load(c) for c in spec["candidates"]]


def meta_step(sel, cands, obs, counts):
    choice = forward(sel, obs).argmax(dim=1)
    action = torch.empty(obs.shape[0], 1)
    for k, net in enumerate(cands):
        rows = (choice == k).nonzero().squeeze(1)
        if rows.numel():
            counts[k] += rows.numel()
            action.index_copy_(0, rows, forward(net, obs.index_select(0, rows)))
    return torch.cos(2.0 * torch.acos(obs) + 0.5 * action)


def run(sel, cands, batch, seconds):
    t = 0.1 * torch.arange(batch, dtype=torch.float32)
    obs = torch.stack([torch.cos(t), torch.sin(t), torch.sin(0.7 * t)], dim=1)
    counts = [0] * len(cands)
    t0 = time.perf_counter()
    while time.perf_counter() - t0 < 0.2 * seconds:  # warm-up
        obs = meta_step(sel, cands, obs, counts)
    counts = [0] * len(cands)
    steps, t0 = 0, time.perf_counter()
    while True:
        obs = meta_step(sel, cands, obs, counts)
        steps += 1
        dt = time.perf_counter() - t0
        if dt >= seconds:
            break
    rows = steps * batch
    return {"impl": "torch", "batch": batch, "rows_per_s": rows / dt, "usage": [c / rows for c in counts]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("batches", nargs="*", type=int, default=[1, 4, 16, 64, 256, 1024, 4096])
    ap.add_argument("--seconds", type=float, default=0.5)
    ap.add_argument("--weights", help="JSON networks written by the Rust bench")
    args = ap.parse_args()
    torch.set_num_threads(1)
    sel, cands = networks(args.weights)
    with torch.inference_mode():
        for b in args.batches:
            print(json.dumps(run(sel, cands, b, args.seconds)), flush=True)


if __name__ == "__main__":
    main()
