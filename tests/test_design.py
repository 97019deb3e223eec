"""The paper's controller design (3.5)-(3.10), (4.2)-(4.8) against pole placement."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest
import scipy.signal
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from equilibrist import DesignError, RobotParams
from equilibrist.design import (
    PAPER_FAST_BASE_POLES,
    PAPER_SLOW_POLES,
    char_poly_coeffs,
    criterion_46,
    k4_zero_design,
    paper_gains,
    z_c_bar,
)
from equilibrist.design.paper import (
    c_coefficients,
    d_coefficients,
    kappa_from_coeffs,
)
from equilibrist.model import closed_loop_matrix, paper_state_space, voltage_state_space
from equilibrist.model.linear import drive_relation, paper_entries

from .conftest import robots

pole_sets = st.lists(
    st.floats(-30.0, -0.2, allow_nan=False), min_size=5, max_size=5, unique=True
).filter(lambda ps: np.min(np.diff(np.sort(ps))) > 0.05)


def _assert_char_poly(Acl, poles, rtol=1e-7):
    """Closed-loop eigenvalues equal ``poles`` within the Bauer-Fike bound.

    Single-input pole placement is ill-conditioned: rounding the gains (relative eps)
    perturbs A_cl by ~eps ||A_cl||, which moves the eigenvalues by up to
    cond(V) eps ||A_cl|| (V the eigenvector matrix).  We allow 100x that bound, and never
    less than ``rtol`` relative.
    """
    ev, V = np.linalg.eig(Acl)
    bound = 100 * np.finfo(float).eps * np.linalg.cond(V) * np.linalg.norm(Acl, 2)
    got = np.sort(ev.real)
    want = np.sort(np.asarray(poles, dtype=float))
    assert np.max(np.abs(ev.imag)) <= max(bound, rtol * np.abs(want).max())
    np.testing.assert_allclose(got, want, rtol=rtol, atol=bound)


def test_vieta_3_10():
    lam = np.array([-1.0, -2.0, -3.0, -4.0, -5.0])
    a = char_poly_coeffs(lam)
    import itertools

    expect = [
        (-1) ** r * sum(np.prod(c) for c in itertools.combinations(lam, r)) for r in range(1, 6)
    ]
    np.testing.assert_allclose(a, expect, rtol=1e-14)


@settings(max_examples=60, deadline=None)
@given(robots(), st.lists(st.floats(-100, 100), min_size=5, max_size=5))
def test_forward_map_3_5_3_6(p, kappa):
    """char. polynomial of A + B kappa equals (3.5) with the coefficients (3.6)."""
    A, B = paper_state_space(p)
    kap = np.asarray(kappa)
    c = c_coefficients(p)
    k1, k2, k3, k4, k5 = kap
    a = [
        c["c13"] * k3 + c["c14"] * k4 + c["c15"] * k5,
        c["c21"] * k1 + c["c22"] * k2 + c["c20"],
        c["c34"] * k4 + c["c35"] * k5,
        c["c42"] * k2,
        c["c55"] * k5,
    ]
    coeffs = np.poly(A + B @ kap.reshape(1, 5))[1:]
    scale = np.abs(coeffs).max() + np.abs(a).max() + 1
    np.testing.assert_allclose(coeffs, a, atol=1e-9 * scale)
    # identities printed in (3.6)
    q = paper_entries(p)
    assert c["c34"] == pytest.approx(q["a31"] * q["b4"] - q["a41"] * q["b3"], rel=1e-9)
    assert c["c55"] == pytest.approx(q["a52"] * c["c34"], rel=1e-9)
    assert c["c35"] == pytest.approx(
        q["a31"] * q["b5"] - q["a52"] * q["b4"] - q["a51"] * q["b3"], rel=1e-7, abs=1e-9
    )


@settings(max_examples=60, deadline=None)
@given(robots(), pole_sets)
def test_closed_form_places_the_poles(p, poles):
    """(3.7)-(3.8) + (4.4): eig(A_u + B_u k) are the requested poles."""
    k = paper_gains(p, poles, check=False)
    _assert_char_poly(closed_loop_matrix(p, k), poles)
    # and the u-bar law alone places them on (3.1)
    A, B = paper_state_space(p)
    kappa = kappa_from_coeffs(p, char_poly_coeffs(poles))
    _assert_char_poly(A + B @ kappa.reshape(1, 5), poles)


def _ackermann_mp(A, B, poles, dps=50):
    """Ackermann's formula in 50-digit arithmetic: a reference for the gains."""
    import mpmath

    with mpmath.workdps(dps):
        Am, Bm = mpmath.matrix(A.tolist()), mpmath.matrix(B.tolist())
        C = mpmath.matrix(5, 5)
        v = Bm
        for j in range(5):
            for i in range(5):
                C[i, j] = v[i]
            v = Am * v
        phi, P = mpmath.zeros(5, 5), mpmath.eye(5)
        for c in np.poly(poles)[::-1]:
            phi += mpmath.mpf(c) * P
            P = P * Am
        K = mpmath.matrix([[0, 0, 0, 0, 1]]) * mpmath.inverse(C) * phi
        return np.array([-float(K[0, i]) for i in range(5)])


