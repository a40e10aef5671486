#!/usr/bin/env bash
# Steps/s of caaps-envs next to Gymnasium 1.4.0 on the same machine, one
# environment at a time (peer, then ours), and the ratio.
#
#   peer: scripts/peers/gym_step_peer.py ENV_ID STEPS  (random actions, reset on done)
#   ours: cargo bench -p caaps-envs --bench step      (the same protocol, benches/step.rs)
#
# The machine is shared and noisy: quote ratios from one run of this script,
# not figures from different sessions.
#
# usage: scripts/bench-envs.sh [--steps N] [ENV_ID ...]
#   --steps N   steps of the Python peer per environment (default 200000)
#   ENV_ID      default: the five classic-control ids
# env: CAAPS_PEERS_VENV (default ../peers-venv, see scripts/setup-peers.sh),
#      CAAPS_PEERS (default scripts/peers)
set -euo pipefail

steps=200000
ids=()
while [[ $# -gt 0 ]]; do
    case "$1" in
        --steps)
            steps="$2"
            shift 2
            ;;
        -h | --help)
            sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'
            exit 0
            ;;
        *)
            ids+=("$1")
            shift
            ;;
    esac
done
if [[ ${#ids[@]} -eq 0 ]]; then
    ids=(CartPole-v1 Pendulum-v1 MountainCar-v0 MountainCarContinuous-v0 Acrobot-v1)
fi

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
peers="${CAAPS_PEERS:-$root/scripts/peers}"
# setup-peers.sh is idempotent and prints the venv's python last.
py="$(scripts/setup-peers.sh 2>/dev/null | tail -n 1)"
target="$(cargo metadata --no-deps --format-version 1 | "$py" -c 'import json, sys; print(json.load(sys.stdin)["target_directory"])')"

log="$(mktemp)"
trap 'rm -f "$log"' EXIT
# run CMD...: runs quietly, shows the output only when CMD fails.
run() {
    if ! "$@" >"$log" 2>&1; then
        tail -n 40 "$log" >&2
        echo "bench-envs.sh: failed: $*" >&2
        exit 1
    fi
}

echo "building the benchmark..." >&2
run cargo bench -p caaps-envs --bench step --no-run

results=()
for id in "${ids[@]}"; do
    echo "== $id" >&2
    peer_out="$("$py" -W ignore "$peers/gym_step_peer.py" "$id" "$steps" 2>/dev/null)"
    echo "   gymnasium: $peer_out" >&2
    peer_us="$(sed -n 's/.*(\([0-9.]*\) us\/step).*/\1/p' <<<"$peer_out")"
    run cargo bench -p caaps-envs --bench step -- --exact "step/$id"
    ours_ns="$("$py" - "$target/criterion/step/$id/new" <<'PY'
import json, sys
d = sys.argv[1]
mean = json.load(open(f"{d}/estimates.json"))["mean"]["point_estimate"]
elems = json.load(open(f"{d}/benchmark.json"))["throughput"]["Elements"]
print(f"{mean / elems:.2f}")
PY
)"
    echo "   caaps-envs: $ours_ns ns/step" >&2
    results+=("$id $peer_us $ours_ns")
done

echo
printf '%-26s %16s %16s %10s\n' env "gymnasium us/st" "caaps ns/step" ratio
for r in "${results[@]}"; do
    read -r id peer_us ours_ns <<<"$r"
    "$py" -c "import sys; i, p, o = sys.argv[1], float(sys.argv[2]), float(sys.argv[3]); print(f'{i:<26} {p:>16.2f} {o:>16.2f} {p * 1000 / o:>9.0f}x')" "$id" "$peer_us" "$ours_ns"
done
