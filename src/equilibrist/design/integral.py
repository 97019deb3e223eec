"""Integral action on the flywheel speed: the flywheel back to rest under sensor biases.

Erratum E4 (docs/errata.md): under constant measurement errors the linear law (4.3)
balances the robot with the flywheel spinning at

    phi'_ss = c1 du / (c2 - c1 k5),      du = k . bias                       (E4)

(:func:`~equilibrist.analysis.camera.bias_flywheel_speed`); for the paper's slow gains
1 mrad of alpha bias asks for 93 V.  The Conclusion of the paper (item 3) suggests using
that speed to measure the errors.  Integral action does exactly that: with

    u = k . x_m + k_I I,        I' = phi'_m                                     (I1)

(x_m the measured reduced state, phi'_m the measured flywheel speed), an equilibrium of
the closed loop needs I' = 0, i.e. phi'_m = 0, whatever the camera biases are: the
integral I settles where k_I I = -du and cancels the voltage the biases would ask for,
and the flywheel comes to rest (with an unbiased encoder; an encoder bias dbar_phi
leaves phi' = -dbar_phi / (1 + dpbar_phi)).  The robot itself then rests at
alpha = beta = 0 exactly: with Q = c1 u - c2 phi' = 0 the only static solution of
(1.6) is the upright one.  I is the flywheel angle phi itself (measured as the sum of
the encoder's speeds), so this is feedback on phi - phi(0).

Choice of k_I.  With the five-state loop closed, an extra voltage v drives the flywheel
to phi' = G0 v with the dc gain G0 = c1 / (c2 - c1 k5) of (E4).  For a slow integral
the loop I' = phi' = G0 (k_I I + ...) has the eigenvalue ~ k_I G0, so

    k_I = -sigma_I (c2 - c1 k5) / c1                                           (I2)

puts the integral mode near -sigma_I.  (I2) is a time-scale-separation estimate; the
exact eigenvalues of the six-state loop (:func:`integral_closed_loop`) are checked in
the tests, and the design refuses a loop that is not stable.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import DesignError
from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = ["DEFAULT_INTEGRAL_RATE", "flywheel_integral_gain", "integral_closed_loop"]

#: Default sigma_I of (I2), 1/s: slow against the balancing loop, so that the integral
#: barely changes how the robot recovers, and fast enough to bring the flywheel below
#: 0.1 rad/s within 30 s.  Measured with the sampled ``robust`` gains on 600 robots at
#: +-10 % with the camera's errors at 100 Hz and one frame of delay
#: (docs/robustness.md): 0.1 leaves 91 % still settling at 40 s; 0.2, 0.3, 0.4 and
#: 0.6 all converge every run with the flywheel below 0.1 rad/s after 30 s.
DEFAULT_INTEGRAL_RATE: float = 0.2


def integral_closed_loop(
    params: RobotParams, gains: ArrayLike, integral_gain: float
) -> NDArray[np.float64]:
    """The 6x6 matrix of the linear loop (I1) on (alpha, beta, alpha', beta', phi', I)."""
    A, B = voltage_state_space(params)
    k = np.asarray(gains, dtype=float)
    M = np.zeros((6, 6))
    M[:5, :5] = A + B @ k[None, :]
    M[:5, 5] = B[:, 0] * float(integral_gain)
    M[5, 4] = 1.0
    return M


def flywheel_integral_gain(
    params: RobotParams, gains: ArrayLike, *, rate: float = DEFAULT_INTEGRAL_RATE
) -> float:
    """k_I of (I2) for the law ``gains``, checked on the exact six-state loop.

    Parameters
    ----------
    params
        Robot parameters (c1, c2 and the plant).
    gains
        k1..k5 of the balancing law (4.3).
    rate
        sigma_I > 0, 1/s: the integral mode is placed near -sigma_I.

    Raises
    ------
    DesignError
        If ``rate`` is not positive, c2 - c1 k5 = 0 (no dc gain to the flywheel) or the
        six-state loop is not stable.

    Examples
    --------
    >>> from equilibrist.design.lqr import lqr_gains
    >>> k = lqr_gains()
    >>> kI = flywheel_integral_gain(RobotParams(), k)
    >>> ev = np.linalg.eigvals(integral_closed_loop(RobotParams(), k, kI))
    >>> bool(ev.real.max() < 0)
    True
    """
    if not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
        raise DesignError(f"`rate` must be > 0 (1/s): {rate!r}")
    k = np.asarray(gains, dtype=float)
    denom = params.c2 - params.c1 * float(k[4])
    if denom == 0.0:
        raise DesignError("c2 - c1 k5 = 0: the flywheel has no dc gain to integrate")
    kI = -float(rate) * denom / params.c1
    worst = float(np.linalg.eigvals(integral_closed_loop(params, k, kI)).real.max())
    if not worst < 0:
        raise DesignError(
            f"integral action at sigma_I = {rate!r} 1/s leaves the loop unstable "
            f"(largest real part {worst:.3g} 1/s)"
        )
    return kI
