"""PNG of a robust analysis (:func:`equilibrist.robust.robust_analysis`): success among
the recoverable robots against the uniform tolerance p, one curve per controller, with
the exact intervals and the stated success level."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..fileio import render

__all__ = ["sweep_png"]


def sweep_png(result: Any, *, title: str = "") -> bytes:
    """PNG of success (among recoverable runs) against p for each controller.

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
        line = ax.plot(p, 100 * s, "o-", lw=1.5, ms=4, label=r["controller"])[0]
        ax.fill_between(p, 100 * lo, 100 * hi, color=line.get_color(), alpha=0.18, lw=0)
    level = data.get("level")
    if level is not None:
        ax.axhline(100 * level, ls="--", color="#555555", lw=1, label=f"level {level:g}")
    ax.set_xlabel("uniform tolerance p, % (each parameter within +-p of nominal)")
    ax.set_ylabel("converged, % of the recoverable robots")
    ax.set_ylim(-2, 102)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8, loc="lower left")
    mc = data.get("monte_carlo", {})
    start = mc.get("initial")
    ax.set_title(
        title or f"success against tolerance (start {start}, {mc.get('duration')} s)", fontsize=9
    )
    fig.tight_layout()
    return render(lambda fh: fig.savefig(fh, format="png"))
