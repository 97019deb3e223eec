"""Nonlinear equations of motion (1.3)-(1.6) with the drive law (4.1), batch-first.

The state is ``x = (alpha, beta, phi, alpha', beta', phi')`` with any number of leading
batch axes: every function takes ``state`` of shape ``(..., 6)``.  ``alpha`` is the board
angle to the horizontal, ``beta`` the rolling angle of the board on the cylinder,
``phi`` the flywheel angle relative to the rod; psi = alpha - beta is the cylinder's
rotation (sect. 1).
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..names import STATE_NAMES
from ..params import RobotParams

__all__ = [
    "STATE_NAMES",
    "accelerations",
    "configuration_coefficients",
    "force_function",
    "force_vector",
    "generalized_force",
    "kinetic_energy",
    "mass_matrix",
    "rhs",
    "total_energy",
]


def _state(state: ArrayLike) -> NDArray[np.float64]:
    x = np.asarray(state, dtype=float)
    if x.shape[-1:] != (6,):
        raise ValueError(f"`state` must have last axis of length 6, got shape {x.shape}")
    return x


def configuration_coefficients(
    params: RobotParams, alpha: ArrayLike, beta: ArrayLike
) -> tuple[NDArray[np.float64], ...]:
    """a'_alphaalpha, a'_alphabeta, a'_betabeta of (1.4) and I of (1.6) at (alpha, beta).

    The only place the configuration-dependent coefficients of (1.3)-(1.6) are written
    in numpy; the mass matrix, the force vector and the stationary motions of section 1
    all use it.  Broadcast to the common shape of ``alpha`` and ``beta``; two floats give
    floats (the scalar path of the reference integrators, ten times faster than numpy's
    0-d arrays).
    """
    p = params
    if isinstance(alpha, float) and isinstance(beta, float):
        ca, sa = math.cos(alpha), math.sin(alpha)
    else:
        alpha, beta = np.broadcast_arrays(
            np.asarray(alpha, dtype=float), np.asarray(beta, dtype=float)
        )
        ca, sa = np.cos(alpha), np.sin(alpha)
    a_aa = 2.0 * p.b * (1.0 + ca) + p.c * (beta**2 + 2.0 * beta * sa) + p.d
    a_ab = p.k * (1.0 + ca) + p.c * beta * sa + p.e
    a_bb = 2.0 * p.c * (1.0 + ca) + p.e
    I = p.b * sa - p.c * beta * ca
    return a_aa, a_ab, a_bb, I


def mass_matrix(params: RobotParams, state: ArrayLike) -> NDArray[np.float64]:
    """Mass (kinetic-energy) matrix of (1.3)/(1.6) in the coordinates (alpha, beta, phi).

    Returns an array of shape ``(..., 3, 3)``::

        [[ a'_aa, -a'_ab, a_ap],
         [-a'_ab,  a'_bb,  0  ],
         [ a_ap ,   0   , a_pp]]

    with a'_aa, a'_ab, a'_bb of (1.4) evaluated at the state's alpha, beta.
    """
    x = _state(state)
    p = params
    a_aa, a_ab, a_bb, _ = configuration_coefficients(p, x[..., 0], x[..., 1])
    out = np.zeros((*x.shape[:-1], 3, 3))
    out[..., 0, 0] = a_aa
    out[..., 0, 1] = out[..., 1, 0] = -a_ab
    out[..., 0, 2] = out[..., 2, 0] = p.a_alphaphi
    out[..., 1, 1] = a_bb
    out[..., 2, 2] = p.a_phiphi
    return out


def generalized_force(params: RobotParams, u: ArrayLike, phi_dot: ArrayLike) -> NDArray:
    """Drive torque on phi, Q = c1 u - c2 phi', eq. (4.1)."""
    return params.c1 * np.asarray(u, dtype=float) - params.c2 * np.asarray(phi_dot, dtype=float)


def force_vector(params: RobotParams, state: ArrayLike, Q: ArrayLike) -> NDArray[np.float64]:
    """Right-hand sides of the three Lagrange equations (1.6), shape ``(..., 3)``.

    The first row carries the flywheel coupling on the left (``a_alphaphi phi''`` in the
    mass matrix), so ``mass_matrix @ q'' == force_vector`` is exactly (1.6)::

        I (alpha'^2 + g/R) - 2 c (beta + sin alpha) alpha' beta'
        (c beta - I) alpha'^2 + 2 c alpha' beta' sin alpha - (g c / R) sin alpha
        Q

    with I = b sin alpha - c beta cos alpha.
    """
    x = _state(state)
    p = params
    alpha, beta, da, db = x[..., 0], x[..., 1], x[..., 3], x[..., 4]
    sa = np.sin(alpha)
    _, _, _, I = configuration_coefficients(p, alpha, beta)
    out = np.empty((*x.shape[:-1], 3))
    out[..., 0] = I * (da**2 + p.g / p.R) - 2.0 * p.c * (beta + sa) * da * db
    out[..., 1] = (p.c * beta - I) * da**2 + 2.0 * p.c * da * db * sa - p.g * p.c / p.R * sa
    out[..., 2] = np.broadcast_to(np.asarray(Q, dtype=float), x.shape[:-1])
    return out


def accelerations(params: RobotParams, state: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """(alpha'', beta'', phi'') from (1.6) with Q = c1 u - c2 phi' (4.1), shape ``(..., 3)``.

    ``u`` is the motor voltage (broadcast against the batch shape); no saturation is
    applied here - that is the controller's business (4.5).
    """
    x = _state(state)
    Q = generalized_force(params, u, x[..., 5])
    Mm = mass_matrix(params, x)
    F = force_vector(params, x, Q)
    return np.linalg.solve(Mm, F[..., None])[..., 0]


def rhs(params: RobotParams, state: ArrayLike, u: ArrayLike) -> NDArray[np.float64]:
    """State derivative ``x' = (alpha', beta', phi', alpha'', beta'', phi'')``."""
    x = _state(state)
    out = np.empty_like(x)
    out[..., :3] = x[..., 3:]
    out[..., 3:] = accelerations(params, x, u)
    return out


def kinetic_energy(params: RobotParams, state: ArrayLike) -> NDArray[np.float64]:
    """Kinetic energy T of (1.3): 1/2 q'^T M(q) q'."""
    x = _state(state)
    qd = x[..., 3:]
    return 0.5 * np.einsum("...i,...ij,...j->...", qd, mass_matrix(params, x), qd)


def force_function(params: RobotParams, state: ArrayLike) -> NDArray[np.float64]:
    """Force function U = -(g/R)[b cos alpha + c (1 + beta sin alpha)] of (1.5).

    U is minus the potential energy, measured from the floor contact level with the
    cylinder's own (constant) weight term dropped.
    """
    x = _state(state)
    p = params
    alpha, beta = x[..., 0], x[..., 1]
    return -(p.g / p.R) * (p.b * np.cos(alpha) + p.c * (1.0 + beta * np.sin(alpha)))


def total_energy(params: RobotParams, state: ArrayLike) -> NDArray[np.float64]:
    """Mechanical energy T - U, conserved when Q = 0 (u = 0 and c2 = 0)."""
    return kinetic_energy(params, state) - force_function(params, state)
