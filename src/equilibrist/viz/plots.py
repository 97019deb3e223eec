"""Time histories of a trajectory: alpha, beta, phi' and the voltage u with its limits.

The figure is built on matplotlib's object API with an Agg canvas (no pyplot state, no
display) and written as PNG, atomically.  Angles are shown in degrees by default; the
paper's limits +-u0 of (4.5) are drawn on the voltage panel.
"""

from __future__ import annotations

import io
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any, Literal

import numpy as np
from numpy.typing import ArrayLike

from ..fileio import atomic_write_bytes
from ..params import RobotParams
from ._common import VizError, check_trajectory, require

__all__ = ["trajectory_figure", "trajectory_png", "write_trajectory_plot"]


def trajectory_figure(
    params: RobotParams,
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    *,
    extra: Mapping[str, ArrayLike] | None = None,
    title: str | None = None,
    angle_unit: Literal["deg", "rad"] = "deg",
    width: float = 8.0,
    panel_height: float = 1.8,
    reference: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    phases: Mapping[str, tuple[float, float]] | None = None,
) -> Any:
    """A matplotlib ``Figure`` with one panel per signal against time.

    Parameters
    ----------
    params
        Robot parameters (``u0`` gives the saturation lines of (4.5)).
    t, states, u
        Times (n,), states (n, 6) of (1.6) and voltages (n,).
    extra
        Further panels, ``{label: array (n,)}``, drawn below in the given order.
    title
        Figure title.
    angle_unit
        ``"deg"`` or ``"rad"`` for alpha and beta.
    width, panel_height
        Figure size in inches.
    reference
        A reference trajectory ``(t, states, u_ff)`` (a manoeuvre's), drawn dashed on
        the alpha, beta, phi' and voltage panels (its feed-forward voltage).
    phases
        Named time spans ``{name: (t0, t1)}`` (a manoeuvre's phases), shaded and
        named on every panel.

    Returns
    -------
    matplotlib.figure.Figure
        With an Agg canvas attached (``fig.savefig`` works without pyplot).
    """
    tt, xs, uu, cols = check_trajectory(t, states, u, extra=extra)
    if angle_unit not in ("deg", "rad"):
        raise VizError(f"`angle_unit` must be 'deg' or 'rad': {angle_unit!r}")
    require("matplotlib")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    scale = 180.0 / np.pi if angle_unit == "deg" else 1.0
    unit = "deg" if angle_unit == "deg" else "rad"
    panels: list[tuple[str, np.ndarray, str]] = [
        (rf"$\alpha$, {unit}", xs[:, 0] * scale, "#2f4f6f"),
        (rf"$\beta$, {unit}", xs[:, 1] * scale, "#7a5c2e"),
        (r"$\dot\varphi$, rad/s", xs[:, 5], "#1f4e8c"),
        (r"$u$, V", uu, "#2b7bba"),
    ]
    panels += [(name, col, "#555555") for name, col in cols.items()]
    voltage_panel = 3
    fig = Figure(figsize=(width, panel_height * len(panels) + 0.6), dpi=110, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0]
    ref_curves: list[np.ndarray | None] = [None] * len(panels)
    if reference is not None:
        rt, rx, ru = (np.asarray(a, dtype=float) for a in reference)
        ref_curves[:4] = [rx[:, 0] * scale, rx[:, 1] * scale, rx[:, 5], ru]
    shades = ("#f2e6c9", "#dde8f3", "#e4f0dc", "#efdfe9")
    for i, (ax, (label, y, color)) in enumerate(zip(axes, panels, strict=True)):
        for k, (name, (a, b)) in enumerate((phases or {}).items()):
            ax.axvspan(a, b, color=shades[k % len(shades)], lw=0, zorder=0)
            if i == 0:
                ax.text(0.5 * (a + b), 1.02, name, transform=ax.get_xaxis_transform(),
                        ha="center", va="bottom", fontsize=8, color="#555555")  # fmt: skip
        if phases and i == 0:
            end = max(b for _, b in phases.values())
            if end < tt[-1]:
                ax.text(0.5 * (end + tt[-1]), 1.02, "then the feedback alone",
                        transform=ax.get_xaxis_transform(), ha="center", va="bottom",
                        fontsize=8, color="#555555")  # fmt: skip
        ax.plot(tt, y, color=color, lw=1.4, label="closed loop")
        if ref_curves[i] is not None:  # on top, so that where they agree both show
            ax.plot(rt, ref_curves[i], color="#d95f02", lw=1.3, ls=(0, (3, 2)),
                    label="reference" if i != voltage_panel else "feed-forward")  # fmt: skip
            ax.legend(fontsize=7, loc="upper right", framealpha=0.85)
        ax.set_ylabel(label)
        ax.grid(True, lw=0.4, alpha=0.6)
        if i == voltage_panel:
            for s in (-1.0, 1.0):
                ax.axhline(s * params.u0, color="#d62728", ls="--", lw=1.0)
            ax.text(
                1.0,
                1.0,
                f"|u| <= u0 = {params.u0:g} V",
                transform=ax.transAxes,
                ha="right",
                va="bottom",
                fontsize=8,
                color="#d62728",
            )
            ax.set_ylim(-1.15 * params.u0, 1.15 * params.u0)
    axes[-1].set_xlabel("t, s")
    axes[-1].set_xlim(tt[0], tt[-1])
    if title:
        fig.suptitle(title)
    return fig


def trajectory_png(
    params: RobotParams,
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    *,
    extra: Mapping[str, ArrayLike] | None = None,
    title: str | None = None,
    angle_unit: Literal["deg", "rad"] = "deg",
    dpi: float = 110.0,
    reference: tuple[ArrayLike, ArrayLike, ArrayLike] | None = None,
    phases: Mapping[str, tuple[float, float]] | None = None,
) -> bytes:
    """The :func:`trajectory_figure` as PNG bytes (for embedding in a report)."""
    fig = trajectory_figure(
        params,
        t,
        states,
        u,
        extra=extra,
        title=title,
        angle_unit=angle_unit,
        reference=reference,
        phases=phases,
    )
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi)
    return buf.getvalue()


def write_trajectory_plot(
    path: str | os.PathLike[str],
    params: RobotParams,
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    *,
    extra: Mapping[str, ArrayLike] | None = None,
    title: str | None = None,
    angle_unit: Literal["deg", "rad"] = "deg",
    dpi: float = 110.0,
) -> Path:
    """Write the :func:`trajectory_figure` as a PNG file, atomically; returns ``path``."""
    target = Path(path)
    if target.suffix.lower() != ".png":
        raise VizError(f"`path` must end in .png: {str(target)!r}")
    data = trajectory_png(
        params, t, states, u, extra=extra, title=title, angle_unit=angle_unit, dpi=dpi
    )
    return atomic_write_bytes(target, data)
