#!/usr/bin/env bash
# The whole test suite, as CI runs it: installs OpenMPI and libclang if they
# are missing (scripts/setup-mpi.sh, Debian's packages: caaps-mpi builds
# against them), fetches the MuJoCo library if it is missing
# (scripts/setup-mujoco.sh, from PyPI), then runs every crate's tests with
# every feature.
#
# usage: scripts/test.sh [extra cargo test arguments]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
scripts/setup-mpi.sh --quiet
eval "$(scripts/setup-mujoco.sh --quiet)"
export LD_LIBRARY_PATH="${MUJOCO_DYNAMIC_LINK_DIR}${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
cargo test --workspace --all-features "$@"
# The binary without the `mpi` feature: it refuses `--mpi` and
# `[execution] evaluator = "mpi"`, saying how to rebuild.
cargo test -p caaps --features mujoco --test without_mpi "$@"
# The rover crate without its optional figure dependency (plotters).
cargo test -p caaps-obks --no-default-features --lib --tests "$@"
