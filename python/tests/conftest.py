"""Shared fixtures: the repository, the `robosync` CLI and the Rust frame peer.

The CLI (`ROBOSYNC`, default target/release/robosync) and the peer
(`ROBOSYNC_FRAME_PEER`, default python/target/release/robosync-frame-peer) must be built
first (.ci/python-package.sh does); a missing one fails the test that needs it.
"""

import math
import os
import pathlib
import struct
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[2]


def _binary(env, default):
    path = pathlib.Path(os.environ.get(env, ROOT / default))
    if not path.is_file():
        pytest.fail(f"{path} is missing: build it (see .ci/python-package.sh) or set {env}")
    return path


@pytest.fixture(scope="session")
def cli():
    """Runs the robosync CLI, returns its stdout; a failure shows its stderr."""
    path = _binary("ROBOSYNC", "target/release/robosync")

    def run(*args, input=None):
        p = subprocess.run([str(path), *map(str, args)], capture_output=True, text=True,
                           input=input, timeout=600)
        assert p.returncode == 0, f"robosync {' '.join(map(str, args))}: {p.stderr}"
        return p.stdout

    run.path = path
    return run


@pytest.fixture(scope="session")
def peer():
    """Runs the Rust frame peer: peer("open", mode, *options, input=lines) -> stdout lines."""
    path = _binary("ROBOSYNC_FRAME_PEER", "python/target/release/robosync-frame-peer")

    def run(*args, input=""):
        p = subprocess.run([str(path), *map(str, args)], capture_output=True, text=True,
                           input=input, timeout=60)
        assert p.returncode == 0, f"robosync-frame-peer {' '.join(map(str, args))}: {p.stderr}"
        return p.stdout.splitlines()

    return run


def bits(x):
    """The 64-bit pattern of a float (so that comparisons are bit for bit)."""
    return struct.unpack("<Q", struct.pack("<d", x))[0]


def assert_same_bits(a, b, path="$"):
    """Recursive equality of JSON-like values where floats must have identical bits."""
    if isinstance(a, float) or isinstance(b, float):
        assert isinstance(a, float) and isinstance(b, float), f"{path}: {a!r} vs {b!r}"
        assert bits(a) == bits(b) or (math.isnan(a) and math.isnan(b)), f"{path}: {a!r} != {b!r}"
    elif isinstance(a, dict):
        assert isinstance(b, dict) and list(a) == list(b), f"{path}: keys {list(a)} vs {list(b)}"
        for k in a:
            assert_same_bits(a[k], b[k], f"{path}.{k}")
    elif isinstance(a, list):
        assert isinstance(b, list) and len(a) == len(b), f"{path}: lengths differ"
        for i, (x, y) in enumerate(zip(a, b)):
            assert_same_bits(x, y, f"{path}[{i}]")
    else:
        assert type(a) is type(b) and a == b, f"{path}: {a!r} != {b!r}"
