"""Robotarium's own barrier certificate on robosync's crossing swap, for the speed table.

The geometry of `robosync run scenarios/swap.toml --set fleet.followers=N`: N robots on a ring
0.5 m apart, each heading for its start mirrored through the centre, points ahead kept 0.3 m
apart. The controller and certificate are Robotarium's, from its Python simulator on PyPI
(`pip install robotarium-python-simulator`, module `rps`): its single-integrator position
controller, its central single-integrator barrier certificate (one QP over all robots a step,
solved by cvxopt) and its single-integrator-to-unicycle mapping with a 0.05 m projection, at its
own time step (0.033 s) and its robots' speed limit (0.2 m/s, the most its certificate accepts).
Robotarium's plotting and real-time pacing are left out, so only the control loop is timed.

Prints one JSON object: robots, steps, seconds, robot_steps_per_s, the robots within 0.1 m of
their goal at the end (`arrived`), whether the crowd stopped short of its goals (`deadlocked`:
fewer than every robot arrived and the mean speed of the last 5 s below 1 mm/s) and the
closest distance between two robots' points ahead (`closest_m`).

Usage: robotarium_swap.py [--robots 50] [--duration 120]
"""

import argparse
import json
import math
import sys
import time

import numpy as np

try:
    from rps.utilities.barrier_certificates import create_single_integrator_barrier_certificate
    from rps.utilities.controllers import create_si_position_controller
    from rps.utilities.transformations import create_si_to_uni_mapping
except ImportError:
    sys.exit("robotarium_swap.py needs Robotarium's simulator: "
             "pip install robotarium-python-simulator (it brings cvxopt)")

SPACING_M = 0.5
SAFETY_RADIUS_M = 0.3
PROJECTION_M = 0.05
STEP_S = 0.033
SPEED_LIMIT_MPS = 0.2


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--robots", type=int, default=50)
    parser.add_argument("--duration", type=float, default=120.0, help="simulated seconds")
    args = parser.parse_args()
    n = args.robots
    radius = n * SPACING_M / (2 * math.pi)
    angle = 2 * math.pi * np.arange(n) / n
    poses = np.vstack([radius * np.cos(angle), radius * np.sin(angle), angle + math.pi])
    goals = -poses[:2].copy()

    position_controller = create_si_position_controller(velocity_magnitude_limit=SPEED_LIMIT_MPS)
    certificate = create_single_integrator_barrier_certificate(
        safety_radius=SAFETY_RADIUS_M, magnitude_limit=SPEED_LIMIT_MPS)
    si_to_uni, uni_to_si = create_si_to_uni_mapping(projection_distance=PROJECTION_M)

    steps = int(round(args.duration / STEP_S))
    closest = math.inf
    recent_speeds = []
    start = time.perf_counter()
    for _ in range(steps):
        points = uni_to_si(poses)
        gaps = points[:, :, None] - points[:, None, :]
        dist = np.hypot(gaps[0], gaps[1])
        np.fill_diagonal(dist, np.inf)
        closest = min(closest, float(dist.min()))
        dxi = position_controller(points, goals)
        dxi = certificate(dxi, points)
        dxu = si_to_uni(dxi, poses)
        poses[0] += STEP_S * dxu[0] * np.cos(poses[2])
        poses[1] += STEP_S * dxu[0] * np.sin(poses[2])
        poses[2] += STEP_S * dxu[1]
        recent_speeds.append(float(np.abs(dxu[0]).mean()))
    seconds = time.perf_counter() - start

    arrived = int((np.hypot(*(uni_to_si(poses) - goals)) < 0.1).sum())
    last = recent_speeds[-int(5.0 / STEP_S):]
    print(json.dumps({
        "robots": n,
        "steps": steps,
        "seconds": seconds,
        "robot_steps_per_s": n * steps / seconds,
        "arrived": arrived,
        "deadlocked": arrived < n and float(np.mean(last)) < 1e-3,
        "closest_m": closest,
    }))


if __name__ == "__main__":
    main()
