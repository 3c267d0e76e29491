"""``robosync-physics``: MuJoCo ROSbots behind the ROS 2 interface of a real ROSbot, over
Zenoh as ``zenoh-bridge-ros2dds`` carries it.

Per robot (namespace ``ns``): ``geometry_msgs/msg/Twist`` on ``<ns>/cmd_vel`` in,
``nav_msgs/msg/Odometry`` (wheel odometry, frame ``odom``) on ``<ns>/odometry/filtered`` and
the body's true pose (frame ``world``) on ``<ns>/ground_truth/odometry`` out, every
``1/odometry_rate_hz``; ``rosgraph_msgs/msg/Clock`` on ``clock`` whenever time moves.

Real time (the default): simulated time follows the wall clock from the start.

Lockstep (``--lockstep ID,ID,...``): the process owns time; the named nodes run with
``--use-sim-time`` and take turns with it. A node asks for a turn at a simulated time with a
``rosgraph_msgs/msg/Clock`` on ``robosync/<fleet>/<id>/clock/physics`` (the time it sleeps
until; the largest time there is, ``sec = 2^31 − 1, nanosec = 999999999``, when it leaves);
the process grants it on ``robosync/<fleet>/physics/clock/<id>`` with a Clock followed by the
request it holds from every other node (``cdr.encode_grant``: the node's turn starts once it
has heard those requests, which follow their frames on the same links). Turns at one
time go one node at a time, in the order of ``--lockstep``; the process advances to the
earliest time anyone asks for (or its next odometry) only when every node has asked for a
time later than now. Every wait is bounded: a node that does not answer for ``--stall-s`` of
real time (``--start-timeout-s`` for its first request) ends the run with exit status 3 and a
message naming it; requests and grants are repeated every 0.2 s while a side waits, so a lost
message costs time, not the run.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys
import threading
import time
from typing import Dict, List, Optional

from . import MissingEngine, require_zenoh
from .cdr import CdrError, decode_twist, encode_clock, encode_grant, encode_odometry

CMD_VEL = "cmd_vel"
ODOMETRY = "odometry/filtered"
GROUND_TRUTH = "ground_truth/odometry"
CLOCK = "clock"
#: The time a leaving node asks for: the largest builtin_interfaces/Time.
NEVER_NS = (2**31 - 1) * 1_000_000_000 + 999_999_999
RESEND_S = 0.2
#: Odometry messages per simulated second (diff_drive_controller.yaml publish_rate).
DEFAULT_ODOMETRY_RATE_HZ = 20.0
#: nav_msgs/Odometry covariance diagonals of the ROSbot's controller (diff_drive_controller.yaml).
POSE_COVARIANCE = (0.001, 0.001, 0.001, 0.001, 0.001, 0.01)
TWIST_COVARIANCE = (3.3e-5, 3.3e-5, 0.0, 0.0, 0.0, 2.8e-3)


def topic_key(namespace: str, topic: str) -> str:
    """The bridge's key of a ROS topic: ``topic_key("/bot1", "cmd_vel") == "bot1/cmd_vel"``
    (robosync_ros::topic_key)."""
    parts = [p for p in namespace.strip("/").split("/") if p] + topic.strip("/").split("/")
    return "/".join(parts)


def turn_key(fleet: str, node: str) -> str:
    return f"robosync/{fleet}/physics/clock/{node}"


def ready_key(fleet: str, node: str) -> str:
    return f"robosync/{fleet}/{node}/clock/physics"


def decode_clock_ns(data: bytes) -> int:
    """The time of a rosgraph_msgs/msg/Clock, ns."""
    b = bytes(data)
    if len(b) < 12 or b[:2] not in (b"\x00\x01", b"\x00\x00"):
        raise CdrError(f"{len(b)} bytes: not a rosgraph_msgs/msg/Clock")
    order = "<" if b[1] == 1 else ">"
    import struct
    sec, nanosec = struct.unpack(order + "iI", b[4:12])
    return sec * 1_000_000_000 + nanosec


class Stalled(RuntimeError):
    """A lockstep participant stopped answering."""


def parse_robot(text: str) -> dict:
    """``name=follower,ns=/follower,x=-0.5,y=0,yaw=0`` → a dict (ns defaults to ``/<name>``)."""
    out = {"x": 0.0, "y": 0.0, "yaw": 0.0}
    for part in text.split(","):
        k, sep, v = part.partition("=")
        if not sep:
            raise argparse.ArgumentTypeError(f"--robot {text!r}: write name=ID,ns=/NS,x=M,y=M,yaw=RAD")
        k = k.strip()
        if k in ("x", "y", "yaw"):
            out[k] = float(v)
        elif k in ("name", "ns"):
            out[k] = v.strip()
        else:
            raise argparse.ArgumentTypeError(f"--robot {text!r}: unknown field {k!r} (name, ns, x, y, yaw)")
    if "name" not in out:
        raise argparse.ArgumentTypeError(f"--robot {text!r}: name=ID is missing")
    out.setdefault("ns", "/" + out["name"])
    return out


class Physics:
    """The world, its Zenoh session and the lockstep state."""

    def __init__(self, args, world, session):
        zenoh = require_zenoh()
        self.args = args
        self.world = world
        self.session = session
        self.cv = threading.Condition()
        self.pending: List[tuple] = []
        self.wake: Dict[str, Optional[int]] = {n: None for n in args.lockstep}
        self.refused = 0
        self.commands: Dict[str, int] = {r["name"]: 0 for r in args.robot}
        self.turns = 0
        self.subs = []
        prio = zenoh.Priority.REAL_TIME
        block = zenoh.CongestionControl.BLOCK

        def pub(key):
            return session.declare_publisher(key, priority=prio, congestion_control=block)

        self.odom_pub, self.truth_pub = {}, {}
        # One subscriber for every command and every request: Zenoh delivers a peer's
        # messages to one subscriber in the order they were put, which two subscribers'
        # callbacks would not keep (a step's Twist must count before the request ending it).
        self.routes = {}
        for r in args.robot:
            name, ns = r["name"], r["ns"]
            self.odom_pub[name] = pub(topic_key(ns, ODOMETRY))
            self.truth_pub[name] = pub(topic_key(ns, GROUND_TRUTH))
            self.routes[topic_key(ns, CMD_VEL)] = self._on_twist(name)
        self.clock_pub = pub(CLOCK)
        self.turn_pub = {n: pub(turn_key(args.fleet, n)) for n in args.lockstep}
        for n in args.lockstep:
            self.routes[ready_key(args.fleet, n)] = self._on_ready(n)
        self.subs.append(session.declare_subscriber("**", self._dispatch))

    def _dispatch(self, sample):
        route = self.routes.get(str(sample.key_expr))
        if route is not None:
            route(sample)

    def _on_twist(self, name):
        def cb(sample):
            try:
                t = decode_twist(sample.payload.to_bytes())
            except CdrError:
                with self.cv:
                    self.refused += 1
                return
            with self.cv:
                self.pending.append((name, t[0], t[5]))
                self.commands[name] += 1
                self.cv.notify_all()
        return cb

    def _on_ready(self, node):
        def cb(sample):
            try:
                t = decode_clock_ns(sample.payload.to_bytes())
            except CdrError:
                return
            with self.cv:
                old = self.wake[node]
                # Requests only move forward (a repeated old one changes nothing).
                if old is None or t > old:
                    self.wake[node] = t
                self.cv.notify_all()
        return cb

    def apply_commands(self) -> None:
        with self.cv:
            cmds, self.pending = self.pending, []
        for name, v, w in cmds:
            if self.args.trace:
                print(f"trace: t={self.world.t_ns} twist {name} {v!r} {w!r}", file=sys.stderr)
            self.world.command(name, v, w)

    def publish(self, t_ns: int) -> None:
        for r in self.args.robot:
            name = r["name"]
            o = self.world.robots[name].odometry
            self.odom_pub[name].put(encode_odometry(
                t_ns, "odom", "base_link", o.x_m, o.y_m, o.yaw_rad, o.linear_mps, o.angular_radps,
                POSE_COVARIANCE, TWIST_COVARIANCE))
            g = self.world.ground_truth(name)
            v, w = self.world.ground_truth_twist(name)
            self.truth_pub[name].put(encode_odometry(t_ns, "world", "base_link", g.x_m, g.y_m, g.yaw_rad, v, w))

    def wait_until(self, ok, limit_s: float, resend, what) -> None:
        """Waits (real time) until ``ok()`` under the lock, resending every RESEND_S."""
        start = time.monotonic()
        with self.cv:
            while not ok():
                left = limit_s - (time.monotonic() - start)
                if left <= 0:
                    raise Stalled(what())
                if not self.cv.wait(timeout=min(RESEND_S, left)) and resend is not None:
                    self.cv.release()
                    try:
                        resend()
                    finally:
                        self.cv.acquire()


def _truth_line(r) -> str:
    """A row of ``--truth-csv`` (and of ``--rows-stdout``)."""
    return f"{r[0]:.6f},{r[1]}," + ",".join(repr(v) for v in r[2:]) + "\n"


def _record(rows, world, names, t_ns, stream=None):
    for n in names:
        g, o = world.ground_truth(n), world.odometry(n)
        rows.append((t_ns / 1e9, n, g.x_m, g.y_m, g.yaw_rad, o.x_m, o.y_m, o.yaw_rad) + world.wheel_angles(n))
        if stream is not None:
            stream.write(_truth_line(rows[-1]))
    if stream is not None:
        # Every robot of the instant at once: a live reader draws them as one scene.
        stream.flush()


def run(args) -> dict:
    zenoh = require_zenoh()
    from .model import RobotSpec
    from .world import World

    specs = [RobotSpec(r["name"], r["x"], r["y"], r["yaw"]) for r in args.robot]
    world = World(specs, model=args.model, friction=args.friction, odometry=args.odometry)
    step_ns = round(world.dt_s * 1e9)
    odom_ns = max(step_ns, round(1e9 / args.odometry_rate_hz / step_ns) * step_ns)
    record_ns = max(step_ns, round(args.record_period_s * 1e9 / step_ns) * step_ns)
    end_ns = round(args.duration_s * 1e9)
    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("listen/endpoints", json.dumps(args.listen))
    conf.insert_json5("connect/endpoints", json.dumps(args.connect))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    names = [r["name"] for r in args.robot]
    rows: list = []
    wall0 = time.monotonic()
    with zenoh.open(conf) as session:
        ph = Physics(args, world, session)
        print(f"robosync-physics: {len(names)} robot(s) {', '.join(names)}; "
              f"{'lockstep with ' + ', '.join(args.lockstep) if args.lockstep else 'real time'}; "
              f"listening on {', '.join(args.listen) or 'nothing'}", file=sys.stderr, flush=True)
        t_ns, next_odom, next_rec = 0, 0, 0
        if args.lockstep:
            ph.wait_until(lambda: all(w is not None for w in ph.wake.values()), args.start_timeout_s, None,
                          lambda: "lockstep: no request for a turn from " + ", ".join(
                              n for n, w in ph.wake.items() if w is None)
                          + f" within {args.start_timeout_s} s of the start (are they running with "
                            "--use-sim-time and connected to this process?)")
            # Zenoh declares subscriptions to the other peers asynchronously: a frame put at
            # t = 0 before the route to its subscriber is known would be lost in one run and
            # not in the next. Time starts once the declarations have settled.
            time.sleep(args.settle_s)
        while True:
            ph.apply_commands()
            if t_ns >= next_odom:
                ph.publish(t_ns)
                next_odom += odom_ns
            if t_ns >= next_rec:
                _record(rows, world, names, t_ns, sys.stdout if args.rows_stdout else None)
                next_rec += record_ns
            ph.clock_pub.put(encode_clock(t_ns))
            if args.lockstep:
                for n in args.lockstep:
                    with ph.cv:
                        due = ph.wake[n] is not None and ph.wake[n] <= t_ns
                    if not due:
                        continue
                    # The grant names every other node's last request: the node's turn
                    # starts once it has heard them, i.e. once their frames have arrived.
                    with ph.cv:
                        peers = [(m, w) for m, w in ph.wake.items() if m != n and w is not None]
                    grant = encode_grant(t_ns, peers)
                    ph.turns += 1
                    ph.turn_pub[n].put(grant)
                    ph.wait_until(lambda: ph.wake[n] > t_ns, args.stall_s,
                                  lambda: ph.turn_pub[n].put(grant),
                                  lambda: f"lockstep: {n} took its turn at t = {t_ns / 1e9:.3f} s and did not "
                                          f"ask for the next one within {args.stall_s} s of real time "
                                          "(stopped, or blocked outside its clock)")
                    ph.apply_commands()
                with ph.cv:
                    asked = [w for w in ph.wake.values() if w is not None and w < NEVER_NS]
                if not asked:
                    break  # every node has left
                nxt = min(min(asked), next_odom, next_rec)
            else:
                nxt = min(next_odom, next_rec)
                wait = wall0 + nxt / 1e9 - time.monotonic()
                if wait > 0:
                    time.sleep(wait)
            if nxt > end_ns:
                break
            world.step_to(nxt)
            t_ns = nxt
        for s in ph.subs:
            s.undeclare()
    wall = time.monotonic() - wall0
    if args.truth_csv:
        path = pathlib.Path(args.truth_csv)
        tmp = path.with_suffix(path.suffix + ".tmp")
        with tmp.open("w") as f:
            f.write("t_s,robot,x_m,y_m,yaw_rad,odom_x_m,odom_y_m,odom_yaw_rad,"
                    "wheel_fl_rad,wheel_fr_rad,wheel_rl_rad,wheel_rr_rad\n")
            for r in rows:
                f.write(_truth_line(r))
        tmp.replace(path)
    report = {"plant": "mujoco", "mujoco": require_mujoco_version(), "odometry": args.odometry, "sim_time_s": t_ns / 1e9,
              "wall_time_s": round(wall, 3), "steps": world.steps, "turns": ph.turns,
              "lockstep": list(args.lockstep), "refused_twists": ph.refused, "robots": {}}
    for n in names:
        r = world.robots[n]
        g, o = world.ground_truth(n), world.odometry(n)
        report["robots"][n] = {
            "commands": ph.commands[n],
            "ground_truth": [g.x_m, g.y_m, g.yaw_rad],
            "odometry": [o.x_m, o.y_m, o.yaw_rad],
            "odometry_error_m": math.hypot(g.x_m - o.x_m, g.y_m - o.y_m),
            "odometry_heading_error_rad": math.remainder(o.yaw_rad - g.yaw_rad, 2 * math.pi),
            "wheel_speed_saturated_fraction": r.drive.saturated_steps / max(1, r.drive.steps),
            "torque_saturated_fraction": r.torque_saturated_steps / max(1, world.steps),
            "command_timeouts": r.drive.timeouts,
        }
    return report


def require_mujoco_version() -> str:
    from . import require_mujoco
    return require_mujoco().__version__


def main(argv=None) -> int:
    p = argparse.ArgumentParser(prog="robosync-physics", description=__doc__.split("\n\n")[0])
    p.add_argument("--listen", action="append", default=[], help="Zenoh endpoint to listen on (e.g. tcp/127.0.0.1:7450)")
    p.add_argument("--connect", action="append", default=[], help="Zenoh endpoint to connect to")
    p.add_argument("--robot", action="append", type=parse_robot, required=True,
                   help="name=ID[,ns=/NS][,x=M][,y=M][,yaw=RAD] (repeat for more robots)")
    p.add_argument("--model", type=pathlib.Path, default=None, help="MJCF file (default: the shipped rosbot.xml)")
    p.add_argument("--friction", type=float, default=None, help="sliding friction of floor and wheels (default: the model's, 1.0)")
    p.add_argument("--odometry", choices=("wheels", "imu"), default="wheels",
                   help="turn rate of odometry/filtered: the wheels' (drifts when they scrub) or the IMU's")
    p.add_argument("--fleet", default="robosync", help="fleet name of the lockstep keys")
    p.add_argument("--lockstep", type=lambda s: [x for x in s.split(",") if x], default=[],
                   help="ID,ID,...: the nodes that take turns with the physics (their order breaks ties)")
    p.add_argument("--duration-s", type=float, default=60.0, help="simulated seconds at most")
    p.add_argument("--odometry-rate-hz", type=float, default=DEFAULT_ODOMETRY_RATE_HZ, help="odometry messages per simulated second")
    p.add_argument("--record-period-s", type=float, default=0.01, help="period of the --truth-csv rows")
    p.add_argument("--truth-csv", default=None, help="write ground truth and odometry rows here")
    p.add_argument("--rows-stdout", action="store_true",
                   help="write each --truth-csv row on stdout as it is recorded (the report goes to --report then)")
    p.add_argument("--report", default=None, help="write the report (JSON) here instead of on stdout")
    p.add_argument("--trace", action="store_true", help="print every Twist applied, with its time (stderr)")
    p.add_argument("--settle-s", type=float, default=1.0,
                   help="lockstep: real time between the last node's first request and t = 0")
    p.add_argument("--stall-s", type=float, default=30.0, help="real time a lockstep node may take for a turn")
    p.add_argument("--start-timeout-s", type=float, default=120.0, help="real time for every lockstep node's first request")
    args = p.parse_args(argv)
    if not args.listen and not args.connect:
        p.error("give --listen or --connect (an explicit endpoint, e.g. --listen tcp/127.0.0.1:7450)")
    if not (args.odometry_rate_hz > 0 and args.duration_s > 0 and args.record_period_s > 0):
        p.error("--odometry-rate-hz, --duration-s and --record-period-s must be positive")
    if args.rows_stdout and not args.report:
        p.error("--rows-stdout needs --report (the report would go on stdout among the rows)")
    try:
        report = run(args)
    except MissingEngine as e:
        print(f"robosync-physics: {e}", file=sys.stderr)
        return 2
    except Stalled as e:
        print(f"robosync-physics: {e}", file=sys.stderr)
        return 3
    if args.report:
        with open(args.report, "w") as f:
            json.dump(report, f)
            f.write("\n")
    else:
        json.dump(report, sys.stdout)
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
