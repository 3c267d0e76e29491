#!/usr/bin/env bash
# MuJoCo ROSbots (docs/physics.md): installs mujoco and eclipse-zenoh from PyPI into a venv,
# runs the physics tests (model values against docs/physics.md, wheel odometry against the
# ground truth), then a short lockstep physics fleet twice — `robosync fleet` starting
# robosync-physics beside a leader and a follower, every robot a MuJoCo body driven over ROS 2
# — and checks that both runs wrote the same ground truth and that the summary names the
# MuJoCo plant. The package's own code is taken from python/ (PYTHONPATH) with the extension
# that .ci/python-package.sh built there; every step is bounded in time.
set -euo pipefail
cd "$(dirname "$0")/.."

start=$(date +%s)
# shellcheck source=.ci/lib.sh
source .ci/lib.sh physics
bin=$(realpath "$(robosync_bin)")
venv="${CARGO_TARGET_DIR:-target}/physics-venv"
[ -x "$venv/bin/python" ] || timeout 600 python3 -m venv "$venv"
timeout 600 "$venv/bin/pip" install --quiet "mujoco>=3.2" "eclipse-zenoh==1.10.2" numpy pytest
py=$(realpath "$venv/bin/python")
installed=$(date +%s)

# robosync.physics needs no Rust, but `import robosync` loads the extension: use the one
# .ci/python-package.sh installed into its venv, else build it here (maturin develop).
ext=$(ls python/robosync/_robosync*.so 2>/dev/null | head -1 || true)
if [ -z "$ext" ]; then
    timeout 600 "$venv/bin/pip" install --quiet "maturin>=1.9,<2"
    (cd python && VIRTUAL_ENV="$(realpath "../$venv")" CARGO_TARGET_DIR="$PWD/target" \
        timeout 1800 "../$venv/bin/maturin" develop --quiet --skip-install)
fi
export PYTHONPATH="$PWD/python"

echo "== physics tests (pytest python/tests/test_physics.py)"
ROBOSYNC="$bin" timeout 300 "$py" -m pytest python/tests/test_physics.py -q -p no:cacheprovider

echo "== a missing mujoco is one clear error"
set +e
msg=$(PYTHONPATH="$PWD/python" timeout 60 python3 -S -c \
    'import sys, types; m = types.ModuleType("robosync"); m.__path__ = ["python/robosync"]; sys.modules["robosync"] = m
from robosync.physics import require_mujoco, MissingEngine
sys.modules["mujoco"] = None
try:
    require_mujoco()
except MissingEngine as e:
    print(e)' 2>&1)
set -e
echo "$msg"
grep -q "pip install './python\[physics\]'" <<<"$msg" || { echo "no install command in: $msg"; exit 1; }

echo "== a lockstep physics fleet, twice: the same ground truth"
export ROBOSYNC_PHYSICS="$py" ROBOSYNC_PHYSICS_ARGS="-m robosync.physics"
for run in 1 2; do
    timeout 300 "$bin" fleet scenarios/rosbot-physics.toml --set duration_s=4 \
        --set metrics.settle_s=2 --out "$work/run$run" --json >"$work/run$run.json" \
        2>"$work/run$run.log" || { echo "fleet run $run FAILED"; cat "$work/run$run.log"; exit 1; }
done
cmp "$work/run1/truth.csv" "$work/run2/truth.csv" \
    || { echo "two lockstep runs wrote different ground truth"; exit 1; }
python3 - "$work/run1.json" <<'PY'
import json, sys
s = json.load(open(sys.argv[1]))
p = s["plant"]
assert p["kind"] == "mujoco" and p["lockstep"], p
ph = p["physics"]
assert ph["plant"] == "mujoco" and ph["lockstep"] == ["leader", "follower"], ph
assert ph["turns"] > 0 and abs(ph["sim_time_s"] - 4.0) < 0.05, ph
for r in ("leader", "follower"):
    assert ph["robots"][r]["commands"] > 0, (r, ph["robots"][r])
f = s["robots"]["follower"]["error_max_after_settle_m"]
print(f"physics fleet: 4 s simulated in {ph['wall_time_s']:.1f} s of physics wall time, "
      f"{ph['turns']} turns; follower error after settling {f:.3f} m; "
      f"leader odometry drift {p['odometry_drift']['leader']['final_m']:.3f} m; the same truth.csv twice")
PY
echo "physics: install $((installed - start)) s, tests and fleets $(( $(date +%s) - installed )) s"
