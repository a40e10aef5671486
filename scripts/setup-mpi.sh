#!/usr/bin/env bash
# Installs what the `mpi` feature (caaps-mpi, the rsmpi crate) needs on a
# Debian machine: OpenMPI 4.1 (`libopenmpi-dev openmpi-bin`: the library,
# its headers and `mpirun`) and `libclang-dev` (rsmpi's bindings are made
# by bindgen at build time). Idempotent, and quiet when everything is
# already there; run as root (CI and this project's machines are).
#
# usage: scripts/setup-mpi.sh [--quiet]
set -euo pipefail
quiet=${1:-}
packages=(libopenmpi-dev openmpi-bin libclang-dev)
missing=()
for p in "${packages[@]}"; do
    if ! dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed"; then
        missing+=("$p")
    fi
done
if [ ${#missing[@]} -eq 0 ]; then
    [ "$quiet" = "--quiet" ] || echo "setup-mpi: ${packages[*]} already installed ($(mpirun --version | head -n 1))"
    exit 0
fi
echo "setup-mpi: installing ${missing[*]}" >&2
export DEBIAN_FRONTEND=noninteractive
apt-get update -qq >&2
apt-get install -y -qq "${missing[@]}" >&2
echo "setup-mpi: $(mpirun --version | head -n 1)" >&2
