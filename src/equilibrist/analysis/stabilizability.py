"""Stabilizability region of the saturated system, section 5: (5.1)-(5.18).

With the flywheel eliminated, the tilt dynamics (5.2) are driven by the bounded
control U of (5.3)-(5.4).  The system has one oscillating mode (mu_1 < 0) and one
unstable mode (mu_2 > 0); the unstable mode coordinate xi_2 can be brought to zero
only from the strip (5.16), |xi_2 + xi_2'/sqrt(mu_2)| < u_bar.  In the original
coordinates that is (5.18)::

    -u0 < a_beta (beta + beta'/sqrt(mu_2)) - a_alpha (alpha + alpha'/sqrt(mu_2)) < u0.

Two sets of coefficients are provided: :func:`region_coefficients_paper` evaluates
(5.18) exactly as printed, :func:`region_coefficients` the exact ones.  They differ by
a common factor (see ``docs/errata.md``, E2): (5.8) gives the modal controls as
u_i = U alpha_i, but with the eigenvectors (5.7) as columns of the modal matrix V the
input of mode 2 is the second entry of V^-1 M~^-1 (1, 0)^T = a_phiphi /
((mu_2 - mu_1) Delta0), not mu_2 a_betabeta.  The exact coefficients simplify to
a_beta = -g c a_phiphi / (R |c1| a_alphaphi) and
a_alpha = a_beta (mu_1 a_alphabeta - g c / R) / (mu_1 a_betabeta).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..params import RobotParams

__all__ = [
    "ReducedTiltSystem",
    "alpha_range",
    "eigenvectors",
    "mu_roots",
    "reduced_tilt_system",
    "region_coefficients",
    "region_coefficients_paper",
    "region_value",
    "unstable_mode",
]


def mu_roots(params: RobotParams) -> tuple[float, float]:
    """Roots mu_1 < 0 < mu_2 of (5.6) (units s^-2).

    (5.6): (Delta0/a_pp) mu^2 + (g/R)(4c^2 + 2ce - eb) mu - g^2 c^2 / R^2 = 0.
    Solved in the cancellation-free form: the product of the roots is negative, so
    the roots are q/A and C/q with q = -(B + sign(B) sqrt(B^2 - 4AC))/2.
    """
    p = params
    gR = p.g / p.R
    A = p.Delta0 / p.a_phiphi
    B = gR * (4.0 * p.c**2 + 2.0 * p.c * p.e - p.e * p.b)
    C = -(gR**2) * p.c**2
    q = -0.5 * (B + np.copysign(np.sqrt(B * B - 4.0 * A * C), B))
    r1, r2 = q / A, C / q
    return (float(min(r1, r2)), float(max(r1, r2)))


def eigenvectors(params: RobotParams) -> tuple[tuple[float, float], tuple[float, float]]:
    """Eigenvectors (alpha_i, beta_i) of (5.5) as printed in (5.7), for mu_1 and mu_2."""
    p = params
    gc_R = p.g * p.c / p.R
    out = []
    for mu in mu_roots(params):
        out.append((mu * p.a_betabeta, mu * p.a_alphabeta - gc_R))
    return out[0], out[1]


@dataclass(frozen=True)
class ReducedTiltSystem:
    """The tilt subsystem (5.2) as ``x' = A x + B U`` with x = (alpha, beta, alpha', beta')."""

    A: NDArray[np.float64]
    B: NDArray[np.float64]
    U_min: float
    """Lower bound U_m of (5.4)."""
    U_max: float
    """Upper bound U_M of (5.4)."""


