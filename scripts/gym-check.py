#!/usr/bin/env python3
"""Independent replay of a caaps study in Gymnasium's own environments.

Loads the model files of a study folder with numpy (its own reader of the
`caaps-mlp` safetensors format, no Rust code), runs every single policy and
every meta-policy (argmax selector over the candidates, `min_dwell`
hysteresis) deterministically in `gymnasium.make(env)` on fresh seeds, and
compares the mean undiscounted returns with the study's `report.json`.

    usage: scripts/gym-check.py STUDY_DIR [--episodes N] [--seed S]
                                [--training-seed K] [--json OUT]
           scripts/gym-check.py --model FILE --env ID [--episodes N] [--seed S]

The second form replays one policy model file alone (a trained candidate
before its study is evaluated, say) and prints its mean return with the
95% interval, with nothing to compare against.

Episodes are reset with seeds S, S+1, ..., S+N-1 (default 100 episodes from
20_000_000, disjoint from the study's own seeds). A row agrees when
|gym mean - report mean| <= sqrt(ci_report^2 + ci_gym^2) (Student-t 95%
half-widths). Exit code: 0 if every row agrees, 1 if one does not, 2 on a
usage or loading error. A multi-seed study (`seeds` in report.json) is
checked folder by folder (STUDY_DIR/seed<k>/), or only seed K.

Run it with the venv of `scripts/setup-peers.sh` (`--mujoco` for the MuJoCo
ids): gymnasium==1.4.0 and numpy, plus mujoco==3.17.0 for MuJoCo.
"""

import argparse
import decimal
import json
import math
import re
import sys
from pathlib import Path

try:
    import numpy as np
except ImportError:
    print("gym-check: numpy is missing: run `scripts/setup-peers.sh`, then this script with the "
          "venv python it prints", file=sys.stderr)
    sys.exit(2)

MUJOCO_IDS = {"Hopper-v5", "HalfCheetah-v5", "Humanoid-v5", "Walker2d-v5", "Ant-v5",
              "InvertedPendulum-v5", "Humanoid-v5-45obs"}
# caaps-envs/src/mujoco/mod.rs: Humanoid-v5 without the four extra observation parts.
ENV_KWARGS = {"Humanoid-v5-45obs": ("Humanoid-v5", dict(
    include_cinert_in_observation=False, include_cvel_in_observation=False,
    include_qfrc_actuator_in_observation=False, include_cfrc_ext_in_observation=False))}
DTYPES = {"F32": "<f4", "F64": "<f8"}


class CheckError(Exception):
    """A problem with the study folder or the environment (exit code 2)."""


def make_env(env_id):
    """`gymnasium.make` of a caaps env id, with a clear message if a package is missing."""
    hint = "scripts/setup-peers.sh" + (" --mujoco" if env_id in MUJOCO_IDS else "")
    try:
        import gymnasium
        if env_id in MUJOCO_IDS:
            import mujoco  # noqa: F401
            import gymnasium.envs.mujoco  # noqa: F401
    except ImportError as e:
        raise CheckError(f"{e}: run `{hint}` and use the venv python it prints") from e
    if gymnasium.__version__ != "1.4.0":
        print(f"warning: gymnasium {gymnasium.__version__}, the study's envs follow 1.4.0",
              file=sys.stderr)
    gym_id, kwargs = ENV_KWARGS.get(env_id, (env_id, {}))
    return gymnasium.make(gym_id, **kwargs)


def read_safetensors(path):
    """The `__metadata__` strings and the tensors (numpy arrays) of a safetensors file."""
    raw = path.read_bytes()
    n = int.from_bytes(raw[:8], "little")
    try:
        header = json.loads(raw[8:8 + n])
    except ValueError as e:
        raise CheckError(f"{path}: not a readable safetensors file ({e}); truncated?") from e
    meta = header.pop("__metadata__", None) or {}
    data = memoryview(raw)[8 + n:]
    tensors = {}
    for name, t in header.items():
        if t["dtype"] not in DTYPES:
            raise CheckError(f"{path}: tensor {name} has dtype {t['dtype']}; F32 or F64 expected")
        lo, hi = t["data_offsets"]
        if len(raw) < 8 + n or hi > len(data):
            raise CheckError(f"{path}: truncated safetensors file (tensor {name})")
        tensors[name] = np.frombuffer(data[lo:hi], dtype=DTYPES[t["dtype"]]).reshape(t["shape"])
    return meta, tensors


