#!/usr/bin/env python3
"""Session-mode interop: a follower written against docs/net.md and the robosync_link
handshake docs only, with the Python `noiseprotocol` package over the Python `eclipse-zenoh`
client.

It runs hello -> challenge -> Noise KK message 1 (payload = the challenge) -> message 2 ->
confirmation (the first transport message, empty payload) with a robosync leader, then
decodes the leader's session frames: ChaCha20-Poly1305 under the responder->initiator key,
nonce = 4 zero bytes || sequence u64 LE (the noise library's own receiving cipher state,
its nonce set to the frame's sequence), the 40-byte header as associated data.

Exit status 0 when --count frames were decoded and every check held, 1 otherwise.
"""
import argparse
import hashlib
import math
import os
import queue
import struct
import sys
import time
import tomllib

import zenoh
from noise.connection import Keypair, NoiseConnection

HS = struct.Struct("<4sBBHIIQ")  # magic, version, kind, body len, from, to, attempt
HELLO, CHALLENGE, INIT, RESPONSE, CONFIRM = 1, 2, 3, 4, 5
FRAME = struct.Struct("<4sBBHIIQQQ")  # magic, version, mode, len, sender, epoch, stream, seq, ts
SESSION_MODE = 4
TAG_LEN = 16


def read_key(path, tag):
    with open(path, "r", encoding="ascii") as f:
        word, hexkey = f.read().split()
    if word != tag or len(hexkey) != 64:
        raise ValueError(f"{path}: not a {tag} file")
    return bytes.fromhex(hexkey)


def read_roster_key(path, robot):
    with open(path, "rb") as f:
        roster = tomllib.load(f)
    try:
        return bytes.fromhex(roster["robots"][robot])
    except KeyError:
        raise ValueError(f"{robot} is not in {path}") from None


def hs_message(kind, frm, to, attempt, body=b""):
    return HS.pack(b"RSHS", 1, kind, len(body), frm, to, attempt) + body


