#!/usr/bin/env bash
# MuJoCo ROSbots (docs/physics.md): installs mujoco and eclipse-zenoh from PyPI into a venv,
# runs the physics tests (model values against docs/physics.md, wheel odometry against the
# ground truth), then a short lockstep physics fleet twice — `robosync fleet` starting
# robosync-physics beside a leader and a follower, every robot a MuJoCo body driven over ROS 2
# — checks that the summary names the MuJoCo plant and the physics stepped every robot, and
# that the two runs are identical. Every step is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."

start=$(date +%s)
# shellcheck source=.ci/lib.sh
source .ci/lib.sh physics
bin=$(realpath "$(robosync_bin)")
# After .ci/python-package.sh the package (the physics subpackage and the robosync-physics
# entry point with it) is installed in python/target/venv: add the physics extra's packages
# there. Without that venv (a local run), a venv of its own and the package from python/ on
# PYTHONPATH, with the extension built in place (maturin develop) unless it is there.
if [ -x python/target/venv/bin/python ]; then
    venv="$PWD/python/target/venv"
    timeout 600 "$venv/bin/pip" install --quiet "mujoco>=3.2" "eclipse-zenoh==1.10.2" "mcap>=1.2,<2" "websockets>=12,<16" pytest
    py="$venv/bin/python"
    "$venv/bin/robosync-physics" --help >/dev/null   # the entry point of the package
