"""The ROSbot's drive as its software runs it, without MuJoCo: a Twist becomes the speeds of
the left and the right wheel pair, and the measured wheel speeds become wheel odometry.

On the robot, ``diff_drive_controller`` (ros2_controllers, configured by Husarion's
``diff_drive_controller.yaml``) limits the command's speed and acceleration, turns it into
left and right wheel speeds with the ICR-corrected track ``wheel_separation ·
wheel_separation_multiplier`` and hands them to the firmware's per-wheel speed loop; the same
controller integrates the wheels' measured speeds into the odometry. It stops the wheels when
no command has arrived for ``cmd_vel_timeout``. :class:`DriveController` and
:class:`WheelOdometry` do that here; the speed loop itself is MuJoCo's velocity servo
(``rosbot.xml``). Every constant is in :data:`ROSBOT_DRIVE`, with its source in
docs/physics.md.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Optional, Tuple


@dataclass(frozen=True)
class DriveParams:
    """The drive's constants (SI units in the names)."""

    #: Wheel radius, m (diff_drive_controller.yaml ``wheel_radius``).
    wheel_radius_m: float = 0.0425
    #: Track the controller assumes, m (``wheel_separation``).
    wheel_separation_m: float = 0.186
    #: Skid-steer ICR factor on the track (``wheel_separation_multiplier``).
    wheel_separation_multiplier: float = 1.45
    #: |linear.x| limit, m/s (``linear.x.max_velocity``).
    max_linear_mps: float = 0.9
    #: |linear acceleration| limit, m/s² (``linear.x.max_acceleration``).
    max_linear_accel_mps2: float = 1.0
    #: |angular.z| limit, rad/s (``angular.z.max_velocity``).
    max_angular_radps: float = 3.0
    #: |angular acceleration| limit, rad/s² (``angular.z.max_acceleration``).
    max_angular_accel_radps2: float = 4.0
    #: Time without a command after which the wheels stop, s (``cmd_vel_timeout``).
    cmd_vel_timeout_s: float = 0.5
    #: Wheel speed limit, rad/s (the wheel joints' ``<limit velocity>``).
    max_wheel_speed_radps: float = 24.0

    @property
    def effective_track_m(self) -> float:
        """The track the kinematics use: separation × multiplier, m."""
        return self.wheel_separation_m * self.wheel_separation_multiplier


ROSBOT_DRIVE = DriveParams()


def _toward(current: float, target: float, max_step: float) -> float:
    return current + max(-max_step, min(max_step, target - current))


class DriveController:
    """Twist in, the left and right wheel pairs' target speeds out (rad/s), with the limits of
    :class:`DriveParams` and the command timeout."""

    def __init__(self, params: DriveParams = ROSBOT_DRIVE):
        self.params = params
        self._target = (0.0, 0.0)
        self._last_command_s = None
        self._v = 0.0
        self._w = 0.0
        #: Control steps whose wheel targets were scaled down to the wheel-speed limit.
        self.saturated_steps = 0
        #: Control steps taken.
        self.steps = 0
        #: Times the command timed out.
        self.timeouts = 0
        self._timed_out = True

    def command(self, t_s: float, linear_x_mps: float, angular_z_radps: float) -> None:
        """A Twist arrived at ``t_s`` (non-finite values count as zero)."""
        ok = math.isfinite(linear_x_mps) and math.isfinite(angular_z_radps)
        self._target = (linear_x_mps, angular_z_radps) if ok else (0.0, 0.0)
        self._last_command_s = t_s
        self._timed_out = False

    def wheel_speeds(self, t_s: float, dt_s: float) -> Tuple[float, float]:
        """The (left, right) wheel speed targets for the step of ``dt_s`` starting at ``t_s``."""
        p = self.params
        self.steps += 1
        fresh = self._last_command_s is not None and t_s - self._last_command_s <= p.cmd_vel_timeout_s
        if not fresh and not self._timed_out:
            self._timed_out = True
            self.timeouts += 1
        v_cmd, w_cmd = self._target if fresh else (0.0, 0.0)
        v_cmd = max(-p.max_linear_mps, min(p.max_linear_mps, v_cmd))
        w_cmd = max(-p.max_angular_radps, min(p.max_angular_radps, w_cmd))
        self._v = _toward(self._v, v_cmd, p.max_linear_accel_mps2 * dt_s)
        self._w = _toward(self._w, w_cmd, p.max_angular_accel_radps2 * dt_s)
        half = p.effective_track_m / 2.0
        left = (self._v - self._w * half) / p.wheel_radius_m
        right = (self._v + self._w * half) / p.wheel_radius_m
        peak = max(abs(left), abs(right))
        if peak > p.max_wheel_speed_radps:
            self.saturated_steps += 1
            scale = p.max_wheel_speed_radps / peak
            left, right = left * scale, right * scale
        return left, right


