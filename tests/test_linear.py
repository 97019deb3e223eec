"""Linear model (2.1)-(2.5), (3.1), (4.2): analytic matrices against numerical Jacobians."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings

from equilibrist.model import (
    accelerations,
    controllability_det_formula,
    controllability_matrix,
    numerical_jacobian,
    open_loop_roots,
    paper_state_space,
    rhs,
    voltage_state_space,
)
from equilibrist.model.linear import drive_relation, paper_entries

from .conftest import robots


def _reduced_rhs(p):
    def f(z):
        x = np.array([z[0], z[1], 0.0, z[2], z[3], z[4]])
        return rhs(p, x, z[5])[[0, 1, 3, 4, 5]]

    return f


def _jacobian_tol(A):
    # central differences with h = 1e-6: truncation ~h^2 |f'''|, rounding ~eps |f| / h
    return 1e-7 * max(1.0, np.abs(A).max())


@settings(max_examples=40, deadline=None)
@given(robots())
def test_voltage_plant_equals_jacobian_of_nonlinear_model(p):
    A_u, B_u = voltage_state_space(p)
    J = numerical_jacobian(_reduced_rhs(p), np.zeros(6))
    np.testing.assert_allclose(J[:, :5], A_u, atol=_jacobian_tol(A_u))
    np.testing.assert_allclose(J[:, 5:], B_u, atol=_jacobian_tol(B_u))


@settings(max_examples=40, deadline=None)
@given(robots())
def test_paper_A_B_equal_jacobian_with_u_bar_input(p):
    """(3.1) with u-bar of (2.5) as input, from the nonlinear model's Jacobian.

    The nonlinear accelerations are linearised in (state, Q); u-bar is then an affine
    function of (state, Q) through (4.2), Q = A u-bar + B alpha - C beta.
    """
    A, B = paper_state_space(p)
    Ad, Bd, Cd = drive_relation(p)

    def f(z):  # z = (alpha, beta, alpha', beta', phi', u_bar)
        Q = Ad * z[5] + Bd * z[0] - Cd * z[1]
        # express Q as a voltage with phi' feedback removed: Q = c1 u - c2 phi'
        u = (Q + p.c2 * z[4]) / p.c1
        x = np.array([z[0], z[1], 0.0, z[2], z[3], z[4]])
        return rhs(p, x, u)[[0, 1, 3, 4, 5]]

    J = numerical_jacobian(f, np.zeros(6))
    np.testing.assert_allclose(J[:, :5], A, atol=_jacobian_tol(A))
    np.testing.assert_allclose(J[:, 5:], B, atol=_jacobian_tol(B))


@settings(max_examples=40, deadline=None)
@given(robots())
def test_u_bar_definition_2_5(p):
    """u-bar = a_ap phi'' - (gb/R) alpha + (gc/R) beta reproduces (2.4) near 0."""
    A, B = paper_state_space(p)
    rng = np.random.default_rng(1)
    x5 = rng.normal(size=5) * 1e-7
    u = 1e-7
    x = np.array([x5[0], x5[1], 0.0, x5[2], x5[3], x5[4]])
    qdd = accelerations(p, x, u)
    u_bar = p.a_alphaphi * qdd[2] - p.g * p.b / p.R * x5[0] + p.g * p.c / p.R * x5[1]
    lin = A @ x5 + B[:, 0] * u_bar
    scale = np.abs(qdd).max()
    np.testing.assert_allclose(lin[2:], qdd, atol=1e-6 * scale + 1e-20)


@settings(max_examples=100, deadline=None)
@given(robots())
def test_controllability_det_formula(p):
    Uc = controllability_matrix(p)
    det_formula = controllability_det_formula(p)
    assert np.linalg.det(Uc) == pytest.approx(det_formula, rel=1e-6)
    q = paper_entries(p)
    # b3 a41 - b4 a31 = g c / (R Delta) > 0: controllable for every robot (sect. 3)
    assert q["b3"] * q["a41"] - q["b4"] * q["a31"] == pytest.approx(
        p.g * p.c / (p.R * p.Delta), rel=1e-9
    )
    assert det_formula != 0


def test_controllability_matrix_printed_entries(params):
    """The printed columns of U (sect. 3) against powers of A applied to B."""
    q = paper_entries(params)
    a31, a41, a51, a52, b3, b4, b5 = (q[k] for k in ("a31", "a41", "a51", "a52", "b3", "b4", "b5"))
    printed = np.array(
        [
            [0, b3, 0, a31 * b3, 0],
            [0, b4, 0, a41 * b3, 0],
            [b3, 0, a31 * b3, 0, a31**2 * b3],
            [b4, 0, a41 * b3, 0, a41 * a31 * b3],
            [b5, 0, a51 * b3 + a52 * b4, 0, a31 * a51 * b3 + a41 * a52 * b3],
        ]
    )
    np.testing.assert_allclose(controllability_matrix(params), printed, rtol=1e-12)


@settings(max_examples=60, deadline=None)
@given(robots())
def test_open_loop_roots_2_3(p):
    """(2.3) against the generalized eigenproblem of (2.1) with Q = 0."""
    gR = p.g / p.R
    Mlin = np.array(
        [
            [p.a_alphaalpha, -p.a_alphabeta, p.a_alphaphi],
            [-p.a_alphabeta, p.a_betabeta, 0],
            [p.a_alphaphi, 0, p.a_phiphi],
        ]
    )
    K = np.array([[gR * p.b, -gR * p.c, 0], [-gR * p.c, 0, 0], [0, 0, 0]])
    lam = np.sort(scipy.linalg.eigvals(K, Mlin).real)  # s^2 values: lambda of (2.3), and 0
    r = open_loop_roots(p)
    assert r[0] < 0 < r[1]
    zero = np.argmin(np.abs(lam))
    others = np.delete(lam, zero)
    assert abs(lam[zero]) < 1e-9 * np.abs(lam).max()
    np.testing.assert_allclose(np.sort(others), r, rtol=1e-8)


def test_open_loop_exponents_section7(params):
    """5-state voltage plant with u = 0: one positive, three ~0 real part, one negative."""
    # With Q = 0 (c2 = 0, u = 0) the exponents are 0, +-i sqrt(-lambda_2), +-sqrt(lambda_3).
    import dataclasses

    p = dataclasses.replace(params, c2=0.0)
    A_u, _ = voltage_state_space(p)
    ev = np.linalg.eigvals(A_u)
    r = open_loop_roots(p)
    assert np.sum(ev.real > 1e-9) == 1
    assert np.sum(np.abs(ev.real) < 1e-9) == 3
    assert np.sum(ev.real < -1e-9) == 1
    np.testing.assert_allclose(np.sort(ev.real[ev.real > 1e-9]), np.sqrt(r[1]), rtol=1e-10)
    np.testing.assert_allclose(np.sort(np.abs(ev.imag))[-1], np.sqrt(-r[0]), rtol=1e-10)
