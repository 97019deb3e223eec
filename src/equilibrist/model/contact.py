"""Contact forces at the board-cylinder and cylinder-floor contacts, batch-first.

The paper's model (1.6) assumes rolling without slip at both contacts and that both
contacts hold.  Whether they do follows from Newton's second law for each body, given
the accelerations of (1.6):

* the upper body (board, rod, motor, flywheel; mass M + m, centre of mass C' at the
  height z'_c of (1.4) on the rod) feels gravity and the contact force F_b from the
  cylinder, so F_b = (M + m)(a_C' + g e_z);
* the cylinder (mass m0, centre G = (-R psi, R), psi = alpha - beta) feels -F_b,
  gravity and the floor force F_f, so F_f = F_b + m0 (a_G + g e_z).

F_b is split along the board's normal n = (-sin alpha, cos alpha) and its direction
t = (cos alpha, sin alpha); F_f along e_z (normal) and e_x (friction).  A contact
lifts when its normal force is <= 0 and slips when |T| > mu N.

The torque balance of the cylinder, J0 psi'' = R (T_board + T_floor), is not used to
compute the forces and so serves as an independent check (tests).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..params import RobotParams
from .dynamics import accelerations

__all__ = ["ContactForces", "board_clearance", "contact_forces"]


class ContactForces(NamedTuple):
    """Normal and tangential contact forces, each of the batch shape, N."""

    normal_board: NDArray[np.float64]
    """Normal force of the cylinder on the board, along (-sin alpha, cos alpha)."""
    tangential_board: NDArray[np.float64]
    """Friction of the cylinder on the board, along the board (cos alpha, sin alpha)."""
    normal_floor: NDArray[np.float64]
    """Normal force of the floor on the cylinder (vertical)."""
    tangential_floor: NDArray[np.float64]
    """Friction of the floor on the cylinder, along +x."""


def contact_forces(params: RobotParams, state: ArrayLike, u: ArrayLike) -> ContactForces:
    """Contact forces implied by the motion (1.6) at ``state`` under voltage ``u``.

    Parameters
    ----------
    params
        Robot parameters.
    state
        States ``(alpha, beta, phi, alpha', beta', phi')`` of shape ``(..., 6)``.
    u
        Motor voltage, broadcast against the batch shape (no saturation applied).

    Returns
    -------
    ContactForces
        In static equilibrium (alpha = beta = 0, at rest, u = 0) the board carries
        (M + m) g, the floor (M + m + m0) g, and both frictions vanish.
    """
    p = params
    x = np.asarray(state, dtype=float)
    acc = accelerations(p, x, u)
    al, be, da, db = x[..., 0], x[..., 1], x[..., 3], x[..., 4]
    dda, ddb = acc[..., 0], acc[..., 1]
    sa, ca = np.sin(al), np.cos(al)
    R, zc, mm = p.R, p.z_c, p.M + p.m
    # second time derivative of C' = O' + z'_c (-sin alpha, cos alpha), O' from (1.1)
    ax = (
        (-R * (1 + ca) - R * be * sa - zc * ca) * dda
        + R * (1 + ca) * ddb
        + ((R + zc) * sa - R * be * ca) * da**2
        - 2 * R * sa * da * db
    )
    az = (
        (-(R + zc) * sa + R * be * ca) * dda
        + R * sa * ddb
        + (-(R + zc) * ca - R * be * sa) * da**2
        + 2 * R * ca * da * db
    )
    fx = mm * ax
    fz = mm * (az + p.g)
    return ContactForces(
        normal_board=-sa * fx + ca * fz,
        tangential_board=ca * fx + sa * fz,
        normal_floor=fz + p.m0 * p.g,
        tangential_floor=fx - p.m0 * R * (dda - ddb),
    )


def board_clearance(
    params: RobotParams, alpha: ArrayLike, beta: ArrayLike, *, board_half_length: float
) -> NDArray[np.float64]:
    """Height above the floor of the lower board end, z_o - L |sin alpha| (1.1), m.

    The board is taken as a segment of half-length L centred on O' (the foot of the rod);
    it touches the floor when this is <= 0.
    """
    al, be = np.asarray(alpha, float), np.asarray(beta, float)
    z_o = params.R * (1.0 + np.cos(al) + be * np.sin(al))
    return z_o - board_half_length * np.abs(np.sin(al))
