"""Equation-error fit: (1.6) + (4.1) in linear-in-parameters form on filtered signals.

With the state-variable-filter estimates of the angles, rates and accelerations
(:func:`~.regressor.filtered`) every sample gives three equations
``Phi_j @ theta(p) = 0`` (:func:`~.regressor.regressor`).  theta is linear in the
inertias and the drive constants (the usual unknowns) and polynomial in masses and
lengths; :func:`fit_equation_error` minimizes the weighted equation error

    sum_j sum_r (Phi_jr @ theta(p) / s_r)^2

over the unknown parameters (:func:`scipy.optimize.least_squares`).  Each equation is
first divided by its own inertia at the upright pose, a_alphaalpha = 4 b + d,
a_betabeta = 4 c + e and a_phiphi (2.2), (1.4): the residual becomes an acceleration
error (rad/s^2), and the fit is no longer free to shrink every unknown coefficient of a
row towards zero (the equations are homogeneous in theta, so Phi @ theta alone is
smallest at theta = 0 when a row has no known coefficient, as the flywheel row has when
J_m, J_u, c1 and c2 are all unknown).  Then each row r is weighted by its residual
spread s_r (from the prior, then once more from the first solution).  This is
fast and needs no simulation, but it is biased: the accelerations are differentiated
noise and smoothed signal (errors in the regressors, correlated with the voltage of a
closed loop), and its residuals are coloured by the filter, so its standard errors
are optimistic.  It is the start of the output-error fit and the comparison for it.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import least_squares

from ..params import RobotParams
from .regressor import Filtered, theta
from .structure import unchecked, with_values

__all__ = ["EquationErrorFit", "fit_equation_error"]


@dataclass(frozen=True)
class EquationErrorFit:
    """Result of :func:`fit_equation_error`.

    Attributes
    ----------
    values
        Estimates of the unknowns (order of ``free``).
    covariance
        The least-squares covariance s^2 (J^T J)^-1 as if the equation errors were
        white (they are not: an optimistic figure, reported for comparison).
    row_rms
        RMS acceleration error of the alpha, beta and phi rows at the estimate (rad/s^2).
    physical
        Whether the estimate is a valid robot (positive inertias, ...).
    """

    values: NDArray[np.float64]
    covariance: NDArray[np.float64]
    row_rms: NDArray[np.float64]
    physical: bool


def fit_equation_error(
    signals: Filtered, prior: RobotParams, free: tuple[str, ...]
) -> EquationErrorFit:
    """Least-squares fit of the unknowns ``free`` to the equation error (see module).

    The filter's start-up (``signals.settle`` samples) is left out.
    """
    Phi = signals.regressor()[signals.settle :]  # (n, 3, 10)
    x0 = np.array([getattr(prior, n) for n in free])
    scale = np.where(x0 != 0, np.abs(x0), 1.0)

    def accel_error(delta):
        # unchecked: a trial step may leave the physical range; theta is a polynomial
        q = unchecked(prior, free, x0 + scale * delta)
        inertia = np.array([4.0 * q.b + q.d, 4.0 * q.c + q.e, q.a_phiphi])
        return (Phi @ theta(q)) / inertia

    def residual(delta, w):
        return (accel_error(delta) / w).ravel()

    delta = np.zeros(len(free))
    w = np.sqrt(np.mean(accel_error(delta) ** 2, axis=0)) + 1e-300
    for _ in range(2):  # weights from the residuals at the prior, then at the estimate
        res = least_squares(residual, delta, args=(w,), method="lm")
        delta = res.x
        w = np.sqrt(np.mean(accel_error(delta) ** 2, axis=0)) + 1e-300
    res = least_squares(residual, delta, args=(w,), method="lm")
    J = res.jac
    m, n = J.shape
    s2 = float(res.fun @ res.fun / max(m - n, 1))
    try:
        cov = np.linalg.inv(J.T @ J) * s2 * np.outer(scale, scale)
    except np.linalg.LinAlgError:
        cov = np.full((n, n), np.inf)
    values = x0 + scale * res.x
    try:
        with_values(prior, free, values)
        physical = True
    except ValueError:
        physical = False
    return EquationErrorFit(
        values=values,
        covariance=cov,
        row_rms=np.sqrt(np.mean(accel_error(res.x) ** 2, axis=0)),
        physical=physical,
    )
