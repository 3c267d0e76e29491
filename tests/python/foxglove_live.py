"""A foxglove.websocket.v1 client on the Python `websockets` package (nobody here wrote it).

The Foxglove SDK's server names the protocol `foxglove.sdk.v1` (Foxglove's current name for
foxglove.websocket.v1, the same messages) and accepts only that name, so the client offers
both and checks that the server chose one of them.

Connects to a robosync live server, subscribes to the pose and state channels of one or more
robots (ids separated by commas: one connection to `robosync fleet --live` carries them all),
and to `/link/frames` (the recording's cipher trace for `robosync run --live`, every frame a
node sealed or opened for nodes and `robosync fleet --live`) and to `/physics/scene` (the
bodies and wheels of a physics fleet), decodes every message until
the server closes (or --seconds pass), and writes what it got as JSON: per message pair
(same log time) the pose's position and the state's t_s, under "pairs" for the first robot
and under "by_robot" for each, the link-frame messages under "frames" and the scene updates
under "scenes" (with their log time). Usage:

    foxglove_live.py ws://127.0.0.1:PORT ROBOT_ID[,ROBOT_ID…] OUT.json [--seconds 120]
"""

import argparse
import json
import struct
import sys
import time

from websockets.sync.client import connect
from websockets.exceptions import ConnectionClosed

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]
MESSAGE_DATA = 0x01  # binary opcode: u8 op, u32 subscription id, u64 log time ns, payload


def main():
    p = argparse.ArgumentParser()
    p.add_argument("url")
    p.add_argument("robot")
    p.add_argument("out")
    p.add_argument("--seconds", type=float, default=120.0)
    a = p.parse_args()
    robots = a.robot.split(",")
    want = {}
    for i, r in enumerate(robots):
        want[f"/robots/{r}/pose"] = 2 * i + 1
        want[f"/robots/{r}/state"] = 2 * i + 2
    want["/link/frames"] = 2 * len(robots) + 1
    want["/physics/scene"] = 2 * len(robots) + 2
    deadline = time.monotonic() + a.seconds
    ws = None
    while ws is None:
        try:
            ws = connect(a.url, subprotocols=SUBPROTOCOLS, open_timeout=5, max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    assert ws.subprotocol in SUBPROTOCOLS, ws.subprotocol
    server_info = None
    channels = {}
    subscribed = {}
    poses = {r: {} for r in robots}
    states = {r: {} for r in robots}
    schemas = {}
    frames = []
    scenes = []
    try:
        while time.monotonic() < deadline:
            try:
                msg = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m["op"] == "serverInfo":
                    server_info = m
                elif m["op"] == "advertise":
                    subs = []
                    for ch in m["channels"]:
                        channels[ch["id"]] = ch
                        schemas[ch["topic"]] = (ch["schemaName"], ch.get("schemaEncoding"), ch["encoding"])
                        sid = want.get(ch["topic"])
                        if sid is not None and sid not in subscribed:
                            subscribed[sid] = ch["topic"]
                            subs.append({"id": sid, "channelId": ch["id"]})
                    if subs:
                        ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if msg[0] != MESSAGE_DATA:
                continue
            sid, log_time = struct.unpack_from("<IQ", msg, 1)
            topic = subscribed.get(sid, "")
            if not topic:
                continue
            body = json.loads(msg[13:])
            if topic == "/link/frames":
                frames.append(body)
                continue
            if topic == "/physics/scene":
                scenes.append({"log_time_ns": log_time, "update": body})
                continue
            robot = topic.split("/")[2]
            if topic.endswith("/pose"):
                poses[robot][log_time] = body
            elif topic.endswith("/state"):
                states[robot][log_time] = body
    except ConnectionClosed:
        pass  # the run ended and stopped its server
    finally:
        ws.close()
    by_robot = {}
    for r in robots:
        pairs = []
        for lt in sorted(poses[r]):
            if lt in states[r]:
                pos = poses[r][lt]["pose"]["position"]
                pairs.append({"log_time_ns": lt, "t_s": states[r][lt]["t_s"], "x": pos["x"], "y": pos["y"],
                              "state_x_m": states[r][lt]["x_m"], "frame_id": poses[r][lt]["frame_id"]})
        by_robot[r] = pairs
    n_poses = sum(len(p) for p in poses.values())
    n_states = sum(len(s) for s in states.values())
    # Whether the server ended with a WebSocket close frame (not a dropped connection).
    close_rcvd = getattr(getattr(ws, "protocol", None), "close_rcvd", None)
    json.dump({"server": server_info and server_info.get("name"), "subprotocol": ws.subprotocol, "schemas": schemas,
               "closed_by_server_frame": close_rcvd is not None,
               "poses": n_poses, "states": n_states, "pairs": by_robot[robots[0]], "by_robot": by_robot,
               "frames": frames, "scenes": scenes},
              open(a.out, "w"))
    print(f"foxglove client: {n_poses} pose, {n_states} state, {len(frames)} link-frame and "
          f"{len(scenes)} scene messages of "
          f"{len(robots)} robot(s) from "
          f"{server_info and server_info.get('name')}", file=sys.stderr)


if __name__ == "__main__":
    main()
