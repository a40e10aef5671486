#!/usr/bin/env bash
# Sets up Python for the caaps Python package (caaps-py/): python3 with its
# headers and venv module (Debian's python3-dev and python3-venv, installed
# with apt when missing), then a virtual environment with maturin, numpy,
# gymnasium and pytest from PyPI:
#
#     ${CAAPS_PY_VENV:-../py-venv}    (relative paths: from the workspace root)
#
# Idempotent: an existing venv is reused and packages already importable are
# not reinstalled. Prints the venv's python at the end.
#
# usage: scripts/setup-python.sh [VENV]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
venv="${1:-${CAAPS_PY_VENV:-../py-venv}}"
case "$venv" in
    /*) ;;
    *) venv="$root/$venv" ;;
esac

py3="$(command -v python3 || true)"
need_apt=0
if [[ -z "$py3" ]]; then
    need_apt=1
elif ! "$py3" -c 'import sysconfig, os, sys; h = sysconfig.get_paths()["include"]; sys.exit(0 if os.path.exists(os.path.join(h, "Python.h")) else 1)' 2>/dev/null; then
    need_apt=1
elif ! "$py3" -c 'import venv, ensurepip' 2>/dev/null; then
    need_apt=1
fi
if [[ "$need_apt" == 1 ]]; then
    echo "installing python3-dev python3-venv with apt" >&2
    export DEBIAN_FRONTEND=noninteractive
    apt-get update -qq >&2
    apt-get install -y -qq python3 python3-dev python3-venv >&2
    py3="$(command -v python3)"
fi

if [[ ! -x "$venv/bin/python" ]]; then
    echo "creating venv $venv" >&2
    "$py3" -m venv "$venv"
fi
py="$venv/bin/python"
if ! "$py" -c 'import maturin, numpy, gymnasium, pytest' >/dev/null 2>&1 \
    && ! { "$py" -c 'import numpy, gymnasium, pytest' >/dev/null 2>&1 && [[ -x "$venv/bin/maturin" ]]; }; then
    echo "installing into $venv: maturin numpy gymnasium pytest" >&2
    "$py" -m pip install --disable-pip-version-check -q "maturin>=1.7,<2" numpy "gymnasium==1.4.0" pytest >&2
fi
echo "$py"
