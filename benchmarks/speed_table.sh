#!/usr/bin/env bash
# The README's speed table, every figure from this one run on this machine: robosync's ideal
# and [realism] kernels on 2 and 1 threads, the NumPy and (when importable) JAX baselines of
# the ideal loop, their ratios, the README sweep batched and one run at a time (ideal and with
# [realism] noise), the [safety] kernel at 10⁴ followers on 2 and 1 threads against the same
# fleet without the filter, the roofline (the engine's step loop against a minimal kernel of
# the same controller), the 50-robot crossing swap with robosync's filter and with Robotarium's
# own barrier certificate (when $ROBOTARIUM_PYTHON imports Robotarium's simulator), and the
# memory of a 10⁶-follower run. Prints Markdown tables after a line naming the machine, and last
# the front page's short table (README.md, "Speed"), every figure from this one run.
#
# Usage: benchmarks/speed_table.sh          (from the repository root, after cargo build --release)
# Environment:
#   ROBOSYNC   the binary (default: target/release/robosync)
#   PYTHON     the interpreter for the baselines (default: python3; JAX optional)
#   SIZES      follower counts (default: "100 10000 100000")
#   MILLION    followers of the memory run (default: 1000000; 0 skips it)
#   ROUNDS     runs of each figure but the memory run; the fastest is reported (default: 3)
#   ROBOTARIUM_PYTHON  an interpreter with robotarium-python-simulator (pip install
#              robotarium-python-simulator; default: $PYTHON); without it the swap row's
#              Robotarium cells read '-'
#   SWAP_S     simulated seconds of the Robotarium swap (default: 90; its robots move at 0.2 m/s)
set -euo pipefail

here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
root="$(cd "$here/.." && pwd)"
robosync="${ROBOSYNC:-$root/target/release/robosync}"
python="${PYTHON:-python3}"
sizes="${SIZES:-100 10000 100000}"
million="${MILLION:-1000000}"
rounds="${ROUNDS:-3}"
robotarium_python="${ROBOTARIUM_PYTHON:-$python}"
swap_s="${SWAP_S:-90}"
# The front page's figures (10⁴ followers); '-' where SIZES leaves 10⁴ out.
k_i1=- k_i2=- k_r1=- k_r2=- k_np=- k_jx=- k_s1=- k_s2=-
realism=(--set realism.odometry=true --set realism.slip_std=0.05)

[[ -x "$robosync" ]] || { echo "error: $robosync not found; build it with: cargo build --release" >&2; exit 1; }
"$python" -c 'import numpy' 2>/dev/null || "$python" -m pip install --quiet numpy
jax=0
if "$python" -c 'import jax' 2>/dev/null; then jax=1; else
    echo "jax is not importable by $python: its columns read '-' (pip install jax numpy in a venv, PYTHON=that venv's python)" >&2
fi

