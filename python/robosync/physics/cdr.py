"""The ROS 2 messages of the physics process in CDR (XCDR1), byte for byte as robosync-ros
encodes them: ``geometry_msgs/msg/Twist`` (decoded, either byte order),
``nav_msgs/msg/Odometry`` and ``rosgraph_msgs/msg/Clock`` (encoded little-endian).

Alignment counts from the byte after the 4-byte encapsulation header (``00 01 00 00``
little-endian, ``00 00 00 00`` big-endian).
"""

from __future__ import annotations

import math
import struct
from typing import Sequence, Tuple

CDR_LE = b"\x00\x01\x00\x00"
CDR_BE = b"\x00\x00\x00\x00"


class CdrError(ValueError):
    """Bytes that are not the expected message."""


def _time(t_ns: int) -> Tuple[int, int]:
    sec, nanosec = divmod(max(0, int(t_ns)), 1_000_000_000)
    return min(sec, 2**31 - 1), nanosec


def decode_twist(data: bytes) -> Tuple[float, float, float, float, float, float]:
    """``(linear.x, linear.y, linear.z, angular.x, angular.y, angular.z)`` of a Twist."""
    if len(data) < 4:
        raise CdrError(f"{len(data)} bytes: no CDR encapsulation header")
    head = bytes(data[:4])
    if head[:2] == CDR_LE[:2]:
        fmt = "<6d"
    elif head[:2] == CDR_BE[:2]:
        fmt = ">6d"
    else:
        raise CdrError(f"encapsulation {head[0]:02x} {head[1]:02x}: only plain CDR")
    body = bytes(data[4:])
    if not 48 <= len(body) <= 51:
        raise CdrError(f"geometry_msgs/msg/Twist is 48 bytes after the header, got {len(body)}")
    return struct.unpack(fmt, body[:48])


class _Writer:
    def __init__(self):
        self.buf = bytearray()

    def align(self, n: int) -> None:
        self.buf.extend(b"\x00" * ((-len(self.buf)) % n))

    def i32(self, v: int) -> None:
        self.align(4)
        self.buf.extend(struct.pack("<i", v))

    def u32(self, v: int) -> None:
        self.align(4)
        self.buf.extend(struct.pack("<I", v))

    def f64s(self, vs: Sequence[float]) -> None:
        self.align(8)
        self.buf.extend(struct.pack(f"<{len(vs)}d", *vs))

    def string(self, s: str) -> None:
        b = s.encode() + b"\x00"
        self.u32(len(b))
        self.buf.extend(b)

    def finish(self) -> bytes:
        return CDR_LE + bytes(self.buf)


def encode_clock(t_ns: int) -> bytes:
    """``rosgraph_msgs/msg/Clock``: ``builtin_interfaces/Time clock`` (12 bytes)."""
    w = _Writer()
    sec, nanosec = _time(t_ns)
    w.i32(sec)
    w.u32(nanosec)
    return w.finish()


def encode_grant(t_ns: int, peers: Sequence[Tuple[str, int]]) -> bytes:
    """A lockstep grant (``robosync/msg/LockstepGrant``, robosync_net::clock::sim_time::Grant):
    a Clock's ``builtin_interfaces/Time clock`` (the turn's time), then a sequence of
    ``(string node, builtin_interfaces/Time requested)``: the request the process holds from
    every other node of the lockstep."""
    w = _Writer()
    sec, nanosec = _time(t_ns)
    w.i32(sec)
    w.u32(nanosec)
    w.u32(len(peers))
    for node, requested_ns in peers:
        w.string(node)
        sec, nanosec = _time(requested_ns)
        w.i32(sec)
        w.u32(nanosec)
    return w.finish()


def encode_odometry(t_ns: int, frame_id: str, child_frame_id: str,
                    x_m: float, y_m: float, yaw_rad: float,
                    linear_x_mps: float, angular_z_radps: float,
                    pose_covariance_diagonal: Sequence[float] = (0.0,) * 6,
                    twist_covariance_diagonal: Sequence[float] = (0.0,) * 6) -> bytes:
    """A planar ``nav_msgs/msg/Odometry`` (z = 0, orientation the yaw about +z)."""
    w = _Writer()
    sec, nanosec = _time(t_ns)
    w.i32(sec)
    w.u32(nanosec)
    w.string(frame_id)
    w.string(child_frame_id)
    half = yaw_rad / 2.0
    w.f64s([x_m, y_m, 0.0, 0.0, 0.0, math.sin(half), math.cos(half)])
    w.f64s(_diagonal(pose_covariance_diagonal))
    w.f64s([linear_x_mps, 0.0, 0.0, 0.0, 0.0, angular_z_radps])
    w.f64s(_diagonal(twist_covariance_diagonal))
    return w.finish()


def _diagonal(d: Sequence[float]) -> list:
    m = [0.0] * 36
    for i, v in enumerate(d):
        m[i * 7] = float(v)
    return m
