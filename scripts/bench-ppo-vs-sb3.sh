#!/usr/bin/env bash
# PPO training frames per second, caaps against Stable-Baselines3, one thread
# each, side by side on one env id (issue 17's MuJoCo speed target: >= 3x).
#
#   scripts/bench-ppo-vs-sb3.sh ENV_ID [FRAMES] [HIDDEN]
#
# Both train the same policy shape (HIDDEN, default 64,64,64; value network
# [64,64]) with the same PPO settings: Table A.1's 10 epochs, gamma 0.99,
# GAE 0.95, clip 0.2 (value clip 0.2), scaled to 8000 frames per update and
# 32 minibatches, as scripts/peers/sb3_ppo_peer.py sets SB3. caaps runs
# through the command users run, `caaps train-policies` on a generated study
# config (in a temporary folder), with RAYON_NUM_THREADS=1; SB3 with
# torch.set_num_threads(1). FRAMES (default 40000) is rounded down to whole
# updates of 8000 for caaps. The two alternate ROUNDS times (default 2), and
# the fastest of each is kept, since load from other work only slows.
#
# caaps' frames/s is its frames over the time of its updates (the `fps`
# fields of the PPO curve, collection and optimisation, as SB3's `learn`
# time); SB3's is what the peer prints.
#
# Environment:
#   PEER_PYTHON   python with stable-baselines3 and gymnasium[mujoco] with
#                 mujoco==3.17.0 (default ../peers-venv/bin/python from the
#                 workspace root; scripts/setup-peers.sh --sb3 --mujoco)
#   CAAPS_BIN     the caaps binary (default: cargo build --release --features mujoco)
#   ROUNDS        alternations (default 2)
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
env_id="${1:?usage: scripts/bench-ppo-vs-sb3.sh ENV_ID [FRAMES] [HIDDEN]}"
frames="${2:-40000}"
hidden="${3:-64,64,64}"
rounds="${ROUNDS:-2}"
peer_py="${PEER_PYTHON:-$root/../peers-venv/bin/python}"
updates=$((frames / 8000))
if ((updates < 1)); then
    echo "bench-ppo-vs-sb3.sh: FRAMES must be at least 8000 (one update), got $frames" >&2
    exit 2
fi
if [[ -z "${MUJOCO_DYNAMIC_LINK_DIR:-}" ]]; then
    eval "$("$root/scripts/setup-mujoco.sh" --quiet)"
fi
export MUJOCO_DYNAMIC_LINK_DIR
export LD_LIBRARY_PATH="$MUJOCO_DYNAMIC_LINK_DIR${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
bin="${CAAPS_BIN:-}"
if [[ -z "$bin" ]]; then
    (cd "$root" && cargo build --release --features mujoco --quiet)
    bin="$root/target/release/caaps"
fi

tmp="$(mktemp -d)"
trap 'rm -rf "$tmp"' EXIT
shape="[${hidden}]"
cat > "$tmp/ppo.toml" <<EOF
name = "ppo_speed"
env = "$env_id"
seed = 0
out_dir = "$tmp/run"

[policies]
shapes = [${shape//,/, }]

[policies.trainer]
kind = "ppo"
frames_per_update = 8000
n_minibatches = 32
updates = $updates

# Not run by train-policies; a study config needs them.
[trainer]
kind = "cem"

[objective]
w = [1.0]
EOF

best_caaps=0
best_sb3=0
for ((r = 1; r <= rounds; r++)); do
    rm -rf "$tmp/run"
    RAYON_NUM_THREADS=1 "$bin" train-policies "$tmp/ppo.toml" > "$tmp/caaps.log" 2>&1 || {
        cat "$tmp/caaps.log" >&2
        exit 1
    }
    curve="$(ls "$tmp"/run/policies/*.jsonl)"
    fps="$(python3 -c '
import json, sys
rows = [json.loads(l) for l in open(sys.argv[1]) if l.strip()]
n = rows[-1]["frames"]
t = sum((b["frames"] - a) / b["fps"] for a, b in zip([0.0] + [x["frames"] for x in rows[:-1]], rows))
print(round(n / t))' "$curve")"
    echo "round $r: caaps $fps frames/s"
    ((fps > best_caaps)) && best_caaps=$fps
    line="$("$peer_py" "$root/scripts/peers/sb3_ppo_peer.py" "$env_id" "$frames" "$hidden" 1 2>/dev/null | tail -1)"
    echo "round $r: $line"
    sb3="$(sed -E 's/.*: ([0-9]+) frames\/s.*/\1/' <<< "$line")"
    ((sb3 > best_sb3)) && best_sb3=$sb3
done
python3 -c "import sys; c, s = int(sys.argv[1]), int(sys.argv[2]); print(f'| $env_id | [$hidden] | {s} | {c} | {c / s:.1f}x |')" "$best_caaps" "$best_sb3"
echo "(load: $(cut -d' ' -f1-3 /proc/loadavg))"
