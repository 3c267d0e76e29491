#!/usr/bin/env bash
# Does live streaming keep up? `robosync fleet --live` with FOLLOWERS follower processes (and
# the leader) at 50 Hz (step_s = record_period_s = link.period_s = 0.02 s: every control step
# records and publishes its pose), real time, run twice on the same machine in one go:
#   none  no client connected (the server encodes nothing: nobody subscribed);
#   slow  a client that subscribes to every channel and reads one message per DELAY_MS
#         (benchmarks/python/live_slow_client.py), far slower than the fleet publishes, so
#         its bounded send queue on the server must drop.
# For each: the control loops' steps and missed deadlines (a step that starts more than one
# period late, summed over the nodes' records), their largest lateness, the rows the nodes
# handed to the server through their feeds, the messages the server queued for the client
# and those the client received (the difference is what the server dropped).
#
#   benchmarks/live_fleet.sh [FOLLOWERS=100] [DURATION_S=20]
# Environment: ROUNDS (default 2: none, slow, none, slow — interleaved, so that a change of
# the machine's load hits both cases alike), STARTUP_S (default 30: the nodes' Zenoh sessions connect before t = 0),
# DELAY_MS (default 1), ROBOSYNC_BIN (default: the release build), OUT (a folder to keep the
# runs in; default a temporary one). Prints a table, then the figures as one JSON line.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh live-bench

followers=${1:-100}
duration=${2:-20}
startup=${STARTUP_S:-30}
rounds=${ROUNDS:-2}
delay=${DELAY_MS:-1}
out=${OUT:-$work}
mkdir -p "$out"

venv="${CARGO_TARGET_DIR:-target}/live-interop-venv"
[ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
timeout 600 "$venv/bin/pip" install --quiet "websockets>=12,<16"
py="$venv/bin/python"
bin=$(robosync_bin)

# The paper preset's leader and generated followers (a fleet made by --set replaces the
# preset's follower), everything at 50 Hz.
sets=(--set "fleet.followers=$followers" --set step_s=0.02 --set output.record_period_s=0.02
      --set link.period_s=0.02 --set "duration_s=$duration" --set metrics.settle_s=0
      --set "output.recorded_followers=$followers")

run_case() {
    local name=$1 client=$2 port
    port=$(free_port)
    echo "== $name: $followers followers at 50 Hz for $duration s, live on 127.0.0.1:$port" >&2
    "$bin" fleet "${sets[@]}" --startup-s "$startup" --live="127.0.0.1:$port" \
        --out "$out/$name" --json >"$out/$name.json" 2>"$out/$name.log" &
    local fleet=$!
    pids+=("$fleet")
    if [ "$client" = yes ]; then
        timeout $((startup + duration + 600)) "$py" benchmarks/python/live_slow_client.py \
            "ws://127.0.0.1:$port" --delay-ms "$delay" >"$out/$name.client.json" &
        local c=$!
        pids+=("$c")
    fi
    wait "$fleet" || { echo "robosync fleet FAILED ($name)"; tail -20 "$out/$name.log"; exit 1; }
    if [ "$client" = yes ]; then wait "$c"; fi
}

load_before=$(cut -d' ' -f1-3 /proc/loadavg)
for r in $(seq "$rounds"); do
    run_case "none$r" no
    run_case "slow$r" yes
done
load_after=$(cut -d' ' -f1-3 /proc/loadavg)

"$py" - "$out" "$followers" "$delay" "$rounds" "$load_before" "$load_after" <<'PY'
import json, os, sys
out, followers, delay, rounds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3]), int(sys.argv[4])
res = {"followers": followers, "rate_hz": 50, "client_delay_ms": delay, "cpus": os.cpu_count(),
       "load_average_before": sys.argv[5], "load_average_after": sys.argv[6], "cases": {}}
for name in [f"{c}{r}" for r in range(1, rounds + 1) for c in ("none", "slow")]:
    s = json.load(open(os.path.join(out, f"{name}.json")))
    nodes = s["nodes"]["by_node"]
    steps = sum(n["stats"]["steps"] for n in nodes.values())
    missed = sum(n["stats"]["missed_deadlines"] for n in nodes.values())
    late_nodes = sum(1 for n in nodes.values() if n["stats"]["missed_deadlines"] > 0)
    worst = max(n["stats"]["max_lateness_s"] for n in nodes.values())
    live = s["live"]
    case = {"nodes": len(nodes), "steps": steps, "missed_deadlines": missed, "nodes_with_missed": late_nodes,
            "max_lateness_ms": worst * 1e3, "rows_recorded": live["rows_recorded"],
            "rows_served": live["rows_served"], "messages_to_client": live["messages_logged"]}
    cpath = os.path.join(out, f"{name}.client.json")
    if os.path.exists(cpath):
        c = json.load(open(cpath))
        case["client_received"] = c["received"]
        case["client_channels"] = c["channels"]
        case["server_dropped"] = live["messages_logged"] - c["received"]
    res["cases"][name] = case
print(f"{followers} followers + leader at 50 Hz; client reads one message per {delay} ms; "
      f"{os.cpu_count()} CPUs, load average {sys.argv[5]} before, {sys.argv[6]} after")
print(f"{'case':>6} {'nodes':>5} {'steps':>8} {'missed':>7} {'late nodes':>10} {'max late ms':>11} "
      f"{'rows served/recorded':>21} {'msgs to client':>14} {'received':>9} {'dropped':>8}")
for name, c in res["cases"].items():
    print(f"{name:>6} {c['nodes']:>5} {c['steps']:>8} {c['missed_deadlines']:>7} {c['nodes_with_missed']:>10} "
          f"{c['max_lateness_ms']:>11.1f} {str(c['rows_served']) + '/' + str(c['rows_recorded']):>21} "
          f"{c['messages_to_client']:>14} {c.get('client_received', '-'):>9} {c.get('server_dropped', '-'):>8}")
print(json.dumps(res))
PY
