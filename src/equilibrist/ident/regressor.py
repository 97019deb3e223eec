"""(1.6) with (4.1) in linear-in-parameters form, and the filtered signals it needs.

Written out with k = b + c (1.4), the three equations (1.6) are linear in the ten
coefficients :data:`THETA_NAMES`,

    theta = (b, c, d, e, a_alphaphi, a_phiphi, c1, c2, (g/R) b, (g/R) c),

so that for every sample ``Phi(q, q', q'', u) @ theta = M(q) q'' - F(q, q', Q) = 0``
with the mass matrix and the forces of (1.6) (:func:`equilibrist.model.dynamics.mass_matrix`,
:func:`~equilibrist.model.dynamics.force_vector`; tested to 1e-12).  The rows of Phi
(sin a = ``sa``, cos a = ``ca``)::

    alpha: b [2(1+ca) a'' - (1+ca) b'' - sa a'^2]
           + c [(b^2 + 2 b sa) a'' - (1+ca+b sa) b'' + b ca a'^2 + 2 (b + sa) a' b']
           + d a'' - e b'' + a_alphaphi phi'' - (g/R) b sa + (g/R) c b ca
    beta:  b [-(1+ca) a'' + sa a'^2]
           + c [-(1+ca+b sa) a'' + 2(1+ca) b'' - b (1+ca) a'^2 - 2 sa a' b']
           - e (a'' - b'') + (g/R) c sa
    phi:   a_alphaphi a'' + a_phiphi phi'' - c1 u + c2 phi'

(here b stands for beta where it multiplies a coefficient).  The derivatives come from
a state-variable filter (:func:`filtered`): every signal, the voltage included, through
one low-pass F(s) = (w/(s + w))^4, the derivatives as s F and s^2 F - no noisy
differentiation of samples, and the same filter on every term of the equations.

Why not Savitzky-Golay: its differentiators are consistent with its smoother only for
polynomial signals, and the flywheel speed of a sampled loop is not one (phi'' jumps
with every voltage step).  On a simulated 200 Hz run with the *true* states, the
flywheel row's equation error through a 31-sample Savitzky-Golay window was 20 % of
phi'', through this filter 0.1 %.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..params import RobotParams

__all__ = [
    "SVF_ORDER",
    "THETA_NAMES",
    "Filtered",
    "filtered",
    "noise_covariance",
    "regressor",
    "theta",
]

#: The coefficients in which (1.6) + (4.1) is linear.
THETA_NAMES: tuple[str, ...] = (
    "b",
    "c",
    "d",
    "e",
    "a_alphaphi",
    "a_phiphi",
    "c1",
    "c2",
    "gR_b",
    "gR_c",
)


def theta(params: RobotParams) -> NDArray[np.float64]:
    """The coefficients :data:`THETA_NAMES` of a robot, shape (10,)."""
    p = params
    gR = p.g / p.R
    return np.array([p.b, p.c, p.d, p.e, p.a_alphaphi, p.a_phiphi, p.c1, p.c2, gR * p.b, gR * p.c])


def regressor(
    alpha: NDArray,
    beta: NDArray,
    alpha_dot: NDArray,
    beta_dot: NDArray,
    phi_dot: NDArray,
    alpha_ddot: NDArray,
    beta_ddot: NDArray,
    phi_ddot: NDArray,
    u: NDArray,
) -> NDArray[np.float64]:
    """Phi of the module docstring, shape ``(..., 3, 10)``: rows alpha, beta, phi.

    ``Phi @ theta(params)`` equals ``mass_matrix @ q'' - force_vector`` of (1.6) with
    Q = c1 u - c2 phi' (4.1) for any signals; for a motion of the robot it is zero.
    """
    al, be = np.asarray(alpha, float), np.asarray(beta, float)
    da, db, dp = (np.asarray(x, float) for x in (alpha_dot, beta_dot, phi_dot))
    dda, ddb, ddp = (np.asarray(x, float) for x in (alpha_ddot, beta_ddot, phi_ddot))
    u = np.asarray(u, float)
    sa, ca = np.sin(al), np.cos(al)
    one = 1.0 + ca
    da2 = da * da
    out = np.zeros((*np.broadcast(al, be, u).shape, 3, len(THETA_NAMES)))
    # alpha row
    out[..., 0, 0] = 2.0 * one * dda - one * ddb - sa * da2
    out[..., 0, 1] = (
        (be * be + 2.0 * be * sa) * dda
        - (one + be * sa) * ddb
        + be * ca * da2
        + 2.0 * (be + sa) * da * db
    )
    out[..., 0, 2] = dda
    out[..., 0, 3] = -ddb
    out[..., 0, 4] = ddp
    out[..., 0, 8] = -sa
    out[..., 0, 9] = be * ca
    # beta row
    out[..., 1, 0] = -one * dda + sa * da2
    out[..., 1, 1] = -(one + be * sa) * dda + 2.0 * one * ddb - be * one * da2 - 2.0 * sa * da * db
    out[..., 1, 3] = ddb - dda
    out[..., 1, 9] = sa
    # phi row
    out[..., 2, 4] = dda
    out[..., 2, 5] = ddp
    out[..., 2, 6] = -u
    out[..., 2, 7] = dp
    return out


@dataclass(frozen=True)
class Filtered:
    """State-variable-filter estimates of the signals of a log and their derivatives.

    Every signal v is passed through F(s) = (w / (s + w))^4 and its first two
    derivatives are the outputs s F v and s^2 F v of the same filter, so each term of
    (1.6) is filtered by one F.  The filter is discretized exactly for the voltage the
    motor got (zero-order hold) and with a first-order hold for the sampled sensors
    (linear interpolation between samples, error O(T^2) for these smooth signals), so
    the flywheel row, linear with constant coefficients, holds for the filtered signals
    to that order; the first two rows hold up to the filter's effect on their
    products, which is second order in the small angles of a balancing run.

    Attributes
    ----------
    alpha, beta, alpha_dot, beta_dot, alpha_ddot, beta_ddot, phi_dot, phi_ddot, u
        Filtered signals, each of the log's length (the first samples carry the
        filter's start-up: drop :attr:`settle` of them).
    cutoff
        w, rad/s.
    settle
        Samples after which the start-up transient is below 1e-6 of the signal.
    """

    alpha: NDArray[np.float64]
    beta: NDArray[np.float64]
    alpha_dot: NDArray[np.float64]
    beta_dot: NDArray[np.float64]
    alpha_ddot: NDArray[np.float64]
    beta_ddot: NDArray[np.float64]
    phi_dot: NDArray[np.float64]
    phi_ddot: NDArray[np.float64]
    u: NDArray[np.float64]
    cutoff: float
    settle: int

    def regressor(self) -> NDArray[np.float64]:
        """Phi of the filtered signals, shape (n, 3, 10)."""
        return regressor(
            self.alpha,
            self.beta,
            self.alpha_dot,
            self.beta_dot,
            self.phi_dot,
            self.alpha_ddot,
            self.beta_ddot,
            self.phi_ddot,
            self.u,
        )


#: Order of the state-variable filter (a chain of this many first-order lags).
SVF_ORDER = 4


def _svf(v: NDArray, w: float, T: float, method: str) -> NDArray[np.float64]:
    """(F v, s F v, s^2 F v) at the samples, shape (n, 3)."""
    from scipy.signal import cont2discrete, dlsim

    n = SVF_ORDER
    A = w * (np.eye(n, k=-1) - np.eye(n))
    B = np.zeros((n, 1))
    B[0, 0] = w
    C = np.zeros((3, n))
    C[0, n - 1] = 1.0
    C[1, n - 2], C[1, n - 1] = w, -w
    C[2, n - 3], C[2, n - 2], C[2, n - 1] = w * w, -2 * w * w, w * w
    Ad, Bd, Cd, Dd, _ = cont2discrete((A, B, C, np.zeros((3, 1))), T, method=method)
    # start at rest at the first value (no step into the filter)
    _, y, _ = dlsim((Ad, Bd, Cd, Dd, T), np.asarray(v, float)[:, None], x0=np.full(n, v[0]))
    return np.asarray(y)


def filtered(
    alpha: NDArray, beta: NDArray, phi_dot: NDArray, u: NDArray, *, rate: float, cutoff: float
) -> Filtered:
    """State-variable filtering of the measured signals (see :class:`Filtered`).

    Parameters
    ----------
    alpha, beta, phi_dot, u
        Measured angles (rad), flywheel speed (rad/s) and applied voltage (V), (n,).
    rate
        Sample rate, Hz.
    cutoff
        Filter corner w, rad/s: below the Nyquist rate pi * rate, above the motion's
        frequencies; lower means less noise in the accelerations, and less signal.

    Raises
    ------
    ParameterError
        For a corner outside (0, pi * rate / 2].
    """
    T = 1.0 / rate
    if not (math.isfinite(cutoff) and 0 < cutoff <= math.pi * rate / 2):
        raise ParameterError(
            f"`cutoff` must be in (0, {math.pi * rate / 2:g}] rad/s (a quarter of the "
            f"sample rate): {cutoff!r}",
            field="cutoff",
        )
    a = _svf(alpha, cutoff, T, "foh")
    b = _svf(beta, cutoff, T, "foh")
    p = _svf(phi_dot, cutoff, T, "foh")
    v = _svf(u, cutoff, T, "zoh")
    # the start-up decays like t^3 e^(-w t): 20 / w is below 1e-6
    settle = min(len(alpha) // 2, math.ceil(20.0 / cutoff * rate))
    return Filtered(
        alpha=a[:, 0],
        beta=b[:, 0],
        alpha_dot=a[:, 1],
        beta_dot=b[:, 1],
        alpha_ddot=a[:, 2],
        beta_ddot=b[:, 2],
        phi_dot=p[:, 0],
        phi_ddot=p[:, 1],
        u=v[:, 0],
        cutoff=float(cutoff),
        settle=settle,
    )


def noise_covariance(y: NDArray[np.float64]) -> NDArray[np.float64]:
    """A first guess of the sensor noise covariance from second differences.

    For white noise of covariance S, the second difference has covariance 6 S; a smooth
    signal adds (y'' T^2)^2, negligible for the angles of a balancing run at 200 Hz.
    The flywheel speed follows each voltage step within a sample, so its guess holds
    signal and is too large: it only weights the first pass of the output-error fit.
    """
    d2 = np.diff(np.asarray(y, float), n=2, axis=0)
    return (d2.T @ d2) / (6.0 * d2.shape[0])
