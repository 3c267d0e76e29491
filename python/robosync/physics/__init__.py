"""robosync.physics: Husarion ROSbot 2.0 PRO robots as MuJoCo bodies behind the ROS 2
interface of a real ROSbot (Twist on ``cmd_vel`` in, Odometry on ``odometry/filtered`` out),
optionally in lockstep with the robosync nodes (docs/physics.md).

The engine is the ``mujoco`` package, an extra of this package::

    pip install './python[physics]'

Modules: :mod:`.drive` (the Twist → wheel-speed controller and wheel odometry, no MuJoCo),
:mod:`.model` (the MJCF world), :mod:`.world` (the simulation), :mod:`.cdr` (the messages),
:mod:`.process` (the ``robosync-physics`` process over Zenoh).
"""

from __future__ import annotations

#: The command that installs what this package needs.
INSTALL = "pip install './python[physics]'  (from the robosync repository; or: pip install mujoco eclipse-zenoh)"


class MissingEngine(ImportError):
    """MuJoCo (or Zenoh, for the process) is not installed."""


def require_mujoco():
    """The ``mujoco`` module, or :class:`MissingEngine` with the command that installs it."""
    try:
        import mujoco
    except ImportError as e:
        raise MissingEngine(f"robosync.physics needs the MuJoCo engine (the `mujoco` package): {INSTALL}") from e
    return mujoco


def require_zenoh():
    """The ``zenoh`` module, or :class:`MissingEngine` with the command that installs it."""
    try:
        import zenoh
    except ImportError as e:
        raise MissingEngine(f"robosync-physics needs Zenoh (the `eclipse-zenoh` package): {INSTALL}") from e
    return zenoh
