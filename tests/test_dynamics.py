"""Nonlinear model (1.3)-(1.6), (4.1) and kinematics (1.1)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.integrate import solve_ivp

from equilibrist import RobotParams
from equilibrist.model import (
    accelerations,
    force_function,
    force_vector,
    kinetic_energy,
    mass_matrix,
    points,
    rhs,
    total_energy,
)
from equilibrist.model.dynamics import generalized_force

from .conftest import robots


def _random_states(rng, n, scale=(0.6, 0.5, 3.0, 2.0, 2.0, 20.0)):
    return rng.uniform(-1, 1, size=(n, 6)) * np.asarray(scale)


def test_batch_equals_single(params, rng):
    X = _random_states(rng, 40)
    u = rng.uniform(-12, 12, size=40)
    batch = rhs(params, X, u)
    for i in range(40):
        np.testing.assert_array_equal(rhs(params, X[i], u[i]), batch[i])
    # arbitrary leading axes
    np.testing.assert_allclose(
        rhs(params, X.reshape(4, 10, 6), u.reshape(4, 10)).reshape(40, 6), batch, rtol=1e-15
    )


def test_state_shape_checked(params):
    with pytest.raises(ValueError, match="length 6"):
        rhs(params, np.zeros(5), 0.0)


@settings(max_examples=60, deadline=None)
@given(robots(), st.integers(0, 2**32 - 1))
def test_mass_matrix_symmetric_positive_definite(p, seed):
    X = _random_states(np.random.default_rng(seed), 20)
    Mm = mass_matrix(p, X)
    np.testing.assert_array_equal(Mm, np.swapaxes(Mm, -1, -2))
    assert np.all(np.linalg.eigvalsh(Mm) > 0)


def test_accelerations_solve_1_6(params, rng):
    X = _random_states(rng, 30)
    u = rng.uniform(-12, 12, size=30)
    qdd = accelerations(params, X, u)
    Q = generalized_force(params, u, X[:, 5])
    lhs = np.einsum("nij,nj->ni", mass_matrix(params, X), qdd)
    np.testing.assert_allclose(lhs, force_vector(params, X, Q), rtol=1e-12, atol=1e-12)


def test_mass_matrix_at_zero_is_linear_mass_matrix(params):
    Mm = mass_matrix(params, np.zeros(6))
    p = params
    expected = [
        [p.a_alphaalpha, -p.a_alphabeta, p.a_alphaphi],
        [-p.a_alphabeta, p.a_betabeta, 0],
        [p.a_alphaphi, 0, p.a_phiphi],
    ]
    np.testing.assert_allclose(Mm, expected, rtol=1e-15)
    assert np.linalg.det(Mm) == pytest.approx(p.Delta0, rel=1e-10)


@settings(max_examples=40, deadline=None)
@given(robots(), st.integers(0, 2**32 - 1))
def test_power_balance(p, seed):
    """d(T - U)/dt = Q phi' along the flow: (1.6) is consistent with (1.3) and (1.5)."""
    rng = np.random.default_rng(seed)
    X = _random_states(rng, 10)
    u = rng.uniform(-p.u0, p.u0, size=10)
    Xd = rhs(p, X, u)
    h = 1e-6
    dE = (total_energy(p, X + h * Xd) - total_energy(p, X - h * Xd)) / (2 * h)
    power = generalized_force(p, u, X[:, 5]) * X[:, 5]
    scale = np.abs(kinetic_energy(p, X)).max() + np.abs(power).max() + 1.0
    np.testing.assert_allclose(dE, power, atol=1e-6 * scale * np.abs(Xd).max())


def test_energy_conserved_without_drive():
    """T - U is conserved for u = 0, c2 = 0 over 3 s of large-amplitude motion."""
    p = dataclasses.replace(RobotParams(), c2=0.0)
    x0 = np.array([0.3, -0.2, 0.0, 0.5, -0.4, 5.0])
    sol = solve_ivp(
        lambda t, x: rhs(p, x, 0.0),
        (0, 3.0),
        x0,
        method="DOP853",
        rtol=1e-12,
        atol=1e-12,
        dense_output=False,
    )
    assert sol.success
    E = total_energy(p, sol.y.T)
    scale = kinetic_energy(p, x0) + abs(force_function(p, x0))
    assert np.max(np.abs(E - E[0])) < 1e-9 * scale


def test_upright_stationary_motion_is_equilibrium(params):
    """alpha = beta = 0, phi' = const is stationary when Q = 0, i.e. u = c2 phi'/c1 (case 3)."""
    for w in (0.0, 3.0, -40.0):
        x = np.array([0, 0, 1.0, 0, 0, w])
        np.testing.assert_allclose(
            accelerations(params, x, params.c2 * w / params.c1), 0, atol=1e-12
        )


