#!/usr/bin/env bash
# Sets up the Python peers of scripts/peers/ (what a user would run instead of
# caaps, for side-by-side benchmarks) in a virtual environment outside the
# repository:
#
#     ${CAAPS_PEERS_VENV:-../peers-venv}    (relative paths: from the workspace root)
#
# Always: gymnasium==1.4.0 and numpy (gym_step_peer.py, caaps_numpy_peer.py).
#   --sb3      also stable-baselines3 (sb3_ppo_peer.py; pulls PyTorch, several GB)
#   --mujoco   also gymnasium[mujoco] with mujoco==3.17.0 (the MuJoCo ids)
#   --torch    also the CPU build of PyTorch (torch_meta_peer.py): from
#              https://download.pytorch.org/whl/cpu, else plain PyPI `torch`
#              when that index is unreachable (then it may pull CUDA wheels)
#
# Idempotent: an existing venv is reused, and a group whose packages already
# import at the right version is not reinstalled. Needs python3 with venv and
# PyPI (the only network access besides the PyTorch index of --torch). Prints
# the venv's python at the end.
#
# usage: scripts/setup-peers.sh [--sb3] [--mujoco] [--torch]
set -euo pipefail

GYMNASIUM_VERSION=1.4.0
MUJOCO_VERSION=3.17.0

sb3=0
mujoco=0
torch=0
for arg in "$@"; do
    case "$arg" in
        --sb3) sb3=1 ;;
        --mujoco) mujoco=1 ;;
        --torch) torch=1 ;;
        -h | --help)
            sed -n '2,/^set -euo/p' "$0" | sed '$d; s/^# \{0,1\}//'
            exit 0
            ;;
        *)
            echo "setup-peers.sh: unknown argument '$arg' (try --help)" >&2
            exit 2
            ;;
    esac
done

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${CAAPS_PEERS_VENV:-../peers-venv}"
case "$venv" in
    /*) ;;
    *) venv="$root/$venv" ;;
esac
py="$venv/bin/python"

if [[ ! -x "$py" ]]; then
    echo "creating venv $venv" >&2
    python3 -m venv "$venv"
fi
venv="$(cd "$venv" && pwd)"
py="$venv/bin/python"

# has CODE: true when CODE runs in the venv without error.
has() { "$py" -c "$1" >/dev/null 2>&1; }

pip_install() {
    echo "installing into $venv: $*" >&2
    "$py" -m pip install --disable-pip-version-check -q "$@"
}

if has "import gymnasium, numpy; assert gymnasium.__version__ == '$GYMNASIUM_VERSION'"; then
    echo "gymnasium $GYMNASIUM_VERSION and numpy: present" >&2
else
    pip_install "gymnasium==$GYMNASIUM_VERSION" numpy
fi

if [[ $mujoco -eq 1 ]]; then
    if has "import mujoco, gymnasium.envs.mujoco; assert mujoco.__version__ == '$MUJOCO_VERSION'"; then
        echo "mujoco $MUJOCO_VERSION: present" >&2
    else
        pip_install "gymnasium[mujoco]==$GYMNASIUM_VERSION" "mujoco==$MUJOCO_VERSION"
    fi
fi

if [[ $torch -eq 1 ]]; then
    if has "import torch"; then
        echo "torch: present" >&2
    # Few retries on the CPU index, so that an unreachable one falls back soon.
    elif ! pip_install --retries 1 --timeout 20 \
        --index-url https://download.pytorch.org/whl/cpu torch; then
        echo "the PyTorch CPU index is unreachable; trying PyPI torch" >&2
        pip_install torch
    fi
fi

if [[ $sb3 -eq 1 ]]; then
    if has "import stable_baselines3"; then
        echo "stable-baselines3: present" >&2
    else
        # Keep gymnasium at the pinned version while pip resolves SB3.
        pip_install stable-baselines3 "gymnasium==$GYMNASIUM_VERSION"
    fi
fi

"$py" -c "import gymnasium, numpy; print(f'gymnasium {gymnasium.__version__}, numpy {numpy.__version__}')" >&2
echo "$py"
