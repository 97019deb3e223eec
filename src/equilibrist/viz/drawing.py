"""The robot drawn on matplotlib axes, to scale, from the kinematics (1.1).

:class:`RobotArtist` owns one set of artists (floor, cylinder with a rotation mark,
board DE, rod O'B, flywheel with a spoke, labelled centres C and B) and moves them with
:meth:`RobotArtist.update` from a plain state array, so a live run, a replay and the
animation writer all draw through the same code.  matplotlib is imported only when an
artist is made.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..params import RobotParams
from ._common import require
from .geometry import flywheel_display_radius, robot_geometry, view_windows

__all__ = ["COLORS", "RobotArtist", "draw_robot"]

#: Colours of the parts (matplotlib and the HTML player use the same ones).
COLORS: dict[str, str] = {
    "floor": "#4d4d4d",
    "hatch": "#9a9a9a",
    "cylinder": "#d9c7a3",
    "cylinder_edge": "#7a5c2e",
    "mark": "#7a5c2e",
    "board": "#2f4f6f",
    "rod": "#555555",
    "flywheel": "#cfdff0",
    "flywheel_edge": "#1f4e8c",
    "spoke": "#1f4e8c",
    "C": "#c0392b",
    "B": "#1f4e8c",
    "text": "#222222",
}

#: Labelled points and the label offsets in typographic points (scale independent).
_LABELS: dict[str, tuple[str, tuple[float, float]]] = {
    "C": ("C", (7.0, -3.0)),
    "B": ("B", (7.0, 7.0)),
    "O_prime": ("O'", (6.0, 1.0)),
    "G": ("G", (-14.0, -4.0)),
    "D": ("D", (-10.0, -11.0)),
    "E": ("E", (3.0, -11.0)),
}


class RobotArtist:
    """The robot's artists on one matplotlib ``Axes``; :meth:`update` moves them.

    Parameters
    ----------
    ax
        The axes to draw on; its aspect is set to equal so lengths are to scale.
    params
        Robot parameters (R, l, a of (1.1); J_m, m for the default flywheel radius).
    board_half_length
        Half the length of the board DE, m (the paper leaves it open).
    flywheel_radius
        Drawn flywheel radius, m; default the uniform disc of mass m and inertia J_m,
        :func:`~equilibrist.viz.geometry.flywheel_display_radius`.
    labels
        Label the points C, B, O', G, D and E.
    floor_hatch
        Spacing of the hatch marks under the floor, m (they make rolling visible when
        the camera follows the robot); ``None`` for a bare floor line.

    Attributes
    ----------
    floor, board, rod, cylinder_mark, spoke, c_marker, b_marker : Line2D
    cylinder, flywheel : Circle
    hatch : LineCollection or None
    labels : dict of str to Annotation
    artists : list
        Everything above, in drawing order (for blitting).
    """

    def __init__(
        self,
        ax: Any,
        params: RobotParams,
        *,
        board_half_length: float = 0.5,
        flywheel_radius: float | None = None,
        labels: bool = True,
        floor_hatch: float | None = 0.05,
    ) -> None:
        require("matplotlib")
        from matplotlib.lines import Line2D
        from matplotlib.patches import Circle

        self.ax = ax
        self.params = params
        self.board_half_length = float(board_half_length)
        self.flywheel_radius = (
            flywheel_display_radius(params) if flywheel_radius is None else float(flywheel_radius)
        )
        self.floor_hatch = floor_hatch
        ax.set_aspect("equal", adjustable="box")
        c = COLORS
        self.floor = Line2D([-1e3, 1e3], [0.0, 0.0], color=c["floor"], lw=2.0, zorder=1)
        self.hatch = None
        self.cylinder = Circle(
            (0.0, params.R),
            params.R,
            facecolor=c["cylinder"],
            edgecolor=c["cylinder_edge"],
            lw=1.5,
            zorder=2,
        )
        self.cylinder_mark = Line2D([], [], color=c["mark"], lw=1.5, zorder=3)
        self.rod = Line2D([], [], color=c["rod"], lw=3.0, solid_capstyle="butt", zorder=4)
        self.board = Line2D([], [], color=c["board"], lw=5.0, solid_capstyle="butt", zorder=5)
        self.flywheel = Circle(
            (0.0, 0.0),
            self.flywheel_radius,
            facecolor=c["flywheel"],
            edgecolor=c["flywheel_edge"],
            lw=2.0,
            zorder=6,
            alpha=0.95,
        )
        self.spoke = Line2D([], [], color=c["spoke"], lw=2.0, zorder=7)
        self.b_marker = Line2D([], [], ls="", marker="o", ms=5, color=c["B"], zorder=8)
        self.c_marker = Line2D(
            [], [], ls="", marker="o", ms=8, mfc="white", mec=c["C"], mew=2.0, zorder=8
        )
        for artist in (
            self.floor,
            self.cylinder_mark,
            self.rod,
            self.board,
            self.spoke,
            self.b_marker,
            self.c_marker,
        ):
            ax.add_line(artist)
        ax.add_patch(self.cylinder)
        ax.add_patch(self.flywheel)
        self.labels: dict[str, Any] = {}
        if labels:
            for key, (text, offset) in _LABELS.items():
                self.labels[key] = ax.annotate(
                    text,
                    xy=(0.0, 0.0),
                    xytext=offset,
                    textcoords="offset points",
                    fontsize=9,
                    color=c["C"] if key == "C" else c["text"],
                    zorder=9,
                    annotation_clip=False,
                )
        self.geometry: dict[str, NDArray] = {}

    @property
    def artists(self) -> list[Any]:
        """All artists in drawing order."""
        out = [self.floor]
        if self.hatch is not None:
            out.append(self.hatch)
        out += [
            self.cylinder,
            self.cylinder_mark,
            self.rod,
            self.board,
            self.flywheel,
            self.spoke,
            self.b_marker,
            self.c_marker,
        ]
        return out + list(self.labels.values())

    def update(self, state: ArrayLike) -> list[Any]:
        """Move every artist to ``state`` = (alpha, beta, phi, alpha', beta', phi').

        Returns the artists that changed (all but the floor), for blitting.
        """
        x = np.asarray(state, dtype=float)
        if x.shape != (6,):
            from ._common import VizError

            raise VizError(f"`state` must have shape (6,), got {x.shape}")
        g = robot_geometry(
            self.params,
            x,
            board_half_length=self.board_half_length,
            flywheel_radius=self.flywheel_radius,
        )
        self.geometry = g

        def seg(line: Any, p: str, q: str) -> None:
            line.set_data([g[p][0], g[q][0]], [g[p][1], g[q][1]])

        seg(self.board, "D", "E")
        seg(self.rod, "O_prime", "B")
        seg(self.cylinder_mark, "G", "cylinder_mark")
        seg(self.spoke, "B", "spoke")
        self.cylinder.set_center((float(g["G"][0]), float(g["G"][1])))
        self.flywheel.set_center((float(g["B"][0]), float(g["B"][1])))
        self.b_marker.set_data([g["B"][0]], [g["B"][1]])
        self.c_marker.set_data([g["C"][0]], [g["C"][1]])
        for key, ann in self.labels.items():
            ann.xy = (float(g[key][0]), float(g[key][1]))
        return self.artists[1:]

    def set_window(self, window: ArrayLike) -> None:
        """Show ``(x_lo, x_hi, z_lo, z_hi)`` and lay floor hatch marks across it."""
        x_lo, x_hi, z_lo, z_hi = (float(v) for v in np.asarray(window, dtype=float))
        self.ax.set_xlim(x_lo, x_hi)
        self.ax.set_ylim(z_lo, z_hi)
        if self.floor_hatch is None:
            return
        from matplotlib.collections import LineCollection

        step = float(self.floor_hatch)
        depth = 0.6 * step
        xs = np.arange(np.floor(x_lo / step) * step, x_hi + 2 * depth, step)
        segs = np.stack(
            [np.stack([xs, np.zeros_like(xs)], -1), np.stack([xs - depth, -depth + 0 * xs], -1)],
            axis=1,
        )
        if self.hatch is None:
            self.hatch = LineCollection(segs, colors=COLORS["hatch"], lw=1.0, zorder=1)
            self.ax.add_collection(self.hatch, autolim=False)
        else:
            self.hatch.set_segments(segs)


def draw_robot(
    ax: Any,
    params: RobotParams,
    state: ArrayLike,
    *,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    labels: bool = True,
    floor_hatch: float | None = 0.05,
    window: ArrayLike | None = None,
) -> RobotArtist:
    """Draw the robot at one state, to scale and with equal aspect, from (1.1).

    Parameters
    ----------
    ax
        matplotlib ``Axes``.
    params
        Robot parameters.
    state
        ``(alpha, beta, phi, alpha', beta', phi')``, shape ``(6,)``; only the angles are
        drawn: the cylinder centre G and its mark at pi/2 + psi (psi = alpha - beta),
        the board DE centred at O' along the angle alpha, the rod O'B perpendicular to
        it, the flywheel at B with a spoke at pi/2 + alpha + phi, and C on the rod at
        distance a from the board.
    board_half_length, flywheel_radius, labels, floor_hatch
        See :class:`RobotArtist`.
    window
        ``(x_lo, x_hi, z_lo, z_hi)`` to show; default a window around this state from
        :func:`~equilibrist.viz.geometry.view_windows`.

    Returns
    -------
    RobotArtist
        Call its ``update(state)`` to move the drawing.

    Examples
    --------
    >>> import matplotlib
    >>> matplotlib.use("Agg")
    >>> from matplotlib.figure import Figure
    >>> from equilibrist import RobotParams
    >>> from equilibrist.viz import draw_robot
    >>> ax = Figure().add_subplot()
    >>> robot = draw_robot(ax, RobotParams(), [0.1, 0.0, 0.0, 0.0, 0.0, 0.0])
    >>> robot.rod.get_xydata().shape
    (2, 2)
    """
    robot = RobotArtist(
        ax,
        params,
        board_half_length=board_half_length,
        flywheel_radius=flywheel_radius,
        labels=labels,
        floor_hatch=floor_hatch,
    )
    robot.update(state)
    if window is None:
        window = view_windows(
            params,
            {k: v[None] for k, v in robot.geometry.items()},
            board_half_length=board_half_length,
            flywheel_radius=robot.flywheel_radius,
            follow=False,
        )[0]
    robot.set_window(window)
    return robot