@pytest.mark.parametrize(
    ("poles", "peer_rtol"),
    [
        # scipy's YT iteration is only ~1e-5 accurate for the clustered slow poles
        (PAPER_SLOW_POLES, 1e-4),
        ((-2, -3, -4, -5, -6), 1e-7),
        ((-15, -16, -17, -18, -19), 1e-7),
    ],
)
def test_agrees_with_exact_ackermann_scipy_and_python_control(params, poles, peer_rtol):
    A_u, B_u = voltage_state_space(params)
    k = paper_gains(params, poles)
    # the closed form is exact to rounding: 50-digit Ackermann agrees to ~1e-15
    np.testing.assert_allclose(k, _ackermann_mp(A_u, B_u, poles), rtol=1e-12)
    K_scipy = scipy.signal.place_poles(A_u, B_u, poles).gain_matrix  # A - B K convention
    np.testing.assert_allclose(-K_scipy[0], k, rtol=peer_rtol)
    K_place = np.asarray(control.place(A_u, B_u, poles)).ravel()
    np.testing.assert_allclose(-K_place, k, rtol=peer_rtol)
    K_acker = np.asarray(control.acker(A_u, B_u, poles)).ravel()
    np.testing.assert_allclose(-K_acker, k, rtol=1e-6)


@pytest.mark.parametrize(
    ("poles", "fragment"),
    [
        ((-1, -2, -3, -4), "5 numbers"),
        ((-1, -2, -3, -4, 1), "negative"),
        ((-1, -2, -3, -4, 0), "negative"),
        ((-1, -1, -3, -4, -5), "distinct"),
        ((-1 + 1j, -1 - 1j, -3, -4, -5), "real"),
        ((-1, -2, -3, -4, float("nan")), "finite"),
        (("a", -2, -3, -4, -5), "real numbers"),
    ],
)
def test_impossible_pole_requests(params, poles, fragment):
    with pytest.raises(DesignError, match=fragment):
        paper_gains(params, poles)


def test_drive_relation_4_2(params):
    """A > 0 and (4.2) equals the third equation of (2.1) after eliminating alpha''."""
    Ad, Bd, Cd = drive_relation(params)
    assert Ad > 0
    p = params
    q = paper_entries(p)
    # Q = a_pp phi'' + a_ap alpha'' with (3.1) substituted
    assert Ad == pytest.approx(p.a_phiphi * q["b5"] + p.a_alphaphi * q["b3"], rel=1e-12)
    assert Bd == pytest.approx(p.a_phiphi * q["a51"] + p.a_alphaphi * q["a31"], rel=1e-12)
    assert -Cd == pytest.approx(p.a_phiphi * q["a52"], rel=1e-12)


@settings(max_examples=100, deadline=None)
@given(robots())
def test_section4_identities(p):
    """The sign arguments of section 4: -A d10 + B > 0 and the k3 = k4 = 0 impossibility."""
    Ad, Bd, _ = drive_relation(p)
    d = d_coefficients(p)
    lhs = -Ad * d["d10"] + Bd
    rhs = p.g * p.a_phiphi * (p.b - p.c) * (2 * p.c + p.e) / (p.R * p.a_alphaphi * p.a_betabeta)
    assert lhs == pytest.approx(rhs, rel=1e-6, abs=1e-9 * abs(Bd))
    assert (p.b - p.c) * (2 * p.c + p.e) > 0
    combo = d["d45"] * d["d33"] / d["d43"] + d["d35"]
    assert combo == pytest.approx(p.R**2 * p.Delta**2 / (p.g**2 * p.c**2 * p.a_betabeta), rel=1e-7)
    # (4.6) is the condition d45 > 0
    assert criterion_46(p) == (d["d45"] > 0) or abs(p.z_c - z_c_bar(p)) < 1e-9 * p.z_c


def test_section7_robot_satisfies_4_6(params):
    assert criterion_46(params)
    assert params.z_c == pytest.approx(0.82)
    assert z_c_bar(params) == pytest.approx(0.05 * (1 + 4 * 0.05**2 * 5 / 0.01125))


