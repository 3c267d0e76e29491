"""Robots in MuJoCo, without a network: commands in, ground truth and wheel odometry out.

:class:`World` owns one ``mujoco.MjModel`` with every robot, a :class:`DriveController` and a
:class:`WheelOdometry` per robot, and steps them together at the model's time step (1 ms).
Time is counted in whole steps, so a run is the same on any machine.
"""

from __future__ import annotations

import math
import pathlib
from dataclasses import dataclass
from typing import Dict, Optional, Sequence

from . import require_mujoco
from .drive import ROSBOT_DRIVE, DriveController, DriveParams, WheelOdometry, WheelSpeedLoop
from .model import WHEELS, RobotSpec, world_xml


@dataclass
class Pose:
    """A planar pose: x, y (m) and yaw (rad)."""

    x_m: float
    y_m: float
    yaw_rad: float


class Robot:
    """One robot's handles into the MuJoCo model and its drive."""

    def __init__(self, mj, model, spec: RobotSpec, params: DriveParams):
        self.spec = spec
        self.body = mj.mj_name2id(model, mj.mjtObj.mjOBJ_BODY, spec.name)
        root = mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, f"{spec.name}_root")
        self.qpos = model.jnt_qposadr[root]
        self.root_dof = model.jnt_dofadr[root]
        wheels = [mj.mj_name2id(model, mj.mjtObj.mjOBJ_JOINT, f"{spec.name}_{w}_wheel_joint") for w in WHEELS]
        self.dof = [model.jnt_dofadr[j] for j in wheels]
        #: qpos addresses of the wheel hinges (fl, fr, rl, rr).
        self.wheel_qpos = [model.jnt_qposadr[j] for j in wheels]
        self.act = [mj.mj_name2id(model, mj.mjtObj.mjOBJ_ACTUATOR, f"{spec.name}_{w}_motor") for w in WHEELS]
        self.drive = DriveController(params)
        self.odometry = WheelOdometry(spec.x_m, spec.y_m, spec.yaw_rad, params)
        self.loops = [WheelSpeedLoop() for _ in WHEELS]
        #: Steps at which some wheel's motor torque was at its limit.
        self.torque_saturated_steps = 0


class World:
    """Every robot of a run in one MuJoCo model."""

    def __init__(self, robots: Sequence[RobotSpec], model: Optional[pathlib.Path] = None,
                 friction: Optional[float] = None, params: DriveParams = ROSBOT_DRIVE,
                 odometry: str = "wheels"):
        if odometry not in ("wheels", "imu"):
            raise ValueError(f"odometry {odometry!r}: use \"wheels\" or \"imu\"")
        #: "wheels": the turn rate from the wheels (drifts when they scrub); "imu": from the
        #: body's true yaw rate, as a gyro fused into odometry/filtered gives it.
        self.odometry_source = odometry
        mj = require_mujoco()
        self._mj = mj
        self.model = mj.MjModel.from_xml_string(world_xml(robots, model, friction))
        self.data = mj.MjData(self.model)
        self.dt_s = float(self.model.opt.timestep)
        self.steps = 0
        self.robots: Dict[str, Robot] = {r.name: Robot(mj, self.model, r, params) for r in robots}
        mj.mj_forward(self.model, self.data)

    @property
    def t_s(self) -> float:
        """Simulated time, s."""
        return self.steps * self.dt_s

    @property
    def t_ns(self) -> int:
        """Simulated time, ns (whole steps)."""
        return self.steps * round(self.dt_s * 1e9)

    def command(self, name: str, linear_x_mps: float, angular_z_radps: float) -> None:
        """A Twist for robot ``name``, arriving now."""
        self.robots[name].drive.command(self.t_s, linear_x_mps, angular_z_radps)

    def step(self) -> None:
        """One physics step: the drives set the wheel targets, MuJoCo steps, the odometry
        integrates the wheels' measured speeds."""
        d = self.data
        for r in self.robots.values():
            left, right = r.drive.wheel_speeds(self.t_s, self.dt_s)
            saturated = False
            for loop, a, i, target in zip(r.loops, r.act, r.dof, (left, right, left, right)):
                u, at_limit = loop.torque(target, float(d.qvel[i]), self.dt_s)
                d.ctrl[a] = u
                saturated |= at_limit
            r.torque_saturated_steps += saturated
        self._mj.mj_step(self.model, d)
        self.steps += 1
        for r in self.robots.values():
            fl, fr, rl, rr = (float(d.qvel[i]) for i in r.dof)
            gyro = float(d.qvel[r.root_dof + 5]) if self.odometry_source == "imu" else None
            r.odometry.update((fl + rl) / 2.0, (fr + rr) / 2.0, self.dt_s, gyro)

    def step_to(self, t_ns: int) -> None:
        """Steps until simulated time reaches ``t_ns`` (to the nearest step)."""
        step_ns = round(self.dt_s * 1e9)
        target = (t_ns + step_ns // 2) // step_ns
        while self.steps < target:
            self.step()

    def ground_truth(self, name: str) -> Pose:
        """The robot's true pose (its base_link on the floor)."""
        q = self.data.qpos
        r = self.robots[name]
        x, y = float(q[r.qpos]), float(q[r.qpos + 1])
        w, qx, qy, qz = (float(v) for v in q[r.qpos + 3:r.qpos + 7])
        yaw = math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz))
        return Pose(x, y, yaw)

    def ground_truth_twist(self, name: str):
        """(forward speed m/s, yaw rate rad/s) of the body, in its own frame."""
        r = self.robots[name]
        v = self.data.qvel
        dof = self.model.jnt_dofadr[self._mj.mj_name2id(self.model, self._mj.mjtObj.mjOBJ_JOINT,
                                                         f"{r.spec.name}_root")]
        yaw = self.ground_truth(name).yaw_rad
        vx, vy, wz = float(v[dof]), float(v[dof + 1]), float(v[dof + 5])
        return vx * math.cos(yaw) + vy * math.sin(yaw), wz

    def wheel_angles(self, name: str):
        """The wheels' hinge angles (fl, fr, rl, rr), rad: how far each has turned."""
        q = self.data.qpos
        return tuple(float(q[i]) for i in self.robots[name].wheel_qpos)

    def odometry(self, name: str) -> Pose:
        """The robot's wheel odometry."""
        o = self.robots[name].odometry
        return Pose(o.x_m, o.y_m, o.yaw_rad)
