#!/usr/bin/env bash
# robosync's engine against the NumPy baseline (closed_loop.py) on the same closed loop:
# a star of N followers around a leader on the paper lemniscate, paper gains, RK4 at 1 ms,
# the chaotic mask applied and removed on every 20 ms frame.
#
# Usage: benchmarks/python/compare.sh            (from the repository root)
# Environment:
#   ROBOSYNC   the binary (default: target/release/robosync; build it with cargo build --release)
#   THREADS    robosync worker threads (default: 2)
#   SIZES      follower counts (default: "100 10000 100000")
#   DURATION_<N>  simulated seconds for N followers (defaults below: each run takes seconds)
#   PYTHON     the interpreter (default: python3)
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

printf '%-8s %-8s %-8s %16s %16s %8s\n' followers seconds threads robosync_rs/s numpy_rs/s ratio
for n in $sizes; do
    s="$(duration_for "$n")"
    rs_json="$("$robosync" bench sim --robots "$n" --duration "$s" --threads "$threads" --json)"
    np_json="$("$python" "$here/closed_loop.py" --robots "$n" --duration "$s")"
    rs="$(field robot_steps_per_s <<<"$rs_json")"
    np="$(field robot_steps_per_s <<<"$np_json")"
    ratio="$("$python" -c 'import sys; print(f"{float(sys.argv[1]) / float(sys.argv[2]):.1f}")' "$rs" "$np")"
    printf '%-8s %-8s %-8s %16.4g %16.4g %7sx\n' "$n" "$s" "$threads" "$rs" "$np" "$ratio"
done
