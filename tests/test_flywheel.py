"""Flywheel factor f(gamma) after (1.6): root, extrema, limits, monotonicity."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.optimize import minimize_scalar

from equilibrist import RobotParams
from equilibrist.analysis.flywheel import (
    flywheel_factor,
    gamma_1,
    gamma_2,
    gamma_star,
    max_flywheel_factor,
    min_flywheel_factor,
)

inertias = st.tuples(st.floats(1e-4, 10.0), st.floats(1e-6, 1.0))


def test_section7_values():
    p = RobotParams()
    assert gamma_star(p.J_m, p.J_u) == pytest.approx(-300.0)
    assert flywheel_factor(p.gamma, p.J_m, p.J_u) == pytest.approx(0.029 / 0.04)
    assert flywheel_factor(p.gamma, p.J_m, p.J_u) == pytest.approx(p.a_alphaphi / p.a_phiphi)
    rho = 300.0
    assert gamma_2(p.J_m, p.J_u) == pytest.approx(-rho + np.sqrt(rho * (1 + rho)), rel=1e-9)


@settings(max_examples=200, deadline=None)
@given(inertias)
def test_root_extrema_and_order(JJ):
    J_m, J_u = JJ
    gs, g1, g2 = gamma_star(J_m, J_u), gamma_1(J_m, J_u), gamma_2(J_m, J_u)
    assert g1 < gs < 0 < g2
    assert flywheel_factor(gs, J_m, J_u) == pytest.approx(0.0, abs=1e-12)
    # the extrema are where a numerical optimiser finds them, with the printed values
    f = lambda g: flywheel_factor(g, J_m, J_u)  # noqa: E731
    fmin = min_flywheel_factor(J_m, J_u)
    fmax = max_flywheel_factor(J_m, J_u)
    assert f(g1) == pytest.approx(1 / (2 * g1), rel=1e-9) == fmin
    assert f(g2) == pytest.approx(1 / (2 * g2), rel=1e-9) == fmax
    res = minimize_scalar(lambda g: -f(g), bracket=(0.5 * g2, g2, 2 * g2 + 1))
    assert res.x == pytest.approx(g2, rel=1e-4)
    res = minimize_scalar(f, bracket=(2 * g1, g1, 0.5 * g1))
    assert res.x == pytest.approx(g1, rel=1e-4)
    # f(gamma_2) > 1 and f is increasing on (gamma*, gamma_2]
    assert fmax > 1
    grid = np.linspace(gs, g2, 2001)[1:]
    assert np.all(np.diff(f(grid)) > 0)
    # global bounds on a wide grid
    wide = np.concatenate([-np.logspace(-3, 8, 500), np.logspace(-3, 8, 500)])
    assert np.all(f(wide) <= fmax * (1 + 1e-12))
    assert np.all(f(wide) >= fmin * (1 + 1e-12))


@settings(max_examples=100, deadline=None)
@given(inertias)
def test_unique_root(JJ):
    J_m, J_u = JJ
    gs = gamma_star(J_m, J_u)
    g = np.concatenate(
        [np.linspace(gs - 1e3, gs - 1e-6, 2000), np.linspace(gs + 1e-6, gs + 1e3, 2000)]
    )
    fv = flywheel_factor(g, J_m, J_u)
    assert np.all(fv[g < gs] < 0) and np.all(fv[g > gs] > 0)


@settings(max_examples=100, deadline=None)
@given(inertias)
def test_limits_at_infinity(JJ):
    J_m, J_u = JJ
    big = 1e12
    assert 0 < flywheel_factor(big, J_m, J_u) < 1e-6
    assert -1e-6 < flywheel_factor(-big, J_m, J_u) < 0


def test_large_flywheel_to_rotor_ratio():
    """As J_m/J_u -> inf: max f -> 1 (from above) and min f -> -0 (sect. 1)."""
    ratios = np.logspace(1, 9, 9)
    fmax = np.array([max_flywheel_factor(r, 1.0) for r in ratios])
    fmin = np.array([min_flywheel_factor(r, 1.0) for r in ratios])
    assert np.all(fmax > 1) and np.all(np.diff(fmax) < 0)
    assert fmax[-1] == pytest.approx(1.0, abs=1e-8)
    assert np.all(fmin < 0) and np.all(np.diff(fmin) > 0)
    assert abs(fmin[-1]) < 1e-9