else
    venv="${CARGO_TARGET_DIR:-target}/physics-venv"
    case "$venv" in /*) ;; *) venv="$PWD/$venv" ;; esac
    [ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
    timeout 600 "$venv/bin/pip" install --quiet "mujoco>=3.2" "eclipse-zenoh==1.10.2" "mcap>=1.2,<2" "websockets>=12,<16" numpy pytest
    py="$venv/bin/python"   # not realpath: that would leave the venv
    if ! ls python/robosync/_robosync*.so >/dev/null 2>&1; then
        timeout 600 "$venv/bin/pip" install --quiet "maturin>=1.9,<2"
        (cd python && VIRTUAL_ENV="$venv" CARGO_TARGET_DIR="$PWD/target" \
            timeout 1800 "$venv/bin/maturin" develop --quiet --skip-install)
    fi
    export PYTHONPATH="$PWD/python"
fi
installed=$(date +%s)

echo "== physics tests (pytest python/tests/test_physics.py)"
ROBOSYNC="$bin" timeout 300 "$py" -m pytest python/tests/test_physics.py -q -p no:cacheprovider

echo "== without mujoco, robosync-physics exits 2 with the command that installs it"
set +e
msg=$(timeout 60 "$py" -c 'import sys; sys.modules["mujoco"] = None
from robosync.physics.process import main
sys.exit(main(["--listen", "tcp/127.0.0.1:1", "--robot", "name=r"]))' 2>&1)
rc=$?
set -e
echo "$msg (exit status $rc)"
[ "$rc" -eq 2 ] && grep -q "pip install './python\[physics\]'" <<<"$msg" \
    || { echo "expected exit status 2 and the install command"; exit 1; }

echo "== a lockstep physics fleet, twice (the runs must be identical)"
export ROBOSYNC_PHYSICS="$py" ROBOSYNC_PHYSICS_ARGS="-m robosync.physics"
for run in 1 2; do
    mcap=(); [ "$run" = 2 ] && mcap=(--mcap)   # the second also records physics.mcap
    timeout 300 "$bin" fleet scenarios/rosbot-physics.toml --set duration_s=4 \
        --set metrics.settle_s=2 --out "$work/run$run" --json "${mcap[@]}" >"$work/run$run.json" \
        2>"$work/run$run.log" || { echo "fleet run $run FAILED"; cat "$work/run$run.log"; exit 1; }
done
# Lockstep repeats exactly: the physics, the commands and, since a turn starts only once
# the frames of the turns before it have arrived, every frame each node opens
# (docs/physics.md, Lockstep). The two runs' ground truth and time series must be equal.
python3 - "$work/run1" "$work/run2" <<'PY'
import csv, sys
a, b = (list(csv.reader(open(f"{d}/truth.csv")))[1:] for d in sys.argv[1:3])
assert len(a) == len(b) and len(a) > 0, (len(a), len(b))
diff = [max(abs(float(p) - float(q)) for p, q in zip(x[2:], y[2:])) for x, y in zip(a, b)]
parted = next((float(x[0]) for x, d in zip(a, diff) if d > 0), None)
if parted is not None:
    sys.exit(f"two lockstep runs parted at t = {parted:.3f} s (largest difference "
             f"{max(diff) * 1000:.3f} mm): lockstep runs must repeat exactly")
ts = [open(f"{d}/timeseries.csv").read() for d in sys.argv[1:3]]
assert ts[0] == ts[1], "the two runs' timeseries.csv differ"
print(f"two lockstep runs: all {len(a)} ground-truth rows and the time series identical")
PY
python3 - "$work/run1.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
p = s["plant"]
assert p["kind"] == "mujoco" and p["lockstep"], p
ph = p["physics"]
assert ph["plant"] == "mujoco" and ph["lockstep"] == ["follower", "leader"], ph
assert ph["turns"] > 0 and abs(ph["sim_time_s"] - 4.0) < 0.05, ph
for r in ("leader", "follower"):
    assert ph["robots"][r]["commands"] > 0, (r, ph["robots"][r])
f = s["robots"]["follower"]["error_max_after_settle_m"]
print(f"physics fleet: 4 s simulated in {ph['wall_time_s']:.1f} s of physics wall time, "
      f"{ph['turns']} turns; follower error after settling {f:.3f} m; "
      f"leader odometry drift {p['odometry_drift']['leader']['final_m']:.3f} m")
PY
echo "== a real-time physics fleet (plant.lockstep = false): the nodes on their own clocks"
timeout 120 "$bin" fleet scenarios/rosbot-physics.toml --set plant.lockstep=false \
    --set duration_s=3 --set metrics.settle_s=1 --out "$work/rt" --json >"$work/rt.json" \
    2>"$work/rt.log" || { echo "real-time fleet FAILED"; cat "$work/rt.log"; exit 1; }
python3 - "$work/rt.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
p = s["plant"]
ph = p["physics"]
assert p["kind"] == "mujoco" and not p["lockstep"] and ph["lockstep"] == [] and ph["turns"] == 0, p
for r in ("leader", "follower"):
    assert ph["robots"][r]["commands"] > 0, (r, ph["robots"][r])
print(f"real-time physics fleet: {ph['sim_time_s']:.2f} s simulated in {ph['wall_time_s']:.1f} s; "
      f"commands {ph['robots']['leader']['commands']} (leader), "
      f"{ph['robots']['follower']['commands']} (follower)")
PY

echo "== physics.mcap: the bodies and wheels as foxglove.SceneUpdate, read by the Python mcap package"
"$py" - "$work/run2" <<'PY'
import csv, json, math, sys
from mcap.reader import make_reader
d = sys.argv[1]
truth = {(round(float(r["t_s"]), 6), r["robot"]): r for r in csv.DictReader(open(f"{d}/truth.csv"))}
n, spun = 0, set()
with open(f"{d}/physics.mcap", "rb") as f:
    for schema, channel, msg in make_reader(f).iter_messages(topics=["/physics/scene"]):
        assert schema.name == "foxglove.SceneUpdate" and channel.message_encoding == "json"
        m = json.loads(msg.data)
        assert [e["id"] for e in m["entities"]] == ["follower", "leader"], m["entities"]
        for e in m["entities"]:
            assert len(e["cubes"]) == 1 and len(e["cylinders"]) == 4, e
            row = truth[(round(msg.log_time / 1e9, 6), e["id"])]
            c = e["cubes"][0]["pose"]["position"]
            assert math.isclose(c["x"], float(row["x_m"]), abs_tol=1e-9), (c, row)
            assert math.isclose(c["y"], float(row["y_m"]), abs_tol=1e-9), (c, row)
            spun.add((e["id"], json.dumps(e["cylinders"][0]["pose"]["orientation"])))
        n += 1
rows = len(truth) // 2
assert n == rows, (n, rows)
assert len(spun) > 2 * 10, "the wheels do not turn"
print(f"physics.mcap: {n} scene updates, each 2 robots with a chassis cube and 4 wheel "
      "cylinders at the ground truth")
PY
echo "== fleet --live with the physics: the bodies and wheels as foxglove.SceneUpdate on /physics/scene"
# A 1 s lockstep fleet with --live; the Foxglove client (tests/python/foxglove_live.py) connects
# before time starts (the physics waits for the nodes and 1 s more). Every scene it gets must
# hold both robots, each a chassis cube and four wheels at the truth.csv row of its instant
# (log time − the first one's = simulated time since t = 0), and every row must arrive.
lport=$(free_port)
timeout 120 "$bin" fleet scenarios/rosbot-physics.toml --set duration_s=1 --set metrics.settle_s=0.5 \
    --live="127.0.0.1:$lport" --out "$work/live" --json >"$work/live.json" 2>"$work/live.log" &
fleet=$!
pids+=("$fleet")
timeout 90 "$py" tests/python/foxglove_live.py "ws://127.0.0.1:$lport" leader,follower "$work/got.json" \
    --seconds 80 || { echo "client FAILED"; cat "$work/live.log"; exit 1; }
wait "$fleet" || { echo "robosync fleet --live with physics FAILED"; cat "$work/live.log"; exit 1; }
"$py" - "$work/got.json" "$work/live/truth.csv" "$work/live.json" <<'PY'
import csv, json, math, sys
got = json.load(open(sys.argv[1]))
assert got["schemas"]["/physics/scene"] == ["foxglove.SceneUpdate", "jsonschema", "json"], got["schemas"]
rows = {}
for r in csv.DictReader(open(sys.argv[2])):
    rows.setdefault(r["robot"], []).append(r)
scenes = got["scenes"]
assert len(scenes) >= 50, f"only {len(scenes)} scene updates"
# The client connected before time started: it has every instant from t = 0.
t0 = float(rows["leader"][0]["t_s"])
by_t = {robot: {round(float(r["t_s"]), 6): r for r in rs} for robot, rs in rows.items()}
worst, spun = 0.0, set()
for s in scenes:
    t = round(t0 + (s["log_time_ns"] - scenes[0]["log_time_ns"]) / 1e9, 6)
    ents = s["update"]["entities"]
    assert sorted(e["id"] for e in ents) == ["follower", "leader"], ents
    for e in ents:
        assert len(e["cubes"]) == 1 and len(e["cylinders"]) == 4 and e["frame_id"] == "world", e
        r = by_t[e["id"]][t]
        c = e["cubes"][0]["pose"]["position"]
        worst = max(worst, abs(c["x"] - float(r["x_m"])), abs(c["y"] - float(r["y_m"])))
        spun.add((e["id"], json.dumps(e["cylinders"][0]["pose"]["orientation"])))
assert worst <= 1e-9, worst
assert len(spun) > 2 * 10, "the wheels do not turn"
live = json.load(open(sys.argv[3]))["live"]
assert live["scenes_served"] == len(rows["leader"]) == len(scenes) and not live.get("problems"), live
print(f"fleet --live with the physics: all {len(scenes)} scene updates received "
      f"(t = {t0:.2f} s on), each both robots' chassis and 4 wheels; largest difference to "
      f"truth.csv {worst:.1e} m (≤ 1e-9 m)")
PY
echo "physics: install $((installed - start)) s, tests and fleets $(( $(date +%s) - installed )) s"
