"""PNG of a region slice (:func:`equilibrist.region.region_slice`): outcome classes with
the theoretical boundaries overlaid."""

from __future__ import annotations

import os

import numpy as np

from ..fileio import atomic_write_bytes, render
from ..region.tasks import SliceResult
from ..region.theory import coordinate_index, slab_lines
from ..sim.results import Outcome

__all__ = ["OUTCOME_COLORS", "plot_slice", "slice_png"]

#: Largest number of grid points drawn along a side of the picture.
MAX_IMAGE_SIDE = 1500

#: One colour per outcome class (colour-blind friendly where possible).
OUTCOME_COLORS: dict[str, str] = {
    "timeout": "#bbbbbb",
    "converged": "#4daf4a",
    "fallen": "#e41a1c",
    "floor": "#984ea3",
    "rolled_off": "#ff7f00",
    "lift": "#377eb8",
    "slip": "#a65628",
    "diverged": "#000000",
}

_LIMIT_STYLES = {
    "paper": ("(5.18) as printed", "--", "#1f1f1f"),
    "paper_exact": ("(5.18) exact coefficients", ":", "#1f1f1f"),
    "null_controllable": ("null-controllable (linear, motor)", "-", "#0050a0"),
}


def plot_slice(result: SliceResult, path: str | os.PathLike[str], *, title: str = "") -> None:
    """Write :func:`slice_png` to ``path`` (atomically; the folder must exist)."""
    atomic_write_bytes(path, slice_png(result, title=title))


def slice_png(result: SliceResult, *, title: str = "") -> bytes:
    """PNG of the outcome classes of a slice and the theoretical boundaries."""
    from matplotlib.colors import ListedColormap
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    names = [o.name.lower() for o in Outcome]
    codes = [int(o) for o in Outcome]
    # codes are 0..7 in Outcome order: the image indexes the colour map by code; a grid
    # larger than the picture's pixels is thinned to every k-th point (the CSV has all)
    k = max(1, -(-max(result.outcome.shape) // MAX_IMAGE_SIDE))
    img = np.asarray(result.outcome[::k, ::k], dtype=np.float32)
    cmap = ListedColormap([OUTCOME_COLORS[n] for n in names])
    fig = Figure(figsize=(7.5, 6.0), dpi=110)
    ax = fig.add_subplot()
    xs, ys = result.x_values, result.y_values
    dx = (xs[-1] - xs[0]) / max(1, len(xs) - 1)
    dy = (ys[-1] - ys[0]) / max(1, len(ys) - 1)
    ax.imshow(
        img.T,
        origin="lower",
        extent=(xs[0] - dx / 2, xs[-1] + dx / 2, ys[0] - dy / 2, ys[-1] + dy / 2),
        aspect="auto",
        cmap=cmap,
        vmin=-0.5,
        vmax=len(names) - 0.5,
        interpolation="nearest",
    )
    axes = (coordinate_index(result.axes[0]), coordinate_index(result.axes[1]))
    handles = []
    xx = np.linspace(xs[0], xs[-1], 200)
    for kind, (label, style, color) in _LIMIT_STYLES.items():
        c2, r_lo, r_hi = slab_lines(result.config.params, kind, axes=axes, base=result.base)
        for r in (r_lo, r_hi):
            if abs(c2[1]) > 1e-300:
                ax.plot(xx, (r - c2[0] * xx) / c2[1], style, color=color, lw=1.3)
            elif abs(c2[0]) > 0:
                ax.axvline(r / c2[0], ls=style, color=color, lw=1.3)
        handles.append(Line2D([], [], ls=style, color=color, label=label))
    ax.set_xlim(xs[0] - dx / 2, xs[-1] + dx / 2)
    ax.set_ylim(ys[0] - dy / 2, ys[-1] + dy / 2)
    present = [n for n, c in zip(names, codes, strict=True) if np.any(result.outcome == c)]
    handles += [Patch(color=OUTCOME_COLORS[n], label=n) for n in present]
    ax.legend(handles=handles, fontsize=7, loc="upper right", framealpha=0.85)
    units = {"alpha": "rad", "beta": "rad", "phi": "rad"}
    ax.set_xlabel(f"{result.axes[0]}0, {units.get(result.axes[0], 'rad/s')}")
    ax.set_ylabel(f"{result.axes[1]}0, {units.get(result.axes[1], 'rad/s')}")
    ax.set_title(
        title or f"outcome of each initial state ({result.converged_fraction:.1%} converged)"
    )
    fig.tight_layout()
    return render(lambda fh: fig.savefig(fh, format="png"))
