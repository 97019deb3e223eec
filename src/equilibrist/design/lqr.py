"""Linear-quadratic regulators on the voltage plant (3.1) + (4.2), continuous and sampled.

The plant is ``x' = A_u x + B_u u`` on the reduced state x = (alpha, beta, alpha',
beta', phi') with the motor voltage u as input
(:func:`~equilibrist.model.linear.voltage_state_space`).  The regulators minimise

    J = integral (x^T Q x + R u^2) dt              (continuous, :func:`lqr`)
    J = sum_j (x_j^T Q_d x_j + R_d u_j^2)          (sampled with zero-order hold, :func:`dlqr`)

and return gains in the package convention ``u = k . x`` (4.3), to be clipped to
[-u0, u0] (4.5) like the paper's.  (python-control and MATLAB write u = -K x, so
k = -K.)

Weights
-------
The default weights follow Bryson's rule: Q = diag(1 / x_max_i^2), R = 1 / u0^2, with
the tolerated deviations :data:`BRYSON_MAX_DEVIATION` (see there).  The rule makes each
term of J dimensionless and equal to 1 when a coordinate reaches its tolerated value,
so the regulator trades the tilt against the whole voltage range rather than against an
arbitrary volt.

The sampled regulator uses Q_d = Q T and R_d = R T with T the control period: the
Riemann sum of the continuous cost, so that dlqr -> lqr as T -> 0 (at 1 kHz the gains
agree to about 1 %, :func:`dlqr` tests).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import expm, solve_continuous_are, solve_discrete_are

from ..errors import DesignError
from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = [
    "BRYSON_MAX_DEVIATION",
    "LQRDesign",
    "bryson_weights",
    "discretize",
    "dlqr",
    "flywheel_speed_limit",
    "lqr",
    "lqr_gains",
]

#: Tolerated deviations (alpha, beta, alpha', beta', phi') for Bryson's rule, SI units:
#:
#: * alpha 0.05 rad - beyond 0.032 rad no admissible voltage recovers the linear plant
#:   (:mod:`~equilibrist.analysis.null_controllable`), so 0.05 rad is the largest tilt
#:   the regulator ever meets;
#: * beta 5 rad - the cylinder rolls R beta = 0.25 m, half the default board half-length;
#: * alpha' 1 rad/s, beta' 10 rad/s - the rates those excursions reach in the
#:   closed-loop swings (about the angle times the 2.7 rad/s oscillation of the plant);
#: * phi' = the no-load flywheel speed |c1| u0 / c2, filled in by :func:`bryson_weights`
#:   (``nan`` here): the drive cannot spin the flywheel faster, so any larger
#:   tolerance would be meaningless.
BRYSON_MAX_DEVIATION: tuple[float, ...] = (0.05, 5.0, 1.0, 10.0, math.nan)


def flywheel_speed_limit(params: RobotParams) -> float:
    """No-load flywheel speed |c1| u0 / c2 of the drive (4.1), rad/s (inf if c2 = 0)."""
    return math.inf if params.c2 == 0.0 else abs(params.c1) * params.u0 / params.c2


@dataclass(frozen=True)
class LQRDesign:
    """A linear-quadratic regulator and its Riccati solution.

    Attributes
    ----------
    gains
        k1..k5 with u = k . x (4.3), shape (5,).
    P
        Stabilising solution of the algebraic Riccati equation, shape (5, 5).
    poles
        Closed-loop eigenvalues: of A_u + B_u k (continuous, 1/s) or of A_d + B_d k
        (sampled, as z-plane multipliers), shape (5,).
    Q, R
        Weights the Riccati equation was solved with (Q_d, R_d for a sampled design).
    period
        Control period T, s (None: continuous).
    """

    gains: NDArray[np.float64]
    P: NDArray[np.float64]
    poles: NDArray[np.complex128]
    Q: NDArray[np.float64]
    R: float
    period: float | None = None

    @property
    def continuous_poles(self) -> NDArray[np.complex128]:
        """Closed-loop exponents, 1/s: ``poles`` or log(poles) / T for a sampled design."""
        if self.period is None:
            return self.poles
        return np.log(self.poles.astype(complex)) / self.period


def bryson_weights(
    params: RobotParams, *, max_deviation: ArrayLike | None = None, max_input: float | None = None
) -> tuple[NDArray[np.float64], float]:
    """Bryson's rule: Q = diag(1 / x_max^2), R = 1 / u_max^2.

    Parameters
    ----------
    params
        Robot parameters (u0 and the flywheel speed limit |c1| u0 / c2).
    max_deviation
        Tolerated (alpha, beta, alpha', beta', phi'), SI units; ``nan`` entries take the
        defaults of :data:`BRYSON_MAX_DEVIATION` (phi': :func:`flywheel_speed_limit`).
    max_input
        Tolerated voltage, V (default u0).

    Returns
    -------
    Q : ndarray, shape (5, 5)
    R : float

    Raises
    ------
    DesignError
        If a deviation or the input bound is not a positive number.
    """
    dev = np.array(BRYSON_MAX_DEVIATION, dtype=float)
    dev[4] = flywheel_speed_limit(params)
    if max_deviation is not None:
        given = np.asarray(max_deviation, dtype=float)
        if given.shape != (5,):
            raise DesignError(
                "`max_deviation` must be 5 numbers (alpha, beta, alpha', beta', phi'), got "
                f"shape {given.shape}"
            )
        dev = np.where(np.isnan(given), dev, given)
    if not np.all(dev > 0):
        raise DesignError(f"`max_deviation` must be > 0 (or nan for the default): {dev.tolist()}")
    u_max = params.u0 if max_input is None else float(max_input)
    if not (math.isfinite(u_max) and u_max > 0):
        raise DesignError(f"`max_input` must be > 0 (V): {max_input!r}")
    return np.diag(1.0 / dev**2), 1.0 / u_max**2


def _weights(
    params: RobotParams, Q: ArrayLike | None, R: float | None
) -> tuple[NDArray[np.float64], float]:
    Qb, Rb = bryson_weights(params)
    Qm = Qb if Q is None else np.asarray(Q, dtype=float)
    Rm = Rb if R is None else float(R)
    if Qm.shape != (5, 5) or not np.all(np.isfinite(Qm)) or not np.allclose(Qm, Qm.T):
        raise DesignError(f"`Q` must be a symmetric finite 5x5 matrix, got shape {Qm.shape}")
    if np.linalg.eigvalsh(Qm).min() < -1e-12 * max(1.0, np.abs(Qm).max()):
        raise DesignError("`Q` must be positive semi-definite")
    if not (math.isfinite(Rm) and Rm > 0):
        raise DesignError(f"`R` must be > 0: {R!r}")
    return Qm, Rm


def discretize(
    A: ArrayLike, B: ArrayLike, period: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Zero-order-hold discretization: A_d = e^{A T}, B_d = int_0^T e^{A s} ds B.

    Computed as one matrix exponential of the block matrix [[A, B], [0, 0]] T.
    """
    A = np.asarray(A, dtype=float)
    B = np.asarray(B, dtype=float).reshape(A.shape[0], -1)
    if not (math.isfinite(period) and period > 0):
        raise DesignError(f"`period` must be > 0 (s): {period!r}")
    n, m = B.shape
    M = np.zeros((n + m, n + m))
    M[:n, :n], M[:n, n:] = A, B
    E = expm(M * period)
    return E[:n, :n], E[:n, n:]


def lqr(params: RobotParams, *, Q: ArrayLike | None = None, R: float | None = None) -> LQRDesign:
    """Continuous LQR on the voltage plant: k = -R^-1 B_u^T P.

    P solves A_u^T P + P A_u - P B_u R^-1 B_u^T P + Q = 0
    (:func:`scipy.linalg.solve_continuous_are`).

    Parameters
    ----------
    params
        Robot parameters.
    Q, R
        State and input weights (default: Bryson's rule, :func:`bryson_weights`).

    Returns
    -------
    LQRDesign
        Gains for u = k . x (4.3) with eig(A_u + B_u k) in the open left half-plane.

    Raises
    ------
    DesignError
        For weights that are not allowed, or no stabilising solution.

    Examples
    --------
    >>> d = lqr(RobotParams())
    >>> bool(np.all(d.poles.real < 0))
    True
    """
    Qm, Rm = _weights(params, Q, R)
    A, B = voltage_state_space(params)
    try:
        P = solve_continuous_are(A, B, Qm, np.array([[Rm]]))
    except (np.linalg.LinAlgError, ValueError) as err:
        raise DesignError(f"no stabilising Riccati solution: {err}") from None
    k = -(B.T @ P)[0] / Rm
    poles = np.linalg.eigvals(A + B @ k[None, :])
    return LQRDesign(gains=k, P=P, poles=poles, Q=Qm, R=Rm)


def dlqr(
    params: RobotParams,
    *,
    rate: float,
    Q: ArrayLike | None = None,
    R: float | None = None,
) -> LQRDesign:
    """Sampled LQR: the plant discretized with zero-order hold at T = 1/rate.

    P solves the discrete algebraic Riccati equation for (A_d, B_d, Q T, R T)
    (:func:`scipy.linalg.solve_discrete_are`) and k = -(R_d + B_d^T P B_d)^-1 B_d^T P A_d.

    Parameters
    ----------
    params
        Robot parameters.
    rate
        Control rate, Hz.
    Q, R
        Continuous weights (default Bryson's rule); the discrete ones are Q T, R T.

    Returns
    -------
    LQRDesign
        Gains for u_j = k . x_j, ``poles`` the eigenvalues of A_d + B_d k (|z| < 1).

    Raises
    ------
    DesignError
        For a rate or weights that are not allowed.
    """
    if isinstance(rate, bool) or not (isinstance(rate, int | float) and math.isfinite(rate)):
        raise DesignError(f"`rate` must be > 0 (Hz): {rate!r}")
    if rate <= 0:
        raise DesignError(f"`rate` must be > 0 (Hz): {rate!r}")
    T = 1.0 / float(rate)
    Qm, Rm = _weights(params, Q, R)
    A, B = voltage_state_space(params)
    Ad, Bd = discretize(A, B, T)
    Qd, Rd = Qm * T, Rm * T
    try:
        P = solve_discrete_are(Ad, Bd, Qd, np.array([[Rd]]))
    except (np.linalg.LinAlgError, ValueError) as err:
        raise DesignError(f"no stabilising discrete Riccati solution: {err}") from None
    k = -np.linalg.solve(Rd + Bd.T @ P @ Bd, Bd.T @ P @ Ad)[0]
    poles = np.linalg.eigvals(Ad + Bd @ k[None, :])
    return LQRDesign(gains=k, P=P, poles=poles, Q=Qd, R=Rd, period=T)


def lqr_gains(
    params: RobotParams | None = None,
    *,
    Q: ArrayLike | None = None,
    R: float | None = None,
    rate: float | None = None,
) -> NDArray[np.float64]:
    """Gains k (u = k . x) of :func:`lqr`, or of :func:`dlqr` when ``rate`` is given."""
    p = params or RobotParams()
    return (lqr(p, Q=Q, R=R) if rate is None else dlqr(p, rate=rate, Q=Q, R=R)).gains
