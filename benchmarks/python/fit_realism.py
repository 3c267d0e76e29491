#!/usr/bin/env python3
"""Fits the kinematic engine's ``[realism]`` slip and drift parameters to a MuJoCo run.

The physics run is ``robosync fleet scenarios/rosbot-physics.toml`` (two MuJoCo ROSbots in
lockstep, docs/physics.md); the kinematic runs are ``robosync run`` of the same scenario on
the unicycle (``plant.kind = "kinematic"``) with ``[realism]`` on: the drive's limits
(0.9 m/s, 3.0 rad/s, 1.0 m/s², 4.0 rad/s²), wheel odometry with a constant slip bias
``[b − a, b + a]`` (the left wheel reads ``1 + b − a`` of its speed, the right ``1 + b + a``)
and a random slip ``slip_std``, and an actuator delay. A coordinate search over a grid of (b, a, slip_std, delay) runs the points,
those with noise over ``--seeds`` draws; the residual of a point is

    R = sqrt(R_e² + R_d²)
    R_e = RMS over robots and recorded instants of e_kin(t) − e_phys(t)   (tracking errors)
    R_d = RMS over robots of the odometry drift's difference, at the end and at its largest

(kinematic values averaged over the seeds). Every point is printed with R, R_e and R_d, and
the best one with the two runs' errors and drifts beside each other.

Usage (from the repository root, robosync-physics installed or named as for the fleet):

    python3 benchmarks/python/fit_realism.py --odometry wheels
    python3 benchmarks/python/fit_realism.py --physics-run out/rosbot-physics-fleet

Environment: ROBOSYNC (the binary, default target/release/robosync), ROBOSYNC_PHYSICS and
ROBOSYNC_PHYSICS_ARGS as for ``robosync fleet``.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[2]
SCENARIO = ROOT / "scenarios" / "rosbot-physics.toml"
ROBOTS = ("leader", "follower")
#: The physics drive's limits (docs/physics.md, The drive), as [realism] limits.
LIMITS = {"max_linear_mps": 0.9, "max_angular_radps": 3.0,
          "max_linear_accel_mps2": 1.0, "max_angular_accel_radps2": 4.0}
GRID = {
    "bias": [0.0, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9],
    "slip_std": [0.0, 0.02, 0.05, 0.1],
    "delay_s": [0.0, 0.01, 0.02, 0.03, 0.05],
    "asym": [-0.1, -0.05, -0.02, 0.0, 0.02, 0.05, 0.1],
}
AXES = ("bias", "slip_std", "delay_s", "asym")


def errors(run_dir: pathlib.Path):
    """``{robot: [error_m per row]}`` and the row times of a run folder's timeseries.csv."""
    with open(run_dir / "timeseries.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    t = [float(r["t_s"]) for r in rows]
    return t, {r: [float(x[f"{r}.error_m"]) for x in rows] for r in ROBOTS}


def physics_drift(run_dir: pathlib.Path):
    """``{robot: (final, max)}`` odometry drift (m) from the physics run's truth.csv."""
    drift = {r: [] for r in ROBOTS}
    with open(run_dir / "truth.csv", newline="") as f:
        for row in csv.DictReader(f):
            d = math.hypot(float(row["x_m"]) - float(row["odom_x_m"]),
                           float(row["y_m"]) - float(row["odom_y_m"]))
            drift[row["robot"]].append(d)
    return {r: (v[-1], max(v)) for r, v in drift.items()}


def run_physics(robosync: str, odometry: str, duration_s: float, out: pathlib.Path) -> float:
    start = time.monotonic()
    subprocess.run([robosync, "fleet", str(SCENARIO), "--set", f"duration_s={duration_s}",
                    "--set", f'plant.odometry="{odometry}"', "--out", str(out), "--json"],
                   check=True, stdout=subprocess.DEVNULL)
    return time.monotonic() - start


def kinematic(robosync: str, duration_s: float, bias: float, slip_std: float, delay_s: float,
              asym: float, seed: int, out: pathlib.Path):
    """One kinematic run with [realism]: (row times, errors, {robot: (drift final, max)})."""
    sets = {"plant.kind": '"kinematic"', "duration_s": duration_s, "channel.seed": seed,
            "realism.limits": "true", "realism.odometry": "true",
            "realism.slip_bias": f"[{round(bias - asym, 4)}, {round(bias + asym, 4)}]", "realism.slip_std": slip_std,
            "realism.actuator_delay_s": delay_s}
    sets.update({f"realism.{k}": v for k, v in LIMITS.items()})
    args = [robosync, "run", str(SCENARIO), "--out", str(out), "--json"]
    for k, v in sets.items():
        args += ["--set", f"{k}={v}"]
    summary = json.loads(subprocess.run(args, check=True, capture_output=True, text=True).stdout)
    t, e = errors(out)
    drift = {}
    for r in ROBOTS:
        real = summary["robots"][r]["realism"]
        drift[r] = (real["odometry_drift_final_m"], real["odometry_drift_max_m"])
    return t, e, drift


def residual(phys_e, phys_d, kin):
    """(R, R_e, R_d) of the kinematic runs ``kin`` (one per seed) against the physics."""
    n = len(kin)
    sq, count = 0.0, 0
    for r in ROBOTS:
        for i, ep in enumerate(phys_e[r]):
            ek = sum(k[1][r][i] for k in kin) / n
            sq += (ek - ep) ** 2
            count += 1
    r_e = math.sqrt(sq / count)
    dsq = 0.0
    for r in ROBOTS:
        for j in (0, 1):
            dk = sum(k[2][r][j] for k in kin) / n
            dsq += (dk - phys_d[r][j]) ** 2
    r_d = math.sqrt(dsq / (2 * len(ROBOTS)))
    return math.hypot(r_e, r_d), r_e, r_d


def search(evaluate):
    """Coordinate search over GRID: the bias first (no noise, no delay, symmetric), then the
    left–right difference, the delay and slip_std, then the bias again, twice, half a step
    and a quarter step either side; returns the evaluations, best first."""
    seen = {}

    def at(point):
        if point not in seen:
            seen[point] = evaluate(*point)
        return seen[point]

    best = (0.0, 0.0, 0.0, 0.0)
    for axis in (0, 3, 2, 1):
        cands = [tuple(v if i == axis else best[i] for i in range(4)) for v in GRID[AXES[axis]]]
        cands = [c for c in cands if c[0] + abs(c[3]) < 1]   # slip_bias in (−1, 1)
        best = min(cands, key=lambda c: at(c)[0][0])
    step = GRID["bias"][1] - GRID["bias"][0]
    for _ in range(2):
        step /= 2
        cands = [best] + [(round(best[0] + d, 4),) + best[1:] for d in (-step, step)
                          if 0 <= best[0] + d and best[0] + d + abs(best[3]) < 1]
        best = min(cands, key=lambda c: at(c)[0][0])
    return sorted(((v[0], k, v[1]) for k, v in seen.items()), key=lambda x: x[0][0])


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--physics-run", type=pathlib.Path, help="an existing physics run folder (else one is run)")
    p.add_argument("--odometry", choices=("wheels", "imu"), default="wheels", help="plant.odometry of the physics run")
    p.add_argument("--duration-s", type=float, default=20.0)
    p.add_argument("--seeds", type=int, default=3, help="noise draws per point with slip_std > 0")
    args = p.parse_args(argv)
    robosync = os.environ.get("ROBOSYNC", str(ROOT / "target" / "release" / "robosync"))
    with tempfile.TemporaryDirectory(prefix="robosync-fit-") as tmp:
        tmp = pathlib.Path(tmp)
        phys = args.physics_run
        if phys is None:
            phys = tmp / "physics"
            wall = run_physics(robosync, args.odometry, args.duration_s, phys)
            print(f"physics run ({args.odometry} odometry, {args.duration_s} s): {wall:.1f} s of wall time")
        t_p, phys_e = errors(phys)
        phys_d = physics_drift(phys)
        start = time.monotonic()
        runs = 0

        def evaluate(bias, std, delay, asym):
            nonlocal runs
            seeds = range(args.seeds) if std > 0 else range(1)
            kin = [kinematic(robosync, args.duration_s, bias, std, delay, asym, s, tmp / "kin")
                   for s in seeds]
            runs += len(kin)
            if len(kin[0][0]) != len(t_p):
                raise SystemExit(f"{len(kin[0][0])} kinematic rows against {len(t_p)} physics rows")
            return residual(phys_e, phys_d, kin), kin

        results = search(evaluate)
        (r, r_e, r_d), (bias, std, delay, asym), kin = results[0]
        print(f"search: {len(results)} points, {runs} kinematic runs in {time.monotonic() - start:.1f} s")
        for (rr, re_, rd), (b, sd, dl, a), _ in results:
            print(f"  slip_bias [{round(b - a, 4)}, {round(b + a, 4)}], slip_std {sd}, delay {dl} s: "
                  f"R = {rr * 1000:.1f} mm (R_e {re_ * 1000:.1f}, R_d {rd * 1000:.1f})")
        print(f"best: slip_bias = [{round(bias - asym, 4)}, {round(bias + asym, 4)}], slip_std = {std}, "
              f"actuator_delay_s = {delay}: "
              f"R = {r * 1000:.1f} mm (tracking R_e = {r_e * 1000:.1f} mm, drift R_d = {r_d * 1000:.1f} mm)")
        settle = 10.0
        for rob in ROBOTS:
            after = [i for i, t in enumerate(t_p) if t >= settle]
            ep = max(phys_e[rob][i] for i in after)
            ek = sum(max(k[1][rob][i] for i in after) for k in kin) / len(kin)
            dk = [sum(k[2][rob][j] for k in kin) / len(kin) for j in (0, 1)]
            print(f"  {rob}: error max t≥{settle:.0f} s physics {ep:.3f} m, fitted {ek:.3f} m; "
                  f"odometry drift final/max physics {phys_d[rob][0]:.3f}/{phys_d[rob][1]:.3f} m, "
                  f"fitted {dk[0]:.3f}/{dk[1]:.3f} m")
    return 0


if __name__ == "__main__":
    sys.exit(main())
