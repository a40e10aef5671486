#!/usr/bin/env bash
# The Python package's tests as CI runs them: builds caaps-py as a user
# would install it (`pip install ./caaps-py`: maturin from PyPI as the build
# backend) into a fresh virtual environment, then runs pytest on
# caaps-py/tests/ against the installed package.
#
# The wheel is built with the `ci` profile (release with more codegen
# units: a shorter build); CAAPS_PY_PROFILE=release builds what a user gets.
# Cargo's target folder is $CARGO_TARGET_DIR, else caaps-py/target (kept
# between runs). Python itself (python3 with its headers and venv) is checked
# and installed by scripts/setup-python.sh. The from_sb3/from_torch tests
# skip without torch and Stable-Baselines3.
#
# usage: scripts/test-python.sh [extra pytest arguments]
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
scripts/setup-python.sh >/dev/null
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$root/caaps-py/target}"
work="$(mktemp -d)"
trap 'rm -rf "$work"' EXIT
python3 -m venv "$work/venv"
py="$work/venv/bin/python"
export MATURIN_PEP517_ARGS="--profile ${CAAPS_PY_PROFILE:-ci}"
echo "== pip install ./caaps-py (fresh venv, profile ${CAAPS_PY_PROFILE:-ci})"
start=$SECONDS
"$py" -m pip install --disable-pip-version-check -q ./caaps-py pytest
echo "   built and installed in $((SECONDS - start)) s"
echo "== pytest caaps-py/tests"
cd caaps-py/tests
"$py" -m pytest -q -p no:cacheprovider "$@"
