#!/usr/bin/env bash
# The MPI tests, as CI runs them (after scripts/test.sh, whose build they
# reuse): installs OpenMPI if it is missing (scripts/setup-mpi.sh), then
#
# 1. caaps-mpi's test program under `mpirun -np 2` and `-np 3` (uneven
#    blocks): a CEM run, a hybrid run and the evaluation episodes
#    bit-identical with the local evaluator, and an error on the last rank
#    reaching every rank;
# 2. a small study (PPO candidates, CEM selectors, evaluation, report)
#    run locally and under `mpirun -np 2` and `-np 3 caaps run --mpi`: the
#    same report.json numbers (timings aside), the same files in the study
#    folder and no scratch folder left behind; the cascade's and the
#    budget selector's CEM, locally and over 3 and 2 ranks; and the CEM-RL
#    hybrid (gradient members and evaluations spread), over 2 and 3 ranks;
# 3. faults: rank 1 killed (SIGKILL) in the middle of CEM: mpirun returns,
#    non-zero, naming rank 1 (a hang would be caught by `timeout`), and
#    the study resumed on this machine from rank 0's checkpoint gives the
#    uninterrupted report; and the other way round, a local run killed in
#    the middle of CEM resumed under `mpirun -np 3`.
#
# usage: scripts/test-mpi.sh
set -euo pipefail
cd "$(dirname "${BASH_SOURCE[0]}")/.."
root=$(pwd)
scripts/setup-mpi.sh --quiet
eval "$(scripts/setup-mujoco.sh --quiet)"
export LD_LIBRARY_PATH="${MUJOCO_DYNAMIC_LINK_DIR}${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
# Root may run MPI programs here (CI and the project's machines run as root).
export OMPI_ALLOW_RUN_AS_ROOT=1 OMPI_ALLOW_RUN_AS_ROOT_CONFIRM=1
mpirun=(mpirun --allow-run-as-root --oversubscribe)

# The executables of `cargo test --all-features` (built by scripts/test.sh).
artifacts=$(cargo test -p caaps -p caaps-mpi --all-features --no-run --message-format=json 2>/dev/null)
pick() {
    python3 -c '
import json, sys
kind, name = sys.argv[1], sys.argv[2]
for line in sys.stdin:
    m = json.loads(line)
    t = m.get("target", {})
    # A bin target comes twice under `cargo test`: the program and its
    # unit-test harness (profile.test); the program is wanted.
    harness = m.get("profile", {}).get("test", False)
    if m.get("reason") == "compiler-artifact" and m.get("executable") and kind in t.get("kind", []) \
            and t.get("name") == name and (kind != "bin" or not harness):
        print(m["executable"]); break
' "$1" "$2" <<<"$artifacts"
}
mpi_test=$(pick test mpi)
caaps=$(pick bin caaps)
[ -x "$mpi_test" ] && [ -x "$caaps" ] || { echo "test-mpi: the test executables were not built" >&2; exit 1; }

passed=0
failed=0
check() { # name, command... (a command's output: run it through `logged`)
    local name=$1
    shift
    if "$@"; then
        echo "test $name ... ok"
        passed=$((passed + 1))
    else
        echo "test $name ... FAILED"
        failed=$((failed + 1))
    fi
}

logged() { # log file, command...: the command's output to the log file
    local log=$1
    shift
    "$@" >"$log" 2>&1 || { tail -n 20 "$log"; return 1; }
}

for n in 2 3; do
    check "caaps-mpi under mpirun -np $n" timeout 300 "${mpirun[@]}" -np "$n" "$mpi_test"
done

work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
# The ranks' scratch folders go under $TMPDIR: this run's own.
mkdir "$work/tmp"
export TMPDIR="$work/tmp"
study_config() { # epochs
    cat <<TOML
name = "mpi"
env = "Pendulum-v1"
[policies]
shapes = [[], [16]]
[policies.trainer]
kind = "ppo"
frames_per_update = 1024
updates = 3
n_minibatches = 4
[trainer]
kind = "cem"
samples = 10
elites = 3
epochs = $1
[objective]
w = [0.0, 2.0]
rollouts_per_sample = 2
[evaluation]
validation_episodes = 7
test_episodes = 7
timing_steps = 100
TOML
}
study_config 3 >"$work/short.toml"
study_config 150 >"$work/long.toml"
same_report() { python3 "$root/scripts/report-diff.py" "$1/report.json" "$2/report.json"; }
same_files() { diff <(cd "$1" && find . -type f | sort) <(cd "$2" && find . -type f | sort); }
no_scratch() { ! ls -d "$TMPDIR"/caaps-mpi-*-rank* >/dev/null 2>&1; }
with_policies() { mkdir -p "$2" && cp -r "$1/policies" "$2/"; }

# 2. The same study locally and over 2 and 3 ranks (at 2 ranks from
# scratch, PPO included; at 3 from the local run's candidates).
cd "$work"
check "local study" logged local.log "$caaps" run --quiet short.toml --out local
check "study under mpirun -np 2" logged np2.log timeout 300 "${mpirun[@]}" -np 2 "$caaps" run --quiet --mpi short.toml --out np2
with_policies local np3
check "study under mpirun -np 3" logged np3.log timeout 300 "${mpirun[@]}" -np 3 "$caaps" run --quiet --mpi short.toml --out np3
check "np 2 report.json = local" same_report local np2
check "np 3 report.json = local" same_report local np3
check "np 2 wrote the local run's files, no more" same_files local np2
check "no rank left a scratch folder" no_scratch

