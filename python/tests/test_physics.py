"""robosync.physics: the MuJoCo ROSbot against docs/physics.md, wheel odometry against the
physics ground truth, and the CDR of its messages against robosync-ros (via the CLI). Skipped
when the `mujoco` package is absent (pip install './python[physics]')."""

import math
import re

import pytest

from conftest import ROOT

mujoco = pytest.importorskip("mujoco", reason="the physics extra is not installed: pip install './python[physics]'")

from robosync.physics import cdr  # noqa: E402
from robosync.physics.drive import ROSBOT_DRIVE, ROSBOT_SPEED_LOOP  # noqa: E402
from robosync.physics.model import RobotSpec, world_xml, ModelError  # noqa: E402
from robosync.physics.world import World  # noqa: E402


def documented():
    """The model table of docs/physics.md: key -> text of its value."""
    rows = {}
    for line in (ROOT / "docs" / "physics.md").read_text().splitlines():
        m = re.match(r"^\| `([a-z0-9_]+)` \| ([^|]+) \|", line)
        if m:
            rows[m.group(1)] = m.group(2).strip()
    return rows


def test_the_model_has_the_documented_values():
    doc = documented()
    num = {k: float(v) for k, v in doc.items() if re.fullmatch(r"[0-9.]+", v)}
    w = World([RobotSpec("r")])
    m = w.model
    name = lambda kind, n: mujoco.mj_name2id(m, kind, n)  # noqa: E731
    body = name(mujoco.mjtObj.mjOBJ_BODY, "r")
    wheel = name(mujoco.mjtObj.mjOBJ_BODY, "r_fl_wheel")
    geom = name(mujoco.mjtObj.mjOBJ_GEOM, "r_fl_wheel")
    joint = name(mujoco.mjtObj.mjOBJ_JOINT, "r_fl_wheel_joint")
    chassis = name(mujoco.mjtObj.mjOBJ_GEOM, "r_chassis")
    close = lambda a, b: math.isclose(a, b, rel_tol=1e-9, abs_tol=1e-12)  # noqa: E731
    assert close(m.geom_size[geom][0], num["wheel_radius_m"])
    assert close(2 * m.geom_size[geom][1], num["wheel_width_m"])
    pos = {w_: m.body_pos[name(mujoco.mjtObj.mjOBJ_BODY, f"r_{w_}_wheel")] for w_ in ("fl", "fr", "rl", "rr")}
    assert close(pos["fl"][0] - pos["rl"][0], num["wheelbase_m"])
    assert close(pos["fl"][1] - pos["fr"][1], num["track_m"])
    assert close(m.body_mass[wheel], num["wheel_mass_kg"])
    # MuJoCo may reorder principal axes; the set of moments is what the URDF gives.
    assert sorted(m.body_inertia[wheel]) == pytest.approx(sorted(
        [num["wheel_inertia_cross_kgm2"], num["wheel_inertia_spin_kgm2"], num["wheel_inertia_cross_kgm2"]]))
    assert close(m.body_mass[body], num["body_mass_kg"])
    assert sorted(m.body_inertia[body]) == pytest.approx(sorted(
        [num["body_inertia_xx_kgm2"], num["body_inertia_yy_kgm2"], num["body_inertia_zz_kgm2"]]))
    assert close(m.body_ipos[body][2], num["body_com_height_m"])
    assert close(m.body_pos[body][2], num["body_height_m"])
    box = [float(x) for x in doc["body_box_m"].split("×")]
    assert [2 * s for s in m.geom_size[chassis]] == pytest.approx(box)
    motor = name(mujoco.mjtObj.mjOBJ_ACTUATOR, "r_fl_motor")
    assert close(m.actuator_ctrlrange[motor][1], num["max_wheel_torque_nm"])
    assert close(ROSBOT_SPEED_LOOP.max_torque_nm, num["max_wheel_torque_nm"])
    assert close(m.dof_damping[m.jnt_dofadr[joint]], num["wheel_damping_nms"])
    assert close(m.dof_frictionloss[m.jnt_dofadr[joint]], num["wheel_friction_nm"])
    assert close(m.geom_friction[geom][0], num["floor_friction"])
    assert close(m.opt.timestep, num["timestep_s"])
    d = ROSBOT_DRIVE
    for key, value in [
        ("max_wheel_speed_radps", d.max_wheel_speed_radps), ("drive_wheel_radius_m", d.wheel_radius_m),
        ("drive_wheel_separation_m", d.wheel_separation_m),
        ("drive_separation_multiplier", d.wheel_separation_multiplier),
        ("max_linear_mps", d.max_linear_mps), ("max_linear_accel_mps2", d.max_linear_accel_mps2),
        ("max_angular_radps", d.max_angular_radps), ("max_angular_accel_radps2", d.max_angular_accel_radps2),
        ("cmd_vel_timeout_s", d.cmd_vel_timeout_s), ("speed_loop_kp", ROSBOT_SPEED_LOOP.kp_nm_per_radps),
        ("speed_loop_ki", ROSBOT_SPEED_LOOP.ki_nm_per_rad),
    ]:
        assert close(value, num[key]), key
    from robosync.physics.process import DEFAULT_ODOMETRY_RATE_HZ
    assert DEFAULT_ODOMETRY_RATE_HZ == num["odometry_rate_hz"]


