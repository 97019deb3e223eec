"""The paper's controller: closed-form pole placement (3.5)-(3.10), the voltage gains
(4.2)-(4.4), the saturated law (4.5), criterion (4.6) and the k4 = 0 design (4.7)-(4.8).

The gains act on the reduced state ``x = (alpha, beta, alpha', beta', phi')`` and give
the voltage ``V = k . x`` (4.3), clipped to [-u0, u0] (4.5).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DesignError
from ..model.linear import closed_loop_matrix, drive_relation
from ..params import RobotParams

__all__ = [
    "PAPER_FAST_BASE_POLES",
    "PAPER_SLOW_POLES",
    "K4ZeroDesign",
    "c_coefficients",
    "char_poly_coeffs",
    "check_placement",
    "criterion_46",
    "d_coefficients",
    "gains_from_kappa",
    "k4_zero_design",
    "kappa_from_coeffs",
    "paper_fast_gains",
    "paper_gains",
    "paper_slow_gains",
    "z_c_bar",
]

#: Characteristic exponents of the "calm" design of section 7.
PAPER_SLOW_POLES: tuple[float, ...] = (-1.0, -1.01, -1.02, -1.03, -1.04)
#: The base exponents lambda-bar (4.7) of the k4 = 0 design of section 7.
PAPER_FAST_BASE_POLES: tuple[float, ...] = (-15.0, -16.0, -17.0, -18.0, -19.0)

#: Two requested poles closer than this (relative to their size) count as equal: the
#: closed form needs distinct real roots (3.9).
_DISTINCT_RTOL = 1e-9


def _check_poles(poles: ArrayLike, *, name: str = "poles") -> NDArray[np.float64]:
    arr = np.asarray(poles)
    if arr.shape != (5,):
        raise DesignError(f"`{name}` must be 5 numbers (one per state), got shape {arr.shape}")
    if np.iscomplexobj(arr):
        if np.any(arr.imag != 0):
            raise DesignError(
                f"`{name}` must be real (3.9): {arr.tolist()}; complex poles are "
                "not covered by the paper's closed form"
            )
        arr = arr.real
    try:
        arr = arr.astype(float)
    except (TypeError, ValueError):
        raise DesignError(f"`{name}` must be real numbers: {arr.tolist()!r}") from None
    if not np.all(np.isfinite(arr)):
        raise DesignError(f"`{name}` must be finite: {arr.tolist()}")
    if np.any(arr >= 0):
        raise DesignError(f"`{name}` must all be negative (3.9): {arr.tolist()}")
    s = np.sort(arr)
    gaps = np.diff(s)
    if np.any(gaps <= _DISTINCT_RTOL * np.abs(s[1:])):
        raise DesignError(f"`{name}` must be distinct (3.9): {arr.tolist()}")
    return s


def char_poly_coeffs(poles: ArrayLike) -> NDArray[np.float64]:
    """Coefficients a_1..a_5 of (3.4) from its roots by Vieta's formulas (3.10)."""
    return np.real(np.poly(np.asarray(poles)))[1:]


def c_coefficients(params: RobotParams) -> dict[str, float]:
    """c_13 ... c_55 of (3.6), mapping gains kappa to the coefficients (3.5)."""
    p = params
    gR = p.g / p.R
    X = p.b * p.e - 2.0 * p.c * p.e - 4.0 * p.c**2
    c13 = p.a_betabeta / p.Delta
    c14 = p.a_alphabeta / p.Delta
    c34 = -gR * p.c / p.Delta
    return {
        "c13": c13,
        "c21": c13,
        "c14": c14,
        "c22": c14,
        "c15": -1.0 / p.a_alphaphi,
        "c20": gR * p.c * p.a_alphabeta / p.Delta,
        "c34": c34,
        "c42": c34,
        "c55": gR**2 * p.c**2 / (p.Delta * p.a_alphaphi),
        "c35": gR * X / (p.Delta * p.a_alphaphi),
    }


