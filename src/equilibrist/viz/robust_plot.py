"""PNG of a robust analysis (:func:`equilibrist.robust.robust_analysis`): success among
the recoverable robots against the uniform tolerance p, one curve per controller, with
the exact intervals and the stated success level."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..fileio import render

__all__ = ["sweep_figure", "sweep_png"]


def sweep_png(result: Any, *, title: str = "") -> bytes:
    """:func:`sweep_figure` as PNG bytes."""
    fig = sweep_figure(result, title=title)
    return render(lambda fh: fig.savefig(fh, format="png"))


def sweep_figure(result: Any, *, title: str = ""):
    """Success (among recoverable runs) against p for each controller.

    ``result`` is a :class:`~equilibrist.robust.analysis.RobustResult` or its
    ``to_json()`` dict (the report reads the JSON).
    """
    from matplotlib.figure import Figure

    data: Mapping[str, Any] = result if isinstance(result, Mapping) else result.to_json()
    rows: Sequence[Mapping[str, Any]] = data["rows"]
    fig = Figure(figsize=(7.0, 4.6), dpi=110)
    ax = fig.add_subplot()
    for r in rows:
        pts = [pt for pt in r.get("sweep") or [] if pt["success_recoverable"] is not None]
        if not pts:
            continue
        p = 100 * np.array([pt["p"] for pt in pts])
        s = np.array([pt["success_recoverable"] for pt in pts])
        lo = np.array([pt["ci_recoverable"][0] for pt in pts])
        hi = np.array([pt["ci_recoverable"][1] for pt in pts])
        # success as a share (0..1), as the legend's level, robust.md and the tables give it
        line = ax.plot(p, s, "o-", lw=1.5, ms=4, label=r["controller"])[0]
        ax.fill_between(p, lo, hi, color=line.get_color(), alpha=0.18, lw=0)
    level = data.get("level")
    if level is not None:
        ax.axhline(level, ls="--", color="#555555", lw=1, label=f"level {level:g}")
    ax.set_xlabel("uniform tolerance p, % (each parameter within +-p of nominal)")
    ax.set_ylabel("success among the recoverable robots (share)")
    ax.set_ylim(-0.02, 1.02)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    mc = data.get("monte_carlo", {})
    ax.set_title(title or f"success against tolerance ({_start_text(mc)})", fontsize=9)
    fig.tight_layout()
    return fig


def _start_text(mc: Mapping[str, Any]) -> str:
    """Where the runs start and for how long, in words."""
    names = ("alpha", "beta", "phi", "alpha'", "beta'", "phi'")
    duration = mc.get("duration")
    tail = "" if duration is None else f", {duration:g} s"
    if mc.get("box") is not None:
        lo, hi = mc["box"]
        box = ", ".join(
            f"{n} {a:g}..{b:g}" for n, a, b in zip(names, lo, hi, strict=True) if a or b
        )
        return f"starts in the box {box or 'at rest'}{tail}"
    start = mc.get("initial") or []
    units = ("rad", "rad", "rad", "rad/s", "rad/s", "rad/s")
    given = ", ".join(
        f"{n}0 = {v:g} {u}" for n, v, u in zip(names, start, units, strict=False) if v
    )
    return f"from rest{' at ' + given if given else ''}{tail}"
