"""Checks robosync's recordings and ROS 2 messages with tools nobody here wrote.

1. The Python `mcap` package reads a recording of `robosync run --mcap` and finds the
   expected channels, schemas and message counts.
2. The Python `rosbags` package deserialises robosync's CDR Twist and Odometry, and robosync
   decodes the CDR Twist and Odometry that `rosbags` serialises.

Usage: ros_interop.py --bin target/release/robosync --work DIR
Prints "N passed, 0 failed" and exits 0 when every check passes.
"""

import argparse
import csv
import json
import math
import pathlib
import subprocess
import sys

import numpy as np
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore

CHECKS = []


def check(fn):
    CHECKS.append(fn)
    return fn


def run(bin_, *args, timeout=600):
    p = subprocess.run([bin_, *args], capture_output=True, timeout=timeout)
    if p.returncode != 0:
        raise AssertionError(f"robosync {' '.join(args)} failed: {p.stderr.decode()}")
    return p.stdout


def read_mcap(path):
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        counts = {
            summary.channels[cid].topic: n
            for cid, n in summary.statistics.channel_message_counts.items()
        }
        schemas = {
            c.topic: (summary.schemas[c.schema_id].name, summary.schemas[c.schema_id].encoding, c.message_encoding)
            for c in summary.channels.values()
        }
        first = {}
        for schema, channel, message in reader.iter_messages():
            first.setdefault(channel.topic, message)
        return counts, schemas, first


@check
def mcap_reads_a_run_recording(ctx):
    out = ctx.work / "run"
    run(ctx.bin, "run", "--mcap", "--out", str(out), "--json")
    rows = sum(1 for _ in csv.reader(open(out / "timeseries.csv"))) - 1
    robots = len(json.load(open(out / "summary.json"))["scenario"]["robots"])
    counts, schemas, first = read_mcap(out / "run.mcap")
    expected = {"/tf": 2 * rows}
    for rid in ("leader", "follower"):
        for ch in ("pose", "reference", "state"):
            expected[f"/robots/{rid}/{ch}"] = rows
    for topic, n in expected.items():
        assert counts.get(topic) == n, (topic, counts.get(topic), n)
    # The paper preset uses a chaos link: one frame every link.period_s = 0.02 s for 50 s.
    assert counts.get("/link/frames") == 2500, counts.get("/link/frames")
    assert schemas["/robots/leader/pose"] == ("foxglove.PoseInFrame", "jsonschema", "json")
    assert schemas["/tf"] == ("foxglove.FrameTransform", "jsonschema", "json")
    assert schemas["/robots/follower/state"][0] == "robosync.RobotState"
    pose = json.loads(first["/robots/leader/pose"].data)
    assert pose["frame_id"] == "world" and set(pose["pose"]) == {"position", "orientation"}
    tf = json.loads(first["/tf"].data)
    assert tf["parent_frame_id"] == "world", tf
    assert robots == 2
    return f"{sum(counts.values())} messages on {len(counts)} channels, {rows} rows"


@check
def mcap_reads_a_fleet_recording(ctx):
    out = ctx.work / "fleet"
    run(ctx.bin, "fleet", "--mcap", "--out", str(out), "--time-scale", "10",
        "--set", "duration_s=3", "--set", "metrics.settle_s=1", "--startup-s", "2", timeout=120)
    rows = sum(1 for _ in csv.reader(open(out / "timeseries.csv"))) - 1
    counts, schemas, _ = read_mcap(out / "run.mcap")
    assert counts["/robots/follower/state"] == rows, (counts, rows)
    assert counts["/tf"] == 2 * rows
    return f"{rows} rows per robot"


@check
def mcap_reads_a_node_recording_with_ros2_messages(ctx):
    path = pathlib.Path(ctx.node_mcap)
    counts, schemas, first = read_mcap(path)
    assert schemas["/cmd_vel"] == ("geometry_msgs/msg/Twist", "ros2msg", "cdr"), schemas
    assert schemas["/odometry/filtered"] == ("nav_msgs/msg/Odometry", "ros2msg", "cdr")
    ts = get_typestore(Stores.ROS2_HUMBLE)
    twist = ts.deserialize_cdr(first["/cmd_vel"].data, "geometry_msgs/msg/Twist")
    odom = ts.deserialize_cdr(first["/odometry/filtered"].data, "nav_msgs/msg/Odometry")
    assert odom.header.frame_id == "odom"
    assert math.isfinite(twist.linear.x)
    assert counts["/cmd_vel"] > 10 and counts["/odometry/filtered"] > 10, counts
    assert counts["/robots/follower/state"] > 10
    return f"{counts['/cmd_vel']} Twist, {counts['/odometry/filtered']} Odometry"


@check
def rosbags_reads_robosync_twist(ctx):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = ctx.work / "twist.cdr"
    run(ctx.bin, "ros2", "encode", "twist", "--linear-x", "0.25", "--angular-z", "-1.5", "--out", str(path))
    t = ts.deserialize_cdr(path.read_bytes(), "geometry_msgs/msg/Twist")
    assert (t.linear.x, t.linear.y, t.linear.z) == (0.25, 0.0, 0.0)
    assert (t.angular.x, t.angular.y, t.angular.z) == (0.0, 0.0, -1.5)
    ref = ts.serialize_cdr(t, "geometry_msgs/msg/Twist")
    assert bytes(ref) == path.read_bytes(), "robosync's bytes differ from rosbags' for the same Twist"
    return "52 bytes, identical to rosbags' own"


