"""The MJCF world of a physics run: the floor and one copy of the ROSbot
(``rosbot.xml``) per robot, each under the robot's own name at its start pose, with the
floor friction of the run. Only the standard library: MuJoCo compiles the text."""

from __future__ import annotations

import copy
import math
import pathlib
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from typing import Optional, Sequence

#: The one-robot model shipped with the package.
ROSBOT_XML = pathlib.Path(__file__).with_name("rosbot.xml")
#: The prefix of every name of the robot in ``rosbot.xml``.
PREFIX = "rosbot"
#: The wheels, in the order of their actuators: front left, front right, rear left, rear right.
WHEELS = ("fl", "fr", "rl", "rr")
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class ModelError(ValueError):
    """A model file or robot list that cannot make a world."""


@dataclass(frozen=True)
class RobotSpec:
    """One robot of the world: its name (a body name prefix, e.g. ``follower``) and start
    pose on the floor."""

    name: str
    x_m: float = 0.0
    y_m: float = 0.0
    yaw_rad: float = 0.0


def _rename(el: ET.Element, name: str) -> None:
    for node in el.iter():
        for attr in ("name", "joint"):
            v = node.get(attr)
            if v is not None and v.startswith(PREFIX):
                node.set(attr, name + v[len(PREFIX):])


def world_xml(robots: Sequence[RobotSpec], model: Optional[pathlib.Path] = None,
              friction: Optional[float] = None) -> str:
    """The MJCF text of a world with ``robots`` (one copy of the model's ``rosbot`` body and
    its actuators each). ``friction`` replaces the sliding friction of the floor and of every
    wheel (MuJoCo takes the larger of two geoms' coefficients)."""
    path = pathlib.Path(model) if model is not None else ROSBOT_XML
    try:
        root = ET.parse(path).getroot()
    except (OSError, ET.ParseError) as e:
        raise ModelError(f"model file {path}: {e}") from e
    if not robots:
        raise ModelError("a world needs at least one robot")
    names = [r.name for r in robots]
    for n in names:
        if not _NAME.match(n):
            raise ModelError(f"robot name {n!r}: use letters, digits and '_' (not first a digit)")
    if len(set(names)) != len(names):
        raise ModelError(f"robot names {names} repeat one")
    world = root.find("worldbody")
    actuator = root.find("actuator")
    body = world.find(f"body[@name='{PREFIX}']") if world is not None else None
    if body is None or actuator is None:
        raise ModelError(f"model file {path}: no <worldbody><body name='{PREFIX}'> and <actuator>")
    motors = list(actuator)
    world.remove(body)
    for m in motors:
        actuator.remove(m)
    for r in robots:
        b = copy.deepcopy(body)
        _rename(b, r.name)
        z = float(b.get("pos", "0 0 0").split()[2])
        b.set("pos", f"{r.x_m!r} {r.y_m!r} {z!r}")
        half = r.yaw_rad / 2.0
        b.set("quat", f"{math.cos(half)!r} 0 0 {math.sin(half)!r}")
        world.append(b)
        for m in motors:
            mm = copy.deepcopy(m)
            _rename(mm, r.name)
            actuator.append(mm)
    if friction is not None:
        if not (math.isfinite(friction) and friction > 0.0):
            raise ModelError(f"friction {friction}: use a positive number (rubber on a floor ≈ 0.5–1)")
        for g in root.iter("geom"):
            f = g.get("friction")
            if f is not None:
                parts = f.split()
                parts[0] = repr(float(friction))
                g.set("friction", " ".join(parts))
    return ET.tostring(root, encoding="unicode")
