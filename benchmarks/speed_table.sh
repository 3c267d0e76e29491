#!/usr/bin/env bash
# The README's speed table, every figure from this one run on this machine: robosync's ideal
# and [realism] kernels on 2 and 1 threads, the NumPy and (when importable) JAX baselines of
# the ideal loop, their ratios, the README sweep batched and one run at a time (ideal and with
# [realism] noise), and the memory of a 10⁶-follower run. Prints a Markdown table (paste it into README.md) after a
# line naming the machine.
#
# Usage: benchmarks/speed_table.sh          (from the repository root, after cargo build --release)
# Environment:
#   ROBOSYNC   the binary (default: target/release/robosync)
#   PYTHON     the interpreter for the baselines (default: python3; JAX optional)
#   SIZES      follower counts (default: "100 10000 100000")
#   MILLION    followers of the memory run (default: 1000000; 0 skips it)
#   ROUNDS     runs of each figure but the memory run; the fastest is reported (default: 3)
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
robosync="${ROBOSYNC:-$root/target/release/robosync}"
python="${PYTHON:-python3}"
sizes="${SIZES:-100 10000 100000}"
million="${MILLION:-1000000}"
rounds="${ROUNDS:-3}"
realism=(--set realism.odometry=true --set realism.slip_std=0.05)

[[ -x "$robosync" ]] || { echo "error: $robosync not found; build it with: cargo build --release" >&2; exit 1; }
"$python" -c 'import numpy' 2>/dev/null || "$python" -m pip install --quiet numpy
jax=0
if "$python" -c 'import jax' 2>/dev/null; then jax=1; else
    echo "jax is not importable by $python: its columns read '-' (pip install jax numpy in a venv, PYTHON=that venv's python)" >&2
fi

field() { "$python" -c 'import json,sys; print(json.loads(sys.stdin.read())[sys.argv[1]])' "$1"; }
sci() { "$python" -c '
import sys
v = float(sys.argv[1]); e = len(str(int(v))) - 1 if v >= 1 else 0
m = v / 10 ** e
sup = str.maketrans("0123456789-", "⁰¹²³⁴⁵⁶⁷⁸⁹⁻")
print(f"{m:.1f} × 10{str(e).translate(sup)}")' "$1"; }
ratio() { "$python" -c 'import sys; r = float(sys.argv[1]) / float(sys.argv[2]); print(f"{r:.2f}×" if r < 10 else f"{r:.0f}×")' "$1" "$2"; }
duration_for() { case "$1" in 100) echo 10 ;; 10000) echo 1 ;; 100000) echo 0.5 ;; *) echo 0.5 ;; esac; }
bench() { "$robosync" bench sim --json "$@"; }
# The fastest of $rounds runs of a baseline (robot-steps/s), as `bench sim --rounds` reports.
baseline() {
    local best=0 r
    for _ in $(seq "$rounds"); do
        r="$("$python" "$@" | field robot_steps_per_s)"
        best="$("$python" -c 'import sys; print(max(float(sys.argv[1]), float(sys.argv[2])))' "$best" "$r")"
    done
    echo "$best"
}

cpu="$(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2- | sed 's/^ *//')"
isa="$(bench --robots 8 --duration 0.01 | field instruction_set)"
echo "Machine: $cpu, $(nproc) cores, kernel build $isa, load average $(cut -d' ' -f1-3 /proc/loadavg) at the start, $(date -u +%F); every figure the fastest of $rounds runs but the memory run's."
echo
echo "| followers | simulated | ideal, 2 threads | ideal, 1 thread | 1 → 2 threads | realism, 2 threads | realism, 1 thread | realism / ideal | NumPy | JAX | robosync / NumPy | robosync / JAX | worst follower error, t = 0 → end |"
echo "|---|---|---|---|---|---|---|---|---|---|---|---|---|"
for n in $sizes; do
    s="$(duration_for "$n")"
    i2="$(bench --robots "$n" --duration "$s" --threads 2 --rounds "$rounds")"
    i1="$(bench --robots "$n" --duration "$s" --threads 1 --rounds "$rounds")"
    r2="$(bench --robots "$n" --duration "$s" --threads 2 --rounds "$rounds" "${realism[@]}")"
    r1="$(bench --robots "$n" --duration "$s" --threads 1 --rounds "$rounds" "${realism[@]}")"
    np="$(baseline "$here/python/closed_loop.py" --robots "$n" --duration "$s")"
    jx="-"
    if [[ "$jax" == 1 ]]; then
        jx="$(baseline "$here/python/closed_loop_jax.py" --robots "$n" --duration "$s")"
    fi
    a2="$(field robot_steps_per_s <<<"$i2")"; a1="$(field robot_steps_per_s <<<"$i1")"
    b2="$(field robot_steps_per_s <<<"$r2")"; b1="$(field robot_steps_per_s <<<"$r1")"
    e0="$(field worst_follower_start_error_m <<<"$i2")"; e1="$(field worst_follower_final_error_m <<<"$i2")"
    jxs="-"; jxr="-"
    if [[ "$jx" != "-" ]]; then jxs="$(sci "$jx")"; jxr="$(ratio "$a2" "$jx")"; fi
    printf '| %s | %s s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %s | %.3f → %.3f m |\n' \
        "$n" "$s" "$(sci "$a2")" "$(sci "$a1")" "$(ratio "$a2" "$a1")" "$(sci "$b2")" "$(sci "$b1")" \
        "$(ratio "$b2" "$a2")" "$(sci "$np")" "$jxs" "$(ratio "$a2" "$np")" "$jxr" "$e0" "$e1"
done
echo
if "$robosync" bench sweep --help >/dev/null 2>&1; then
    "$robosync" bench sweep --rounds "$rounds"
    echo
    echo "with [realism] (odometry, slip, encoder and pose noise; every point its own noise seed):"
    "$robosync" bench sweep --rounds "$rounds" --set realism.odometry=true --set realism.slip_std=0.05 \
        --set realism.encoder_noise_std_radps=0.05 --set realism.pose_noise_std_m=0.01
    echo
fi
if [[ "$million" != 0 ]]; then
    m="$(bench --robots "$million" --duration 0.2 --threads 2)"
    printf '%s followers, 0.2 s: %s robot-steps/s on 2 threads, %.0f bytes of engine state per robot, resident set +%.0f MiB (%.0f bytes per robot).\n' \
        "$million" "$(sci "$(field robot_steps_per_s <<<"$m")")" "$(field state_bytes_per_robot <<<"$m")" \
        "$("$python" -c 'import sys; print(float(sys.argv[1]) / 1048576)' "$(field peak_rss_delta_bytes <<<"$m")")" \
        "$(field peak_rss_delta_bytes_per_robot <<<"$m")"
fi
