#!/usr/bin/env bash
# Fetches the MuJoCo 3.17.0 shared library for the `mujoco` feature of
# caaps-envs (the Hopper/HalfCheetah/Humanoid/Walker2d/Ant/InvertedPendulum
# environments, linked through the `mujoco-rs` crate).
#
# MuJoCo ships as `libmujoco.so.3.17.0` inside the PyPI wheel `mujoco==3.17.0`.
# This script downloads that wheel with pip (no other network access), takes
# the shared library out of it and lays out
#
#     ${CAAPS_MUJOCO_DIR:-<workspace>/.mujoco}/
#         wheels/mujoco-3.17.0-*.whl     the downloaded wheel
#         lib/libmujoco.so.3.17.0        the library (its SONAME)
#         lib/libmujoco.so -> libmujoco.so.3.17.0
#
# and prints the variable to export before building:
#
#     export MUJOCO_DYNAMIC_LINK_DIR=<dir>/lib
#
# mujoco-rs links against `$MUJOCO_DYNAMIC_LINK_DIR/libmujoco.so`; the build
# script of caaps-envs adds the same folder as an rpath of caaps-envs' own
# tests, benches and examples, so those run without LD_LIBRARY_PATH. Binaries
# of other crates that enable `caaps-envs/mujoco` need
# `LD_LIBRARY_PATH=$MUJOCO_DYNAMIC_LINK_DIR` (or an rpath of their own).
#
# Idempotent: a second run reuses the wheel and the files already there.
#
# usage: scripts/setup-mujoco.sh [--quiet]
#   --quiet   print only the export line (for `eval "$(scripts/setup-mujoco.sh --quiet)"`)
set -euo pipefail

MUJOCO_VERSION=3.17.0
LIB_NAME="libmujoco.so.${MUJOCO_VERSION}"

quiet=0
if [[ "${1:-}" == "--quiet" ]]; then
    quiet=1
fi
say() {
    if [[ $quiet -eq 0 ]]; then
        echo "$@" >&2
    fi
}

root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
dir="${CAAPS_MUJOCO_DIR:-$root/.mujoco}"
mkdir -p "$dir"
dir="$(cd "$dir" && pwd)" # absolute: mujoco-rs refuses relative paths
lib_dir="$dir/lib"
wheel_dir="$dir/wheels"
mkdir -p "$lib_dir" "$wheel_dir"

python="${PYTHON:-python3}"
if ! command -v "$python" >/dev/null 2>&1; then
    echo "setup-mujoco.sh: $python not found (set PYTHON=...); it is needed for pip" >&2
    exit 1
fi

case "$(uname -s)-$(uname -m)" in
    Linux-x86_64 | Linux-aarch64) ;;
    *)
        echo "setup-mujoco.sh: only Linux x86_64/aarch64 is supported (got $(uname -s)-$(uname -m))" >&2
        exit 1
        ;;
esac

if [[ ! -f "$lib_dir/$LIB_NAME" ]]; then
    wheel="$(ls "$wheel_dir"/mujoco-"${MUJOCO_VERSION}"-*.whl 2>/dev/null | head -n 1 || true)"
    if [[ -z "$wheel" ]]; then
        say "downloading mujoco==${MUJOCO_VERSION} from PyPI into $wheel_dir"
        # The wheel for this interpreter; failing that (a Python without a
        # mujoco 3.17.0 wheel), the CPython 3.11 one: only its C library is used.
        if ! "$python" -m pip download --quiet --no-deps --only-binary=:all: \
            --dest "$wheel_dir" "mujoco==${MUJOCO_VERSION}" >&2; then
            say "no wheel for this Python; fetching the CPython 3.11 wheel instead"
            "$python" -m pip download --quiet --no-deps --only-binary=:all: \
                --python-version 3.11 --implementation cp --abi cp311 \
                --platform "manylinux_2_28_$(uname -m)" \
                --dest "$wheel_dir" "mujoco==${MUJOCO_VERSION}" >&2
        fi
        wheel="$(ls "$wheel_dir"/mujoco-"${MUJOCO_VERSION}"-*.whl 2>/dev/null | head -n 1 || true)"
    fi
    if [[ -z "$wheel" ]]; then
        echo "setup-mujoco.sh: pip did not leave a mujoco-${MUJOCO_VERSION} wheel in $wheel_dir" >&2
        exit 1
    fi
    say "extracting $LIB_NAME from $(basename "$wheel")"
    "$python" - "$wheel" "$lib_dir" "$LIB_NAME" <<'PY'
import os, shutil, sys, zipfile

wheel, lib_dir, lib_name = sys.argv[1:4]
with zipfile.ZipFile(wheel) as z:
    members = [n for n in z.namelist() if n.rsplit("/", 1)[-1] == lib_name]
    if not members:
        sys.exit(f"setup-mujoco.sh: {lib_name} not found in {wheel}")
    tmp = os.path.join(lib_dir, lib_name + ".part")
    with z.open(members[0]) as src, open(tmp, "wb") as dst:
        shutil.copyfileobj(src, dst)
    os.chmod(tmp, 0o755)
    os.replace(tmp, os.path.join(lib_dir, lib_name))
PY
fi

# The link-time name mujoco-rs looks for.
ln -sfn "$LIB_NAME" "$lib_dir/libmujoco.so"

if [[ ! -f "$lib_dir/libmujoco.so" ]]; then
    echo "setup-mujoco.sh: $lib_dir/libmujoco.so does not resolve to a file" >&2
    exit 1
fi

say "MuJoCo ${MUJOCO_VERSION} is in $lib_dir. Before building with --features mujoco:"
echo "export MUJOCO_DYNAMIC_LINK_DIR=$lib_dir"