def d_coefficients(params: RobotParams) -> dict[str, float]:
    """d_10 ... d_55 of (3.8), the inverse map (3.7) from a_i to kappa_i."""
    p = params
    Rg = p.R / p.g
    X = p.b * p.e - 2.0 * p.c * p.e - 4.0 * p.c**2
    d12 = p.Delta / p.a_betabeta
    d14 = Rg * p.a_alphabeta * p.Delta / (p.c * p.a_betabeta)
    d24 = Rg * p.Delta / p.c
    return {
        "d12": d12,
        "d31": d12,
        "d14": d14,
        "d33": d14,
        "d10": p.c * p.a_alphabeta / (Rg * p.a_betabeta),
        "d24": d24,
        "d43": d24,
        "d35": Rg**2 * p.Delta / (p.c**2 * p.a_betabeta) * (p.Delta - X * p.a_alphabeta / p.c),
        "d45": X * Rg**2 * p.Delta / p.c**3,
        "d55": Rg**2 * p.a_alphaphi * p.Delta / p.c**2,
    }


def kappa_from_coeffs(params: RobotParams, coeffs: ArrayLike) -> NDArray[np.float64]:
    """Gains kappa_1..kappa_5 of the u-bar law (3.2) from a_1..a_5, eq. (3.7)."""
    a1, a2, a3, a4, a5 = np.asarray(coeffs, dtype=float)
    d = d_coefficients(params)
    return np.array(
        [
            d["d12"] * a2 + d["d14"] * a4 - d["d10"],
            -d["d24"] * a4,
            d["d31"] * a1 + d["d33"] * a3 + d["d35"] * a5,
            -d["d43"] * a3 + d["d45"] * a5,
            d["d55"] * a5,
        ]
    )


def gains_from_kappa(params: RobotParams, kappa: ArrayLike) -> NDArray[np.float64]:
    """Voltage gains k_1..k_5 of (4.3) from kappa by (4.4)."""
    k1, k2, k3, k4, k5 = np.asarray(kappa, dtype=float)
    A, B, C = drive_relation(params)
    c1, c2 = params.c1, params.c2
    return np.array(
        [(A * k1 + B) / c1, (A * k2 - C) / c1, A * k3 / c1, A * k4 / c1, (A * k5 + c2) / c1]
    )


def paper_gains(
    params: RobotParams, poles: ArrayLike, *, check: bool = True
) -> NDArray[np.float64]:
    """Voltage gains placing the linear closed loop at ``poles``: (3.10), (3.7), (4.4).

    Parameters
    ----------
    params
        Robot parameters.
    poles
        Five distinct negative real characteristic exponents (3.9), any order.
    check
        Confirm the placement on the closed loop computed in floating point
        (:func:`check_placement`); False returns the closed form as it stands (to study
        the formula itself).

    Returns
    -------
    ndarray, shape (5,)
        ``k`` such that ``u = k . (alpha, beta, alpha', beta', phi')`` (4.3).

    Raises
    ------
    DesignError
        If the poles are not five distinct negative real numbers, or (with ``check``)
        the closed loop computed from the gains does not have them.
    """
    s = _check_poles(poles)
    try:
        with np.errstate(all="raise"):
            k = gains_from_kappa(params, kappa_from_coeffs(params, char_poly_coeffs(s)))
    except FloatingPointError:
        k = np.full(5, np.inf)
    if not np.all(np.isfinite(k)):
        raise DesignError(
            f"`poles` {s.tolist()} overflow the closed form (3.7), (4.4): the gains are not "
            "representable; choose poles of moderate size"
        )
    if check:
        check_placement(params, k, s)
    return k


#: Largest error of a closed-loop eigenvalue, relative to its requested pole, that
#: :func:`check_placement` accepts (real and imaginary parts).  The section 7 designs
#: reach 2e-6 (slow) and 3e-6 (fast); gains too large for floating point miss by far.
PLACEMENT_RTOL = 1e-3


