"""PNG plots of identification: a fit (measured against simulated) and an experiment.

matplotlib is imported lazily with the Agg backend, as for the other plots.
"""

from __future__ import annotations

import numpy as np

from ..fileio import render
from .batch_plot import require_matplotlib

__all__ = ["experiment_png", "fit_png"]

_CHANNELS = (("alpha", "rad"), ("beta", "rad"), ("phi'", "rad/s"))


def fit_png(identification, *, window: float = 10.0) -> bytes:
    """Measured against simulated (alpha, beta, phi') of an output-error fit.

    Left: the first ``window`` seconds of the fitted samples, measured as dots and the
    multiple-shooting simulation as lines (each segment starts from its fitted initial
    state); right: the residuals over the whole run against their noise level.

    Raises
    ------
    ImportError
        If matplotlib is not installed (with an install hint).
    """
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    r = identification
    t, y, s = r.t, r.measured, r.simulated
    L = int(r.info["segment_samples"])
    fig = Figure(figsize=(11, 8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(3, 2, sharex="col")
    keep = t <= t[0] + window
    for i, (name, unit) in enumerate(_CHANNELS):
        ax = axes[i, 0]
        ax.plot(t[keep], y[keep, i], ".", ms=1.5, color="0.55", label="measured")
        for k in range(0, int(keep.sum()), L):  # one line per segment
            sl = slice(k, min(k + L, int(keep.sum())))
            ax.plot(t[sl], s[sl, i], "-", lw=1.0, color="C0", label="simulated" if k == 0 else None)
        ax.set_ylabel(f"{name}, {unit}")
        res = y[:, i] - s[:, i]
        ax2 = axes[i, 1]
        ax2.plot(t, res, ",", color="C3")
        sd = float(r.noise_std[i])
        for sign in (-2, 2):
            ax2.axhline(sign * sd, color="k", lw=0.6, ls="--")
        ax2.set_ylabel(f"residual {name}, {unit}")
    axes[0, 0].legend(fontsize="small", markerscale=6)
    axes[0, 0].set_title(f"measured and simulated, first {window:g} s")
    axes[0, 1].set_title("residuals (dashed: +-2 noise std)")
    axes[2, 0].set_xlabel("t, s")
    axes[2, 1].set_xlabel("t, s")
    return render(lambda fh: fig.savefig(fh, format="png", dpi=90))


def experiment_png(t, excitation, state, u) -> bytes:
    """The excitation and the nominal robot's response of an identification run.

    ``state`` is (n, 6) (alpha, beta, phi, alpha', beta', phi'), ``u`` the voltage (n,).
    """
    require_matplotlib()
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    t = np.asarray(t)
    fig = Figure(figsize=(8, 8), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(4, 1, sharex=True)
    axes[0].plot(t, excitation, lw=0.8, label="excitation")
    axes[0].plot(t, u, lw=0.8, alpha=0.7, label="applied u")
    axes[0].set_ylabel("V")
    axes[0].legend(fontsize="small")
    for ax, j, label in (
        (axes[1], 0, "alpha, rad"),
        (axes[2], 1, "beta, rad"),
        (axes[3], 5, "phi', rad/s"),
    ):
        ax.plot(t, state[:, j], lw=0.8)
        ax.set_ylabel(label)
    axes[3].set_xlabel("t, s")
    axes[0].set_title("identification run on the prior robot (noise-free sensors)")
    return render(lambda fh: fig.savefig(fh, format="png", dpi=90))
