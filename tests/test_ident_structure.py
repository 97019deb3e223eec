"""Which parameters a run can determine: the lumped coefficients, the rank, the null
directions - checked by algebra and by simulating robots that differ along them."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from equilibrist import RobotParams
from equilibrist.errors import ParameterError
from equilibrist.ident.shooting import simulate_segments
from equilibrist.ident.structure import (
    IDENTIFIABLE_COMBINATIONS,
    check_free,
    identifiability,
    lumped,
    lumped_jacobian,
)
from equilibrist.params import PARAM_FIELDS

P = RobotParams()
IN_MOTION = tuple(f for f in PARAM_FIELDS if f != "u0")


def _outputs(robot: RobotParams, *, seed: int = 0) -> np.ndarray:
    """(alpha, beta, phi') over 2 s under a fixed random voltage, from a fixed state."""
    rng = np.random.default_rng(seed)
    U = 0.5 * rng.standard_normal((1, 399))
    X0 = np.array([[0.002, 0.01, 0.0, 0.0, 0.0, 0.1]])
    row = np.array([[getattr(robot, f) for f in PARAM_FIELDS]])
    return simulate_segments(row, X0, U, dt=1e-3, every=5)[0]


def test_k_is_b_plus_c_so_nine_coefficients_carry_the_motion():
    # (1.4): k = R (M + m)(2R + z'c) = b + c for any robot
    for q in (P, RobotParams(R=0.07, M=1.3, m=2.2, a=0.3, l=0.9)):
        assert q.k == pytest.approx(q.b + q.c, rel=1e-14)
    assert lumped(P).tolist() == pytest.approx(
        [P.b, P.c, P.d, P.e, P.a_alphaphi, P.a_phiphi, P.c1, P.c2, P.g / P.R]
    )


def test_lumped_jacobian_matches_an_analytic_column():
    # d/dJ of (b, c, d, e, ...) is (0, 0, 1, 0, ...); per relative change: J
    col = lumped_jacobian(P, ["J"])[:, 0]
    expected = np.zeros(9)
    expected[2] = P.J
    np.testing.assert_allclose(col, expected, atol=1e-12)
    # gamma enters a_alphaphi = J_m + gamma J_u and a_phiphi = J_m + gamma^2 J_u
    col = lumped_jacobian(P, ["gamma"])[:, 0]
    assert col[4] == pytest.approx(P.J_u * abs(P.gamma), rel=1e-9)
    assert col[5] == pytest.approx(2 * P.gamma * P.J_u * abs(P.gamma), rel=1e-9)


def test_fourteen_parameters_reach_the_motion_as_eight_combinations():
    r = identifiability(P, IN_MOTION)
    assert r.rank == IDENTIFIABLE_COMBINATIONS == 8
    assert r.null_directions.shape == (14 - 8, 14)
    np.testing.assert_allclose(r.null_directions @ r.null_directions.T, np.eye(6), atol=1e-12)


def test_null_directions_move_the_simulated_motion_only_at_second_order():
    # independent of the algebra: along a null direction the outputs change like eps^2,
    # along its complement like eps
    r = identifiability(P, IN_MOTION)
    N = r.null_directions
    Q, _ = np.linalg.qr(N.T, mode="complete")
    complement = Q[:, N.shape[0] :].T
    row0 = np.array([getattr(P, f) for f in IN_MOTION])
    y0 = _outputs(P)

    def change(v, eps):
        vals = row0 + np.abs(row0) * eps * v
        robot = replace(P, **dict(zip(IN_MOTION, vals.tolist(), strict=True)))
        return np.max(np.abs(_outputs(robot) - y0)) / eps

    for v in N:
        a, b = change(v, 1e-3), change(v, 1e-4)
        assert b < 0.15 * a, (a, b)  # ratio 0.1: second order
        assert a < 1e-2
    for v in complement:
        a, b = change(v, 1e-3), change(v, 1e-4)
        assert b == pytest.approx(a, rel=0.05)  # first order
        assert a > 0.3


def test_a_common_scale_of_masses_inertias_and_drive_is_exactly_invisible():
    lam = 1.37
    names = ("M", "m", "m0", "J", "J_m", "J_u", "J0", "c1", "c2")
    scaled = replace(P, **{n: lam * getattr(P, n) for n in names})
    np.testing.assert_allclose(_outputs(scaled), _outputs(P), rtol=0, atol=1e-12)
    r = identifiability(P, names)
    # two null directions: the common scale, and m0 against J0 (e = J0 + m0 R^2)
    assert r.rank == len(names) - 2
    # relative changes are dp / |p|: scaling c1 < 0 by lam moves it by (lam - 1) c1 / |c1|
    scale = np.sign([getattr(P, n) for n in names]) / np.sqrt(len(names))
    in_null = r.null_directions.T @ (r.null_directions @ scale)
    np.testing.assert_allclose(in_null, scale, atol=1e-9)
    moved = replace(P, m0=P.m0 + 0.4, J0=P.J0 - 0.4 * P.R**2)
    np.testing.assert_allclose(_outputs(moved), _outputs(P), rtol=0, atol=1e-12)
    # a change that is not null moves the motion
    assert np.max(np.abs(_outputs(replace(P, J=1.01 * P.J)) - _outputs(P))) > 1e-5


def test_the_usual_unknowns_are_identifiable_and_gamma_with_them_is_not():
    assert identifiability(P, ["J", "J_m", "J_u", "J0", "c1", "c2"]).identifiable
    assert identifiability(P, ["J", "J_m", "J_u", "J0", "c1", "c2", "M"]).identifiable
    r = identifiability(P, ["J", "J_m", "J_u", "gamma"])
    assert (r.rank, len(r.null_directions)) == (3, 1)
    # a_alphaphi, a_phiphi, d fix J_m + gamma J_u, J_m + gamma^2 J_u, J + J_m + J_u only
    text = r.describe()[0]
    assert "J_u" in text and "gamma" in text


@pytest.mark.parametrize(
    ("free", "words"),
    [
        (["J", "u0"], "voltage limit"),
        (["J", "K"], "unknown parameter 'K'"),
        (["J", "J"], "twice"),
        ([], "at least one"),
    ],
)
def test_check_free_refuses_with_one_line(free, words):
    with pytest.raises(ParameterError, match=words):
        check_free(free)
