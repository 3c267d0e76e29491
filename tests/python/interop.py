#!/usr/bin/env python3
"""Interop test: a client written against docs/frame-format.md and docs/net.md only.

Subscribes with the Python `eclipse-zenoh` package to everything a robosync leader sends
(`robosync/<fleet>/leader/state/*`), checks the frame layout, decodes `plain` frames, and,
with the Python `cryptography` package and the pre-shared key file, decrypts `aead` frames
(HKDF-SHA256 per-link key, ChaCha20-Poly1305 with the 32-byte header as associated data).

Exit status 0 when --count frames were decoded and every check held, 1 otherwise.
"""
import argparse
import json
import math
import struct
import sys
import threading
import time

import zenoh

# Frame format version 2: magic, version, mode, payload len, sender, epoch, stream id, seq, ts.
HEADER = struct.Struct("<4sBBHIIQQQ")
MODES = {0: "plain", 1: "chaos", 2: "aead", 3: "chaos+aead", 4: "session", 5: "chaos+session"}
TAG_LEN = 16


def load_psk(path):
    with open(path, "r", encoding="ascii") as f:
        tag, hexkey = f.read().split()
    if tag != "robosync-psk-v1" or len(hexkey) != 64:
        raise ValueError(f"{path}: not a robosync-psk-v1 key file")
    return bytes.fromhex(hexkey)


def link_key(psk, fleet, sender, receiver, stream, epoch):
    """HKDF-SHA256 as docs/frame-format.md gives it (fleet tag, both ends, stream id, epoch)."""
    import hashlib

    from cryptography.hazmat.primitives import hashes
    from cryptography.hazmat.primitives.kdf.hkdf import HKDF

    fleet_tag = hashlib.sha256(b"robosync-fleet/v1" + fleet.encode()).digest()
    info = (
        b"robosync-link/v2 chacha20poly1305"
        + fleet_tag
        + struct.pack("<IIQI", sender, receiver, stream, epoch)
    )
    return HKDF(algorithm=hashes.SHA256(), length=32, salt=b"robosync-link/v2", info=info).derive(psk)


def decode(frame, psk, receiver, fleet):
    """Returns (header dict, values) or raises ValueError."""
    if len(frame) < HEADER.size:
        raise ValueError(f"frame of {len(frame)} bytes is shorter than the header")
    magic, version, mode, plen, sender, epoch, stream, seq, ts = HEADER.unpack_from(frame)
    if magic != b"RSYN" or version != 2 or mode not in MODES or plen not in (32, 48):
        raise ValueError(f"bad header {magic!r} v{version} mode {mode} len {plen}")
    tag = TAG_LEN if mode in (2, 3, 4, 5) else 0
    if len(frame) != HEADER.size + plen + tag:
        raise ValueError(f"frame length {len(frame)} != {HEADER.size} + {plen} + {tag}")
    header = frame[: HEADER.size]
    body = frame[HEADER.size :]
    if mode in (2, 3):
        from cryptography.hazmat.primitives.ciphers.aead import ChaCha20Poly1305

        if psk is None:
            raise ValueError("an aead frame but no --psk")
        key = link_key(psk, fleet, sender, receiver, stream, epoch)
        nonce = struct.pack("<IQ", epoch, seq)
        body = ChaCha20Poly1305(key).decrypt(nonce, body, header)
    values = struct.unpack(f"<{plen // 8}d", body)
    h = dict(mode=MODES[mode], sender=sender, epoch=epoch, stream=stream, sequence=seq, timestamp_ns=ts)
    return h, values


def main():
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--connect", required=True, help="the leader's endpoint, e.g. tcp/127.0.0.1:7447")
    ap.add_argument("--fleet", required=True)
    ap.add_argument("--receiver", default="follower", help="receiver robot id (key suffix)")
    ap.add_argument("--receiver-index", type=int, default=1, help="its index in the scenario")
    ap.add_argument("--mode", required=True, choices=["plain", "aead"])
    ap.add_argument("--psk", help="key file for aead")
    ap.add_argument("--count", type=int, default=50)
    ap.add_argument("--timeout", type=float, default=30.0)
    a = ap.parse_args()
    psk = load_psk(a.psk) if a.psk else None

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", json.dumps([a.connect]))
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")

    frames = []
    lock = threading.Lock()
    done = threading.Event()

    def on_sample(sample):
        with lock:
            frames.append((str(sample.key_expr), bytes(sample.payload.to_bytes())))
            if len(frames) >= a.count:
                done.set()

    key = f"robosync/{a.fleet}/leader/state/*"
    with zenoh.open(conf) as session:
        sub = session.declare_subscriber(key, on_sample)
        done.wait(a.timeout)
        sub.undeclare()

    problems = []
    decoded = []
    for k, f in frames:
        if k != f"robosync/{a.fleet}/leader/state/{a.receiver}":
            continue
        try:
            h, v = decode(f, psk, a.receiver_index, a.fleet)
        except Exception as e:  # noqa: BLE001 - every failure is a finding
            problems.append(f"{k}: {e}")
            continue
        if h["mode"] != a.mode:
            problems.append(f"mode {h['mode']} != {a.mode}")
        if not all(math.isfinite(x) for x in v) or abs(v[0]) > 2 or abs(v[1]) > 2:
            problems.append(f"implausible leader state {v}")
        age_s = time.time() - h["timestamp_ns"] / 1e9
        if not (-1.0 < age_s < 120.0):
            problems.append(f"time stamp {h['timestamp_ns']} is {age_s:.1f} s old")
        decoded.append((h, v))
    seqs = [h["sequence"] for h, _ in decoded]
    if any(b <= a_ for a_, b in zip(seqs, seqs[1:])):
        problems.append("sequence numbers do not increase")
    if len(decoded) < a.count:
        problems.append(f"decoded {len(decoded)} frames of the {a.count} wanted within {a.timeout} s")
    report = {
        "mode": a.mode,
        "frames": len(frames),
        "decoded": len(decoded),
        "first": decoded[0] if decoded else None,
        "problems": problems[:10],
    }
    print(json.dumps(report, default=str))
    return 0 if not problems else 1


if __name__ == "__main__":
    sys.exit(main())
