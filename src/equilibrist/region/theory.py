"""Theoretical limits to set beside a measured region of attraction.

Both limits are slabs ``|c . x| < 1`` in the reduced state x = (alpha, beta, alpha',
beta', phi'):

* ``"paper"`` - the stabilizability region (5.18) of section 5, with the coefficients
  as printed (:func:`~equilibrist.analysis.stabilizability.region_coefficients_paper`).
  The paper gives it for phi' = 0 only; its phi' coefficient is taken as 0.
* ``"paper_exact"`` - the same strip with the exact coefficients (errata E2).
* ``"null_controllable"`` - the exact null-controllable region of the full linear plant
  with the motor dynamics and |u| <= u0
  (:mod:`equilibrist.analysis.null_controllable`): no controller of any kind can
  recover the *linear* plant from outside it.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.null_controllable import unstable_voltage_mode
from ..analysis.stabilizability import (
    mu_roots,
    region_coefficients,
    region_coefficients_paper,
)
from ..params import RobotParams

__all__ = [
    "COORDINATES",
    "LIMITS",
    "coordinate_index",
    "limit_along",
    "reduced",
    "slab_coefficients",
    "slab_lines",
]

#: Coordinates of the full state, in order.
COORDINATES: tuple[str, ...] = ("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")
#: Indices of the reduced state (alpha, beta, alpha', beta', phi') in the full one.
_REDUCED = (0, 1, 3, 4, 5)
LIMITS: tuple[str, ...] = ("paper", "paper_exact", "null_controllable")


def coordinate_index(name: str) -> int:
    """Index of a state coordinate by name (``alpha``, ``beta``, ``alpha_dot``, ...)."""
    from ..errors import ParameterError

    try:
        return COORDINATES.index(name)
    except ValueError:
        raise ParameterError(
            f"unknown coordinate {name!r}; allowed: {', '.join(COORDINATES)}", field=name
        ) from None


def reduced(states: ArrayLike) -> NDArray[np.float64]:
    """The reduced state (alpha, beta, alpha', beta', phi') of full states (..., 6)."""
    return np.asarray(states, dtype=float)[..., list(_REDUCED)]


def slab_coefficients(params: RobotParams, kind: str) -> NDArray[np.float64]:
    """c (5,) such that the limit ``kind`` is ``|c . x_reduced| < 1``."""
    if kind == "null_controllable":
        lam, w = unstable_voltage_mode(params)
        return lam * w / params.u0
    if kind in ("paper", "paper_exact"):
        a_alpha, a_beta = (
            region_coefficients_paper(params) if kind == "paper" else region_coefficients(params)
        )
        s = np.sqrt(mu_roots(params)[1])
        return np.array([-a_alpha, a_beta, -a_alpha / s, a_beta / s, 0.0]) / params.u0
    raise ValueError(f"`kind` must be one of {LIMITS}, got {kind!r}")


def limit_along(params: RobotParams, kind: str, direction: ArrayLike) -> float:
    """Largest s with s * direction inside the limit (direction: full state (6,))."""
    c = slab_coefficients(params, kind)
    proj = abs(float(reduced(direction) @ c))
    return float("inf") if proj == 0.0 else 1.0 / proj


def slab_lines(
    params: RobotParams, kind: str, *, axes: tuple[int, int], base: ArrayLike
) -> tuple[NDArray[np.float64], float, float]:
    """The two boundary lines of a slab in a 2-D slice through ``base``.

    Returns ``(c2, r_minus, r_plus)``: the boundary is ``c2[0] x + c2[1] y = r`` for
    r in (r_minus, r_plus), x and y being the coordinates ``axes`` of the full state.
    """
    c = np.zeros(6)
    c[list(_REDUCED)] = slab_coefficients(params, kind)
    b = np.asarray(base, dtype=float).copy()
    b[list(axes)] = 0.0
    rest = float(c @ b)
    return c[list(axes)], -1.0 - rest, 1.0 - rest