class Mlp:
    """A `caaps-mlp` network (caaps-core/src/model.rs, mlp.rs), evaluated in float32."""

    def __init__(self, path, kind):
        self.meta, t = read_safetensors(path)
        m = self.meta
        keys = ("kind", "obs_dim", "out_dim", "hidden", "activation", "head", "normalizer")
        if (m.get("format"), m.get("format_version")) != ("caaps-mlp", "1") or any(
                k not in m for k in keys):
            raise CheckError(f"{path}: not a caaps-mlp version 1 model file")
        if m["kind"] != kind:
            raise CheckError(f"{path}: a {m['kind']} file, a {kind} was expected")
        self.obs_dim, self.out_dim = int(m["obs_dim"]), int(m["out_dim"])
        self.hidden = [int(h) for h in json.loads(m["hidden"])]
        self.activation, self.head = m["activation"], m["head"]
        heads = ("gaussian", "categorical", "linear")
        if self.activation not in ("tanh", "relu") or self.head not in heads:
            raise CheckError(f"{path}: unknown activation {self.activation} or head {self.head}")
        sizes = [self.obs_dim] + self.hidden + [self.out_dim]
        self.layers = []
        for k, (fi, fo) in enumerate(zip(sizes[:-1], sizes[1:])):
            w, b = t.get(f"layers.{k}.weight"), t.get(f"layers.{k}.bias")
            if w is None or b is None or w.shape != (fo, fi) or b.shape != (fo,):
                raise CheckError(f"{path}: layers.{k} missing or not of shape [{fo}, {fi}]")
            self.layers.append((w.astype(np.float32), b.astype(np.float32)))
        self.flops = sum(2 * fi * fo for fi, fo in zip(sizes[:-1], sizes[1:]))
        self.norm = None
        if m["normalizer"] == "true":
            if "obs_norm.mean" not in t or "obs_norm.var" not in t:
                raise CheckError(f"{path}: normalizer true but obs_norm.mean/var missing")
            mean, var = t["obs_norm.mean"].astype(np.float64), t["obs_norm.var"].astype(np.float64)
            # normalizer.rs refresh(): mean and 1/sqrt(var + 1e-8) computed in f64, kept as f32.
            self.norm = (mean.astype(np.float32), (1.0 / np.sqrt(var + 1e-8)).astype(np.float32))

    def forward(self, obs):
        """Outputs for a raw observation: normalise (clip to +-10), hidden layers, linear last."""
        x = np.asarray(obs, dtype=np.float64).astype(np.float32)
        if self.norm is not None:
            x = np.clip((x - self.norm[0]) * self.norm[1], np.float32(-10), np.float32(10))
        last = len(self.layers) - 1
        for k, (w, b) in enumerate(self.layers):
            x = w @ x + b
            if k < last:
                x = np.tanh(x) if self.activation == "tanh" else np.maximum(x, np.float32(0))
        return x

    def act(self, obs):
        """The deterministic action: argmax of the logits, else the raw (Gaussian mean) output."""
        out = self.forward(obs)
        return argmax(out) if self.head == "categorical" else out


def argmax(x):
    """First index of the largest value; NaN never wins (caaps-core/src/math.rs `argmax`)."""
    return int(np.argmax(np.where(np.isnan(x), -np.inf, x)))


class Agent:
    """SinglePolicyAgent (no selector), or MetaPolicy in argmax mode with min_dwell
    (caaps-core/src/agent.rs `choose`). `act` returns the action, the candidate, the FLOPs."""

    def __init__(self, policies, selector=None, min_dwell=1):
        self.policies, self.selector, self.min_dwell = policies, selector, max(1, min_dwell)
        self.current, self.held = None, 0

    def begin_episode(self):
        self.current, self.held = None, 0

    def act(self, obs):
        if self.selector is None:
            return self.policies[0].act(obs), 0, self.policies[0].flops
        flops = 0
        if self.current is not None and self.held < self.min_dwell:
            self.held += 1  # the dwell holds the choice; the selector is not run
        else:
            k = argmax(self.selector.forward(obs))
            self.held = 1 if k != self.current else self.held + 1
            self.current, flops = k, self.selector.flops
        p = self.policies[self.current]
        return p.act(obs), self.current, flops + p.flops