@check
def rosbags_reads_robosync_odometry(ctx):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    path = ctx.work / "odom.cdr"
    run(ctx.bin, "ros2", "encode", "odometry", "--x", "1.25", "--y", "-2.5", "--yaw", "0.75",
        "--stamp-ns", "12345678901", "--frame-id", "odom", "--child-frame-id", "base_link",
        "--linear-x", "0.3", "--angular-z", "0.2", "--out", str(path))
    o = ts.deserialize_cdr(path.read_bytes(), "nav_msgs/msg/Odometry")
    assert (o.header.stamp.sec, o.header.stamp.nanosec) == (12, 345678901)
    assert o.header.frame_id == "odom" and o.child_frame_id == "base_link"
    p = o.pose.pose
    assert (p.position.x, p.position.y) == (1.25, -2.5)
    yaw = math.atan2(2 * (p.orientation.w * p.orientation.z), 1 - 2 * p.orientation.z ** 2)
    assert abs(yaw - 0.75) < 1e-12, yaw
    assert o.twist.twist.linear.x == 0.3 and o.twist.twist.angular.z == 0.2
    assert bytes(ts.serialize_cdr(o, "nav_msgs/msg/Odometry")) == path.read_bytes()
    return f"{path.stat().st_size} bytes, identical to rosbags' own"


def rosbags_odometry(ts, little_endian=True):
    T = ts.types
    return T["nav_msgs/msg/Odometry"](
        header=T["std_msgs/msg/Header"](
            stamp=T["builtin_interfaces/msg/Time"](sec=7, nanosec=250000000),
            frame_id="map_frame_with_a_longer_name"),
        child_frame_id="rosbot_base",
        pose=T["geometry_msgs/msg/PoseWithCovariance"](
            pose=T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=-0.5, y=3.0, z=0.0),
                orientation=T["geometry_msgs/msg/Quaternion"](
                    x=0.0, y=0.0, z=math.sin(-2.0 / 2), w=math.cos(-2.0 / 2))),
            covariance=np.arange(36, dtype=np.float64) * 0.01),
        twist=T["geometry_msgs/msg/TwistWithCovariance"](
            twist=T["geometry_msgs/msg/Twist"](
                linear=T["geometry_msgs/msg/Vector3"](x=0.1, y=0.0, z=0.0),
                angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=-0.4)),
            covariance=np.full(36, 0.5)),
    )


@check
def robosync_reads_rosbags_twist(ctx):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    T = ts.types
    t = T["geometry_msgs/msg/Twist"](
        linear=T["geometry_msgs/msg/Vector3"](x=0.4, y=0.0, z=0.0),
        angular=T["geometry_msgs/msg/Vector3"](x=0.0, y=0.0, z=0.9))
    for name, data in (("le", ts.serialize_cdr(t, "geometry_msgs/msg/Twist")),
                       ("be", ts.serialize_cdr(t, "geometry_msgs/msg/Twist", little_endian=False))):
        path = ctx.work / f"rosbags-twist-{name}.cdr"
        path.write_bytes(bytes(data))
        v = json.loads(run(ctx.bin, "ros2", "decode", "twist", str(path)))
        assert v["linear"] == {"x": 0.4, "y": 0.0, "z": 0.0}, v
        assert v["angular"]["z"] == 0.9, v
    return "little- and big-endian"


@check
def robosync_reads_rosbags_odometry(ctx):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    o = rosbags_odometry(ts)
    for name, data in (("le", ts.serialize_cdr(o, "nav_msgs/msg/Odometry")),
                       ("be", ts.serialize_cdr(o, "nav_msgs/msg/Odometry", little_endian=False))):
        path = ctx.work / f"rosbags-odom-{name}.cdr"
        path.write_bytes(bytes(data))
        v = json.loads(run(ctx.bin, "ros2", "decode", "odometry", str(path)))
        assert v["header"] == {"stamp": {"sec": 7, "nanosec": 250000000},
                               "frame_id": "map_frame_with_a_longer_name"}, v["header"]
        assert v["child_frame_id"] == "rosbot_base"
        assert v["pose"]["pose"]["position"] == {"x": -0.5, "y": 3.0, "z": 0.0}
        assert v["pose"]["covariance"] == list(np.arange(36, dtype=np.float64) * 0.01)
        assert v["twist"]["covariance"] == [0.5] * 36
        assert v["twist"]["twist"]["angular"]["z"] == -0.4
        assert abs(v["yaw_rad"] - (-2.0)) < 1e-12, v["yaw_rad"]
    return "little- and big-endian, with covariances"


@check
def robosync_refuses_a_cut_message_and_names_the_field(ctx):
    ts = get_typestore(Stores.ROS2_HUMBLE)
    data = bytes(ts.serialize_cdr(rosbags_odometry(ts), "nav_msgs/msg/Odometry"))
    path = ctx.work / "cut.cdr"
    path.write_bytes(data[:200])
    p = subprocess.run([ctx.bin, "ros2", "decode", "odometry", str(path)], capture_output=True, timeout=30)
    assert p.returncode == 2, p.returncode
    assert b"pose.covariance" in p.stderr, p.stderr
    return "exit 2, names pose.covariance"


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--bin", required=True)
    ap.add_argument("--work", required=True)
    ap.add_argument("--node-mcap", required=True)
    args = ap.parse_args()
    ctx = argparse.Namespace(bin=args.bin, work=pathlib.Path(args.work), node_mcap=args.node_mcap)
    passed = failed = 0
    for fn in CHECKS:
        try:
            note = fn(ctx)
            print(f"ok   {fn.__name__}: {note}")
            passed += 1
        except Exception as e:  # report every check, then fail
            print(f"FAIL {fn.__name__}: {type(e).__name__}: {e}")
            failed += 1
    print(f"{passed} passed, {failed} failed")
    sys.exit(1 if failed else 0)


if __name__ == "__main__":
    main()