field() { "$python" -c 'import json,sys; print(json.loads(sys.stdin.read())[sys.argv[1]])' "$1"; }
# A field inside a field: `nested safety min_pair_distance_m`.
nested() { "$python" -c 'import json,sys
d = json.loads(sys.stdin.read())
for k in sys.argv[1:]: d = d[k]
print(d)' "$@"; }
sci() { "$python" -c '
import sys
if sys.argv[1] == "-": print("-"); sys.exit()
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
    if [[ "$n" == 10000 ]]; then k_i2="$a2"; k_i1="$a1"; k_r2="$b2"; k_r1="$b1"; k_np="$np"; k_jx="$jx"; fi
done
echo

# [safety] at 10⁴ followers: the followers on a line 0.5 m apart, the same fleet without and
# with the filter in one process (bench sim --safety), on 2 and 1 threads.
echo "| [safety], 10⁴ followers on a line, 1 s | without the filter | with it | with / without | closest pair | interventions |"
echo "|---|---|---|---|---|---|"
for t in 2 1; do
    # bench sim --safety runs one round of each; the run with the fastest filtered fleet counts.
    j="" best=0
    for _ in $(seq "$rounds"); do
        c="$(bench --safety --robots 10000 --duration 1 --threads "$t")"
        f="$(field robot_steps_per_s_with_filter <<<"$c")"
        if "$python" -c 'import sys; sys.exit(float(sys.argv[1]) <= float(sys.argv[2]))' "$f" "$best"; then j="$c" best="$f"; fi
    done
    w="$(field robot_steps_per_s_without_filter <<<"$j")"; f="$(field robot_steps_per_s_with_filter <<<"$j")"
    printf '| %s thread%s | %s | %s | %s | %.3f m | %s |\n' "$t" "$([[ $t == 1 ]] || echo s)" \
        "$(sci "$w")" "$(sci "$f")" "$("$python" -c 'import sys; print(f"{float(sys.argv[1]):.3f}")' "$(field ratio_with_over_without <<<"$j")")" \
        "$(nested safety min_pair_distance_m <<<"$j")" "$(nested safety filter_interventions <<<"$j")"
    if [[ "$t" == 2 ]]; then k_s2="$f"; else k_s1="$f"; fi
done
echo

# The roofline: the engine's step loop against a minimal kernel of the same controller, one
# thread, each rung a fraction of the minimal kernel.
roof="$("$robosync" bench roofline --robots 10000 --duration 1 --rounds "$rounds" --json)"
k_roof="$(field ratio <<<"$roof")"
"$python" - "$roof" <<'PY'
import json, sys
r = json.loads(sys.argv[1])
print("| roofline, 10⁴ followers, 1 s, one thread | robot-steps/s | of the minimal kernel |")
print("|---|---|---|")
for rung in r["rungs"]:
    print(f"| {rung['name']} | {rung['robot_steps_per_s']:.3g} | {rung['of_minimal']:.2f} |")
PY
echo

# The 50-robot crossing swap: robosync's [safety] filter (scenarios/swap.toml, 60 s, one
# thread) and Robotarium's central barrier certificate on the same ring (robotarium_swap.py).
sw="$("$robosync" bench sim --scenario "$root/scenarios/swap.toml" --set fleet.followers=50 \
    --set duration_s=60 --threads 1 --rounds "$rounds" --json)"
swj="$(mktemp -d)"
"$robosync" run "$root/scenarios/swap.toml" --set fleet.followers=50 --set duration_s=60 \
    --out "$swj/run" --json >"$swj/run.json"
k_sw="$(field robot_steps_per_s <<<"$sw")"
k_rb="-"; rb_json="{}"
if "$robotarium_python" -c 'import rps, cvxopt' 2>/dev/null; then
    rb_json="$("$robotarium_python" "$here/python/robotarium_swap.py" --robots 50 --duration "$swap_s")"
    k_rb="$(field robot_steps_per_s <<<"$rb_json")"
else
    echo "Robotarium's simulator is not importable by $robotarium_python: its swap cells read '-' (pip install robotarium-python-simulator, ROBOTARIUM_PYTHON=that python)" >&2
fi
"$python" - "$swj/run.json" "$rb_json" "$k_sw" "$swap_s" <<'PY'
import json, sys
run, rb, sw, swap_s = json.load(open(sys.argv[1])), json.loads(sys.argv[2]), float(sys.argv[3]), sys.argv[4]
followers = [m for m in run["robots"].values() if m["role"] == "follower"]
arrived = sum(m["error_final_m"] < 0.1 for m in followers)
print("| 50-robot crossing swap | robot-steps/s | robots at their goal (0.1 m) | closest points ahead |")
print("|---|---|---|---|")
print(f"| robosync [safety], 60 s, one thread | {sw:.3g} | {arrived} of {len(followers)} | "
      f"{run['safety']['min_pair_distance_m']:.3f} m |")
if rb:
    state = ", stopped short (deadlock)" if rb["deadlocked"] else ""
    print(f"| Robotarium's barrier certificate, {swap_s} s | {rb['robot_steps_per_s']:.3g} | "
          f"{rb['arrived']} of {rb['robots']}{state} | {rb['closest_m']:.3f} m |")
PY
rm -rf "$swj"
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

# The front page's table (README.md, "Speed"): the 10⁴-follower figures of this run.
echo
echo "README:"
echo
jxc="-"; [[ "$k_jx" != "-" ]] && jxc="$(sci "$k_jx")"
rbc="-"; [[ "$k_rb" != "-" ]] && rbc="$(sci "$k_rb") ($(ratio "$k_sw" "$k_rb") slower)"
echo "| 10⁴ followers, robot-steps/s | 1 thread | 2 threads |"
echo "|---|---|---|"
echo "| ideal kernel | $(sci "$k_i1") | $(sci "$k_i2") |"
echo "| \`[realism]\` | $(sci "$k_r1") | $(sci "$k_r2") |"
echo "| \`[safety]\` (a line 0.5 m apart) | $(sci "$k_s1") | $(sci "$k_s2") |"
echo "| NumPy, JAX (the ideal loop, one process) | $(sci "$k_np"), $jxc | |"
echo
echo "Roofline: the engine's step loop is $("$python" -c 'import sys; print(f"{float(sys.argv[1]):.2f}")' "$k_roof") of a minimal kernel of the same maths. The 50-robot swap: robosync's filter $(sci "$k_sw"), Robotarium's certificate $rbc."
