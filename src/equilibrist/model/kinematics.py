"""Positions of the robot's points from (1.1), batch-first.

Origin O is the floor contact of the cylinder at alpha = beta = 0; x is horizontal and
z vertical.  With the no-slip constraints the cylinder centre is G = (-R psi, R) with
psi = alpha - beta, and the board touches the cylinder at the distance R beta from O'
along the board (this is what (1.1) encodes; the symbolic derivation checks it).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..params import RobotParams

__all__ = ["POINT_NAMES", "points"]

#: Names of the points returned by :func:`points`, in order.
POINT_NAMES: tuple[str, ...] = (
    "O_prime",  # board origin, foot of the rod O'B
    "B",  # flywheel centre
    "C",  # centre of mass of board + rod
    "G",  # cylinder centre
    "P_board",  # contact of board and cylinder
    "P_floor",  # contact of cylinder and floor
)


def points(params: RobotParams, alpha: ArrayLike, beta: ArrayLike) -> dict[str, NDArray]:
    """Absolute coordinates (x, z) of O', B, C (1.1), of G and of both contact points.

    Parameters
    ----------
    params
        Robot parameters (uses R, l, a).
    alpha, beta
        Board angle and rolling angle, broadcastable arrays.

    Returns
    -------
    dict
        ``{name: array of shape (..., 2)}`` for the names in :data:`POINT_NAMES`.
    """
    p = params
    al, be = np.broadcast_arrays(np.asarray(alpha, float), np.asarray(beta, float))
    sa, ca = np.sin(al), np.cos(al)
    x_o = -p.R * (al + sa - be * (1.0 + ca))
    z_o = p.R * (1.0 + ca + be * sa)
    psi = al - be
    x_g = -p.R * psi
    z_g = np.full_like(x_g, p.R)
    out = {
        "O_prime": np.stack([x_o, z_o], axis=-1),
        "B": np.stack([x_o - p.l * sa, z_o + p.l * ca], axis=-1),
        "C": np.stack([x_o - p.a * sa, z_o + p.a * ca], axis=-1),
        "G": np.stack([x_g, z_g], axis=-1),
        "P_board": np.stack([x_g - p.R * sa, z_g + p.R * ca], axis=-1),
        "P_floor": np.stack([x_g, np.zeros_like(x_g)], axis=-1),
    }
    return out
