"""Private kernel pieces of the engine: the branch-free sin/cos of the lane loops."""

from __future__ import annotations

import math

import numpy as np

from equilibrist.sim import _kernel as kn


def test_sincos_matches_libm(rng):
    # the reduction is exact to ~1 ulp of pi/2 for |x| <= SINCOS_FAST_MAX; beyond, libm
    X = np.concatenate(
        [
            rng.uniform(-4.0, 4.0, 20000),
            rng.uniform(-kn.SINCOS_FAST_MAX, kn.SINCOS_FAST_MAX, 20000),
            10.0 ** rng.uniform(-300, 0, 200),
            [0.0, -0.0, math.pi / 4, math.pi / 2, math.pi, kn.SINCOS_FAST_MAX, 3e7, -1e300],
        ]
    )
    out = np.empty((X.size, 2))
    kn.sincos_batch(X, out)
    np.testing.assert_allclose(out[:, 0], np.sin(X), rtol=0, atol=2.3e-16)
    np.testing.assert_allclose(out[:, 1], np.cos(X), rtol=0, atol=2.3e-16)
    small = np.abs(X) < 1.0
    np.testing.assert_allclose(out[small, 0], np.sin(X[small]), rtol=4e-16, atol=0)
    bad = np.empty((2, 2))
    kn.sincos_batch(np.array([math.inf, math.nan]), bad)
    assert np.all(np.isnan(bad))
