"""robosync.link against a Rust receiver and sender (python/peer) in every channel mode."""

import os

import pytest

import robosync
from robosync.link import FrameRefused, Receiver, Sender

PSK = bytes(range(32))
SESSION_ID, SESSION_KEY = 0x1234_5678_9ABC_DEF0, bytes(range(100, 132))
STATES = [
    ((0.8, 0.0), (0.1, 0.2), None, 1_000_000),
    ((-0.123456789012345, 1e-300), (3.5, -7.25), None, 2_000_000),
    ((0.5, 0.25), (0.0, -0.0), (0.01, -0.02), 3_000_000),
    ((123.456, -654.321), (1.0 / 3.0, 2.0 / 3.0), None, 4_000_000),
]


def options(mode):
    """Constructor keywords and the same settings as peer options."""
    kw, args = {"fleet": "pytest", "sender": 0, "receiver": 7}, ["--fleet", "pytest", "--receiver", 7]
    if "aead" in mode:
        kw["psk"] = PSK
        args += ["--psk", PSK.hex()]
    if "session" in mode:
        args += ["--session", f"{SESSION_ID}:{SESSION_KEY.hex()}"]
    return kw, args


def sender(mode, **extra):
    kw, _ = options(mode)
    tx = Sender(mode, **kw, **extra)
    if "session" in mode:
        tx.install_session(SESSION_ID, SESSION_KEY)
    return tx


def receiver(mode):
    kw, _ = options(mode)
    rx = Receiver(mode, **kw)
    if "session" in mode:
        rx.install_session(SESSION_ID, SESSION_KEY)
    return rx


@pytest.mark.parametrize("mode", robosync.link.MODES)
def test_a_frame_sealed_in_python_opens_in_rust(mode, peer):
    tx = sender(mode)
    frames = [tx.seal(p, v, a, timestamp_ns=t).hex() for p, v, a, t in STATES]
    _, args = options(mode)
    lines = peer("open", mode, *args, input="\n".join(frames) + "\n")
    assert len(lines) == len(STATES)
    for seq, (line, (p, v, a, t)) in enumerate(zip(lines, STATES)):
        f = line.split()
        assert f[0] == "ok", line
        assert (int(f[1]), int(f[2])) == (seq, t)
        got = [float(x) for x in f[3:]]
        want = [*p, *v, *(a or ())]
        if "chaos" in mode:  # the mask's rounding: |x^ - x| <= ulp(|x| + 2000 |s|) < 5e-13
            assert all(abs(g - w) < 1e-12 for g, w in zip(got, want)), (got, want)
        else:
            assert got == want
        assert len(got) == len(want)


@pytest.mark.parametrize("mode", robosync.link.MODES)
def test_a_frame_sealed_in_rust_opens_in_python(mode, peer):
    _, args = options(mode)
    text = "".join(f"{t} {' '.join(repr(x) for x in (*p, *v, *(a or ())))}\n" for p, v, a, t in STATES)
    frames = peer("seal", mode, *args, input=text)
    rx = receiver(mode)
    for seq, (hexframe, (p, v, a, t)) in enumerate(zip(frames, STATES)):
        frame = bytes.fromhex(hexframe)
        got = rx.open(frame)
        assert got["mode"] == mode and got["sequence"] == seq and got["timestamp_ns"] == t
        assert got["sender"] == 0
        tol = 1e-12 if "chaos" in mode else 0.0
        for g, w in zip((*got["position"], *got["velocity"]), (*p, *v)):
            assert abs(g - w) <= tol
        assert (got["acceleration"] is None) == (a is None)
        with pytest.raises(FrameRefused) as e:
            rx.open(frame)  # every mode's replay window refuses a second copy
        assert e.value.reason == "replay"


@pytest.mark.parametrize("mode", ["aead", "chaos+aead", "session", "chaos+session"])
def test_a_forged_frame_is_refused_as_authentication(mode):
    frame = bytearray(sender(mode).seal((0.8, 0.0), (0.1, 0.2)))
    frame[40] ^= 1
    with pytest.raises(FrameRefused) as e:
        receiver(mode).open(bytes(frame))
    assert e.value.reason == "authentication"


def test_wrong_mode_and_missing_keys():
    frame = sender("plain").seal((0.8, 0.0), (0.1, 0.2))
    with pytest.raises(FrameRefused) as e:
        receiver("chaos").open(frame)
    assert e.value.reason == "wrong_mode"
    with pytest.raises(ValueError, match="psk"):
        Sender("aead")
    with pytest.raises(ValueError, match="unknown channel mode"):
        Sender("rot13")
    with pytest.raises(ValueError, match="32 bytes"):
        Sender("aead", psk=b"short")
    assert Sender("session").next_sequence is None


def test_a_keygen_key_file_is_a_psk(cli, tmp_path):
    path = tmp_path / "fleet.key"
    cli("keygen", "--out", path)
    os.chmod(path, 0o600)
    tx, rx = Sender("aead", psk=path), Receiver("aead", psk=str(path))
    assert rx.open(tx.seal((1.0, 2.0), (3.0, 4.0)))["position"] == (1.0, 2.0)
