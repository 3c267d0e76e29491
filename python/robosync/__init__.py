"""robosync: leader-follower synchronisation of wheeled mobile robots with secure transmission.

The same engine as the ``robosync`` command, in-process, with NumPy arrays out:

>>> import robosync
>>> run = robosync.run()                      # the paper experiment (50 s, RK4 at 1 ms)
>>> run.summary["robots"]["follower"]["error_max_after_settle_m"]   # metres
>>> s = run.series("follower")                # dict of float64 arrays: t_s, x_m, y_m, ...
>>> run.write("out/paper")                    # summary.json, timeseries.csv, figures

Modules: :mod:`robosync.chaos` (keystream, Lyapunov spectrum, key sensitivity) and
:mod:`robosync.link` (seal and open frames of every channel mode).

Units follow the field names: ``_m`` metres, ``_s`` seconds, ``_mps`` m/s, ``_rad`` radians,
``_radps`` rad/s, ``_ns`` nanoseconds.
"""

from __future__ import annotations

import os
from typing import Any, Mapping, Optional, Sequence, Union

from . import chaos, link
from ._robosync import (
    ChaosKeyError,
    FrameRefused,
    LinkError,
    Run,
    ScenarioError,
    SweepError,
    __version__,
)
from ._robosync import run as _run
from ._robosync import sweep as _sweep

ScenarioLike = Union[None, str, "os.PathLike[str]", Mapping[str, Any]]
SetLike = Union[None, Mapping[str, Any], Sequence[str]]

__all__ = [
    "run",
    "sweep",
    "Run",
    "ScenarioError",
    "SweepError",
    "ChaosKeyError",
    "LinkError",
    "FrameRefused",
    "chaos",
    "link",
    "__version__",
]


def run(
    scenario: ScenarioLike = None,
    *,
    preset: str = "paper",
    set: SetLike = None,
    threads: Optional[int] = None,
) -> Run:
    """Run a scenario in the simulation engine and return a :class:`Run`.

    ``scenario`` is ``None`` (the built-in ``preset``), the path of a TOML scenario file
    (``str`` or ``os.PathLike``), TOML text, or a dict with the same tree as the TOML file.
    ``set`` overrides fields as ``robosync run --set`` does: a dict
    ``{"link.period_s": 0.05, "robots.1.theta_rad": 3.1}`` or a list of ``"key=value"``
    strings. ``threads`` is the number of worker threads for the followers (default: one per
    core; the results are bit-identical whatever the count).

    The GIL is released while the engine runs; Ctrl-C (KeyboardInterrupt) stops it. A scenario
    that cannot run raises :class:`ScenarioError` with the CLI's message, which names the
    field, the value and the fix.
    """
    return _run(scenario, preset=preset, set=set, threads=threads)


def sweep(
    grid: Mapping[str, Sequence[float]],
    *,
    seeds: int = 1,
    scenario: ScenarioLike = None,
    preset: str = "paper",
    set: SetLike = None,
    threads: Optional[int] = None,
) -> list[dict[str, Any]]:
    """Run a parameter grid x seeds in parallel (``robosync sweep``) and return one dict per run.

    ``grid`` maps scenario keys (as for ``set``) to lists of values, e.g.
    ``{"gains.follower.lambda1": [1, 2.5, 5], "link.period_s": [0.01, 0.05]}``; the first key
    varies slowest, the seed fastest. ``seeds`` = K runs every point with ``channel.seed`` =
    base seed + 0 ... K-1. Every point is validated before anything runs.

    Each row: ``{"index", "seed", "params": {key: value}, "robots": {id: {"role",
    "error_rms_m", "error_max_after_settle_m", "error_final_m", "energy_rad2_per_s"}}}``
    (errors in m, the energy proxy sum of (omega_L^2 + omega_R^2) * step_s in rad^2/s;
    ``error_max_after_settle_m`` is None when the run took no sample at t >= metrics.settle_s,
    never 0).

    ``threads`` workers run the points (default: one per core). The GIL is released meanwhile;
    Ctrl-C (KeyboardInterrupt) stops every run in progress and starts no other.
    """
    return _sweep(grid, seeds=seeds, scenario=scenario, preset=preset, set=set, threads=threads)
