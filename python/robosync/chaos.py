"""The paper's coupled 4-D hyperchaotic map, as ``robosync chaos ...`` computes it.

A key is ``None`` (the paper key: x_a(0) = (1, 2 pi), x_b(0) = (1.1, 2.2 pi), b = -0.5, c = 4,
eta = -0.5, C = [[0, 0], [1, 0]], s = x_a1, A = 2000), a dict with the key file's fields
(``b``, ``c``, ``eta``, ``coupling``, ``x_a``, ``x_b``, ``masked``, ``amplitude``), the TOML
text of a key file, or its path. A refused key raises :class:`robosync.ChaosKeyError`.

* :func:`keystream` -- ``s(0) ... s(n-1)``, float64 (dimensionless; the mask is ``A * s(k)``).
* :func:`lyapunov` -- the Lyapunov spectrum, nats per iteration.
* :func:`sensitivity` -- after how many iterations a 1-ulp change of x_a1(0) shows.
"""

from ._robosync import ChaosKeyError, keystream, lyapunov, sensitivity

__all__ = ["keystream", "lyapunov", "sensitivity", "ChaosKeyError"]
