#!/usr/bin/env bash
# Fuzzes every cargo-fuzz target in fuzz/ for a bounded time and fails if
# any of them crashes (a panic, an abort, an out-of-memory or a timeout).
# Installs cargo-fuzz if missing; uses the nightly toolchain if rustup has
# one, else the stable one with RUSTC_BOOTSTRAP=1 (cargo-fuzz needs nightly
# flags). Inputs found are added to fuzz/corpus/<target>/ (minimise with
# `cargo fuzz cmin`), starting from the valid inputs of fuzz/seeds/<target>/
# and the format's tokens in fuzz/dicts/<target>.dict; a crash is written to fuzz/artifacts/<target>/, where
# tests/fuzz_corpus.rs replays it on stable once it is fixed.
#
# usage: scripts/fuzz.sh [seconds-per-target] [target...]
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
secs="${1:-60}"
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then
    targets=(study_config model_file checkpoint rover_config trace)
fi
if ! cargo fuzz --version >/dev/null 2>&1; then
    echo "== installing cargo-fuzz"
    cargo install cargo-fuzz --locked
fi
if rustup toolchain list 2>/dev/null | grep -q '^nightly'; then
    fuzz() { cargo +nightly fuzz "$@"; }
else
    fuzz() { RUSTC_BOOTSTRAP=1 cargo fuzz "$@"; }
fi
# No sanitizer: the workspace forbids unsafe code, so what is looked for is
# panics, aborts, unbounded allocations and hangs, which libFuzzer catches
# without one (cargo-fuzz keeps debug assertions and overflow checks on).
echo "== building the fuzz targets"
fuzz build -s none
failed=()
for t in "${targets[@]}"; do
    echo "== fuzzing $t for ${secs}s"
    mkdir -p "fuzz/corpus/$t" "fuzz/artifacts/$t"
    extra=()
    if [ -f "fuzz/dicts/$t.dict" ]; then
        extra+=("-dict=fuzz/dicts/$t.dict")
    fi
    # Inputs up to 16 KiB: the small seeds cover the formats, and mutating
    # the 190 KB PPO checkpoint or a whole trace episode is 50x slower.
    case "$t" in
        checkpoint | trace) extra+=("-max_len=16384") ;;
    esac
    if ! fuzz run -s none "$t" "fuzz/corpus/$t" "fuzz/seeds/$t" -- \
        -max_total_time="$secs" -rss_limit_mb=2048 -timeout=5 -report_slow_units=2 \
        "${extra[@]}" -print_final_stats=1 2>&1 | tail -n 25; then
        failed+=("$t")
    fi
done
if [ ${#failed[@]} -gt 0 ]; then
    echo "fuzzing found crashes in: ${failed[*]} (inputs in fuzz/artifacts/)" >&2
    exit 1
fi
echo "no crash in ${targets[*]}"
