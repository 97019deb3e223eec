"""Linear model about alpha = beta = 0 (sects. 2-4): (2.1)-(2.5), (3.1), (4.2).

The reduced state of section 3 is ``x = (alpha, beta, alpha', beta', phi')``: phi itself
is cyclic and never enters the dynamics.  Two inputs are used:

* the paper's auxiliary control u-bar of (2.5), giving ``x' = A x + B u_bar`` (3.1);
* the motor voltage u through Q = c1 u - c2 phi' (4.1) and the relation (4.2),
  giving ``x' = A_u x + B_u u``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from ..names import REDUCED_STATE_NAMES
from ..params import RobotParams

__all__ = [
    "REDUCED_STATE_NAMES",
    "closed_loop_matrix",
    "controllability_det_formula",
    "controllability_matrix",
    "drive_relation",
    "numerical_jacobian",
    "open_loop_roots",
    "paper_state_space",
    "voltage_state_space",
]


def paper_entries(params: RobotParams) -> dict[str, float]:
    """The entries a_31, a_41, a_51, a_52, b_3, b_4, b_5 of (3.1)."""
    p = params
    gR = p.g / p.R
    return {
        "a31": -gR * p.c * p.a_alphabeta / p.Delta,
        "a41": -gR * p.c * p.a_alphaalpha / p.Delta,
        "a51": gR * p.b / p.a_alphaphi,
        "a52": -gR * p.c / p.a_alphaphi,
        "b3": -p.a_betabeta / p.Delta,
        "b4": -p.a_alphabeta / p.Delta,
        "b5": 1.0 / p.a_alphaphi,
    }


def paper_state_space(params: RobotParams) -> tuple[NDArray, NDArray]:
    """Matrices A (5x5) and B (5x1) of (3.1) with the auxiliary input u-bar (2.5)."""
    q = paper_entries(params)
    A = np.zeros((5, 5))
    A[0, 2] = A[1, 3] = 1.0
    A[2, 0], A[3, 0], A[4, 0], A[4, 1] = q["a31"], q["a41"], q["a51"], q["a52"]
    B = np.array([[0.0], [0.0], [q["b3"]], [q["b4"]], [q["b5"]]])
    return A, B


def drive_relation(params: RobotParams) -> tuple[float, float, float]:
    """Coefficients A, B, C of (4.2): A u_bar + B alpha - C beta = c1 u - c2 phi'."""
    p = params
    gR = p.g / p.R
    A = p.Delta0 / (p.a_alphaphi * p.Delta)
    B = gR * (p.b * p.a_phiphi / p.a_alphaphi - p.c * p.a_alphabeta * p.a_alphaphi / p.Delta)
    C = gR * p.c * p.a_phiphi / p.a_alphaphi
    return A, B, C


def voltage_state_space(params: RobotParams) -> tuple[NDArray, NDArray]:
    """Linear plant with the voltage as input: ``x' = A_u x + B_u u`` (3.1) + (4.2).

    Solving (4.2) for u-bar = (c1 u - c2 phi' - B alpha + C beta) / A and substituting
    into (3.1).
    """
    A, B = paper_state_space(params)
    Ad, Bd, Cd = drive_relation(params)
    row = np.array([[-Bd, Cd, 0.0, 0.0, -params.c2]]) / Ad
    return A + B @ row, B * (params.c1 / Ad)


def closed_loop_matrix(params: RobotParams, gains: NDArray) -> NDArray:
    """A_u + B_u k for the voltage law u = V = k . x of (4.3) (no saturation)."""
    A_u, B_u = voltage_state_space(params)
    return A_u + B_u @ np.asarray(gains, dtype=float).reshape(1, 5)


def controllability_matrix(params: RobotParams) -> NDArray:
    """U = (B, AB, A^2 B, A^3 B, A^4 B) of (3.1)."""
    A, B = paper_state_space(params)
    cols = [B]
    for _ in range(4):
        cols.append(A @ cols[-1])
    return np.hstack(cols)


def controllability_det_formula(params: RobotParams) -> float:
    """det U = -b_3^2 a_52 (b_3 a_41 - b_4 a_31)^3, the closed form of section 3."""
    q = paper_entries(params)
    return -(q["b3"] ** 2) * q["a52"] * (q["b3"] * q["a41"] - q["b4"] * q["a31"]) ** 3


def open_loop_roots(params: RobotParams) -> NDArray:
    """Roots lambda_2 < 0 < lambda_3 of (2.3) (they are squares of the exponents).

    (2.3): Delta0 lambda^2 + (g a_pp / R)(2 c a_ab - b a_bb) lambda - g^2 c^2 a_pp / R^2 = 0.
    The third root lambda_1 = 0 belongs to the flywheel.
    """
    p = params
    gR = p.g / p.R
    coeffs = [
        p.Delta0,
        gR * p.a_phiphi * (2.0 * p.c * p.a_alphabeta - p.b * p.a_betabeta),
        -(gR**2) * p.c**2 * p.a_phiphi,
    ]
    return np.sort(np.roots(coeffs).real)


def numerical_jacobian(
    f: Callable[[NDArray], NDArray], x0: NDArray, *, step: float = 1e-6
) -> NDArray:
    """Central-difference Jacobian of ``f`` at ``x0`` (error O(step^2))."""
    x0 = np.asarray(x0, dtype=float)
    f0 = np.asarray(f(x0))
    J = np.empty((f0.size, x0.size))
    for j in range(x0.size):
        h = step * max(1.0, abs(x0[j]))
        xp, xm = x0.copy(), x0.copy()
        xp[j] += h
        xm[j] -= h
        J[:, j] = (np.asarray(f(xp)) - np.asarray(f(xm))).ravel() / (2.0 * h)
    return J