def reduced_tilt_system(params: RobotParams, *, phi_dot: float = 0.0) -> ReducedTiltSystem:
    """State-space form of (5.2) with the bounds (5.4) at flywheel speed ``phi_dot``."""
    p = params
    gR = p.g / p.R
    M2 = np.array(
        [
            [p.a_alphaalpha - p.a_alphaphi**2 / p.a_phiphi, -p.a_alphabeta],
            [-p.a_alphabeta, p.a_betabeta],
        ]
    )
    K2 = gR * np.array([[p.b, -p.c], [-p.c, 0.0]])
    Minv = np.linalg.inv(M2)
    A = np.zeros((4, 4))
    A[0, 2] = A[1, 3] = 1.0
    A[2:, :2] = Minv @ K2
    B = np.zeros(4)
    B[2:] = Minv @ np.array([1.0, 0.0])
    f = p.a_alphaphi / p.a_phiphi
    U_m = f * (p.c2 * phi_dot - abs(p.c1) * p.u0)
    U_M = f * (p.c2 * phi_dot + abs(p.c1) * p.u0)
    return ReducedTiltSystem(A=A, B=B, U_min=min(U_m, U_M), U_max=max(U_m, U_M))


def unstable_mode(params: RobotParams) -> tuple[float, NDArray[np.float64], float]:
    """Numerical modal decomposition of (5.2): the unstable mode z = w . x.

    Returns ``(lam, w, w_dot_B)`` where lam = sqrt(mu_2) is the positive eigenvalue of
    the 4x4 system, ``w`` its left eigenvector and ``w . B`` the input gain, so that
    z' = lam z + (w . B) U exactly.  This is the independent route to (5.18).
    """
    sys = reduced_tilt_system(params)
    vals, vecs = np.linalg.eig(sys.A.T)
    i = int(np.argmax(vals.real))
    w = vecs[:, i].real
    w = w / np.linalg.norm(w)
    return float(vals[i].real), w, float(w @ sys.B)


def region_coefficients(params: RobotParams) -> tuple[float, float]:
    """Exact coefficients (a_alpha, a_beta) of (5.18) at phi' = 0, in volts.

    a_beta = -g c a_pp / (R |c1| a_ap);  a_alpha = a_beta (mu_1 a_ab - gc/R)/(mu_1 a_bb).
    """
    p = params
    mu1, _ = mu_roots(p)
    a_beta = -p.g * p.c * p.a_phiphi / (p.R * abs(p.c1) * p.a_alphaphi)
    a_alpha = a_beta * (mu1 * p.a_alphabeta - p.g * p.c / p.R) / (mu1 * p.a_betabeta)
    return float(a_alpha), float(a_beta)


def region_coefficients_paper(params: RobotParams) -> tuple[float, float]:
    """Coefficients (a_alpha, a_beta) of (5.18) evaluated exactly as printed."""
    p = params
    mu1, mu2 = mu_roots(p)
    den = (mu2 - mu1) * p.g * p.c * abs(p.c1) * p.a_alphaphi * p.a_betabeta
    a_beta = mu1 * p.R * p.a_phiphi / den
    a_alpha = p.R * p.a_phiphi / (den * p.a_betabeta) * (mu1 * p.a_alphabeta - p.g * p.c / p.R)
    return float(a_alpha), float(a_beta)


def region_value(
    params: RobotParams, x: ArrayLike, *, coefficients: tuple[float, float] | None = None
) -> NDArray[np.float64]:
    """The middle term of (5.18) for states x = (alpha, beta, alpha', beta', ...).

    The state is stabilizable (at phi' = 0) iff ``|region_value| < u0``.  Extra trailing
    entries (e.g. phi') are ignored, so reduced 5-states work too.
    """
    xa = np.asarray(x, dtype=float)
    a_alpha, a_beta = coefficients or region_coefficients(params)
    s = np.sqrt(mu_roots(params)[1])
    return a_beta * (xa[..., 1] + xa[..., 3] / s) - a_alpha * (xa[..., 0] + xa[..., 2] / s)


def alpha_range(params: RobotParams, *, paper_formula: bool = False) -> float:
    """Largest |alpha| in the region (5.18) with beta = alpha' = beta' = 0: u0/|a_alpha|."""
    coeffs = region_coefficients_paper(params) if paper_formula else region_coefficients(params)
    return params.u0 / abs(coeffs[0])
