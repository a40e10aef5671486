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
#                            (default ../peers-venv-mj/bin/python from the workspace root)
#   PEER_STEPS               steps of the peer run (default 20000)
#   CAAPS_PEERS              folder of gym_step_peer.py (default scripts/peers)
#   ROUNDS                   alternations of Rust and Python per id (default 3); the
#                            fastest of each is kept, as load from other work only slows
#
# Prints one line per id, twice: by wall-clock time, then by CPU time of the
# stepping thread (robust to other work on the machine). Rust us/step is
# criterion's median estimate (bench groups mujoco_step and mujoco_step_cpu);
# Gymnasium us/step is what gym_step_peer.py prints, for the CPU figure run
# with time.perf_counter replaced by time.thread_time. The ratio is of
# steps/s, Rust over Gymnasium.
set -euo pipefail

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [[ -z "${MUJOCO_DYNAMIC_LINK_DIR:-}" ]]; then
    eval "$("$root/scripts/setup-mujoco.sh" --quiet)"
fi
export MUJOCO_DYNAMIC_LINK_DIR
peer_py="${PEER_PYTHON:-$root/../peers-venv-mj/bin/python}"
peer_steps="${PEER_STEPS:-20000}"
peers="${CAAPS_PEERS:-$root/scripts/peers}"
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

min() { awk -v a="$1" -v b="$2" 'BEGIN { print (a == "" || b + 0 < a + 0) ? b : a }'; }

# rust_us GROUP ID: criterion's median estimate in microseconds.
rust_us() {
    local line mid unit
    line="$(cargo bench -q -p caaps-envs --features mujoco --bench mujoco_step -- "$1/$2\$" 2>/dev/null |
        grep -A1 -E "$1/$2" | grep -E "time:" | head -n 1)"
    # time:   [lo unit mid unit hi unit]
    read -r mid unit < <(echo "$line" | sed -E 's/.*\[([^ ]+) ([^ ]+) ([^ ]+) ([^ ]+) .*/\3 \4/')
    to_us "$mid" "${unit%(cpu)}"
}

# gym_us CLOCK ID: the peer's us/step, CLOCK = perf_counter (wall) or thread_time (cpu).
gym_us() {
    "$peer_py" -c 'import runpy, sys, time
clock = sys.argv[1]
time.perf_counter = getattr(time, clock)
sys.argv = sys.argv[2:]
runpy.run_path(sys.argv[0], run_name="__main__")' "$1" "$peers/gym_step_peer.py" "$2" "$peer_steps" 2>/dev/null |
        grep "steps/s" | sed -E 's/.*\(([0-9.]+) us\/step\).*/\1/'
}

for clock in wall cpu; do
    echo "== $clock time (best of $rounds)"
    printf "%-22s %12s %12s %8s\n" "env" "rust us/step" "gym us/step" "ratio"
    for id in "${ids[@]}"; do
        r=""
        g=""
        for _ in $(seq "$rounds"); do
            if [[ $clock == wall ]]; then
                r="$(min "$r" "$(rust_us mujoco_step "$id")")"
                g="$(min "$g" "$(gym_us perf_counter "$id")")"
            else
                r="$(min "$r" "$(rust_us mujoco_step_cpu "$id")")"
                g="$(min "$g" "$(gym_us thread_time "$id")")"
            fi
        done
        ratio="$(awk -v r="$r" -v g="$g" 'BEGIN { printf "%.2f", g / r }')"
        printf "%-22s %12s %12s %7sx\n" "$id" "$r" "$g" "$ratio"
    done
done
