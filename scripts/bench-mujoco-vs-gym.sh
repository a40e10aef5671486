#!/usr/bin/env bash
# Steps/s of caaps-envs' MuJoCo environments against Gymnasium's, one env id
# at a time, the Rust bench and the Python peer back to back (the machine is
# shared and noisy: compare ratios taken in the same minute).
#
#   scripts/bench-mujoco-vs-gym.sh [ENV_ID ...]
#
# Environment:
#   MUJOCO_DYNAMIC_LINK_DIR  as printed by scripts/setup-mujoco.sh (set here if unset)
#   PEER_PYTHON              python with gymnasium==1.4.0, gymnasium[mujoco], mujoco==3.17.0
#                            (default /work/peers-venv-mj/bin/python)
#   PEER_STEPS               steps of the peer run (default 20000)
#   CAAPS_PEERS              folder of gym_step_peer.py (default <workspace>/../shared/peers)
#   ROUNDS                   alternations of Rust and Python per id (default 3); the
#                            fastest of each is kept, as load from other work only slows
#
# Prints one line per id: Rust us/step (criterion's median estimate),
# Gymnasium us/step, and the ratio of steps/s (Rust / Gymnasium).
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -z "${MUJOCO_DYNAMIC_LINK_DIR:-}" ]]; then
    eval "$("$root/scripts/setup-mujoco.sh" --quiet)"
fi
export MUJOCO_DYNAMIC_LINK_DIR
peer_py="${PEER_PYTHON:-/work/peers-venv-mj/bin/python}"
peer_steps="${PEER_STEPS:-20000}"
peers="${CAAPS_PEERS:-$root/../shared/peers}"
rounds="${ROUNDS:-3}"

ids=("$@")
if [[ ${#ids[@]} -eq 0 ]]; then
    ids=(Hopper-v5 HalfCheetah-v5 Humanoid-v5 Walker2d-v5 Ant-v5 InvertedPendulum-v5)
fi

cd "$root"
cargo bench -p caaps-envs --features mujoco --bench mujoco_step --no-run >/dev/null 2>&1 ||
    cargo bench -p caaps-envs --features mujoco --bench mujoco_step --no-run

to_us() { # "<value> <unit>" -> microseconds
    awk -v v="$1" -v u="$2" 'BEGIN {
        if (u == "ns") v /= 1000; else if (u == "ms") v *= 1000; else if (u == "s") v *= 1e6;
        printf "%.2f", v }'
}

printf "%-22s %12s %12s %8s\n" "env" "rust us/step" "gym us/step" "ratio"
min() { awk -v a="$1" -v b="$2" 'BEGIN { print (a == "" || b + 0 < a + 0) ? b : a }'; }

for id in "${ids[@]}"; do
    rust_us=""
    gym_us=""
    for _ in $(seq "$rounds"); do
        line="$(cargo bench -q -p caaps-envs --features mujoco --bench mujoco_step -- "mujoco_step/$id\$" 2>/dev/null |
            grep -A1 -E "mujoco_step/$id" | grep -E "time:" | head -n 1)"
        # time:   [lo unit mid unit hi unit]
        read -r mid unit < <(echo "$line" | sed -E 's/.*\[([^ ]+) ([^ ]+) ([^ ]+) ([^ ]+) .*/\3 \4/')
        rust_us="$(min "$rust_us" "$(to_us "$mid" "$unit")")"
        gym_line="$("$peer_py" "$peers/gym_step_peer.py" "$id" "$peer_steps" 2>/dev/null | grep "steps/s")"
        gym_us="$(min "$gym_us" "$(echo "$gym_line" | sed -E 's/.*\(([0-9.]+) us\/step\).*/\1/')")"
    done
    ratio="$(awk -v r="$rust_us" -v g="$gym_us" 'BEGIN { printf "%.2f", g / r }')"
    printf "%-22s %12s %12s %7sx\n" "$id" "$rust_us" "$gym_us" "$ratio"
done