def drive(command, seconds=10.0, friction=None):
    """Drives one robot with `command` (ν, ω) repeated every 50 ms: the unwrapped true and
    odometry headings, the final poses and the world."""
    w = World([RobotSpec("r")], friction=friction)
    true_yaw = odom_yaw = prev_t = prev_o = 0.0
    for k in range(round(seconds / w.dt_s)):
        if k % 50 == 0:
            w.command("r", *command)
        w.step()
        g, o = w.ground_truth("r"), w.odometry("r")
        true_yaw += math.remainder(g.yaw_rad - prev_t, 2 * math.pi)
        odom_yaw += math.remainder(o.yaw_rad - prev_o, 2 * math.pi)
        prev_t, prev_o = g.yaw_rad, o.yaw_rad
    return true_yaw, odom_yaw, g, o, w


def test_on_a_straight_line_wheel_odometry_follows_the_ground_truth():
    true_yaw, odom_yaw, g, o, w = drive((0.3, 0.0))
    assert g.x_m > 2.8  # 0.3 m/s for 10 s, after the 0.3 s ramp
    assert math.hypot(g.x_m - o.x_m, g.y_m - o.y_m) < 0.02
    assert abs(true_yaw) < 1e-3 and abs(odom_yaw) < 1e-3
    r = w.robots["r"]
    assert r.drive.saturated_steps == 0 and r.torque_saturated_steps == 0


def test_spinning_in_place_the_wheels_scrub_and_odometry_drifts():
    true_yaw, odom_yaw, g, o, _ = drive((0.0, 1.5))
    assert math.hypot(g.x_m, g.y_m) < 0.05  # turns about its centre
    assert true_yaw > 5.0  # it does turn
    # Odometry believes the ICR factor 1.45; the body scrubs more and turns less.
    assert odom_yaw > 1.10 * true_yaw, (odom_yaw, true_yaw)


def test_with_the_imu_odometry_keeps_its_heading_while_the_wheels_scrub():
    w = World([RobotSpec("r")], odometry="imu")
    for k in range(10000):
        if k % 50 == 0:
            w.command("r", 0.0, 1.5)
        w.step()
    g, o = w.ground_truth("r"), w.odometry("r")
    assert abs(math.remainder(o.yaw_rad - g.yaw_rad, 2 * math.pi)) < 0.01


def test_the_wheel_speed_limit_scales_both_sides():
    _, _, _, _, w = drive((0.9, 3.0), seconds=2.0)
    assert w.robots["r"].drive.saturated_steps > 0


def test_a_command_times_out_after_half_a_second():
    w = World([RobotSpec("r")])
    w.command("r", 0.3, 0.0)
    for _ in range(2000):
        w.step()
    d = w.robots["r"].drive
    assert d.timeouts == 1
    assert abs(w.ground_truth_twist("r")[0]) < 0.01


def test_worlds_with_bad_robots_or_friction_are_refused():
    with pytest.raises(ModelError, match="repeat"):
        world_xml([RobotSpec("a"), RobotSpec("a")])
    with pytest.raises(ModelError, match="friction"):
        world_xml([RobotSpec("a")], friction=-1.0)
    with pytest.raises(ModelError, match="name"):
        world_xml([RobotSpec("1a")])
    two = World([RobotSpec("leader"), RobotSpec("follower", x_m=-0.5, yaw_rad=0.3)])
    g = two.ground_truth("follower")
    assert (g.x_m, g.y_m) == pytest.approx((-0.5, 0.0)) and g.yaw_rad == pytest.approx(0.3)


def test_the_cdr_is_the_bytes_of_robosync_ros(cli, tmp_path):
    out = tmp_path / "t.cdr"
    cli("ros2", "encode", "twist", "--linear-x", "0.2", "--angular-z", "-0.5", "--out", out)
    t = cdr.decode_twist(out.read_bytes())
    assert t == (0.2, 0.0, 0.0, 0.0, 0.0, -0.5)
    cli("ros2", "encode", "odometry", "--x", "1.5", "--y", "-0.25", "--yaw", "0.7", "--linear-x", "0.3",
        "--angular-z", "-0.2", "--stamp-ns", "12345000000", "--out", tmp_path / "o.cdr")
    odom = cdr.encode_odometry(12_345_000_000, "odom", "base_link", 1.5, -0.25, 0.7, 0.3, -0.2)
    assert odom == (tmp_path / "o.cdr").read_bytes()
    assert cdr.encode_clock(12_345_000_000) == bytes([0, 1, 0, 0, 12, 0, 0, 0]) + (345_000_000).to_bytes(4, "little")
    # A lockstep grant: a Clock, then every other node's last request (the bytes of
    # robosync_net::clock::sim_time's GRANT_BYTES).
    assert cdr.encode_grant(1_500_000_000, [("leader", 2_000_000_000)]).hex() == (
        "00010000010000000065cd1d01000000070000006c656164657200000200000000000000")
