#!/usr/bin/env python3
"""Session-mode interop: a follower written against docs/net.md and the robosync_link
handshake docs only, with the Python `noiseprotocol` package over the Python `eclipse-zenoh`
client.

It runs hello -> challenge -> Noise KK message 1 (the challenge in clear, then the Noise
message with the challenge as payload) -> message 2 -> confirmation (the first transport
message, empty payload) with a robosync leader, every handshake message (version 2) ending
in the 16-byte link MAC: HMAC-SHA256 under a key from HKDF-SHA256 over the static-static
X25519 (the `cryptography` package), checked on every message from the leader; then it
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

import hmac

from zenoh_peer import open_peer
from cryptography.hazmat.primitives.asymmetric.x25519 import X25519PrivateKey, X25519PublicKey
from noise.connection import Keypair, NoiseConnection

HS = struct.Struct("<4sBBHIIQ")  # magic, version, kind, body len, from, to, attempt
HELLO, CHALLENGE, INIT, RESPONSE, CONFIRM = 1, 2, 3, 4, 5
HS_VERSION = 2
MAC_LEN = 16
MAC_SALT = b"robosync-hs-mac/v2"
I2R, R2I = 1, 2  # direction byte of the MAC key: initiator -> responder, responder -> initiator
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


def hkdf_sha256(salt, ikm, info):
    prk = hmac.new(salt, ikm, hashlib.sha256).digest()
    return hmac.new(prk, info + b"\x01", hashlib.sha256).digest()


def mac_key(private, peer_public, fleet_tag, initiator, responder, direction):
    """The link MAC key of one direction: HKDF-SHA256 over the static-static X25519."""
    ss = X25519PrivateKey.from_private_bytes(private).exchange(
        X25519PublicKey.from_public_bytes(peer_public)
    )
    info = fleet_tag + struct.pack("<IIB", initiator, responder, direction)
    return hkdf_sha256(MAC_SALT, ss, info)


def mac(key, data):
    return hmac.new(key, data, hashlib.sha256).digest()[:MAC_LEN]


def hs_message(key, kind, frm, to, attempt, body=b""):
    m = HS.pack(b"RSHS", HS_VERSION, kind, len(body), frm, to, attempt) + body
    return m + mac(key, m)


def parse_hs(key, b):
    """The fields of a handshake message from the leader; None when malformed or forged."""
    if len(b) < HS.size + MAC_LEN:
        return None
    magic, version, kind, n, frm, to, attempt = HS.unpack_from(b)
    if magic != b"RSHS" or version != HS_VERSION or len(b) != HS.size + n + MAC_LEN:
        return None
    if not hmac.compare_digest(mac(key, b[:-MAC_LEN]), b[-MAC_LEN:]):
        return None
    return kind, frm, to, attempt, bytes(b[HS.size : HS.size + n])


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

    session = open_peer(a.connect)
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
    send_key = mac_key(private, leader_pub, fleet_tag, me, ld, I2R)
    recv_key = mac_key(private, leader_pub, fleet_tag, me, ld, R2I)
    forged = 0

    # 1-2. hello until a challenge comes back (the leader may still be starting); a new
    # attempt id for every hello, as the leader answers each attempt once per 2 s.
    challenge = None
    while challenge is None:
        if time.monotonic() > deadline:
            print("no challenge from the leader", file=sys.stderr)
            return 1
        attempt = int.from_bytes(os.urandom(8), "little")
        pub.put(hs_message(send_key, HELLO, me, ld, attempt))
        wait_until = time.monotonic() + 0.5
        while challenge is None and time.monotonic() < wait_until:
            try:
                m = parse_hs(recv_key, hs_in.get(timeout=max(0.0, wait_until - time.monotonic())))
            except queue.Empty:
                break
            if m is None:
                forged += 1
                continue
            kind, frm, to, att, body = m
            if kind == CHALLENGE and att == attempt and (frm, to) == (ld, me):
                challenge = body

    # 3-4. Noise KK message 1 carrying the challenge, message 2 back.
    noise = NoiseConnection.from_name(b"Noise_KK_25519_ChaChaPoly_SHA256")
    noise.set_as_initiator()
    noise.set_keypair_from_private_bytes(Keypair.STATIC, private)
    noise.set_keypair_from_public_bytes(Keypair.REMOTE_STATIC, leader_pub)
    noise.set_prologue(prologue)
    noise.start_handshake()
    init_body = challenge + noise.write_message(challenge)
    pub.put(hs_message(send_key, INIT, me, ld, attempt, init_body))
    while True:
        left = deadline - time.monotonic()
        if left <= 0:
            print("no Noise message 2 from the leader", file=sys.stderr)
            return 1
        try:
            m = parse_hs(recv_key, hs_in.get(timeout=left))
        except queue.Empty:
            continue
        if m is None:
            forged += 1
            continue
        kind, frm, to, att, body = m
        if kind == RESPONSE and att == attempt:
            noise.read_message(body)
            break
    if not noise.handshake_finished:
        print("handshake not finished after message 2", file=sys.stderr)
        return 1
    session_id = struct.unpack("<Q", noise.get_handshake_hash()[:8])[0]
    # 5. The confirmation: the first transport message, empty payload.
    pub.put(hs_message(send_key, CONFIRM, me, ld, attempt, noise.encrypt(b"")))
    print(f"handshake done, session id {session_id:016x} ({forged} messages failed their MAC)")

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
