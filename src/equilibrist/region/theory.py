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
from ..names import LIMITS, STATE_NAMES
from ..params import RobotParams

__all__ = [
    "COORDINATES",
    "HORIZON_FACTOR",
    "HORIZON_RANGE",
    "LIMITS",
    "coordinate_index",
    "default_horizon",
    "limit_along",
    "linear_settling_time",
    "reduced",
    "slab_coefficients",
    "slab_lines",
]

#: Coordinates of the full state, in order.
COORDINATES: tuple[str, ...] = STATE_NAMES
#: Indices of the reduced state (alpha, beta, alpha', beta', phi') in the full one.
_REDUCED = (0, 1, 3, 4, 5)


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


def axis_limits(params: RobotParams) -> dict[str, tuple[float, float]]:
    """Each limit of :data:`LIMITS` along alpha and along beta (the others zero): the
    one source of the region figures the demo, the README and the docs quote."""
    axes = np.eye(6)[:2]
    return {
        kind: (float(limit_along(params, kind, axes[0])), float(limit_along(params, kind, axes[1])))
        for kind in LIMITS
    }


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


#: Longest linear settling time looked for, s.
_SETTLING_SEARCH = 600.0
#: Time step of the search, s.
_SETTLING_STEP = 0.01


def linear_settling_time(
    params: RobotParams,
    gains: ArrayLike,
    x0: ArrayLike,
    *,
    tol: float,
    tol_phi_dot: float,
) -> float:
    """When the *linear* closed loop from the reduced state ``x0`` enters the ball for good.

    The response x(t) = exp((A_u + B_u k) t) x0 of the unsaturated loop (3.1), (4.2),
    (4.3) is followed in steps of 10 ms up to 600 s; the result is the last time it is
    outside the convergence ball |alpha|, |beta|, |alpha'|, |beta'| <= ``tol``,
    |phi'| <= ``tol_phi_dot`` (0 if it never leaves, inf if it has not settled by 600 s
    or the loop is unstable).  The saturated nonlinear loop is slower still; horizons
    are chosen from this with a margin.
    """
    from scipy.linalg import expm

    from ..model.linear import closed_loop_matrix

    A = closed_loop_matrix(params, np.asarray(gains, dtype=float))
    if np.max(np.linalg.eigvals(A).real) >= 0:
        return float("inf")
    phi = expm(A * _SETTLING_STEP)
    ball = np.array([tol, tol, tol, tol, tol_phi_dot])
    x = np.asarray(x0, dtype=float).copy()
    last_out = 0.0
    n = round(_SETTLING_SEARCH / _SETTLING_STEP)
    for j in range(1, n + 1):
        x = phi @ x
        if np.any(np.abs(x) > ball):
            last_out = j * _SETTLING_STEP
        elif j * _SETTLING_STEP - last_out > 5.0 and np.all(np.abs(x) < 1e-3 * ball):
            break  # deep inside and decaying: it stays
    if last_out >= _SETTLING_SEARCH - _SETTLING_STEP:
        return float("inf")
    return last_out


#: Shortest and longest default horizon, s.
HORIZON_RANGE = (10.0, 600.0)
#: Default horizon as a multiple of the linear settling time.
HORIZON_FACTOR = 3.0


def default_horizon(
    params: RobotParams, gains: ArrayLike, *, tol: float, tol_phi_dot: float, hold_time: float
) -> tuple[float, float]:
    """A horizon long enough for the controller: (horizon, linear settling time), s.

    :data:`HORIZON_FACTOR` times the :func:`linear_settling_time` from the
    null-controllable limit along alpha and along beta (the largest starts any
    controller can recover), plus the hold time, rounded up to whole seconds and kept
    within :data:`HORIZON_RANGE`.  For the section 7 robot: paper-slow 59 s (settling
    19.3 s), LQR 36 s, the saturation-aware law 27 s, paper-fast 10 s.
    """
    times = []
    for j in (0, 1):
        d = np.zeros(5)
        d[j] = 1.0
        full = np.zeros(6)
        full[j] = 1.0
        s = limit_along(params, "null_controllable", full)
        times.append(linear_settling_time(params, gains, s * d, tol=tol, tol_phi_dot=tol_phi_dot))
    t = max(times)
    lo, hi = HORIZON_RANGE
    if not np.isfinite(t):
        return hi, t
    return float(min(hi, max(lo, np.ceil(HORIZON_FACTOR * t + hold_time)))), float(t)
