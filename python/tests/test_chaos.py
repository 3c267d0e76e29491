"""robosync.chaos against the chaos crate's golden vectors and `robosync chaos`."""

import json
import re

import numpy as np
import pytest

import robosync
from conftest import ROOT, assert_same_bits

GOLDEN = ROOT / "crates" / "robosync-chaos" / "tests" / "golden.rs"
PAPER_KEY = ROOT / "crates" / "robosync-chaos" / "keys" / "paper.toml"


def golden_bits():
    text = GOLDEN.read_text()
    table = text[text.index("PAPER_KEYSTREAM_BITS"):]
    table = table[: table.index("];")]
    values = [int(h.replace("_", ""), 16) for h in re.findall(r"0x([0-9a-f_]+)", table)]
    assert len(values) == 64
    return np.array(values, dtype=np.uint64)


def test_keystream_equals_the_64_golden_vectors():
    s = robosync.chaos.keystream(64)
    assert s.dtype == np.float64 and s.shape == (64,)
    np.testing.assert_array_equal(s.view(np.uint64), golden_bits())


def test_a_key_as_dict_text_or_file_gives_the_same_keystream():
    paper = robosync.chaos.keystream(256)
    text = PAPER_KEY.read_text()
    key = {"b": -0.5, "c": 4.0, "eta": -0.5, "coupling": [[0.0, 0.0], [1.0, 0.0]],
           "x_a": [1.0, 6.283185307179586], "x_b": [1.1, 6.911503837897546],
           "masked": "xa1", "amplitude": 2000.0}
    for k in (key, text, PAPER_KEY, str(PAPER_KEY)):
        np.testing.assert_array_equal(robosync.chaos.keystream(256, k).view(np.uint64),
                                      paper.view(np.uint64))
    other = dict(key, x_a=[1.0 + 1e-9, 6.283185307179586])
    assert not np.array_equal(robosync.chaos.keystream(256, other), paper)


def test_keystream_matches_the_cli(cli):
    out = json.loads(cli("chaos", "keystream", "--count", 100, "--json"))
    values = out["keystream"]
    np.testing.assert_array_equal(robosync.chaos.keystream(100), np.array(values))


def test_a_bad_key_raises_with_the_field_named():
    with pytest.raises(robosync.ChaosKeyError, match="amplitude"):
        robosync.chaos.keystream(4, {"b": -0.5, "c": 4.0, "eta": -0.5,
                                     "coupling": [[0.0, 0.0], [1.0, 0.0]], "x_a": [1.0, 6.28],
                                     "x_b": [1.1, 6.9], "amplitude": float("nan")})
    with pytest.raises(robosync.ChaosKeyError, match="bogus"):
        robosync.chaos.keystream(4, "bogus = 1\n")


def test_lyapunov_equals_the_cli(cli):
    want = json.loads(cli("chaos", "lyapunov", "--iterations", 20000, "--json"))
    got = robosync.chaos.lyapunov(iterations=20000)
    assert got["exponents"].dtype == np.float64
    got = dict(got, exponents=got["exponents"].tolist())
    assert_same_bits({k: got[k] for k in want if k in got}, {k: want[k] for k in want if k in got})
    assert got["positive"] >= 2


def test_sensitivity_equals_the_cli(cli):
    want = json.loads(cli("chaos", "sensitivity", "--json"))
    got = robosync.chaos.sensitivity(threshold=1e-3)
    assert got["first_bit_difference"] == want["first_bit_difference"]
    assert got["first_propagated_difference"] == want["first_propagated_difference"]
    horizon = [h for h in want["horizons"] if h["threshold"] == 1e-3]
    assert horizon and got["horizon"] == horizon[0]["iteration"]