def t975(df):
    """0.975 quantile of Student's t (the table and expansion of math.rs `t975`)."""
    table = [12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
             2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
             2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423]
    if df <= 0:
        return math.inf
    if df <= 30:
        return table[df - 1]
    z, v = 1.959963984540054, float(df)
    g1, g2 = (z**3 + z) / 4, (5 * z**5 + 16 * z**3 + 3 * z) / 96
    g3 = (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / 384
    return z + g1 / v + g2 / v**2 + g3 / v**3


def run(env, agent, seeds, k):
    """Episode returns, usage fractions of the k candidates and mean FLOPs per step."""
    returns, usage, flops, steps = [], np.zeros(k), 0, 0
    for s in seeds:
        obs, _ = env.reset(seed=s)
        agent.begin_episode()
        ret, done = 0.0, False
        while not done:
            action, chosen, f = agent.act(obs)
            obs, reward, terminated, truncated, _ = env.step(action)
            ret += float(reward)
            usage[chosen] += 1
            flops, steps = flops + f, steps + 1
            done = terminated or truncated
        returns.append(ret)
    x = np.array(returns)
    std = float(x.std(ddof=1)) if len(x) > 1 else 0.0
    ci = t975(len(x) - 1) * std / math.sqrt(len(x)) if len(x) > 1 else math.inf
    return dict(mean=float(x.mean()), ci95=ci, std=std, n=len(x),
                usage=(usage / max(steps, 1)).tolist(), flops=flops / max(steps, 1))


def rust_f64(x):
    """Rust's `format!("{x}")` of an f64: shortest round-trip digits, no exponent, 1.0 -> "1"."""
    r = repr(float(x))
    if "e" in r:
        r = format(decimal.Decimal(r), "f")
    return r[:-2] if r.endswith(".0") else r


def shape_stem(hidden):
    """caaps-pg/src/ppo.rs `shape_stem`: policy_linear, policy_64, policy_64x64."""
    return "policy_" + ("x".join(map(str, hidden)) if hidden else "linear")


def num(v, null):
    """A report.json number; serde_json writes NaN and infinities as null."""
    return null if v is None else float(v)


def compare(row, rep_mean, rep_ci, gym):
    """Fills the comparison fields of a result row."""
    rep_mean, rep_ci = num(rep_mean, math.nan), num(rep_ci, math.inf)  # ci95 null: n < 2
    diff = gym["mean"] - rep_mean
    tol = math.hypot(rep_ci, gym["ci95"])
    row.update(report=dict(mean=rep_mean, ci95=rep_ci), gym=gym, diff=diff, tolerance=tol,
               verdict="agree" if abs(diff) <= tol else "DISAGREE")
    return row


def selector_kind(report, c):
    """The selector kind of a meta-policy row (explicit field, else "trainer (kind)")."""
    for src in (c, report):
        v = src.get("selector_kind", src.get("selector"))
        v = v.get("kind") if isinstance(v, dict) else v
        if isinstance(v, str):
            return v
    m = re.search(r"\((\w+)\)\s*$", c.get("trainer", ""))
    return m.group(1) if m else "mlp"


def load_policy(folder, b, env_id, dims, log):
    """The model file of baseline `b` (its `file`, else policies/<shape_stem>.safetensors)."""
    path = folder / (b.get("file") or f"policies/{shape_stem(b.get('shape', []))}.safetensors")
    if not path.exists():
        raise CheckError(f"{path}: model file of {b['name']} not found")
    p = Mlp(path, "policy")
    if (p.obs_dim, p.out_dim) != dims or p.head == "linear":
        raise CheckError(f"{path}: {p.obs_dim} -> {p.out_dim} ({p.head}) does not fit {env_id}")
    name = p.meta.get("name") or "[" + ",".join(map(str, p.hidden)) + "]"
    if name != b["name"] or p.meta.get("env_id", env_id) != env_id:
        log(f"warning: {path} holds {name} for {p.meta.get('env_id')}, report.json says "
            f"{b['name']} for {env_id}")
    return p


def check_folder(folder, report, seeds, log):
    """Replays one study folder; returns its result rows and the candidates' names."""
    env_id, bl = report.get("env"), report.get("baselines") or []
    if not env_id or not bl:
        raise CheckError(f"{folder}/report.json has no `env` or no `baselines`")
    env = make_env(env_id)
    space = env.action_space
    obs_dim = env.observation_space.shape[0]
    dims = (obs_dim, int(space.n) if hasattr(space, "n") else space.shape[0])
    # The candidates in order: top-level `candidates`, else the baselines with `candidate: true`.
    names = report.get("candidates")
    if not names or any(n not in [b["name"] for b in bl] for n in names):
        names = [b["name"] for b in bl if b.get("candidate", True)]
    policies = {b["name"]: load_policy(folder, b, env_id, dims, log) for b in bl}
    rows = []
    for b in bl:
        p = policies[b["name"]]
        log(f"  {b['name']} ...")
        row = dict(name=b["name"], kind="policy", candidate=b["name"] in names, flops=p.flops,
                   flops_report=b.get("flops"))
        gym = run(env, Agent([p]), seeds, 1)
        del gym["usage"]
        rows.append(compare(row, b["return_mean"], b.get("return_ci95"), gym))
    for c in report.get("caaps") or []:
        w, kind = c["w"], selector_kind(report, c)
        row = dict(name=f"CAAPS w={rust_f64(w)}", kind="meta", w=w,
                   flops_report=c.get("total_flops"), usage_report=c.get("usage"))
        if kind != "mlp":
            rows.append(dict(row, skipped=f"selector kind {kind} not supported"))
            continue
        path = folder / (c.get("selector_file") or f"selectors/w{rust_f64(w)}/selector.safetensors")
        if not path.exists():
            raise CheckError(f"{path}: selector of w={rust_f64(w)} not found")
        sel = Mlp(path, "selector")
        if (sel.obs_dim, sel.out_dim) != (obs_dim, len(names)):
            raise CheckError(f"{path}: {sel.obs_dim} -> {sel.out_dim} scores, "
                             f"{obs_dim} -> {len(names)} expected")
        if json.loads(sel.meta.get("candidates", "null")) not in (None, names):
            log(f"warning: {path} was trained over {sel.meta['candidates']}, not {names}")
        dwell = int(c.get("min_dwell") or sel.meta.get("min_dwell") or 1)
        log(f"  {row['name']} (min_dwell {dwell}) ...")
        gym = run(env, Agent([policies[n] for n in names], sel, dwell), seeds, len(names))
        row.update(min_dwell=dwell, flops=gym["flops"], usage_gym=gym.pop("usage"))
        rows.append(compare(row, c["return_mean"], c.get("return_ci95"), gym))
    env.close()
    return rows, names


def seed_folders(root, report, only):
    """(training seed, folder, report) of every folder to check."""
    if not report.get("seeds"):
        if only is not None:
            raise CheckError(f"{root}/report.json is not a multi-seed study (no `seeds`)")
        return [(None, root, report)]
    # The training seed of entry i: its protocol's, else the top-level list's, else folder order.
    found = sorted(int(m.group(1)) for p in root.iterdir()
                   if p.is_dir() and (m := re.fullmatch(r"seed(\d+)", p.name)))
    top = (report.get("protocol") or {}).get("training_seeds") or found
    out = []
    for i, entry in enumerate(report["seeds"]):
        own = (entry.get("protocol") or {}).get("training_seeds") or []
        k = own[0] if len(own) == 1 else top[i] if i < len(top) else i
        folder = root / f"seed{k}"
        f = folder / "report.json"
        out.append((k, folder, json.loads(f.read_text()) if f.exists() else entry))
    if only is not None:
        out = [x for x in out if str(x[0]) == str(only)]
        if not out:
            raise CheckError(f"no training seed {only} in {root}/report.json")
    return out


def finite(v):
    """`v` with NaN and infinities as null, for strict JSON."""
    if isinstance(v, dict):
        return {k: finite(x) for k, x in v.items()}
    if isinstance(v, list):
        return [finite(x) for x in v]
    return None if isinstance(v, float) and not math.isfinite(v) else v


def print_table(rows, cand_names):
    """The comparison table of one folder."""
    print(f"{'name':<16} {'FLOPs/step':>10} {'report.json return':>20} {'gymnasium return':>20} "
          f"{'diff':>9}  verdict")
    for r in rows:
        flops = r.get("flops_report") if r["kind"] == "meta" else r["flops"]
        flops = "-" if flops is None else f"{flops:.1f}" if r["kind"] == "meta" else str(flops)
        if "skipped" in r:
            print(f"{r['name']:<16} {flops:>10}  skipped: {r['skipped']}")
            continue
        rep, gym = (f"{r[s]['mean']:10.2f} ± {r[s]['ci95']:7.2f}" for s in ("report", "gym"))
        print(f"{r['name']:<16} {flops:>10} {rep:>20} {gym:>20} {r['diff']:9.2f}  {r['verdict']}")
        if r["kind"] == "policy" and r.get("flops_report") not in (None, r["flops"]):
            print(f"{'':<16} FLOPs in report.json: {r['flops_report']} (file: {r['flops']})")
        if r["kind"] == "meta":
            u = lambda v: " / ".join(f"{x:.3f}" for x in v) if v else "-"  # noqa: E731
            print(f"{'':<16} usage ({' / '.join(cand_names)}): report.json {u(r['usage_report'])}, "
                  f"gymnasium {u(r['usage_gym'])}; gymnasium FLOPs/step {r['flops']:.1f}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("study_dir", type=Path, metavar="STUDY_DIR", nargs="?")
    ap.add_argument("--model", type=Path, metavar="FILE", help="replay this policy file alone")
    ap.add_argument("--env", metavar="ID", help="with --model: its environment id")
    ap.add_argument("--episodes", type=int, default=100, metavar="N", help="episodes per row")
    ap.add_argument("--seed", type=int, default=20_000_000, metavar="S", help="first reset seed")
    ap.add_argument("--training-seed", metavar="K", help="only the folder seed<K> (multi-seed)")
    ap.add_argument("--json", type=Path, metavar="OUT", help="also write the comparison as JSON")
    a = ap.parse_args(argv)
    if a.episodes < 1:
        ap.error("--episodes must be at least 1")
    log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
    seeds = [a.seed + i for i in range(a.episodes)]
    if (a.model is None) == (a.study_dir is None):
        ap.error("give STUDY_DIR, or --model FILE with --env ID")
    if a.model is not None:
        if a.env is None:
            ap.error("--model needs --env ID")
        try:
            agent = Agent([Mlp(a.model, "policy")])
            r = run(make_env(a.env), agent, seeds, 1)
        except (CheckError, OSError, ValueError) as e:
            print(f"gym-check: {e}", file=sys.stderr)
            return 2
        print(f"{a.model} in gymnasium {a.env}: mean return {r['mean']:.1f} +- {r['ci95']:.1f} "
              f"(std {r['std']:.1f}, {r['n']} episodes, seeds {a.seed}..{seeds[-1]})")
        return 0
    try:
        report = json.loads((a.study_dir / "report.json").read_text())
        runs = []
        for k, folder, rep in seed_folders(a.study_dir, report, a.training_seed):
            log(f"{folder}: {rep.get('env')}, {a.episodes} episodes from seed {a.seed}")
            rows, names = check_folder(folder, rep, seeds, log)
            runs.append(dict(training_seed=k, dir=str(folder), env=rep.get("env"), rows=rows))
            print(f"\n== {folder} ({rep.get('env')}; report.json: its test episodes; "
                  f"gymnasium: {a.episodes} episodes, seeds {a.seed}..{seeds[-1]})")
            print_table(rows, names)
    except KeyError as e:
        print(f"gym-check: a field is missing in report.json: {e}", file=sys.stderr)
        return 2
    except (CheckError, OSError, ValueError) as e:
        print(f"gym-check: {e}", file=sys.stderr)
        return 2
    ok = all(r.get("verdict", "agree") == "agree" for run_ in runs for r in run_["rows"])
    bad = sum(r.get("verdict") == "DISAGREE" for run_ in runs for r in run_["rows"])
    print(f"\n{'all rows agree' if ok else f'{bad} row(s) DISAGREE'}")
    if a.json:
        out = dict(study=str(a.study_dir), episodes=a.episodes, seed=a.seed, all_agree=ok,
                   runs=runs)
        a.json.write_text(json.dumps(finite(out), indent=2, allow_nan=False) + "\n")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