def test_gravity_pulls_the_right_way(params):
    """Tilting the board (alpha > 0) with the flywheel held makes it fall further."""
    x = np.array([0.01, 0, 0, 0, 0, 0])
    # Lock the flywheel: solve the 2x2 part with phi'' = 0
    Mm = mass_matrix(params, x)[:2, :2]
    F = force_vector(params, x, 0.0)[:2]
    qdd = np.linalg.solve(Mm, F)
    assert qdd[0] > 0


def test_kinematics_geometry(params, rng):
    al = rng.uniform(-1.2, 1.2, 50)
    be = rng.uniform(-1, 1, 50)
    pts = points(params, al, be)
    d_OB = np.linalg.norm(pts["B"] - pts["O_prime"], axis=-1)
    d_OC = np.linalg.norm(pts["C"] - pts["O_prime"], axis=-1)
    d_GP = np.linalg.norm(pts["P_board"] - pts["G"], axis=-1)
    np.testing.assert_allclose(d_OB, params.l, rtol=1e-13)
    np.testing.assert_allclose(d_OC, params.a, rtol=1e-13)
    np.testing.assert_allclose(d_GP, params.R, rtol=1e-13)
    # contact point lies on the board line at signed distance -R beta from O'
    board_dir = np.stack([np.cos(al), np.sin(al)], axis=-1)
    rel = pts["P_board"] - pts["O_prime"]
    np.testing.assert_allclose(np.sum(rel * board_dir, -1), -params.R * be, atol=1e-14)
    normal = np.stack([-np.sin(al), np.cos(al)], axis=-1)
    np.testing.assert_allclose(np.sum(rel * normal, -1), 0, atol=1e-14)
    np.testing.assert_allclose(pts["P_floor"][:, 1], 0)
    # at alpha = beta = 0 the rod stands vertically above the floor contact O
    z = points(params, 0.0, 0.0)
    np.testing.assert_allclose(z["O_prime"], [0, 2 * params.R])
    np.testing.assert_allclose(z["P_floor"], [0, 0])


def test_no_slip_velocities_numerically(params, rng):
    """Material velocities agree at both contacts (finite differences of (1.1))."""
    for _ in range(10):
        al, be, da, db = rng.uniform(-0.8, 0.8, 4)
        h = 1e-6

        pp = points(params, al + da * h, be + db * h)
        pm = points(params, al - da * h, be - db * h)
        v = {k: (pp[k] - pm[k]) / (2 * h) for k in pp}
        P = points(params, al, be)
        w_board = da
        w_cyl = da - db  # psi = alpha - beta
        perp = lambda r: np.stack([-r[..., 1], r[..., 0]], -1)  # noqa: E731
        v_board_at_P = v["O_prime"] + w_board * perp(P["P_board"] - P["O_prime"])
        v_cyl_at_P = v["G"] + w_cyl * perp(P["P_board"] - P["G"])
        v_cyl_at_floor = v["G"] + w_cyl * perp(P["P_floor"] - P["G"])
        np.testing.assert_allclose(v_board_at_P, v_cyl_at_P, atol=1e-8)
        np.testing.assert_allclose(v_cyl_at_floor, 0, atol=1e-8)


def test_kinetic_energy_from_bodies_numerically(params, rng):
    """T of (1.3) equals the sum of the bodies' energies from (1.1) velocities."""
    p = params
    for _ in range(10):
        x = rng.uniform(-0.8, 0.8, 6) * [1, 1, 1, 2, 2, 10]
        al, be, _, da, db, dp = x
        h = 1e-6
        pp = points(p, al + da * h, be + db * h)
        pm = points(p, al - da * h, be - db * h)
        v = {k: (pp[k] - pm[k]) / (2 * h) for k in pp}
        T = 0.5 * (
            p.M * v["C"] @ v["C"]
            + p.J * da**2
            + p.m * v["B"] @ v["B"]
            + p.J_m * (da + dp) ** 2
            + p.J_u * (da + p.gamma * dp) ** 2
            + p.m0 * v["G"] @ v["G"]
            + p.J0 * (da - db) ** 2
        )
        assert kinetic_energy(p, x) == pytest.approx(T, rel=1e-8)
        # potential: heights of C and B
        V = p.g * (p.M * points(p, al, be)["C"][1] + p.m * points(p, al, be)["B"][1])
        V0 = p.g * (p.M * points(p, 0, 0)["C"][1] + p.m * points(p, 0, 0)["B"][1])
        assert -force_function(p, x) - (-force_function(p, np.zeros(6))) == pytest.approx(
            V - V0, rel=1e-10, abs=1e-12
        )
