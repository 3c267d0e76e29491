#!/usr/bin/env bash
# Safety between real robots at scale: the crossing swap (scenarios/swap.toml, [safety], aead
# over Zenoh on loopback) with N follower processes for each N in $SIZES, and per run the pose
# frames each robot sent per link period (mean and range over the nodes), the CPU time of each
# node process per simulated second (mean and largest; read from /proc every 0.5 s, so a
# node's last half second is missing) and the closest pair of centres. Prints a Markdown table.
#
# Usage: benchmarks/fleet_scale.sh      (from the repository root, after cargo build --release)
# Environment:
#   ROBOSYNC    the binary (default: target/release/robosync)
#   SIZES       follower counts (default: "10 30 60")
#   DURATION_S  simulated seconds (default: 8)
#   TIME_SCALE  simulated seconds per wall-clock second (default: 0.25: 61 processes share
#               the machine's cores)
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
robosync="${ROBOSYNC:-$root/target/release/robosync}"
sizes="${SIZES:-10 30 60}"
duration="${DURATION_S:-8}"
scale="${TIME_SCALE:-0.25}"
work="$(mktemp -d -t robosync-fleet-scale-XXXXXX)"
trap 'rm -rf "$work"' EXIT
[[ -x "$robosync" ]] || { echo "error: $robosync not found; build it with: cargo build --release" >&2; exit 1; }

echo "Machine: $(nproc) cores, load average $(cut -d' ' -f1-3 /proc/loadavg) at the start, $(date -u +%F); swap.toml, aead, ${duration} s simulated at ${scale}× real time."
echo
echo "| followers | pose frames per robot per period (mean, range) | CPU per node per simulated s (mean, largest) | closest pair | poses refused (not fresh) |"
echo "|---|---|---|---|---|"
for n in $sizes; do
    dir="$work/$n"
    mkdir -p "$dir"
    "$robosync" fleet "$root/scenarios/swap.toml" --set "fleet.followers=$n" --set "duration_s=$duration" \
        --set metrics.settle_s=4 --set output.record_period_s=0.02 --time-scale "$scale" --startup-s 10 \
        --out "$dir/run" --json >"$dir/summary.json" 2>"$dir/log" &
    fleet=$!
    : >"$dir/cpu"
    while kill -0 "$fleet" 2>/dev/null; do
        for c in $(pgrep -P "$fleet" || true); do
            # utime and stime (fields 14 and 15, clock ticks), after the command's parentheses.
            read -r u s < <(sed 's/.*) //' "/proc/$c/stat" 2>/dev/null | awk '{print $12, $13}') || continue
            echo "$c $u $s" >>"$dir/cpu"
        done
        sleep 0.5
    done
    wait "$fleet" || { echo "fleet of $n followers FAILED:" >&2; tail -20 "$dir/log" >&2; exit 1; }
    python3 - "$dir/summary.json" "$dir/cpu" "$n" "$duration" "$(getconf CLK_TCK)" <<'PY'
import json, sys
summary, cpu_file, n, duration, tck = sys.argv[1], sys.argv[2], int(sys.argv[3]), float(sys.argv[4]), float(sys.argv[5])
run = json.load(open(summary))
periods = duration / 0.02
nodes = run["nodes"]["by_node"].values()
frames = [v["stats"]["pose_frames_sent"] / periods for v in nodes]
refused = sum(v["stats"]["pose_frames_refused"] for v in run["nodes"]["by_node"].values())
accepted = sum(v["stats"]["pose_frames_accepted"] for v in run["nodes"]["by_node"].values())
last = {}
for line in open(cpu_file):
    pid, u, s = line.split()
    last[pid] = (int(u) + int(s)) / tck
cpu = [c / duration for c in last.values()]
closest = run["safety"]["min_pair_distance_m"]
print(f"| {n} | {sum(frames)/len(frames):.3f} ({min(frames):.3f}–{max(frames):.3f}) | "
      f"{sum(cpu)/len(cpu):.3f} s ({max(cpu):.3f} s; {len(cpu)} processes) | {closest:.3f} m | {refused} of {accepted + refused} |")
PY
done
