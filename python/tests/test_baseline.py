"""The NumPy baseline (benchmarks/python/closed_loop.py) agrees with robosync.run to 1e-12 m."""

import importlib.util
import math
import tomllib

import numpy as np

import robosync
from conftest import ROOT

FOLLOWERS = 3
SPACING_M = 0.5
DURATION_S = 10.0
STEP_S = 0.001
RECORD_PERIOD_S = 0.01  # paper.toml's output.record_period_s
LAST_ROW_S = DURATION_S - RECORD_PERIOD_S


def baseline():
    spec = importlib.util.spec_from_file_location(
        "closed_loop", ROOT / "benchmarks" / "python" / "closed_loop.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def scenario():
    """The paper experiment with three followers on a line behind the leader, their start
    positions as formation offsets (closed_loop.py's default)."""
    tree = tomllib.loads((ROOT / "scenarios" / "paper.toml").read_text())
    leader = tree["robots"][0]
    tree["robots"] = [leader] + [
        dict(leader, id=f"f{i}", role="follower", x_m=-SPACING_M * i, offset_m=[-SPACING_M * i, 0.0])
        for i in range(1, FOLLOWERS + 1)
    ]
    tree["duration_s"] = DURATION_S
    return tree


def test_numpy_baseline_agrees_with_robosync_run_to_1e_12_m():
    run = robosync.run(scenario())
    # The last recorded row is the state at t = duration - record period.
    steps, (px, py, rx, ry, xx, xy), _ = baseline().simulate(
        FOLLOWERS, LAST_ROW_S, STEP_S, 0.02, SPACING_M, "line", mask=True)
    assert steps == round(LAST_ROW_S / STEP_S)
    for i, robot in enumerate(run.robot_ids):
        s = run.series(robot)
        assert math.isclose(s["t_s"][-1], LAST_ROW_S, abs_tol=1e-12)
        assert abs(s["x_m"][-1] - px[i]) < 1e-12, robot
        assert abs(s["y_m"][-1] - py[i]) < 1e-12, robot
        assert abs(s["xi_x_mps"][-1] - xx[i]) < 1e-12, robot
        assert abs(s["xi_y_mps"][-1] - xy[i]) < 1e-12, robot
        dtheta = math.remainder(s["theta_rad"][-1] - math.atan2(ry[i], rx[i]), math.tau)
        assert abs(dtheta) < 1e-12, robot
    # Not trivially equal: the followers moved a long way from their starts.
    assert np.hypot(px[1] - (-SPACING_M), py[1]) > 0.1
