"""The JAX baseline (benchmarks/python/closed_loop_jax.py) computes what the NumPy one does.

Skipped when JAX is not installed (CI does not install it); the NumPy baseline is checked
against robosync.run in test_baseline.py.
"""

import importlib.util
import sys

import numpy as np
import pytest

from conftest import ROOT

pytest.importorskip("jax", reason="JAX is optional: pip install jax to check its baseline")


def load(name):
    folder = ROOT / "benchmarks" / "python"
    sys.path.insert(0, str(folder))
    spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.parametrize("layout", ["line", "grid"])
def test_jax_baseline_equals_the_numpy_one_to_1e_12_m(layout):
    args = (10, 2.0, 0.001, 0.02, 0.5, "layout")
    _, np_state, _ = load("closed_loop").simulate(*args, layout=layout)
    _, jx_state, _, _, _ = load("closed_loop_jax").simulate(*args, layout=layout)
    for a, b in zip(np_state, jx_state):
        assert np.max(np.abs(np.asarray(a) - np.asarray(b))) < 1e-12
