#!/usr/bin/env bash
# Live streaming checked by a client nobody here wrote: the Python `websockets` package
# speaking foxglove.websocket.v1 (tests/python/foxglove_live.py; the Foxglove SDK's server
# negotiates it under its current name, foxglove.sdk.v1) connects to
# `robosync run --live` on loopback, subscribes to the leader's pose and state channels and
# decodes them; at least 50 poses must arrive and each must equal the run's timeseries.csv
# row of its simulated time to 1e-9 m (the messages carry the recorded f64 values). Then a
# follower node's own server, and `robosync fleet --live`: one server for the whole fleet,
# whose leader's and follower's poses must equal the fleet run's timeseries.csv to 1e-9 m,
# and whose /link/frames (every frame the nodes seal or open) must pair each frame the
# follower accepted with the one the leader sealed, the x decoded equal to the x sealed.
# Every process this script starts is stopped by its pid; every step is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."

# shellcheck source=.ci/lib.sh
source .ci/lib.sh live

echo "== live interop: Python websockets client on foxglove.websocket.v1"
venv="${CARGO_TARGET_DIR:-target}/live-interop-venv"
[ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
timeout 600 "$venv/bin/pip" install --quiet "websockets>=12,<16"
py="$venv/bin/python"

bin=$(robosync_bin)
port=$(free_port)

# The paper run, played at 10× real time (5 s of playback).
"$bin" run --out "$work/run" --live="127.0.0.1:$port" --time-scale 10 \
    >"$work/run.txt" 2>"$work/run.log" &
run=$!
pids+=("$run")
# The client connects 3 s after the start: the run waits for it and plays from t = 0.
sleep 3
timeout 150 "$py" tests/python/foxglove_live.py "ws://127.0.0.1:$port" leader "$work/got.json" \
    --seconds 120 || { echo "client FAILED"; cat "$work/run.log"; exit 1; }
wait "$run" || { echo "robosync run --live FAILED"; cat "$work/run.log"; exit 1; }

"$py" - "$work/got.json" "$work/run/timeseries.csv" <<'PY'
import csv, json, sys
got = json.load(open(sys.argv[1]))
rows = {}
with open(sys.argv[2]) as f:
    for r in csv.DictReader(f):
        rows[round(float(r["t_s"]), 9)] = (float(r["leader.x_m"]), float(r["leader.y_m"]))
assert got["schemas"]["/robots/leader/pose"] == ["foxglove.PoseInFrame", "jsonschema", "json"], got["schemas"]
assert got["schemas"]["/tf"][0] == "foxglove.FrameTransform", got["schemas"]
# The paper run is a chaos run: its cipher trace plays on /link/frames.
assert got["schemas"]["/link/frames"] == ["robosync.LinkFrame", "jsonschema", "json"], got["schemas"]
assert len(got["frames"]) >= 50, f"only {len(got['frames'])} link frames"
pairs = got["pairs"]
assert len(pairs) >= 50, f"only {len(pairs)} pose messages with their state"
worst = 0.0
for p in pairs:
    x, y = rows[round(p["t_s"], 9)]
    worst = max(worst, abs(p["x"] - x), abs(p["y"] - y), abs(p["state_x_m"] - x))
    assert p["frame_id"] == "world", p
ts = [p["t_s"] for p in pairs]
assert ts == sorted(ts), "poses out of order"
assert worst <= 1e-9, worst
# Connected 3 s after the start, the client still gets the run from its first instant, and
# the server ends it with a close frame.
assert ts[0] == 0.0, f"the first pose is at t = {ts[0]} s, not 0"
assert got["closed_by_server_frame"], "the server dropped the connection without a close frame"
print(f"live interop: {len(pairs)} live poses of the leader (t = {ts[0]:.2f}…{ts[-1]:.2f} s) decoded by "
      f"the Python websockets client (subprotocol {got['subprotocol']}); largest difference to timeseries.csv {worst:.1e} m (≤ 1e-9 m)")
PY

# A follower node on a robot: `robosync follower --live` next to its leader over Zenoh on
# loopback, 10 s of simulated time at 2× real time. The same client decodes the follower's
# live poses, which must equal the rows of the node's own record (--record) to 1e-9 m.
zport=$(free_port)
lport=$(free_port)
while [ "$lport" = "$zport" ] || [ "$lport" = "$port" ]; do lport=$(free_port); done
ep="tcp/127.0.0.1:$zport"
origin=$(( $(date +%s%N) + 3000000000 ))
common=(--set 'link.cipher="none"' --fleet liveci --time-scale 2 --origin-unix-ns "$origin" --duration-s 10)
"$bin" leader "${common[@]}" --listen "$ep" 2>"$work/leader.log" &
pids+=($!)
"$bin" follower --id follower "${common[@]}" --connect "$ep" --live="127.0.0.1:$lport" \
    --record "$work/follower.json" 2>"$work/follower.log" &
follower=$!
pids+=("$follower")
timeout 60 "$py" tests/python/foxglove_live.py "ws://127.0.0.1:$lport" follower "$work/node.json" \
    --seconds 30 || { echo "client FAILED"; cat "$work/follower.log"; exit 1; }
wait "$follower" || { echo "follower FAILED"; cat "$work/follower.log" "$work/leader.log"; exit 1; }
"$py" - "$work/node.json" "$work/follower.json" <<'PY' || { cat "$work/follower.log"; exit 1; }
import json, sys
got = json.load(open(sys.argv[1]))
rec = json.load(open(sys.argv[2]))
s = rec["series"]
rows = {round(t, 9): (x, y) for t, x, y in zip(s["t_s"], s["x_m"], s["y_m"])}
pairs = got["pairs"]
assert len(pairs) >= 50, f"only {len(pairs)} pose messages with their state"
worst = 0.0
for p in pairs:
    x, y = rows[round(p["t_s"], 9)]
    worst = max(worst, abs(p["x"] - x), abs(p["y"] - y))
assert worst <= 1e-9, worst
print(f"live interop: {len(pairs)} live poses of a follower node (t = {pairs[0]['t_s']:.2f}…{pairs[-1]['t_s']:.2f} s) "
      f"decoded; largest difference to the node's record {worst:.1e} m (≤ 1e-9 m)")
PY

# The whole fleet through one server: `robosync fleet --live` (leader and follower as child
# processes, each handing the rows it records to the fleet's server over a pipe), 6 s of
# simulated time at 2× real time. One connection subscribes to both robots' poses and states;
# each pose must equal the fleet run's timeseries.csv row of its simulated time to 1e-9 m.
fport=$(free_port)
"$bin" fleet --set duration_s=6 --set metrics.settle_s=2 --time-scale 2 --startup-s 2 \
    --live="127.0.0.1:$fport" --out "$work/fleet" >"$work/fleet.txt" 2>"$work/fleet.log" &
fleet=$!
pids+=("$fleet")
timeout 90 "$py" tests/python/foxglove_live.py "ws://127.0.0.1:$fport" leader,follower "$work/fleet.json" \
    --seconds 60 || { echo "client FAILED"; cat "$work/fleet.log"; exit 1; }
wait "$fleet" || { echo "robosync fleet --live FAILED"; cat "$work/fleet.log"; exit 1; }
"$py" - "$work/fleet.json" "$work/fleet/timeseries.csv" <<'PY' || { cat "$work/fleet.log"; exit 1; }
import csv, json, sys
got = json.load(open(sys.argv[1]))
with open(sys.argv[2]) as f:
    rows = {round(float(r["t_s"]), 9): r for r in csv.DictReader(f)}
worst, counts = 0.0, {}
for robot, pairs in got["by_robot"].items():
    assert len(pairs) >= 50, f"{robot}: only {len(pairs)} pose messages with their state"
    for p in pairs:
        r = rows[round(p["t_s"], 9)]
        x, y = float(r[f"{robot}.x_m"]), float(r[f"{robot}.y_m"])
        worst = max(worst, abs(p["x"] - x), abs(p["y"] - y), abs(p["state_x_m"] - x))
        assert p["frame_id"] == "world", p
    counts[robot] = len(pairs)
assert got["schemas"]["/robots/follower/pose"][0] == "foxglove.PoseInFrame", got["schemas"]
assert worst <= 1e-9, worst
print(f"live interop: robosync fleet --live, one connection: {counts} live poses decoded; "
      f"largest difference to the fleet's timeseries.csv {worst:.1e} m (≤ 1e-9 m)")
# Every frame the nodes seal or open: the follower decodes the x the leader sealed.
assert got["schemas"]["/link/frames"] == ["robosync.NodeLinkFrame", "jsonschema", "json"], got["schemas"]
frames = got["frames"]
sealed = {f["sequence"]: f for f in frames if f["node"] == "leader" and f["outcome"] == "sealed"}
accepted = [f for f in frames if f["node"] == "follower" and f["outcome"] == "accepted"]
assert len(sealed) >= 50 and len(accepted) >= 50, (len(sealed), len(accepted))
paired, fworst = 0, 0.0
for f in accepted:
    assert (f["from"], f["to"], f["cipher"]) == ("leader", "follower", "chaos"), f
    s = sealed.get(f["sequence"])
    if s is not None:
        fworst = max(fworst, abs(f["decrypted_x_m"] - s["plain_x_m"]))
        assert f["length_bytes"] == s["length_bytes"] and f["wire_x_m"] == s["wire_x_m"], (f, s)
        paired += 1
assert paired >= 50, paired
assert fworst <= 1e-9, fworst
print(f"live interop: /link/frames of the fleet: {len(sealed)} frames sealed by the leader, "
      f"{len(accepted)} accepted by the follower, {paired} paired by sequence number; largest "
      f"difference between the x decoded and the x sealed {fworst:.1e} m (≤ 1e-9 m)")
PY
