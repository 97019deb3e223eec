"""Stationary motions and the harmonic transfer of sect. 1, eqs. (1.6)-(1.11).

Every closed-form statement of the paper is checked against the full nonlinear model
(``equilibrist.model.dynamics``) integrated with solve_ivp at rtol = 1e-10.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
import pytest
import sympy as sp

from equilibrist.analysis import stationary as st
from equilibrist.model import dynamics
from equilibrist.params import RobotParams

P = RobotParams()  # the section 7 robot


def _random_states(n: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    scale = np.array([0.4, 0.5, 3.0, 2.0, 2.0, 50.0])
    return rng.uniform(-1.0, 1.0, size=(n, 6)) * scale


# --------------------------------------------------------------------------- computed torque
def test_computed_torque_reproduces_prescribed_alpha_ddot() -> None:
    # The voltage returned must make the *full* model produce the prescribed alpha'' and
    # the beta'', phi'' of (1.7); only round-off of a 3x3 solve separates them.
    for x in _random_states(20):
        add = float(np.random.default_rng(1).uniform(-30, 30))
        bdd, pdd, Q, u = st.computed_torque(P, x, add)
        acc = dynamics.accelerations(P, x, u)
        np.testing.assert_allclose(acc, [add, bdd, pdd], rtol=1e-10, atol=1e-9)
        assert Q == pytest.approx(P.c1 * u - P.c2 * x[5], rel=1e-12, abs=1e-10)


def test_eq_1_8_is_the_second_eq_of_1_7() -> None:
    # (1.8) is an algebraic rewrite of the second eq. of (1.7); check it at random states.
    for x in _random_states(20, seed=2):
        alpha, beta, _, da, db, _ = x
        add = 7.3 * alpha
        sa, ca = math.sin(alpha), math.cos(alpha)
        a_bb = 2 * P.c * (1 + ca) + P.e
        rhs18 = (
            P.c * beta * ((1 + ca) * da**2 + add * sa)
            + (2 * P.c * da * db - P.b * da**2 - P.g * P.c / P.R) * sa
            + (P.k * (1 + ca) + P.e) * add
        )
        bdd, *_ = st.computed_torque(P, x, add)
        assert bdd == pytest.approx(rhs18 / a_bb, rel=1e-12, abs=1e-12)


# --------------------------------------------------------------------------- case 1
@pytest.mark.parametrize("alpha", [0.2, 0.05, -0.1])
def test_alpha_const_beta_law_is_independent_of_beta(alpha: float) -> None:
    # a'_bb depends on alpha only, and with alpha' = 0 the second eq. of (1.6) loses all
    # beta terms: beta'' must be the same constant for any beta, beta', phi'.
    expected = -P.g * P.c * math.sin(alpha) / (P.R * (2 * P.c * (1 + math.cos(alpha)) + P.e))
    assert st.alpha_const_beta_ddot(P, alpha) == pytest.approx(expected, rel=1e-15)
    for beta, db, dphi in [(0.0, 0.0, 0.0), (0.3, -1.0, 20.0), (-2.0, 0.5, -7.0)]:
        x = np.array([alpha, beta, 0.0, 0.0, db, dphi])
        bdd, pdd, _, _ = st.computed_torque(P, x, 0.0)
        assert bdd == pytest.approx(expected, rel=1e-12)
        # ... whereas phi'' from the consistency condition does depend on beta
        assert pdd == pytest.approx(float(st.alpha_const_phi_ddot(P, alpha, beta)), rel=1e-12)
    assert st.alpha_const_phi_ddot(P, alpha, 0.3) != pytest.approx(
        float(st.alpha_const_phi_ddot(P, alpha, 0.0)), rel=1e-3
    )
    # sign statement of case 1: beta'' < 0 for alpha > 0, > 0 for alpha < 0
    assert math.copysign(1.0, expected) == -math.copysign(1.0, alpha)


@pytest.mark.parametrize("closed_loop", [False, True])
@pytest.mark.parametrize("alpha", [0.1, -0.05])
def test_alpha_const_mode_on_full_model(alpha: float, closed_loop: bool) -> None:
    # Open loop, the mode is unstable (real root ~ +3.4 1/s), so after 2 s round-off is
    # amplified ~1e3; the solution is polynomial in t (beta quadratic, phi quartic),
    # which DOP853 follows to round-off (observed ~1e-15), so 1e-8 is a loose bound.
    sim = st.simulate_alpha_const_mode(
        P, alpha, 2.0, beta0=0.02, beta_dot0=0.01, phi_dot0=1.0, closed_loop=closed_loop
    )
    assert sim.alpha_error < 1e-8
    assert np.max(np.abs(sim.state[:, 3])) < 1e-8
    assert sim.beta_error < 1e-8
    np.testing.assert_allclose(sim.state[:, 5], sim.mode.phi_dot, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(sim.state[:, 2], sim.mode.phi, rtol=1e-9, atol=1e-8)
    np.testing.assert_allclose(sim.u, sim.mode.u, rtol=1e-9, atol=1e-8)
    # beta is exactly the parabola beta0 + beta'0 t + beta'' t^2 / 2
    bdd = st.alpha_const_beta_ddot(P, alpha)
    np.testing.assert_allclose(
        sim.mode.beta, 0.02 + 0.01 * sim.t + 0.5 * bdd * sim.t**2, rtol=0, atol=1e-15
    )


def test_alpha_const_mode_phi_is_consistent() -> None:
    # phi'' = A0 + A1 beta(t) is integrated in closed form; check phi' and phi by
    # differentiating (a 4th-degree polynomial: 5-point stencils are exact up to round-off).
    t = np.linspace(0.0, 1.0, 11)
    h = 1e-3
    m = st.alpha_const_mode(P, 0.15, t, beta0=-0.1, beta_dot0=0.2, phi0=0.5, phi_dot0=3.0)
    mp = [st.alpha_const_mode(P, 0.15, t + s * h, -0.1, 0.2, 0.5, 3.0) for s in (-2, -1, 1, 2)]
    d_phi = (mp[0].phi - 8 * mp[1].phi + 8 * mp[2].phi - mp[3].phi) / (12 * h)
    d_phid = (mp[0].phi_dot - 8 * mp[1].phi_dot + 8 * mp[2].phi_dot - mp[3].phi_dot) / (12 * h)
    np.testing.assert_allclose(d_phi, m.phi_dot, rtol=1e-9)
    np.testing.assert_allclose(d_phid, m.phi_ddot, rtol=1e-9)
    np.testing.assert_allclose(m.phi_ddot, st.alpha_const_phi_ddot(P, 0.15, m.beta), rtol=1e-13)
    np.testing.assert_allclose(m.Q, P.a_phiphi * m.phi_ddot, rtol=1e-15)
    np.testing.assert_allclose(m.u, (m.Q + P.c2 * m.phi_dot) / P.c1, rtol=1e-15)


# --------------------------------------------------------------------------- case 2
def test_alpha_zero_mode_formula_and_simulation() -> None:
    beta = np.linspace(-0.5, 0.5, 7)
    paper = -P.g * P.c * beta / (P.R * P.a_alphaphi)  # case 2 as printed
    np.testing.assert_allclose(st.alpha_zero_phi_ddot(P, beta), paper, rtol=1e-15)
    np.testing.assert_allclose(st.alpha_const_phi_ddot(P, 0.0, beta), paper, rtol=1e-14)
    assert st.alpha_const_beta_ddot(P, 0.0) == 0.0
    sim = st.simulate_alpha_const_mode(P, 0.0, 2.0, beta0=0.05, beta_dot0=-0.03, phi_dot0=2.0)
    assert sim.alpha_error < 1e-10
    np.testing.assert_allclose(sim.state[:, 1], 0.05 - 0.03 * sim.t, rtol=0, atol=1e-10)
    np.testing.assert_allclose(sim.state[:, 4], -0.03, rtol=0, atol=1e-10)
    # phi'' is affine in t here, and zero if beta stays at 0
    m0 = st.alpha_zero_mode(P, np.linspace(0, 1, 5), beta0=0.0, beta_dot0=0.0, phi_dot0=4.0)
    np.testing.assert_array_equal(m0.phi_ddot, 0.0)
    np.testing.assert_array_equal(m0.phi_dot, 4.0)


# --------------------------------------------------------------------------- case 3
@pytest.mark.parametrize("phi_dot", [-500.0, -1.0, 0.0, 3.7, 1000.0])
def test_stationary_motion_is_equilibrium(phi_dot: float) -> None:
    x = st.stationary_state(phi_dot, phi=1.234)
    u = st.stationary_voltage(P, phi_dot)
    assert u == pytest.approx(P.c2 * phi_dot / P.c1, rel=1e-15)
    # Q = c1 (c2 phi'/c1) - c2 phi' is zero up to one rounding of c2 phi'
    acc = dynamics.accelerations(P, x, u)
    np.testing.assert_allclose(acc, 0.0, atol=1e-15 * max(1.0, abs(phi_dot)))
    # with no back-EMF, u = 0 is the stationary voltage and everything is exactly zero
    P0 = replace(P, c2=0.0)
    assert np.all(dynamics.accelerations(P0, x, 0.0) == 0.0)
    if phi_dot != 0.0:
        # with c2 > 0, u = 0 is *not* stationary: the drag torque -c2 phi' tilts the board
        assert abs(dynamics.accelerations(P, x, 0.0)[0]) > 1e-3 * abs(phi_dot)


def test_stationary_motion_simulated() -> None:
    phi_dot = 25.0
    u = float(st.stationary_voltage(P, phi_dot))
    t, x, _ = st._integrate(
        P, st.stationary_state(phi_dot), (0.0, 2.0), lambda t, x: u, None, 1e-10, 1e-13
    )
    assert np.max(np.abs(x[:, [0, 1, 3, 4]])) < 1e-12
    np.testing.assert_allclose(x[:, 5], phi_dot, rtol=1e-13)
    np.testing.assert_allclose(x[:, 2], phi_dot * t, rtol=1e-10)


# --------------------------------------------------------------------------- case 4: linear law
def test_linearization_coefficients() -> None:
    # k = b + c, so the coefficients of the linearized (1.8) are those of (2.1)-(2.2)
    assert 2 * P.k + P.e == pytest.approx(P.a_alphabeta, rel=1e-14)
    assert 4 * P.c + P.e == pytest.approx(P.a_betabeta, rel=1e-14)


def test_paper_integration_of_linear_law_symbolic() -> None:
    # (4c+e) beta'' = -(gc/R) alpha + (2k+e) alpha'', alpha = alpha0 cos(w (t - t0)):
    # the paper's (1.10) solves it with the initial data beta(t0)=beta0, beta'(t0)=bd0.
    t, t0, w, a0, b0, bd0, g, c, R, k, e = sp.symbols("t t0 omega alpha0 beta0 bd0 g c R k e")
    alpha = a0 * sp.cos(w * (t - t0))
    K = (g * c / (R * w**2) + 2 * k + e) / (4 * c + e)
    beta = b0 + K * (alpha - a0) + (t - t0) * bd0  # (1.10)
    ode = (4 * c + e) * sp.diff(beta, t, 2) + g * c / R * alpha - (2 * k + e) * sp.diff(alpha, t, 2)
    assert sp.simplify(ode) == 0
    assert sp.simplify(beta.subs(t, t0) - b0) == 0
    assert sp.simplify(sp.diff(beta, t).subs(t, t0) - bd0) == 0
    inc = sp.simplify(beta.subs(t, t0 + sp.pi / w) - b0)  # (1.11)
    assert sp.simplify(inc - (-2 * a0 * K + sp.pi * bd0 / w)) == 0


def test_beta_increment_approx_numbers() -> None:
    # section 7 robot: gc/R = 2.4525, 2k+e = 0.47125, 4c+e = 0.06125
    K5 = (2.4525 / 25 + 0.47125) / 0.06125
    assert st.beta_gain(P, 5.0) == pytest.approx(K5, rel=1e-12)
    assert st.beta_increment_approx(P, 0.1, 5.0, -0.2) == pytest.approx(
        -0.2 * K5 - math.pi * 0.2 / 5.0, rel=1e-12
    )
    t = np.array([0.0, math.pi / 10, math.pi / 5])
    np.testing.assert_allclose(
        st.beta_linear_law(P, t, 0.1, 5.0, 0.3, -0.2),
        [0.3, 0.3 - 0.1 * K5 - 0.2 * t[1], 0.3 - 0.2 * K5 - 0.2 * t[2]],
        rtol=1e-12,
    )


# --------------------------------------------------------------------------- case 4: nonlinear
def test_manoeuvre_follows_harmonic_alpha_and_linear_law() -> None:
    for a0 in (0.01, 0.02):
        r = st.simulate_manoeuvre(P, a0, 5.0)
        al, _, _ = st.harmonic_alpha(r.t, a0, 5.0)
        # computed torque enforces alpha'' = -w^2 alpha exactly: only integration error
        assert np.max(np.abs(r.state[:, 0] - al)) < 1e-10
        assert r.alpha_end == pytest.approx(-a0, abs=1e-12)
    # beta(t) departs from (1.10) at third order in alpha0 (beta0 = beta'0 = 0): doubling
    # alpha0 multiplies the trajectory error by 8 (+-2 % for the next odd term)
    errs = []
    for a0 in (0.01, 0.02):
        r = st.simulate_manoeuvre(P, a0, 5.0)
        errs.append(np.max(np.abs(r.state[:, 1] - st.beta_linear_law(P, r.t, a0, 5.0))))
    assert errs[1] / errs[0] == pytest.approx(8.0, rel=0.02)


@pytest.mark.parametrize("omega", [2.0, 20.0])
def test_convergence_order_of_eq_1_11(omega: float) -> None:
    # With beta0 = beta'0 = 0, (1.8) is odd in (alpha, beta), so the increment is
    # -2 K alpha0 + O(alpha0^3): relative error of (1.11) is O(alpha0^2).  Integration
    # error (~1e-11) is far below the smallest error measured (~1e-7).
    a0s = np.array([0.0025, 0.005, 0.01, 0.02])
    approx = np.array([st.beta_increment_approx(P, a, omega) for a in a0s])
    nl = np.array([st.beta_increment_nonlinear(P, a, omega) for a in a0s])
    rel = np.abs(approx - nl) / np.abs(nl)
    slope_rel = np.polyfit(np.log(a0s), np.log(rel), 1)[0]
    slope_abs = np.polyfit(np.log(a0s), np.log(np.abs(approx - nl)), 1)[0]
    assert slope_rel == pytest.approx(2.0, abs=0.01)
    assert slope_abs == pytest.approx(3.0, abs=0.01)
    # leading coefficient: rel_err ~ 0.28 alpha0^2 (omega = 2) ... 0.30 alpha0^2 (omega = 20)
    assert np.all((rel / a0s**2 > 0.27) & (rel / a0s**2 < 0.31))
    # (1.11) underestimates the magnitude of the increment
    assert np.all(np.abs(nl) > np.abs(approx))


@pytest.mark.parametrize(("beta_dot0", "beta0"), [(0.0, 0.0), (0.3, 0.0), (-0.2, 0.1)])
def test_corrected_increment(beta_dot0: float, beta0: float) -> None:
    # the third-order expansion leaves O(alpha0^5) (odd part) and O(alpha0^4) times
    # beta0, beta'0; observed rel. error 2e-5 at alpha0 = 0.16 against 7e-3 for (1.11)
    a0s = np.array([0.02, 0.04, 0.08, 0.16])
    nl = np.array([st.beta_increment_nonlinear(P, a, 6.0, beta_dot0, beta0) for a in a0s])
    cor = np.array([st.beta_increment_corrected(P, a, 6.0, beta_dot0, beta0) for a in a0s])
    app = np.array([st.beta_increment_approx(P, a, 6.0, beta_dot0) for a in a0s])
    assert np.all(np.abs(cor - nl) < 0.01 * np.abs(app - nl))
    assert np.all(np.abs(cor - nl) / np.abs(nl) < 3e-5)
    if beta_dot0 == beta0 == 0.0:
        slope = np.polyfit(np.log(a0s), np.log(np.abs(cor - nl)), 1)[0]
        assert slope == pytest.approx(5.0, abs=0.02)


def test_error_table_grid() -> None:
    a0s, ws = [0.01, 0.1, 0.3], [2.0, 5.0, 20.0]
    rows = st.manoeuvre_error_table(P, a0s, ws)
    assert len(rows) == 9
    assert [(r["alpha0"], r["omega"]) for r in rows] == [(a, w) for a in a0s for w in ws]
    for r in rows:
        assert r["abs_err"] == pytest.approx(r["approx"] - r["nonlinear"], rel=1e-15)
        assert r["approx"] == st.beta_increment_approx(P, r["alpha0"], r["omega"])
        assert r["duration"] == pytest.approx(math.pi / r["omega"])
        # observed: 2.8e-5 (alpha0 = 0.01) to 2.7e-2 (alpha0 = 0.3); bound ~0.35 alpha0^2
        assert r["rel_err"] < 0.35 * r["alpha0"] ** 2
    rel = np.array([r["rel_err"] for r in rows]).reshape(3, 3)
    assert np.all(np.diff(rel, axis=0) > 0)  # grows with alpha0 for every omega


@pytest.mark.parametrize("omega", [2.0, 10.0])
def test_beta_dot0_term(omega: float) -> None:
    bd0 = 0.1
    # alpha0 = 0: alpha == 0, beta'' == 0, the increment is pi beta'0 / omega exactly
    assert st.beta_increment_nonlinear(P, 0.0, omega, bd0) == pytest.approx(
        math.pi * bd0 / omega, rel=1e-12
    )
    # (1.8) is linear in beta, so the beta'0 part is exact up to a cross term
    # O(alpha0^2 beta'0) (measured 0.22 alpha0^2 relative): at alpha0 = 1e-4 it is 2e-9.
    a0 = 1e-4
    d = st.beta_increment_nonlinear(P, a0, omega, bd0) - st.beta_increment_nonlinear(P, a0, omega)
    assert d == pytest.approx(math.pi * bd0 / omega, rel=1e-8)
    nl = st.beta_increment_nonlinear(P, a0, omega, bd0)
    assert nl == pytest.approx(st.beta_increment_approx(P, a0, omega, bd0), rel=1e-7)


def test_flywheel_speed_and_beta0() -> None:
    # phi'0 leaves beta untouched and shifts the voltage by c2 phi'0 / c1 exactly; the
    # two runs take different steps (phi differs), so they agree to integration error,
    # ~1e-10 relative with rtol = 1e-10 (observed 1.1e-10 absolute on beta ~ 0.5)
    r0 = st.simulate_manoeuvre(P, 0.05, 6.0)
    r1 = st.simulate_manoeuvre(P, 0.05, 6.0, phi_dot0=40.0)
    np.testing.assert_allclose(r1.state[:, 1], r0.state[:, 1], rtol=0, atol=1e-9)
    np.testing.assert_allclose(r1.u - r0.u, P.c2 * 40.0 / P.c1, rtol=1e-7)
    # beta0 enters the nonlinear increment at O(beta0 alpha0^2), which (1.11) ignores;
    # the coefficient pi^2 c / (4 (4c + e)) = 0.5035 is derived in beta_increment_corrected
    # (next term O(beta0 alpha0^4): 1.8e-4 relative at alpha0 = 0.05, observed)
    d = st.beta_increment_nonlinear(P, 0.05, 6.0, beta0=-0.1) - r0.beta_increment
    assert d == pytest.approx(math.pi**2 * P.c / (4 * P.a_betabeta) * -0.1 * 0.05**2, rel=1e-3)


def test_peak_voltage_reported_not_clipped() -> None:
    small = st.simulate_manoeuvre(P, 0.01, 6.0)
    big = st.simulate_manoeuvre(P, 0.1, 6.0)
    # best frequency ~6-7 rad/s needs ~470 V/rad from rest: 0.01 rad fits u0 = 12 V,
    # 0.1 rad needs ~47 V, which is reported as is
    assert small.u_peak < P.u0 < big.u_peak
    assert small.u_peak == pytest.approx(4.7155, rel=1e-3)
    # the voltage is linear in alpha0 to first order
    assert big.u_peak / small.u_peak == pytest.approx(10.0, rel=0.01)
    np.testing.assert_allclose(
        big.u,
        [st.computed_torque(P, x, -36.0 * x[0])[3] for x in big.state],
        rtol=1e-12,
    )


def test_bad_omega() -> None:
    with pytest.raises(ValueError, match="omega"):
        st.simulate_manoeuvre(P, 0.1, 0.0)
