"""A forged-handshake flood from an unauthenticated Zenoh peer: as many hellos (or, with
--kind init, Noise message 1s) as one Python process can publish on
robosync/<fleet>/<follower>/hs/<leader>, for a bounded time.

Each message has a valid header (magic, version 2, kind 1 hello or 3 init, the follower's and
the leader's node ids, a fresh attempt id), the body its kind has (none for a hello; for an
init 80 random bytes where a challenge and Noise message 1 go) and a MAC of zeros: the sender
holds no key of the link, as an attacker would not. Prints the number sent and the rate.
"""
import argparse
import os
import struct
import time

from zenoh_peer import open_peer


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--connect", required=True, help="a Zenoh endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--fleet", required=True)
    ap.add_argument("--seconds", type=float, required=True, help="how long to flood (bounded)")
    ap.add_argument("--kind", choices=["hello", "init"], default="hello",
                    help="hello (kind 1) or init (kind 3: a challenge and Noise message 1)")
    a = ap.parse_args()
    session = open_peer(a.connect)
    pub = session.declare_publisher(f"robosync/{a.fleet}/follower/hs/leader")
    # follower = node 1, leader = node 0 in the default scenario.
    code, body = (1, b"") if a.kind == "hello" else (3, os.urandom(80))
    head = b"RSHS" + bytes([2, code]) + struct.pack("<HII", len(body), 1, 0)
    mac = bytes(16)
    sent, start = 0, time.monotonic()
    end = start + min(a.seconds, 60.0)
    while time.monotonic() < end:
        for _ in range(1000):
            sent += 1
            pub.put(head + struct.pack("<Q", sent) + body + mac)
    elapsed = time.monotonic() - start
    print(f"sent {sent} forged {a.kind} messages in {elapsed:.1f} s ({sent / elapsed:.0f}/s)")
    session.close()


if __name__ == "__main__":
    main()
