"""The flywheel factor f(gamma) = a_alphaphi / a_phiphi of section 1 (after (1.6)).

f measures how strongly the flywheel's acceleration acts on the robot's tilt.  Its only
root is gamma* = -J_m/J_u (control of alpha and beta is lost there); it has a minimum
1/(2 gamma_1) at gamma_1 < gamma* and a maximum 1/(2 gamma_2) > 1 at gamma_2 > 0.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = [
    "flywheel_factor",
    "gamma_1",
    "gamma_2",
    "gamma_star",
    "max_flywheel_factor",
    "min_flywheel_factor",
]


def flywheel_factor(gamma: ArrayLike, J_m: float, J_u: float) -> NDArray[np.float64]:
    """f(gamma) = (J_m + gamma J_u) / (J_m + gamma^2 J_u) (sect. 1)."""
    g = np.asarray(gamma, dtype=float)
    return (J_m + g * J_u) / (J_m + g**2 * J_u)


def gamma_star(J_m: float, J_u: float) -> float:
    """gamma* = -J_m/J_u, the only root of f."""
    return -J_m / J_u


def _root(J_m: float, J_u: float) -> float:
    rho = J_m / J_u
    return math.sqrt(rho * (1.0 + rho))


def gamma_1(J_m: float, J_u: float) -> float:
    """gamma_1 = -J_m/J_u - sqrt((J_m/J_u)(1 + J_m/J_u)): the minimiser of f."""
    return -J_m / J_u - _root(J_m, J_u)


def gamma_2(J_m: float, J_u: float) -> float:
    """gamma_2 = -J_m/J_u + sqrt((J_m/J_u)(1 + J_m/J_u)): the maximiser of f.

    Computed as rho / (rho + sqrt(rho (1 + rho))) (the same number) to avoid the
    cancellation of the printed form when J_m >> J_u.
    """
    rho = J_m / J_u
    return rho / (rho + _root(J_m, J_u))


def min_flywheel_factor(J_m: float, J_u: float) -> float:
    """min f = f(gamma_1) = 1/(2 gamma_1) < 0."""
    return 0.5 / gamma_1(J_m, J_u)


def max_flywheel_factor(J_m: float, J_u: float) -> float:
    """max f = f(gamma_2) = 1/(2 gamma_2) > 1."""
    return 0.5 / gamma_2(J_m, J_u)