def test_k4_zero_design_section7(params):
    res = k4_zero_design(params, PAPER_FAST_BASE_POLES)
    k = res.gains
    assert abs(k[3]) < 1e-12 * np.abs(k).max()
    _assert_char_poly(closed_loop_matrix(params, k), res.poles)
    np.testing.assert_allclose(res.poles, res.chi * np.sort(PAPER_FAST_BASE_POLES), rtol=1e-15)
    # the signs stated after (4.8)
    c1 = params.c1
    assert k[0] * c1 > 0 and k[1] * c1 < 0 and k[2] * c1 > 0 and k[4] * c1 > 0


@settings(max_examples=60, deadline=None)
@given(robots(), pole_sets)
def test_k4_zero_design_any_robot(p, base):
    assume(criterion_46(p))
    res = k4_zero_design(p, base, check=False)
    k = res.gains
    assert abs(k[3]) < 1e-8 * np.abs(k).max()
    _assert_char_poly(closed_loop_matrix(p, k), res.poles)
    # The signs printed after (4.8) hold for gamma > gamma* (a_alphaphi > 0); below
    # gamma* the coupling changes sign and so do k1, k2, k3 (errata E5).  k5 c1 > 0
    # always: A kappa5 = Delta0 R^2 a5 / (g c)^2 > 0 whatever the sign of a_alphaphi.
    s = p.c1 * np.sign(p.a_alphaphi)
    assert k[0] * s > 0 and k[1] * s < 0 and k[2] * s > 0
    assert k[4] * p.c1 > 0


@settings(max_examples=60, deadline=None)
@given(robots(), pole_sets)
def test_checked_design_is_confirmed_or_refused(p, poles):
    """With the check, gains are returned only if the float closed loop has the poles."""
    from equilibrist.design.paper import PLACEMENT_RTOL

    try:
        k = paper_gains(p, poles)
    except DesignError as err:
        assert "cannot be realised in floating point" in str(err)
        return
    ev = np.linalg.eigvals(closed_loop_matrix(p, k))
    got = ev[np.argsort(ev.real)]
    want = np.sort(np.asarray(poles, dtype=float))
    assert np.all(np.abs(got - want) <= PLACEMENT_RTOL * np.abs(want))


def test_section_7_designs_pass_the_check_and_absurd_poles_do_not():
    p = RobotParams()
    paper_gains(p, PAPER_SLOW_POLES)
    k4_zero_design(p, PAPER_FAST_BASE_POLES)
    with pytest.raises(DesignError, match="cannot be realised in floating point"):
        paper_gains(p, [-1e3, -2e3, -3e3, -4e3, -5e3])


def test_k4_zero_refused_for_a_short_robot():
    short = dataclasses.replace(RobotParams(), l=0.2, a=0.1)
    assert not criterion_46(short)
    with pytest.raises(DesignError, match=r"criterion \(4\.6\) fails"):
        k4_zero_design(short, PAPER_FAST_BASE_POLES)


@settings(max_examples=60, deadline=None)
@given(robots(), pole_sets)
def test_gain_signs_k1_k2_k5_never_vanish(p, poles):
    """Section 4: k1, k2, k5 cannot vanish for real negative poles."""
    k = paper_gains(p, poles, check=False)
    s = p.c1 * np.sign(p.a_alphaphi)  # see test_k4_zero_design_any_robot
    assert k[0] * s > 0
    assert k[1] * s < 0
    assert k[4] * p.c1 > 0


@settings(max_examples=100, deadline=None)
@given(robots())
def test_drive_coefficient_A_sign(p):
    """A = Delta0 / (a_ap Delta) of (4.2) has the sign of a_ap, i.e. of gamma - gamma*.

    The paper states A > 0 for all parameters; that needs gamma > gamma* (errata E5).
    """
    Ad, _, _ = drive_relation(p)
    assert np.sign(Ad) == np.sign(p.a_alphaphi) == np.sign(p.gamma - p.gamma_star)


def test_saturated_voltage_4_5(params):
    from equilibrist.sim import limit_voltage

    k = paper_gains(params, PAPER_SLOW_POLES)
    x = np.array([[1e-3, 0, 0, 0, 0], [1.0, 0, 0, 0, 0], [-1.0, 0, 0, 0, 0]])
    u = limit_voltage(x @ k, params.u0)
    assert u[0] == pytest.approx(k[0] * 1e-3)
    assert u[1] == -params.u0  # k1 < 0 for c1 < 0
    assert u[2] == params.u0
