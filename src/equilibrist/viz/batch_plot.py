"""PNG plot of one trajectory of a :class:`~equilibrist.sim.Batch`: alpha, beta, phi', u
and the contact margins against time.

matplotlib is imported lazily with the Agg backend, so the simulator never needs it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from ..fileio import atomic_write_bytes, render
from ..sim.io import trajectory_table
from ..sim.results import Batch

__all__ = ["batch_png", "plot_run", "require_matplotlib"]


def require_matplotlib() -> None:
    """Raise ImportError with an install hint unless matplotlib can be imported."""
    try:
        import matplotlib.backends.backend_agg  # noqa: F401
    except ImportError as err:  # pragma: no cover - depends on the environment
        raise ImportError(
            "plotting needs matplotlib: pip install 'equilibrist[plot]' (or matplotlib)"
        ) from err


def batch_png(batch: Batch, *, index: int = 0) -> bytes:
    """A five-panel PNG of recorded trajectory ``index``.

    Raises
    ------
    ImportError
        If matplotlib is not installed (with an install hint).
    """
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = trajectory_table(batch, index)
    t = cols["t"]
    fig = Figure(figsize=(8, 10), layout="constrained")
    FigureCanvasAgg(fig)  # the Agg canvas, without touching pyplot's global backend
    axes = fig.subplots(5, 1, sharex=True)
    axes[0].plot(t, cols["alpha"])
    axes[0].set_ylabel("alpha, rad")
    axes[1].plot(t, cols["beta"])
    axes[1].set_ylabel("beta, rad")
    axes[2].plot(t, cols["phi_dot"])
    axes[2].set_ylabel("phi', rad/s")
    axes[3].plot(t, cols["u"])
    axes[3].set_ylabel("u, V")
    for name in ("friction_margin_board", "friction_margin_floor"):
        y = cols[name]
        if np.all(np.isfinite(y)):
            axes[4].plot(t, y, label=name.replace("_", " ") + ", N")
    axes[4].plot(t, cols["normal_board"], label="normal board, N")
    axes[4].axhline(0.0, color="k", lw=0.5)
    axes[4].set_ylabel("contact, N")
    axes[4].legend(fontsize="small")
    axes[4].set_xlabel("t, s")
    axes[0].set_title(f"trajectory {index}: {cols['outcome'][0] if t.size else '-'}")
    return render(lambda fh: fig.savefig(fh, format="png", dpi=100))


def plot_run(batch: Batch, path: str | os.PathLike[str], *, index: int = 0) -> Path:
    """Write :func:`batch_png` to ``path`` (atomically; the folder must exist)."""
    return atomic_write_bytes(Path(path), batch_png(batch, index=index))
