"""Exact null-controllable region of the linear plant with the motor, |u| <= u0.

The voltage plant ``x' = A_u x + B_u u`` of (3.1) + (4.2), x = (alpha, beta, alpha',
beta', phi'), has exactly one eigenvalue with positive real part, lam > 0 (for the
section 7 robot lam = 3.380 s^-1; the others are -19.3, -3.37 and -0.0013 +- 2.69i).
With w the left eigenvector of lam normalised so that ``w . B_u = 1``, the unstable mode
z = w . x obeys z' = lam z + u exactly.  For such a plant (controllable, one real
unstable eigenvalue) the set of states that *some* admissible input brings to the
origin is the open slab

    |w . x| < u0 / lam

(Hu & Lin, *Control Systems with Actuator Saturation*, 2001, ch. 2: the null
controllable region is the product of the whole stable subspace with the null
controllable interval of the anti-stable part).  Outside it z' has the sign of z for
every |u| <= u0, so z runs away; inside, u = -u0 sign(z) drives z to zero in finite time
while the stable modes stay bounded.

Why it differs from the paper's (5.18): section 5 eliminates phi and treats the torque
bound (5.4) at phi' = 0 as fixed.  The real drive loses torque as the flywheel spins up,
Q = c1 u - c2 phi', and its speed saturates at |c1| u0 / c2 (12.6 rad/s for the section 7
robot).  The flywheel can therefore absorb only a bounded angular momentum, and the
region is much thinner: |alpha0| < 0.0324 rad instead of 0.215 rad at rest.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = ["largest_along", "null_controllable_value", "unstable_voltage_mode"]


def unstable_voltage_mode(params: RobotParams) -> tuple[float, NDArray[np.float64]]:
    """(lam, w): the unstable eigenvalue of A_u and its left eigenvector with w . B_u = 1.

    Raises
    ------
    ValueError
        If the plant does not have exactly one eigenvalue with positive real part, or
        it is not real (then the slab description does not apply).
    """
    A, B = voltage_state_space(params)
    vals, vecs = np.linalg.eig(A.T)
    unstable = np.flatnonzero(vals.real > 1e-12 * np.abs(vals).max())
    if unstable.size != 1 or abs(vals[unstable[0]].imag) > 0:
        raise ValueError(
            f"the plant has unstable eigenvalues {vals[unstable].tolist()}; the slab "
            "formula needs exactly one real unstable eigenvalue"
        )
    i = int(unstable[0])
    w = vecs[:, i].real
    return float(vals[i].real), w / float(w @ B[:, 0])


def null_controllable_value(params: RobotParams, x: ArrayLike) -> NDArray[np.float64]:
    """lam (w . x) / u0 for reduced states ``x`` (..., 5): null controllable iff |value| < 1."""
    lam, w = unstable_voltage_mode(params)
    return lam * (np.asarray(x, dtype=float) @ w) / params.u0


def largest_along(params: RobotParams, direction: ArrayLike) -> float:
    """Largest s with s * direction null controllable (the slab is symmetric).

    ``direction`` is a reduced state (alpha, beta, alpha', beta', phi'); e.g.
    ``(1, 0, 0, 0, 0)`` gives the largest recoverable |alpha0| from rest.
    Returns ``inf`` when the direction lies in the stable subspace.
    """
    lam, w = unstable_voltage_mode(params)
    proj = abs(float(np.asarray(direction, dtype=float) @ w))
    return float("inf") if proj == 0.0 else params.u0 / (lam * proj)