def parse_hs(b):
    magic, version, kind, n, frm, to, attempt = HS.unpack_from(b)
    if magic != b"RSHS" or version != 1 or len(b) != HS.size + n:
        raise ValueError("malformed handshake message")
    return kind, frm, to, attempt, bytes(b[HS.size :])


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--connect", required=True)
    ap.add_argument("--fleet", required=True)
    ap.add_argument("--leader", default="leader")
    ap.add_argument("--me", default="follower")
    ap.add_argument("--leader-index", type=int, default=0)
    ap.add_argument("--me-index", type=int, default=1)
    ap.add_argument("--key", required=True, help="this follower's ID.key")
    ap.add_argument("--roster", required=True)
    ap.add_argument("--count", type=int, default=20)
    ap.add_argument("--timeout", type=float, default=30.0)
    a = ap.parse_args()
    deadline = time.monotonic() + a.timeout

    private = read_key(a.key, "robosync-x25519-private-v1")
    leader_pub = read_roster_key(a.roster, a.leader)

    conf = zenoh.Config()
    conf.insert_json5("mode", '"peer"')
    conf.insert_json5("connect/endpoints", f'["{a.connect}"]')
    conf.insert_json5("listen/endpoints", "[]")
    conf.insert_json5("scouting/multicast/enabled", "false")
    conf.insert_json5("scouting/gossip/enabled", "false")
    session = zenoh.open(conf)
    hs_in, frames = queue.Queue(), queue.Queue()
    sub_hs = session.declare_subscriber(
        f"robosync/{a.fleet}/{a.leader}/hs/{a.me}", lambda s: hs_in.put(bytes(s.payload.to_bytes()))
    )
    sub_fr = session.declare_subscriber(
        f"robosync/{a.fleet}/{a.leader}/state/{a.me}",
        lambda s: frames.put(bytes(s.payload.to_bytes())),
    )
    pub = session.declare_publisher(f"robosync/{a.fleet}/{a.me}/hs/{a.leader}")

    fleet_tag = hashlib.sha256(b"robosync-fleet/v1" + a.fleet.encode()).digest()
    prologue = b"robosync-hs/v1" + fleet_tag + struct.pack("<II", a.me_index, a.leader_index)
    me, ld = a.me_index, a.leader_index

    # 1-2. hello until a challenge comes back (the leader may still be starting).
    attempt = int.from_bytes(os.urandom(8), "little")
    challenge = None
    while challenge is None:
        if time.monotonic() > deadline:
            print("no challenge from the leader", file=sys.stderr)
            return 1
        pub.put(hs_message(HELLO, me, ld, attempt))
        try:
            kind, frm, to, att, body = parse_hs(hs_in.get(timeout=0.5))
        except queue.Empty:
            continue
        if kind == CHALLENGE and att == attempt and (frm, to) == (ld, me):
            challenge = body

    # 3-4. Noise KK message 1 carrying the challenge, message 2 back.
    noise = NoiseConnection.from_name(b"Noise_KK_25519_ChaChaPoly_SHA256")
    noise.set_as_initiator()
    noise.set_keypair_from_private_bytes(Keypair.STATIC, private)
    noise.set_keypair_from_public_bytes(Keypair.REMOTE_STATIC, leader_pub)
    noise.set_prologue(prologue)
    noise.start_handshake()
    pub.put(hs_message(INIT, me, ld, attempt, noise.write_message(challenge)))
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            print("no Noise message 2 from the leader", file=sys.stderr)
            return 1
        try:
            kind, frm, to, att, body = parse_hs(hs_in.get(timeout=left))
        except queue.Empty:
            continue
        if kind == RESPONSE and att == attempt:
            noise.read_message(body)
            break
    if not noise.handshake_finished:
        print("handshake not finished after message 2", file=sys.stderr)
        return 1
    session_id = struct.unpack("<Q", noise.get_handshake_hash()[:8])[0]
    # 5. The confirmation: the first transport message, empty payload.
    pub.put(hs_message(CONFIRM, me, ld, attempt, noise.encrypt(b"")))
    print(f"handshake done, session id {session_id:016x}")

    # Frames: decrypt with the library's receiving cipher state, nonce = the sequence.
    cs = noise.noise_protocol.cipher_state_decrypt
    decoded, seqs = 0, set()
    while decoded < a.count:
        left = deadline - time.monotonic()
        if left <= 0:
            print(f"only {decoded} of {a.count} frames decoded", file=sys.stderr)
            return 1
        try:
            f = frames.get(timeout=left)
        except queue.Empty:
            continue
        magic, version, mode, plen, sender, epoch, stream, seq, ts = FRAME.unpack_from(f)
        if magic != b"RSYN" or version != 2 or mode != SESSION_MODE or plen not in (32, 48):
            raise ValueError(f"bad header {magic!r} v{version} mode {mode} len {plen}")
        if len(f) != FRAME.size + plen + TAG_LEN or sender != ld or epoch != 0:
            raise ValueError(f"bad frame: length {len(f)} sender {sender} epoch {epoch}")
        if stream != session_id:
            continue  # another session's frame (none expected)
        if seq in seqs:
            raise ValueError(f"sequence {seq} seen twice")
        seqs.add(seq)
        cs.set_nonce(seq)
        plain = cs.decrypt_with_ad(f[: FRAME.size], f[FRAME.size :])
        values = struct.unpack(f"<{plen // 8}d", plain)
        x, y = values[0], values[1]
        if not all(math.isfinite(v) for v in values) or abs(x) > 1.5 or abs(y) > 1.5:
            raise ValueError(f"frame {seq}: implausible state {values}")
        decoded += 1
    print(f"decoded {decoded} session frames (sequences {min(seqs)}..{max(seqs)}), last x = {x:.3f} m")
    sub_hs.undeclare()
    sub_fr.undeclare()
    session.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
