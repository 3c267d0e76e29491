"""A slow Foxglove WebSocket client for benchmarks/live_fleet.sh (Python `websockets`).

Subscribes to every channel a robosync live server advertises and reads one message every
--delay-ms milliseconds at most, so that a server streaming faster than that must drop (its
per-client queue is bounded). Counts what arrives until the server closes or --seconds
pass, and prints one JSON line: {"received": N, "by_topic": {...}, "channels": C}.

    live_slow_client.py ws://127.0.0.1:PORT [--delay-ms 1] [--seconds 600]
"""

import argparse
import json
import struct
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

SUBPROTOCOLS = ["foxglove.sdk.v1", "foxglove.websocket.v1"]


def main():
    p = argparse.ArgumentParser()
    p.add_argument("url")
    p.add_argument("--delay-ms", type=float, default=1.0)
    p.add_argument("--seconds", type=float, default=600.0)
    a = p.parse_args()
    deadline = time.monotonic() + a.seconds
    ws = None
    while ws is None:
        try:
            ws = connect(a.url, subprotocols=SUBPROTOCOLS, open_timeout=5, max_size=None)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)
    subscribed, by_topic, received = {}, {}, 0
    try:
        while time.monotonic() < deadline:
            try:
                msg = ws.recv(timeout=max(0.1, deadline - time.monotonic()))
            except TimeoutError:
                break
            if isinstance(msg, str):
                m = json.loads(msg)
                if m["op"] == "advertise":
                    subs = []
                    for ch in m["channels"]:
                        sid = len(subscribed) + 1
                        subscribed[sid] = ch["topic"]
                        subs.append({"id": sid, "channelId": ch["id"]})
                    ws.send(json.dumps({"op": "subscribe", "subscriptions": subs}))
                continue
            if msg[0] != 0x01:
                continue
            (sid,) = struct.unpack_from("<I", msg, 1)
            topic = subscribed.get(sid, "?")
            by_topic[topic] = by_topic.get(topic, 0) + 1
            received += 1
            if a.delay_ms > 0:
                time.sleep(a.delay_ms / 1000.0)
    except ConnectionClosed:
        pass  # the fleet ended and stopped its server
    finally:
        ws.close()
    print(json.dumps({"received": received, "channels": len(subscribed), "by_topic": by_topic}))


if __name__ == "__main__":
    main()