def check_placement(params: RobotParams, gains: ArrayLike, poles: ArrayLike) -> None:
    """Check that eig(A_u + B_u k) of (3.1), (4.2) equals the requested ``poles``.

    The closed form (3.7), (4.4) is exact, but the gains are computed in floating point
    and single-input pole placement is ill-conditioned: for large gains (stiff poles, or
    robots far from section 7) the closed loop the gains really make has other
    eigenvalues, and for gains of 1e300 it cannot be evaluated at all.  Refuse what the
    eigenvalues do not confirm to :data:`PLACEMENT_RTOL`.

    Raises
    ------
    DesignError
        With the requested and achieved eigenvalues.
    """
    want = np.sort(np.asarray(poles, dtype=float))
    with np.errstate(all="ignore"):
        A = closed_loop_matrix(params, gains)
        ok = bool(np.all(np.isfinite(A)))
        ev = np.linalg.eigvals(A) if ok else np.full(5, np.nan)
        ok = ok and bool(np.all(np.isfinite(ev)))
        ev = ev[np.argsort(ev.real)]
        achieved = ev.real
        if ok:
            err = np.abs(ev - want) / np.abs(want)
            ok = bool(np.max(err) <= PLACEMENT_RTOL)
    if not ok:
        raise DesignError(
            f"`poles` {want.tolist()} cannot be realised in floating point: the closed "
            f"loop's eigenvalues are {np.asarray(achieved).tolist()} (gains up to "
            f"{np.max(np.abs(gains)):.3g} V per unit); choose poles of moderate size"
        )


def z_c_bar(params: RobotParams) -> float:
    """Threshold height z-bar'_c = R [1 + 4 R^2 (M + m) / (J0 + m0 R^2)] of (4.6)."""
    p = params
    return p.R * (1.0 + 4.0 * p.R**2 * (p.M + p.m) / p.e)


def criterion_46(params: RobotParams) -> bool:
    """Criterion (4.6), z'_c > z-bar'_c: a design with k4 = 0 (no beta' sensor) exists.

    It is equivalent to d_45 > 0 in (3.8).
    """
    return params.z_c > z_c_bar(params)


@dataclass(frozen=True)
class K4ZeroDesign:
    """Result of the k4 = 0 design (4.7)-(4.8)."""

    chi: float
    """Scale factor chi of (4.8)."""
    base_poles: tuple[float, ...]
    """The requested lambda-bar_i (4.7)."""
    poles: tuple[float, ...]
    """The placed exponents lambda_i = chi lambda-bar_i."""
    gains: NDArray[np.float64]
    """Voltage gains k_1..k_5 (k_4 = 0)."""


def k4_zero_design(
    params: RobotParams, base_poles: ArrayLike, *, check: bool = True
) -> K4ZeroDesign:
    """Gains with k4 = 0 by scaling the base exponents with chi of (4.8).

    Raises
    ------
    DesignError
        If criterion (4.6) fails for ``params``, the base poles are not five distinct
        negative reals, or (with ``check``, see :func:`paper_gains`) the closed loop
        computed from the gains does not have the scaled poles.
    """
    s = _check_poles(base_poles, name="base_poles")
    if not criterion_46(params):
        raise DesignError(
            f"criterion (4.6) fails: z'_c = {params.z_c:.6g} m must exceed "
            f"z-bar'_c = {z_c_bar(params):.6g} m for a design with k4 = 0 "
            "(the robot is too short to do without measuring beta')"
        )
    a_bar = char_poly_coeffs(s)
    d = d_coefficients(params)
    with np.errstate(all="ignore"):
        chi = float(np.sqrt(d["d43"] * a_bar[2] / (d["d45"] * a_bar[4])))
    if not (np.isfinite(chi) and chi > 0):
        raise DesignError(
            f"`base_poles` {s.tolist()} give no finite scale chi in (4.8): choose poles of "
            "moderate size"
        )
    poles = chi * s
    gains = paper_gains(params, poles, check=check)  # k4 vanishes up to rounding (tested)
    return K4ZeroDesign(chi=chi, base_poles=tuple(s), poles=tuple(poles), gains=gains)


def paper_slow_gains(params: RobotParams | None = None) -> NDArray[np.float64]:
    """Gains for the section 7 exponents -1, -1.01, ..., -1.04."""
    return paper_gains(params or RobotParams(), PAPER_SLOW_POLES)


def paper_fast_gains(params: RobotParams | None = None) -> NDArray[np.float64]:
    """Gains of the section 7 k4 = 0 design with lambda-bar = -15 ... -19."""
    return k4_zero_design(params or RobotParams(), PAPER_FAST_BASE_POLES).gains
