#!/usr/bin/env python3
"""Do the NumPy and JAX baselines compute what robosync computes? The check of
docs/benchmarks-sim.md, scripted.

A leader and three followers at (-0.5, 0), (-1, 0), (-1.5, 0), offsets equal to those starts,
everything else the paper preset (50 s, the chaotic mask), run with `robosync run`; the last
row of its timeseries.csv (t = 49.99 s, before the last step) against closed_loop.py's and
closed_loop_jax.py's final state after 49.99 s (--layout line). Prints the largest difference
over x, y, theta, xi of the leader and of the followers for each baseline, and exits 1 when
one exceeds --tolerance. JAX is skipped with a message when it is not importable.

    python3 benchmarks/python/agree.py          # ROBOSYNC: the binary (target/release/robosync)
"""

import argparse
import csv
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile

HERE = pathlib.Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import closed_loop as cl  # noqa: E402

ROBOT = """
[[robots]]
id = "{id}"
role = "{role}"
x_m = {x}
y_m = 0.0
theta_rad = 0.0
xi0_mps = [0.1, 0.1]
offset_m = [{x}, 0.0]
"""

SCENARIO = 'name = "numpy-check"\n' + "".join(
    ROBOT.format(id=i, role="leader" if x == 0 else "follower", x=x)
    for i, x in [("leader", 0.0), ("f1", -0.5), ("f2", -1.0), ("f3", -1.5)])

IDS = ["leader", "f1", "f2", "f3"]


def robosync_last_row(binary):
    with tempfile.TemporaryDirectory() as tmp:
        path = pathlib.Path(tmp) / "numpy-check.toml"
        path.write_text(SCENARIO)
        subprocess.run([binary, "run", str(path), "--out", str(pathlib.Path(tmp) / "out"),
                        "--json"], check=True, stdout=subprocess.DEVNULL)
        with open(pathlib.Path(tmp) / "out" / "timeseries.csv") as f:
            rows = list(csv.DictReader(f))
    last = rows[-1]
    cols = {"x": "x_m", "y": "y_m", "theta": "theta_rad", "xi1": "xi_x_mps", "xi2": "xi_y_mps"}
    return float(last["t_s"]), {
        k: [float(last[f"{i}.{c}"]) for i in IDS] for k, c in cols.items()}


def differences(rs, state):
    px, py, rx, ry, xx, xy = (list(map(float, v)) for v in state)
    theirs = {"x": px, "y": py, "theta": [math.atan2(b, a) for a, b in zip(rx, ry)],
              "xi1": xx, "xi2": xy}
    worst = {"leader": 0.0, "followers": 0.0}
    for k, values in theirs.items():
        for i, v in enumerate(values):
            who = "leader" if i == 0 else "followers"
            d = abs(v - rs[k][i])
            if k == "theta":
                d = abs(math.remainder(v - rs[k][i], math.tau))
            worst[who] = max(worst[who], d)
    return worst


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--tolerance", type=float, default=1e-9, help="largest difference allowed")
    a = ap.parse_args()
    binary = os.environ.get("ROBOSYNC", str(HERE.parents[1] / "target" / "release" / "robosync"))
    t, rs = robosync_last_row(binary)
    args = (3, t, 0.001, 0.02, 0.5, "layout")
    results = {}
    _, state, _ = cl.simulate(*args, layout="line")
    results["numpy"] = differences(rs, state)
    try:
        import closed_loop_jax as cj
    except SystemExit:
        print("jax is not importable: only the NumPy baseline is checked (pip install jax)",
              file=sys.stderr)
    else:
        _, state, _, _, _ = cj.simulate(*args, layout="line")
        results["jax"] = differences(rs, state)
    print(json.dumps({"t_s": t, "largest_difference": results}))
    bad = [k for k, v in results.items() if max(v.values()) > a.tolerance]
    if bad:
        sys.exit(f"error: {', '.join(bad)} differ from robosync by more than {a.tolerance}")


if __name__ == "__main__":
    main()
