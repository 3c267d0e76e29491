"""Reading a live robosync leader from Python: eclipse-zenoh subscribes on loopback, and
robosync.link.Receiver opens its frames (chaos and aead). The leader is stopped by its pid."""

import json
import socket
import subprocess
import threading

import pytest

import robosync
import zenoh

FLEET = "pytest"
FRAMES = 25


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize("mode", ["chaos", "aead"])
def test_python_reads_a_live_leader(mode, cli, tmp_path):
    binary = str(cli.path)
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    args = [binary, "leader", "--listen", endpoint, "--fleet", FLEET, "--duration-s", "60",
            "--set", f'link.cipher="{mode}"']
    kw = {"fleet": FLEET, "sender": 0, "receiver": 1}
    if mode == "aead":
        key = tmp_path / "fleet.key"
        cli("keygen", "--out", key)
        args += ["--psk", str(key)]
        kw["psk"] = key
    log = tmp_path / "leader.log"
    leader = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=log.open("w"))
    try:
        conf = zenoh.Config()
        conf.insert_json5("mode", '"peer"')
        conf.insert_json5("connect/endpoints", json.dumps([endpoint]))
        conf.insert_json5("scouting/multicast/enabled", "false")
        conf.insert_json5("scouting/gossip/enabled", "false")
        frames, done = [], threading.Event()

        def on_sample(sample):
            if len(frames) < FRAMES:
                frames.append(bytes(sample.payload.to_bytes()))
            if len(frames) >= FRAMES:
                done.set()

        with zenoh.open(conf) as session:
            sub = session.declare_subscriber(f"robosync/{FLEET}/leader/state/follower", on_sample)
            got_all = done.wait(timeout=60)
            sub.undeclare()
        assert got_all, f"{len(frames)} frames from the leader; its log: {log.read_text()}"
    finally:
        leader.terminate()
        try:
            leader.wait(timeout=10)
        except subprocess.TimeoutExpired:
            leader.kill()
            leader.wait()
    rx = robosync.link.Receiver(mode, **kw)
    states = [rx.open(f) for f in frames]
    seqs = [s["sequence"] for s in states]
    assert seqs == sorted(seqs) and len(set(seqs)) == FRAMES
    for s in states:
        assert s["mode"] == mode and s["sender"] == 0
        x, y = s["position"]
        assert abs(x) < 1.5 and abs(y) < 1.5  # on the paper's lemniscate (a = 0.8 m)
    with pytest.raises(robosync.link.FrameRefused):
        rx.open(frames[0])
