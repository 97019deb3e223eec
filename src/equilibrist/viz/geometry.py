"""What the pictures show, as plain arrays: the robot's drawn points and the camera window.

Everything here is computed from :func:`equilibrist.model.kinematics.points`, i.e. from
the coordinates (1.1) and the no-slip relations of section 1, so the matplotlib drawing,
the animations and the HTML player share one definition of where each part is.  No
plotting library is imported.

Conventions (sect. 1): x is horizontal, z vertical, angles counter-clockwise.  The board
DE lies along the robot axis O'x' = (cos alpha, sin alpha) and the rod O'B along
O'z' = (-sin alpha, cos alpha).  The cylinder turns by psi = alpha - beta, so a mark on
its rim that points up (to the board contact) at alpha = beta = 0 points at the angle
pi/2 + psi.  The flywheel turns by phi relative to the rod, so its absolute rotation is
alpha + phi and a spoke that lies along O'z' at phi = 0 points at pi/2 + alpha + phi.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model.kinematics import points
from ..params import RobotParams
from ._common import VizError

__all__ = [
    "EXAGGERATED_TILT",
    "EXAGGERATION_STEPS",
    "GEOMETRY_POINTS",
    "choose_exaggeration",
    "exaggerate",
    "flywheel_display_radius",
    "robot_geometry",
    "view_windows",
]

#: Points returned by :func:`robot_geometry`, in order.
GEOMETRY_POINTS: tuple[str, ...] = (
    "O_prime",
    "B",
    "C",
    "G",
    "P_board",
    "P_floor",
    "D",
    "E",
    "cylinder_mark",
    "spoke",
)


#: Factors :func:`choose_exaggeration` picks from (round numbers a reader can take in).
EXAGGERATION_STEPS: tuple[float, ...] = (1.0, 2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 200.0, 500.0)
#: Largest drawn tilt |alpha| the automatic factor aims for, rad (about 11 degrees).
EXAGGERATED_TILT = 0.2


def exaggerate(states: ArrayLike, factor: float) -> NDArray[np.float64]:
    """States with alpha, beta and their rates multiplied by ``factor`` (for drawing only).

    A tilt of a few milliradians is invisible at the robot's scale; drawn ``factor``
    times larger it shows how the board and the cylinder move.  The flywheel angle phi
    is left alone (it turns by radians anyway).  The result is a picture, not a state of
    the robot: the picture must say the factor (the animations and the player do).

    Raises
    ------
    VizError
        For a factor that is not a finite number >= 1.
    """
    f = float(factor)
    if not (math.isfinite(f) and f >= 1.0):
        raise VizError(f"`exaggerate` must be a finite number >= 1: {factor!r}")
    x = np.array(states, dtype=float)
    if x.shape[-1:] != (6,):
        raise VizError(f"`states` must have last axis of length 6, got shape {x.shape}")
    if f != 1.0:
        x[..., [0, 1, 3, 4]] *= f
    return x


def choose_exaggeration(
    params: RobotParams,
    states: ArrayLike,
    *,
    board_half_length: float = 0.5,
    target: float = EXAGGERATED_TILT,
) -> float:
    """The largest factor of :data:`EXAGGERATION_STEPS` that keeps the picture physical.

    The factor ``f`` is accepted when the drawn tilt ``f max|alpha|`` stays within
    ``target`` and the drawn robot stays possible: the board touches the cylinder
    inside its middle 80 % and neither board end goes below the floor.  A recording
    that already shows a large motion (a fall) gets 1.
    """
    x = np.asarray(states, dtype=float).reshape(-1, 6)
    best = 1.0
    peak = float(np.max(np.abs(x[:, 0]))) if x.size else 0.0
    for f in EXAGGERATION_STEPS[1:]:
        if f * peak > target:
            break
        geom = robot_geometry(params, exaggerate(x, f), board_half_length=board_half_length)
        along = np.linalg.norm(geom["P_board"] - geom["O_prime"], axis=-1)
        low = min(float(np.min(geom["D"][:, 1])), float(np.min(geom["E"][:, 1])))
        if float(np.max(along)) > 0.8 * board_half_length or low <= 0.0:
            break
        best = f
    return best


def flywheel_display_radius(params: RobotParams) -> float:
    """Radius of a uniform disc with the flywheel's mass and inertia, sqrt(2 J_m / m), m.

    The paper gives the flywheel only as mass m and central inertia J_m (sect. 1); a
    uniform disc (J_m = m r^2 / 2) is the natural picture of it.  For the section 7
    robot this is 0.141 m.
    """
    return math.sqrt(2.0 * params.J_m / params.m)


def _check_options(board_half_length: float, flywheel_radius: float | None) -> None:
    if not (np.isfinite(board_half_length) and board_half_length > 0.0):
        raise VizError(f"`board_half_length` must be > 0 (m): {board_half_length!r}")
    if flywheel_radius is not None and not (np.isfinite(flywheel_radius) and flywheel_radius > 0.0):
        raise VizError(f"`flywheel_radius` must be > 0 (m) or None: {flywheel_radius!r}")


def robot_geometry(
    params: RobotParams,
    states: ArrayLike,
    *,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
) -> dict[str, NDArray[np.float64]]:
    """Coordinates of every drawn point for states of shape ``(..., 6)``, from (1.1).

    Parameters
    ----------
    params
        Robot parameters (R, l, a are used; J_m and m for the default flywheel radius).
    states
        States ``(alpha, beta, phi, alpha', beta', phi')`` of (1.6), shape ``(..., 6)``
        (a single state of shape ``(6,)`` is a batch of none).
    board_half_length
        Half the length of the board DE, m.  The paper leaves the board's length open
        (only its mass and inertia enter (1.4)); the drawing centres it at O'.
    flywheel_radius
        Drawn flywheel radius, m; default :func:`flywheel_display_radius`.

    Returns
    -------
    dict
        ``{name: array of shape (..., 2)}`` for :data:`GEOMETRY_POINTS` - the points of
        :func:`~equilibrist.model.kinematics.points` (O', B, C of (1.1), G and both
        contacts), the board ends D and E, the rim point ``cylinder_mark`` at angle
        pi/2 + psi from G and the rim point ``spoke`` at angle pi/2 + alpha + phi from
        B - and the angles ``psi`` and ``flywheel_angle`` = alpha + phi, shape ``(...)``.
    """
    _check_options(board_half_length, flywheel_radius)
    x = np.asarray(states, dtype=float)
    if x.shape[-1:] != (6,):
        raise VizError(f"`states` must have last axis of length 6, got shape {x.shape}")
    r_fly = flywheel_display_radius(params) if flywheel_radius is None else flywheel_radius
    alpha, beta, phi = x[..., 0], x[..., 1], x[..., 2]
    out = dict(points(params, alpha, beta))
    along = np.stack([np.cos(alpha), np.sin(alpha)], axis=-1)  # O'x', towards E
    o = out["O_prime"]
    out["D"] = o - board_half_length * along
    out["E"] = o + board_half_length * along
    psi = alpha - beta
    mark = 0.5 * np.pi + psi
    out["cylinder_mark"] = out["G"] + params.R * np.stack([np.cos(mark), np.sin(mark)], axis=-1)
    wheel = alpha + phi
    spoke = 0.5 * np.pi + wheel
    out["spoke"] = out["B"] + r_fly * np.stack([np.cos(spoke), np.sin(spoke)], axis=-1)
    out["psi"] = psi
    out["flywheel_angle"] = wheel
    return out


def view_windows(
    params: RobotParams,
    geometry: dict[str, NDArray],
    *,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
    margin: float = 0.12,
    aspect: float | None = None,
) -> NDArray[np.float64]:
    """Camera window ``(x_lo, x_hi, z_lo, z_hi)`` for each frame of a geometry batch.

    Parameters
    ----------
    params, board_half_length, flywheel_radius
        As for :func:`robot_geometry` (they size the robot).
    geometry
        Output of :func:`robot_geometry` for states of shape ``(n, 6)``.
    follow
        ``False``: one fixed window holding every drawn part over the whole trajectory,
        so motion is seen as it is.  ``True``: a window of the upright robot's size
        that moves with the centre of mass C of board and rod.  ``None`` (default):
        fixed unless that window would be more than three robot sizes wide or tall,
        which happens only once the board has left the cylinder - (1.1) holds no floor
        or board-end contact, so a diverged run carries on through both.
    margin
        Padding, as a fraction of the robot's height, on every side.
    aspect
        Width/height ratio to widen the window to (e.g. the canvas's); ``None`` keeps
        the tight box.

    Returns
    -------
    ndarray
        Shape ``(n, 4)``.
    """
    _check_options(board_half_length, flywheel_radius)
    r_fly = flywheel_display_radius(params) if flywheel_radius is None else flywheel_radius
    pts = {
        k: np.asarray(v, dtype=float).reshape(-1, 2)
        for k, v in geometry.items()
        if k in GEOMETRY_POINTS
    }
    n = pts["G"].shape[0]
    p = params
    below_c = p.a + 2.0 * p.R  # C down to the floor, upright
    above_c = max(p.l + r_fly, board_half_length) - p.a  # C up to the top of the wheel
    half_width = max(board_half_length, r_fly, p.R)
    height = below_c + above_c
    pad = margin * height
    # every drawn point with the radius of the circle around it
    stacks = [(pts[k], 0.0) for k in ("D", "E", "O_prime", "C", "P_board", "P_floor")]
    stacks += [(pts["G"], p.R), (pts["B"], r_fly)]
    fixed = np.array(
        [
            min(float(np.min(q[:, 0])) - r for q, r in stacks),
            max(float(np.max(q[:, 0])) + r for q, r in stacks),
            min(0.0, *(float(np.min(q[:, 1])) - r for q, r in stacks)),
            max(float(np.max(q[:, 1])) + r for q, r in stacks),
        ]
    )
    if follow is None:
        follow = bool(
            fixed[1] - fixed[0] > 3.0 * 2.0 * half_width or fixed[3] - fixed[2] > 3.0 * height
        )
    if follow:
        c = pts["C"]
        win = np.stack(
            [c[:, 0] - half_width, c[:, 0] + half_width, c[:, 1] - below_c, c[:, 1] + above_c],
            axis=-1,
        )
    else:
        win = np.tile(fixed, (n, 1))
    win = win + np.array([-pad, pad, -pad, pad])
    if aspect is not None:
        if not (np.isfinite(aspect) and aspect > 0.0):
            raise VizError(f"`aspect` must be > 0 or None: {aspect!r}")
        w = win[:, 1] - win[:, 0]
        h = win[:, 3] - win[:, 2]
        grow_w = np.maximum(aspect * h - w, 0.0) / 2.0
        grow_h = np.maximum(w / aspect - h, 0.0) / 2.0
        win = win + np.stack([-grow_w, grow_w, -grow_h, grow_h], axis=-1)
    return win
