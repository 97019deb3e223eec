"""PNG of a region slice (:func:`equilibrist.region.region_slice`): outcome classes with
the theoretical boundaries overlaid."""

from __future__ import annotations

import os

import numpy as np

from ..fileio import atomic_write_bytes, render
from ..region.tasks import SliceResult
from ..region.theory import coordinate_index, slab_lines
from ..sim.results import Outcome

__all__ = [
    "BASIN_COLORS",
    "OUTCOME_COLORS",
    "basins_figure",
    "basins_png",
    "plot_slice",
    "slice_png",
]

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

    names = [o.label for o in Outcome]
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


#: Colour of each controller's basin in :func:`basins_png`.
BASIN_COLORS: dict[str, str] = {
    "paper-slow": "#e41a1c",
    "paper-fast": "#ff7f00",
    "dlqr": "#984ea3",
    "saturation-aware": "#4daf4a",
}


def _slab(ax, params, kind: str, span: tuple[float, float]) -> None:
    label, style, color = _LIMIT_STYLES[kind]
    c2, r_lo, r_hi = slab_lines(params, kind, axes=(0, 1), base=np.zeros(6))
    xx = np.linspace(span[0], span[1], 200)
    for j, r in enumerate((r_lo, r_hi)):
        ax.plot(
            xx, (r - c2[0] * xx) / c2[1], style, color=color, lw=1.4, label=label if j else None
        )


def _basin(ax, name: str, result: SliceResult, *, fill: bool) -> None:
    mask = (np.asarray(result.outcome) == int(Outcome.CONVERGED)).T.astype(float)
    color = BASIN_COLORS.get(name, "#555555")
    xs, ys = result.x_values, result.y_values
    if fill:
        ax.contourf(xs, ys, mask, levels=[0.5, 1.5], colors=[color], alpha=0.22)
    ax.contour(xs, ys, mask, levels=[0.5], colors=[color], linewidths=1.6)
    ax.plot([], [], color=color, lw=1.6, label=f"{name} basin")


def _frame(ax, box: tuple[float, float, float, float], text: str) -> None:
    from matplotlib.patches import Rectangle

    x0, x1, y0, y1 = box
    ax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, ls="-", lw=0.9, color="#666"))
    ax.annotate(text, (x1, y1), xytext=(3, 3), textcoords="offset points", fontsize=7, color="#444")


def _extent(result: SliceResult) -> tuple[float, float, float, float]:
    xs, ys = result.x_values, result.y_values
    return float(xs[0]), float(xs[-1]), float(ys[0]), float(ys[-1])


def basins_png(finding, *, title: str = "") -> bytes:
    """:func:`basins_figure` as PNG bytes."""
    fig = basins_figure(finding, title=title)
    return render(lambda fh: fig.savefig(fh, format="png"))


def basins_figure(finding, *, title: str = ""):
    """Three panels of the (alpha0, beta0) plane (rates zero) for a
    :class:`~equilibrist.findings.RegionFinding`.

    Left, the claim: the region (5.18) as printed and with exact coefficients against
    the null-controllable slab, the limit of any controller.  Middle: our basins
    against that limit.  Right: the paper's designs, zoomed in.  Each basin is the
    boundary of the converged starts of its slice, filled; the boxes mark the next
    panel's window.
    """
    from matplotlib.figure import Figure

    p = finding.params
    slices = finding.slices
    ours = [n for n in slices if n not in ("paper-slow", "paper-fast")]
    paper = [n for n in slices if n in ("paper-slow", "paper-fast")]
    fig = Figure(figsize=(13.5, 5.4), dpi=100)
    axes = fig.subplots(1, 3)
    a_claim = max(finding.limits["paper"][0], finding.limits["paper_exact"][0])
    b_claim = max(finding.limits["paper"][1], finding.limits["paper_exact"][1])
    wide = (-1.15 * a_claim, 1.15 * a_claim)
    ax = axes[0]
    for kind in ("paper", "paper_exact", "null_controllable"):
        _slab(ax, p, kind, wide)
    if ours:
        _frame(ax, _extent(slices[ours[0]]), "middle panel")
    ax.set_xlim(*wide)
    ax.set_ylim(-1.15 * b_claim, 1.15 * b_claim)
    ax.set_title("the claim: (5.18) against the limit", fontsize=10)
    ax = axes[1]
    if ours:
        x0, x1, y0, y1 = _extent(slices[ours[0]])
        _slab(ax, p, "null_controllable", (x0, x1))
        for name in ours:
            _basin(ax, name, slices[name], fill=True)
        if paper:
            _frame(ax, _extent(slices[paper[0]]), "right panel")
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    ax.set_title("our designs fill the null-controllable slab", fontsize=10)
    ax = axes[2]
    if paper:
        x0, x1, y0, y1 = _extent(slices[paper[0]])
        for name in paper:
            _basin(ax, name, slices[name], fill=True)
        ax.set_xlim(x0, x1)
        ax.set_ylim(y0, y1)
    ax.set_title("the paper's designs, zoomed in", fontsize=10)
    for ax in axes:
        ax.set_xlabel("alpha0, rad")
        ax.set_ylabel("beta0, rad")  # each panel has its own scale
        ax.axhline(0.0, color="#bbb", lw=0.6)
        ax.axvline(0.0, color="#bbb", lw=0.6)
        if ax.get_legend_handles_labels()[0]:
            # below the panel: inside it would cover the slabs' boundary lines
            ax.legend(
                fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.16), ncol=2, frameon=False
            )
    rate = f"{1000:g} Hz" if not slices else _rate_text(next(iter(slices.values())))
    fig.suptitle(
        title
        or f"Starts each controller brings back to rest (rates zero; nonlinear model, "
        f"saturated at u0 = {p.u0:g} V, {rate})",
        fontsize=11,
    )
    fig.tight_layout()
    return fig


def _rate_text(result: SliceResult) -> str:
    rate = result.config.sampling.rate
    return "continuous control" if rate is None else f"sampled at {rate:g} Hz"
