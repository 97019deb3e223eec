"""LQR on the voltage plant: Riccati identities, stability, sampled vs continuous."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.linalg import expm

from equilibrist import RobotParams
from equilibrist.design.lqr import (
    BRYSON_MAX_DEVIATION,
    bryson_weights,
    discretize,
    dlqr,
    flywheel_speed_limit,
    lqr,
    lqr_gains,
)
from equilibrist.errors import DesignError
from equilibrist.model.linear import voltage_state_space

P = RobotParams()


def test_bryson_weights_are_inverse_squares():
    Q, R = bryson_weights(P)
    dev = np.array(BRYSON_MAX_DEVIATION)
    dev[4] = abs(P.c1) * P.u0 / P.c2  # 12.63 rad/s, the no-load flywheel speed
    np.testing.assert_allclose(np.diag(Q), 1.0 / dev**2, rtol=1e-15)
    assert R == pytest.approx(1.0 / 144.0, rel=1e-15)
    assert flywheel_speed_limit(P) == pytest.approx(12.631578947368, rel=1e-12)


def test_continuous_riccati_residual_and_gain_formula():
    A, B = voltage_state_space(P)
    d = lqr(P)
    res = A.T @ d.P + d.P @ A - d.P @ B @ B.T @ d.P / d.R + d.Q
    # residual relative to the size of the terms (|P A| ~ 1e5 here)
    assert np.abs(res).max() <= 1e-9 * np.abs(d.P @ A).max()
    np.testing.assert_allclose(d.gains, -(B.T @ d.P)[0] / d.R, rtol=1e-12)
    assert np.allclose(d.P, d.P.T) and np.linalg.eigvalsh(d.P).min() > 0


def test_closed_loop_stable_and_equal_to_python_control():
    control = pytest.importorskip("control")
    A, B = voltage_state_space(P)
    d = lqr(P)
    assert np.all(d.poles.real < 0)
    np.testing.assert_allclose(
        np.sort_complex(d.poles), np.sort_complex(np.linalg.eigvals(A + B @ d.gains[None])), 1e-12
    )
    K, S, _ = control.lqr(A, B, d.Q, d.R)
    # python-control's u = -K x; ours u = k . x
    np.testing.assert_allclose(d.gains, -np.asarray(K)[0], rtol=1e-8)
    np.testing.assert_allclose(d.P, S, rtol=1e-8)


def test_default_gains_values():
    # pinned so that a change of the default weights is deliberate (docs/controllers.md)
    k = lqr_gains(P)
    np.testing.assert_allclose(k, [-1360.896, 99.6628, -437.733, 39.9762, -2.29350], rtol=1e-5)


def test_discretize_matches_expm_series():
    A, B = voltage_state_space(P)
    T = 1e-3
    Ad, Bd = discretize(A, B, T)
    np.testing.assert_allclose(Ad, expm(A * T), rtol=1e-13, atol=1e-15)
    # Bd = sum T^(i+1) A^i / (i+1)! B, converged after 8 terms at |A| T ~ 0.1
    S, term = np.zeros_like(A), np.eye(5) * T
    for i in range(1, 12):
        S += term
        term = term @ A * T / (i + 1)
    np.testing.assert_allclose(Bd, S @ B, rtol=1e-12, atol=1e-16)


def test_discrete_riccati_and_stability():
    d = dlqr(P, rate=200.0)
    A, B = voltage_state_space(P)
    Ad, Bd = discretize(A, B, 1 / 200)
    Pm = d.P
    res = (
        Ad.T @ Pm @ Ad
        - Pm
        - Ad.T @ Pm @ Bd @ np.linalg.solve(d.R + Bd.T @ Pm @ Bd, Bd.T @ Pm @ Ad)
        + d.Q
    )
    assert np.abs(res).max() <= 1e-9 * np.abs(Pm).max()
    assert np.all(np.abs(d.poles) < 1)


def test_discrete_at_1khz_approaches_continuous():
    # Q T, R T is the Riemann sum of the continuous cost: the gains differ by O(T)
    # (|lam| T ~ 0.02 for the fastest closed-loop pole -28: ~1 %)
    kc = lqr(P).gains
    kd = dlqr(P, rate=1000.0).gains
    np.testing.assert_allclose(kd, kc, rtol=0.015)
    # and the error shrinks like T: 10x the rate, ~10x closer
    kd10 = dlqr(P, rate=10000.0).gains
    e1, e10 = np.abs(kd / kc - 1).max(), np.abs(kd10 / kc - 1).max()
    assert 7 < e1 / e10 < 13
    poles = dlqr(P, rate=1000.0).continuous_poles
    np.testing.assert_allclose(
        np.sort_complex(poles), np.sort_complex(lqr(P).poles), rtol=0.02, atol=1e-3
    )


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"R": -1.0}, "`R` must be > 0"),
        ({"Q": np.eye(4)}, "`Q` must be a symmetric"),
        ({"Q": -np.eye(5)}, "positive semi-definite"),
    ],
)
def test_bad_weights(kwargs, match):
    with pytest.raises(DesignError, match=match):
        lqr(P, **kwargs)


def test_bad_rate_and_deviation():
    with pytest.raises(DesignError, match="`rate` must be > 0"):
        dlqr(P, rate=0.0)
    with pytest.raises(DesignError, match="`max_deviation` must be > 0"):
        bryson_weights(P, max_deviation=[0.05, -1, math.nan, math.nan, math.nan])
