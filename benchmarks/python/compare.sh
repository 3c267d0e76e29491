#!/usr/bin/env bash
# robosync's engine against the NumPy baseline (closed_loop.py) and, when JAX is importable,
# the JAX one (closed_loop_jax.py: jit, float64) on the same closed loop and the same fleet:
# `robosync bench sim`'s grid of N followers around a leader on the paper lemniscate, paper
# gains, RK4 at 1 ms, the chaotic mask applied and removed on every 20 ms frame. Prints every
# robot-steps/s and the ratios robosync/NumPy and robosync/JAX from this one run, and checks
# that the three agree on the worst follower's final error (exit 1 when they do not).
#
# Usage: benchmarks/python/compare.sh            (from the repository root)
# Environment:
#   ROBOSYNC   the binary (default: target/release/robosync; build it with cargo build --release)
#   THREADS    robosync worker threads (default: 2)
#   SIZES      follower counts (default: "100 10000 100000")
#   DURATION_<N>  simulated seconds for N followers (defaults below: each run takes seconds)
#   PYTHON     the interpreter (default: python3); JAX is optional: without it the JAX columns
#              read "-" and a message says so
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/../.." && pwd)"
robosync="${ROBOSYNC:-$root/target/release/robosync}"
threads="${THREADS:-2}"
sizes="${SIZES:-100 10000 100000}"
python="${PYTHON:-python3}"

duration_for() {
    local var="DURATION_$1"
    if [[ -n "${!var:-}" ]]; then echo "${!var}"; return; fi
    case "$1" in
        100) echo 10 ;;
        10000) echo 1 ;;
        100000) echo 0.5 ;;
        *) echo 1 ;;
    esac
}

if [[ ! -x "$robosync" ]]; then
    echo "error: $robosync not found; build it with: cargo build --release (or set ROBOSYNC=path)" >&2
    exit 1
fi
if ! "$robosync" bench sim --help >/dev/null 2>&1; then
    echo "error: $robosync has no 'bench sim' command (robosync bench sim --robots N --duration S --threads T --json);" >&2
    echo "       rebuild from a tree that has it: cargo build --release" >&2
    exit 1
fi
if ! "$python" -c 'import numpy' 2>/dev/null; then
    echo "numpy is missing; installing it with pip" >&2
    "$python" -m pip install --quiet numpy
fi

field() { "$python" -c 'import json,sys; print(json.loads(sys.stdin.read())[sys.argv[1]])' "$1"; }
ratio() { "$python" -c 'import sys; print(f"{float(sys.argv[1]) / float(sys.argv[2]):.1f}x")' "$1" "$2"; }

if "$python" -c 'import jax' 2>/dev/null; then
    jax=1
else
    jax=0
    echo "jax is not importable by $python: the JAX columns are skipped (pip install jax, or PYTHON=an interpreter that has it)" >&2
fi

# The three runs of one size simulate the same fleet: their worst final follower errors must
# agree (to rounding; 1e-9 m leaves room for the last bit of sin and cos).
agree() { "$python" -c 'import sys; a, b = map(float, sys.argv[1:3]); sys.exit(0 if abs(a - b) <= 1e-9 else 1)' "$1" "$2"; }

status=0
printf '%-9s %-7s %-7s %14s %14s %14s %14s %13s %16s\n' followers seconds threads robosync_rs/s numpy_rs/s jax_rs/s robosync/numpy robosync/jax worst_error_m
for n in $sizes; do
    s="$(duration_for "$n")"
    rs_json="$("$robosync" bench sim --robots "$n" --duration "$s" --threads "$threads" --json)"
    np_json="$("$python" "$here/closed_loop.py" --robots "$n" --duration "$s")"
    rs="$(field robot_steps_per_s <<<"$rs_json")"
    np="$(field robot_steps_per_s <<<"$np_json")"
    rs_err="$(field worst_follower_final_error_m <<<"$rs_json")"
    np_err="$(field worst_follower_final_error_m <<<"$np_json")"
    agree "$rs_err" "$np_err" || { echo "robosync and NumPy disagree at N = $n: worst error $rs_err m vs $np_err m" >&2; status=1; }
    jx="-"; jx_ratio="-"
    if [[ "$jax" == 1 ]]; then
        jx_json="$("$python" "$here/closed_loop_jax.py" --robots "$n" --duration "$s")"
        jx="$(field robot_steps_per_s <<<"$jx_json")"
        jx_err="$(field worst_follower_final_error_m <<<"$jx_json")"
        agree "$rs_err" "$jx_err" || { echo "robosync and JAX disagree at N = $n: worst error $rs_err m vs $jx_err m" >&2; status=1; }
        jx="$(printf '%.4g' "$jx")"
        jx_ratio="$(ratio "$rs" "$jx")"
    fi
    printf '%-9s %-7s %-7s %14.4g %14.4g %14s %14s %13s %16.6g\n' "$n" "$s" "$threads" "$rs" "$np" "$jx" "$(ratio "$rs" "$np")" "$jx_ratio" "$rs_err"
done
exit "$status"