# The cascade's and the budget selector's CEM, on the local run's
# candidates: the same report.json over 3 and 2 ranks.
variant() { # name, [selector] table
    study_config 3 | sed "s/^name = \"mpi\"/name = \"$1\"/" >"$1.toml"
    printf '[selector]\n%b\n' "$2" >>"$1.toml"
}
variant cascade 'kind = "cascade"\ngate_hidden = [4]'
variant budget 'kind = "budget"\nbudget_min = 0.2\nbudget_max = 0.8\ncurve_points = 3'
for v in cascade:3 budget:2; do
    name=${v%:*}
    n=${v#*:}
    with_policies local "$name-local"
    with_policies local "$name-np$n"
    check "$name study, local" logged "$name-local.log" "$caaps" run --quiet "$name.toml" --out "$name-local"
    check "$name study under mpirun -np $n" logged "$name-np$n.log" timeout 300 "${mpirun[@]}" -np "$n" "$caaps" run --quiet --mpi "$name.toml" --out "$name-np$n"
    check "$name np $n report.json = local" same_report "$name-local" "$name-np$n"
done

# The CEM-RL hybrid (its gradient members and its members' evaluations
# spread over the ranks), on the local run's candidates: 10 members, 5 of
# them gradient members, uneven over 3 ranks; the same report.json over 2
# and 3 ranks.
study_config 3 | sed -e 's/^name = "mpi"/name = "hybrid"/' \
    -e 's/^kind = "cem"$/kind = "hybrid"\npg_steps = 1\n[trainer.cem]/' >hybrid.toml
grep -q '^kind = "hybrid"' hybrid.toml
for d in hybrid-local hybrid-np2 hybrid-np3; do with_policies local "$d"; done
check "hybrid study, local" logged hybrid-local.log "$caaps" run --quiet hybrid.toml --out hybrid-local
for n in 2 3; do
    check "hybrid study under mpirun -np $n" logged "hybrid-np$n.log" timeout 300 "${mpirun[@]}" -np "$n" "$caaps" run --quiet --mpi hybrid.toml --out "hybrid-np$n"
    check "hybrid np $n report.json = local" same_report hybrid-local "hybrid-np$n"
done

# 3. Faults.
with_policies local whole
check "uninterrupted local study (long)" logged whole.log "$caaps" run --quiet long.toml --out whole
wait_for() { for _ in $(seq 600); do [ -e "$1" ] && return 0; sleep 0.1; done; return 1; }
rank_pid() { # rank: the pid of that rank's caaps
    for p in $(pgrep -x caaps); do
        if tr '\0' '\n' <"/proc/$p/environ" 2>/dev/null | grep -qx "OMPI_COMM_WORLD_RANK=$1"; then
            echo "$p"
            return 0
        fi
    done
    return 1
}
killed_rank() {
    with_policies local killed
    timeout 120 "${mpirun[@]}" -np 2 "$caaps" run --quiet --mpi long.toml --out killed >killed.log 2>&1 &
    local job=$! start end rc=0
    wait_for killed/selectors/w0/checkpoint.json || return 1
    local rank0
    rank0=$(rank_pid 0) || return 1
    kill -9 "$(rank_pid 1)" || return 1
    start=$(date +%s.%N)
    wait "$job" || rc=$?
    end=$(date +%s.%N)
    echo "  mpirun returned $rc, $(python3 -c "print(f'{$end - $start:.1f}')") s after rank 1 was killed"
    # Rank 0, blocked in a collective step with the dead rank, is ended
    # by the MPI runtime: wait for it (a hang would be caught here).
    for _ in $(seq 300); do kill -0 "$rank0" 2>/dev/null || break; sleep 0.1; done
    if kill -0 "$rank0" 2>/dev/null; then
        echo "  rank 0 ($rank0) still runs 30 s after mpirun returned"
        return 1
    fi
    end=$(date +%s.%N)
    echo "  rank 0 gone $(python3 -c "print(f'{$end - $start:.1f}')") s after rank 1 was killed"
    # non-zero, not the timeout's 124, and rank 1 named
    [ "$rc" -ne 0 ] && [ "$rc" -ne 124 ] && grep -q "rank 1" killed.log
}
check "killed rank ends the MPI job" killed_rank
check "resumed locally from rank 0's checkpoint" logged resumed.log "$caaps" run --quiet long.toml --out killed
check "resumed report.json = uninterrupted" same_report whole killed
killed_local() {
    with_policies local local_killed
    "$caaps" run --quiet long.toml --out local_killed >local_killed.log 2>&1 &
    local job=$!
    wait_for local_killed/selectors/w0/checkpoint.json || return 1
    kill -9 "$job"
    wait "$job" 2>/dev/null || true
    [ ! -e local_killed/report.json ]
}
check "local run killed in CEM" killed_local
check "resumed under mpirun -np 3" logged local_resumed.log timeout 300 "${mpirun[@]}" -np 3 "$caaps" run --quiet --mpi long.toml --out local_killed
check "MPI-resumed report.json = uninterrupted" same_report whole local_killed
# The killed job left rank 1's scratch folder; the next MPI run on that
# study (every stage reused) replaces it and removes it at the end.
check "MPI run on the finished study" logged again.log timeout 300 "${mpirun[@]}" -np 2 "$caaps" run --quiet --mpi long.toml --out killed
check "its report.json unchanged" same_report whole killed
check "no rank left a scratch folder after the resumes" no_scratch
echo "$passed passed, $failed failed"
[ "$failed" -eq 0 ]
