"""Section 5: mu roots (5.6), eigenvectors (5.7), region (5.18) - checked by an
independent numerical modal decomposition and by simulation of the saturated plant."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from scipy.integrate import solve_ivp

from equilibrist import RobotParams
from equilibrist.analysis.stabilizability import (
    alpha_range,
    eigenvectors,
    mu_roots,
    reduced_tilt_system,
    region_coefficients,
    region_coefficients_paper,
    region_value,
    unstable_mode,
)
from equilibrist.design.paper import d_coefficients
from equilibrist.model import open_loop_roots

from .conftest import robots


@settings(max_examples=100, deadline=None)
@given(robots())
def test_mu_roots_equal_2_3_and_eigenvalues(p):
    mu1, mu2 = mu_roots(p)
    assert mu1 < 0 < mu2
    np.testing.assert_allclose([mu1, mu2], open_loop_roots(p), rtol=1e-8)
    ev = np.linalg.eigvals(reduced_tilt_system(p).A)
    np.testing.assert_allclose(np.max(ev.real), np.sqrt(mu2), rtol=1e-7)
    np.testing.assert_allclose(np.max(np.abs(ev.imag)), np.sqrt(-mu1), rtol=1e-7)
    # sect. 5: the root of largest modulus is the positive one iff d45 > 0
    d45 = d_coefficients(p)["d45"]
    if abs(abs(mu2) - abs(mu1)) > 1e-9 * abs(mu2):
        assert (abs(mu2) > abs(mu1)) == (d45 > 0)


@settings(max_examples=100, deadline=None)
@given(robots())
def test_eigenvectors_5_7(p):
    gR = p.g / p.R
    M2 = np.array(
        [
            [p.a_alphaalpha - p.a_alphaphi**2 / p.a_phiphi, -p.a_alphabeta],
            [-p.a_alphabeta, p.a_betabeta],
        ]
    )
    K2 = gR * np.array([[p.b, -p.c], [-p.c, 0.0]])
    for mu, v in zip(mu_roots(p), eigenvectors(p), strict=True):
        v = np.asarray(v)
        resid = (K2 - mu * M2) @ v
        assert np.linalg.norm(resid) <= 1e-9 * np.linalg.norm(K2 - mu * M2) * np.linalg.norm(v)


@settings(max_examples=100, deadline=None)
@given(robots())
def test_region_coefficients_equal_numerical_modal_decomposition(p):
    """Closed-form (5.18) coefficients against the left eigenvector of the 4x4 system."""
    lam, w, wB = unstable_mode(p)
    sys = reduced_tilt_system(p)
    # |w.x| < |wB| U_max / lam  <=>  |region_value| < u0
    coef = w / wB * lam / sys.U_max * p.u0  # multiplies (alpha, beta, alpha', beta')
    a_alpha, a_beta = region_coefficients(p)
    expected = np.array([-a_alpha, a_beta, -a_alpha / lam, a_beta / lam])
    # the strip |.| < u0 is symmetric: the overall sign is a convention (sign of a_ap)
    coef = coef * np.sign(coef[1] * expected[1])
    np.testing.assert_allclose(coef, expected, rtol=1e-7)


@settings(max_examples=100, deadline=None)
@given(robots())
def test_printed_formula_off_by_the_modal_factor(p):
    """(5.18) as printed = exact x a_pp / ((mu2 - mu1) a_bb mu2 Delta0) (errata E2)."""
    mu1, mu2 = mu_roots(p)
    factor = p.a_phiphi / ((mu2 - mu1) * p.a_betabeta * mu2 * p.Delta0)
    exact = np.array(region_coefficients(p))
    printed = np.array(region_coefficients_paper(p))
    np.testing.assert_allclose(printed, factor * exact, rtol=1e-9)


def test_section7_region_numbers():
    p = RobotParams()
    mu1, mu2 = mu_roots(p)
    assert mu1 == pytest.approx(-7.3003, abs=1e-4)
    assert mu2 == pytest.approx(11.5306, abs=1e-4)
    assert region_coefficients_paper(p) == pytest.approx((-58.6406, -4.4497), abs=1e-4)
    assert region_coefficients(p) == pytest.approx((-55.7254, -4.2284), abs=1e-4)
    # the paper prints a_alpha = -3.6 and claims |alpha| up to 3 rad; neither holds
    assert alpha_range(p) == pytest.approx(0.21534, abs=1e-5)
    assert alpha_range(p, paper_formula=True) == pytest.approx(0.20464, abs=1e-5)
    assert alpha_range(p) < np.pi / 2 < 3.0


# --------------------------------------------------------------------------- simulation
P7 = RobotParams()
LAM, W, WB = unstable_mode(P7)
SYS = reduced_tilt_system(P7)
Z_EDGE = abs(WB) * SYS.U_max / LAM  # |z| < Z_EDGE is the strip (5.16)


def _simulate(x0, control, t_end, events=None):
    def f(t, x):
        return SYS.A @ x + SYS.B * control(t, x)

    return solve_ivp(f, (0, t_end), x0, rtol=1e-10, atol=1e-12, max_step=0.01, events=events)


def _admissible_inputs(rng):
    """Constant extremes, random piecewise-constant signals, and a relay toward zero."""
    yield lambda t, x: SYS.U_max
    yield lambda t, x: SYS.U_min
    yield lambda t, x: -np.sign(WB * (W @ x)) * SYS.U_max  # the best push back
    for _ in range(8):
        levels = rng.uniform(SYS.U_min, SYS.U_max, 64)
        yield lambda t, x, lv=levels: lv[min(int(t / 0.05), 63)]


@pytest.mark.parametrize("factor", [1.02, 1.2])
def test_unstable_mode_escapes_from_outside_under_every_input(factor, rng):
    """Just outside (5.18) (exact coefficients) the mode runs away whatever U does."""
    x0 = np.array([factor * alpha_range(P7), 0.0, 0.0, 0.0])
    assert abs(region_value(P7, x0)) > P7.u0
    for control in _admissible_inputs(rng):
        sol = _simulate(x0, control, 2.5)
        z = W @ sol.y
        assert np.all(np.abs(z) >= abs(z[0]) * (1 - 1e-9))  # never comes back
        assert abs(z[-1]) > 10 * Z_EDGE  # and escapes


@pytest.mark.parametrize(
    "x0",
    [
        [0.95 * 0.21534, 0, 0, 0],
        [0.21, 0, 0, 0],  # outside the printed formula's region, inside the exact one
        [0.05, 0.3, -0.1, 0.4],
        [-0.1, -1.0, 0.2, 0.5],
    ],
)
def test_unstable_mode_returned_from_inside(x0):
    """Inside (5.18) the relay U = -U_max sign(z wB) drives z to 0 in the predicted time."""
    x0 = np.asarray(x0, dtype=float)
    z0 = W @ x0
    assert abs(z0) < Z_EDGE
    assert abs(region_value(P7, x0)) < P7.u0

    def hit(t, x):
        return W @ x

    hit.terminal = True
    sgn = np.sign(z0 * WB)
    sol = _simulate(x0, lambda t, x: -sgn * SYS.U_max, 10.0, events=hit)
    assert sol.status == 1  # the event z = 0 happened
    # z' = lam z - |wB| U_max sign(z)  =>  t* = -ln(1 - |z0| lam / (|wB| U_max)) / lam
    t_star = -np.log(1 - abs(z0) / Z_EDGE) / LAM
    assert sol.t_events[0][0] == pytest.approx(t_star, rel=1e-6)


def test_paper_formula_region_is_not_the_true_boundary():
    """alpha0 = 0.21 rad is outside the printed (5.18) but can be returned."""
    x0 = np.array([0.21, 0, 0, 0])
    printed = region_coefficients_paper(P7)
    assert abs(region_value(P7, x0, coefficients=printed)) > P7.u0
    assert abs(region_value(P7, x0)) < P7.u0


def test_region_value_sign_matches_modal_coordinate(rng):
    X = rng.normal(size=(500, 4)) * [0.2, 0.5, 0.5, 1.0]
    inside_formula = np.abs(region_value(P7, X)) < P7.u0
    inside_modal = np.abs(X @ W) < Z_EDGE
    np.testing.assert_array_equal(inside_formula, inside_modal)
    assert 0 < inside_formula.sum() < len(X)  # the sample straddles the boundary


def test_region_value_accepts_reduced_five_state():
    x5 = np.array([0.1, 0.2, 0.3, 0.4, 9.0])
    assert region_value(P7, x5) == region_value(P7, x5[:4])


def test_generalized_eigen_agrees():
    """(5.6) roots from scipy's generalized symmetric eigensolver."""
    p = P7
    M2 = np.array(
        [
            [p.a_alphaalpha - p.a_alphaphi**2 / p.a_phiphi, -p.a_alphabeta],
            [-p.a_alphabeta, p.a_betabeta],
        ]
    )
    K2 = p.g / p.R * np.array([[p.b, -p.c], [-p.c, 0.0]])
    np.testing.assert_allclose(
        scipy.linalg.eigh(K2, M2, eigvals_only=True), mu_roots(p), rtol=1e-12
    )