class WheelOdometry:
    """The pose integrated from the measured wheel speeds, as diff_drive_controller does with
    velocity feedback (second-order Runge-Kutta; exact for a constant twist over a step to
    O(dt³))."""

    def __init__(self, x_m: float, y_m: float, yaw_rad: float,
                 params: DriveParams = ROSBOT_DRIVE):
        self.params = params
        self.x_m, self.y_m, self.yaw_rad = x_m, y_m, yaw_rad
        self.linear_mps = 0.0
        self.angular_radps = 0.0

    def update(self, left_radps: float, right_radps: float, dt_s: float,
               gyro_radps: Optional[float] = None) -> None:
        """Integrates one step with the left and right pairs' mean measured speeds; with
        ``gyro_radps`` the turn rate is the IMU's instead of the wheels' (as the robot's
        ``odometry/filtered`` fuses it)."""
        p = self.params
        v = (left_radps + right_radps) * p.wheel_radius_m / 2.0
        w = (right_radps - left_radps) * p.wheel_radius_m / p.effective_track_m
        if gyro_radps is not None:
            w = gyro_radps
        mid = self.yaw_rad + w * dt_s / 2.0
        self.x_m += v * dt_s * math.cos(mid)
        self.y_m += v * dt_s * math.sin(mid)
        self.yaw_rad = math.atan2(math.sin(self.yaw_rad + w * dt_s), math.cos(self.yaw_rad + w * dt_s))
        self.linear_mps, self.angular_radps = v, w


@dataclass(frozen=True)
class SpeedLoopParams:
    """The firmware's per-wheel speed loop (a PI controller on the wheel's speed; its gains
    are not published, these are chosen to settle in ≈ 20 ms on the ROSbot's wheel and a
    quarter of its body)."""

    #: Proportional gain, N m per rad/s.
    kp_nm_per_radps: float = 0.1
    #: Integral gain, N m per rad.
    ki_nm_per_rad: float = 2.0
    #: Motor torque limit, N m (the wheel joints' ``<limit effort>``).
    max_torque_nm: float = 1.5


ROSBOT_SPEED_LOOP = SpeedLoopParams()


class WheelSpeedLoop:
    """One wheel's speed loop: target and measured speed in, motor torque out, clamped to
    the torque limit (the integral stops growing while the torque is clamped)."""

    def __init__(self, params: SpeedLoopParams = ROSBOT_SPEED_LOOP):
        self.params = params
        self._integral = 0.0

    def torque(self, target_radps: float, measured_radps: float, dt_s: float) -> Tuple[float, bool]:
        """(torque N m, whether it is at the limit)."""
        p = self.params
        e = target_radps - measured_radps
        trial = self._integral + e * dt_s
        u = p.kp_nm_per_radps * e + p.ki_nm_per_rad * trial
        if abs(u) > p.max_torque_nm:
            return math.copysign(p.max_torque_nm, u), True
        self._integral = trial
        return u, False
