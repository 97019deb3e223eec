"""One self-contained HTML report: tables, plots and an offline animation player.

The file needs nothing but a browser: the plots are embedded as base64 PNG, the
styles and the player's plain JavaScript are inline, and the trajectories travel as
JSON.  The player only draws: the coordinates of every part for every frame are
computed here by :func:`~equilibrist.viz.geometry.robot_geometry` from the kinematics
(1.1), so the browser and matplotlib show the same robot.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
import re
from collections.abc import Iterable, Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from .. import __version__
from .. import params as _params_module
from ..fileio import atomic_write_bytes
from ..params import PARAM_FIELDS, RobotParams
from ..reproduce import ReproRow
from ._common import VizError, check_trajectory
from ._player import CSS, JS
from .animate import SATURATED_COLOR, frame_times, resample
from .drawing import COLORS
from .geometry import GEOMETRY_POINTS, flywheel_display_radius, robot_geometry, view_windows

__all__ = ["CANVAS_SIZE", "SPEEDS", "player_data", "report_html", "write_report"]

#: Speeds offered by the player's selector.
SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)
#: Canvas size of the player in pixels (width, height); the bottom 40 px hold the bar.
CANVAS_SIZE: tuple[int, int] = (720, 520)
_BAR_PX = 40
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

Trajectory = tuple[ArrayLike, ArrayLike, ArrayLike]


def _round(a: ArrayLike, digits: int = 6) -> list[float]:
    return np.round(np.asarray(a, dtype=float).ravel(), digits).tolist()


def player_data(
    params: RobotParams,
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    *,
    name: str = "trajectory",
    fps: float = 60.0,
    max_frames: int = 6000,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
) -> dict[str, Any]:
    """The JSON-ready frames of one trajectory for the HTML player.

    The recording is resampled (linear interpolation) to ``fps`` frames per simulated
    second - fewer if that would exceed ``max_frames`` - and for each frame the drawn
    points of :func:`~equilibrist.viz.geometry.robot_geometry` (from (1.1)) and the
    camera window of :func:`~equilibrist.viz.geometry.view_windows` are stored, rounded
    to 1e-6 m.  Returns a dict with ``name, fps, t0, n, t, u, alpha, beta, phi, R,
    flywheel_radius, points {name: [x0, z0, x1, z1, ...]}, windows [x_lo, x_hi, z_lo,
    z_hi, ...]``.
    """
    tt, xs, uu, _ = check_trajectory(t, states, u, finite=True, name=f"trajectory {name!r}")
    if not (isinstance(max_frames, int) and max_frames >= 2):
        raise VizError(f"`max_frames` must be an integer >= 2: {max_frames!r}")
    duration = tt[-1] - tt[0]
    fps = float(fps)
    if duration * fps + 1 > max_frames:
        fps = (max_frames - 1) / duration
    times = frame_times(tt, fps=fps)
    xq, uq, _ = resample(tt, xs, uu, times)
    r_fly = flywheel_display_radius(params) if flywheel_radius is None else flywheel_radius
    geom = robot_geometry(params, xq, board_half_length=board_half_length, flywheel_radius=r_fly)
    w, h = CANVAS_SIZE
    windows = view_windows(
        params,
        geom,
        board_half_length=board_half_length,
        flywheel_radius=r_fly,
        follow=follow,
        aspect=w / (h - _BAR_PX),
    )
    return {
        "name": name,
        "fps": fps,
        "t0": float(times[0]),
        "n": int(times.size),
        "t": _round(times, 9),
        "u": _round(uq, 6),
        "alpha": _round(xq[:, 0], 9),
        "beta": _round(xq[:, 1], 9),
        "phi": _round(xq[:, 2], 9),
        "R": params.R,
        "flywheel_radius": r_fly,
        "points": {k: _round(geom[k]) for k in GEOMETRY_POINTS},
        "windows": _round(windows),
    }


# ---------------------------------------------------------------------------- tables
def _fmt(x: float | None, spec: str = ".6g") -> str:
    if x is None:
        return "n/a"
    return format(x, spec)


def _repro_table(rows: Sequence[ReproRow]) -> str:
    out = [
        '<table id="reproduce"><thead><tr><th>quantity</th><th>paper</th><th>computed</th>'
        "<th>rel. diff</th><th>status</th><th>note</th></tr></thead><tbody>"
    ]
    for r in rows:
        status = str(r.status)
        cls = f"status-{status}" if status in ("match", "erratum") else "status-other"
        rel = r.rel_diff
        out.append(
            f'<tr class="{cls}" data-name="{html.escape(r.name)}">'
            f"<td><code>{html.escape(r.name)}</code></td>"
            f'<td class="num">{_fmt(r.paper)}</td><td class="num">{_fmt(r.computed)}</td>'
            f'<td class="num">{_fmt(rel, "+.2e")}</td>'
            f'<td class="status">{html.escape(status)}</td><td>{html.escape(r.note)}</td></tr>'
        )
    out.append("</tbody></table>")
    n_match = sum(r.status == "match" for r in rows)
    out.append(f'<p class="meta">{n_match} of {len(rows)} printed values match.</p>')
    return "\n".join(out)


def _param_meanings() -> dict[str, tuple[str, str]]:
    """Meaning and unit of each field, read from the table in ``equilibrist.params``."""
    found: dict[str, tuple[str, str]] = {}
    pattern = re.compile(r"^``(\w+)``\s+(.+?)\s{2,}(\S.*?)\s*$")
    for line in (_params_module.__doc__ or "").splitlines():
        m = pattern.match(line)
        if m and m.group(1) in PARAM_FIELDS:
            found[m.group(1)] = (m.group(2).strip(), m.group(3).strip())
    return found


def _params_table(params: RobotParams) -> str:
    meanings = _param_meanings()
    out = [
        '<table id="parameters"><thead><tr><th>symbol</th><th>value</th><th>unit</th>'
        "<th>meaning</th></tr></thead><tbody>"
    ]
    for name, value in params.to_dict().items():
        meaning, unit = meanings.get(name, ("", ""))
        out.append(
            f'<tr data-name="{name}"><td><code>{name}</code></td>'
            f'<td class="num">{value:.6g}</td><td>{html.escape(unit)}</td>'
            f"<td>{html.escape(meaning)}</td></tr>"
        )
    out.append("</tbody></table>")
    return "\n".join(out)


def _coefficients_table(params: RobotParams) -> str:
    out = [
        '<table id="coefficients"><thead><tr><th>coefficient</th><th>value</th>'
        "<th>definition</th></tr></thead><tbody>"
    ]
    for name, value in params.coefficients().items():
        doc = getattr(type(params), name).__doc__ or ""
        first = doc.strip().splitlines()[0] if doc.strip() else ""
        out.append(
            f'<tr data-name="{name}"><td><code>{name}</code></td>'
            f'<td class="num">{value:.6g}</td><td>{html.escape(first)}</td></tr>'
        )
    out.append("</tbody></table>")
    return "\n".join(out)


def _png_bytes(name: str, plot: str | os.PathLike[str] | bytes) -> bytes:
    if isinstance(plot, bytes | bytearray | memoryview):
        data = bytes(plot)
    else:
        try:
            data = Path(plot).read_bytes()
        except OSError as err:
            raise VizError(f"plot {name!r}: cannot read {str(plot)!r}: {err.strerror}") from None
    if not data.startswith(_PNG_MAGIC):
        raise VizError(f"plot {name!r} must be a PNG image (bytes or a .png file)")
    return data


def _figures(plots: Mapping[str, str | os.PathLike[str] | bytes]) -> str:
    out = []
    for i, (name, plot) in enumerate(plots.items()):
        b64 = base64.b64encode(_png_bytes(name, plot)).decode("ascii")
        out.append(
            f'<figure id="plot-{i}"><img alt="{html.escape(name)}" '
            f'src="data:image/png;base64,{b64}"><figcaption>{html.escape(name)}</figcaption>'
            "</figure>"
        )
    return "\n".join(out)


def _player(names: Iterable[str]) -> str:
    w, h = CANVAS_SIZE
    options = "".join(f'<option value="{html.escape(n)}">{html.escape(n)}</option>' for n in names)
    speeds = "".join(
        f'<option value="{s:g}"{" selected" if s == 1.0 else ""}>{s:g}x</option>' for s in SPEEDS
    )
    return (
        '<div id="player"><div class="controls">'
        f'<label>trajectory <select id="trajectory">{options}</select></label>'
        '<button id="play" type="button" aria-pressed="false">Play</button>'
        '<input id="scrub" type="range" min="0" max="0" step="1" value="0" '
        'aria-label="time">'
        f'<label>speed <select id="speed">{speeds}</select></label>'
        '<span id="clock">t = 0.000 s</span><span id="vtext"></span></div>'
        f'<canvas id="canvas" width="{w}" height="{h}"></canvas></div>'
    )


def _json_for_script(obj: Any) -> str:
    text = json.dumps(obj, separators=(",", ":"), allow_nan=False)
    # inside <script> only "</" can end the element early; "<!--" is neutralised too
    return text.replace("</", "<\\/").replace("<!--", "<\\!--")


def _robustness(data: Mapping[str, Any]) -> str:
    """The robustness section: one row per controller and the success-against-p plot."""
    from .robust_plot import sweep_png

    c = data.get("confidence", 0.95)
    out = [
        '<table id="robustness-table"><thead><tr><th>controller</th>'
        f"<th>success [{c:.0%} CI]</th><th>recoverable</th>"
        f"<th>success among recoverable [{c:.0%} CI]</th><th>worst parameters</th>"
        f"<th>largest p at {data.get('level', 0.99):g}</th></tr></thead><tbody>"
    ]
    for r in data["rows"]:
        sens = r.get("sensitivity") or {}
        worst = ", ".join(f"{n} {s:.2f}" for n, s in sens.get("top", [])) or "-"
        lp = r.get("largest_p") or {}
        largest = "-" if not lp else f"{lp['passes_up_to']:g}"
        sr = r["success_recoverable"]
        out.append(
            f'<tr data-name="{html.escape(r["controller"])}">'
            f"<td><code>{html.escape(r['controller'])}</code></td>"
            f'<td class="num">{r["success"]:.4f} [{r["ci"][0]:.4f}, {r["ci"][1]:.4f}]</td>'
            f'<td class="num">{r["recoverable_share"]:.4f}</td>'
            f'<td class="num">{_fmt(sr, ".4f")} [{r["ci_recoverable"][0]:.4f}, '
            f"{r['ci_recoverable'][1]:.4f}]</td><td>{html.escape(worst)}</td>"
            f'<td class="num">{largest}</td></tr>'
        )
    out.append("</tbody></table>")
    mc = data.get("monte_carlo", {})
    out.append(
        f'<p class="meta">{mc.get("n")} robots drawn from the tolerances '
        f"{html.escape(str(data.get('tolerances')))}, start {mc.get('initial')}, "
        f"{mc.get('duration')} s at {mc.get('sampling', {}).get('rate')} Hz; every controller "
        "designed on the nominal robot. Recoverable: the start lies inside the robot's own "
        "null-controllable slab.</p>"
    )
    if any(r.get("sweep") for r in data["rows"]):
        out.append(_figures({"success against the uniform tolerance p": sweep_png(data)}))
    return "\n".join(out)


def report_html(
    params: RobotParams,
    *,
    repro_rows: Sequence[ReproRow] | None = None,
    trajectories: Mapping[str, Trajectory] | None = None,
    plots: Mapping[str, str | os.PathLike[str] | bytes] | None = None,
    robustness: Mapping[str, Any] | None = None,
    title: str = "Robot-equilibrist",
    description: str | None = None,
    fps: float = 60.0,
    max_frames: int = 6000,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
) -> str:
    """The report as one HTML string; see :func:`write_report` for the arguments."""
    trajectories = dict(trajectories or {})
    sections = []
    if trajectories:
        data = {
            "u0": params.u0,
            "hatch": 0.05,
            "colors": COLORS,
            "saturated_color": SATURATED_COLOR,
            "order": list(trajectories),
            "trajectories": {
                str(name): player_data(
                    params,
                    *traj,
                    name=str(name),
                    fps=fps,
                    max_frames=max_frames,
                    board_half_length=board_half_length,
                    flywheel_radius=flywheel_radius,
                    follow=follow,
                )
                for name, traj in trajectories.items()
            },
        }
        sections.append(
            '<section id="animation"><h2>Animation</h2>'
            '<p class="meta">The robot drawn to scale from the kinematics (1.1): cylinder '
            "with a mark turning by psi = alpha - beta, board DE, rod O'B, flywheel with a "
            "spoke at its absolute angle alpha + phi; the bar is the voltage u/u0, red "
            "while saturated (4.5). Space toggles play.</p>"
            f"{_player(data['order'])}"
            '<script type="application/json" id="equilibrist-data">'
            f"{_json_for_script(data)}</script></section>"
        )
    if repro_rows is not None:
        sections.append(
            '<section id="reproduction"><h2>Section 7, number by number</h2>'
            f"{_repro_table(list(repro_rows))}</section>"
        )
    sections.append(
        '<section id="robot"><h2>Robot</h2><div class="tables">'
        f"<div><h3>Parameters</h3>{_params_table(params)}</div>"
        f"<div><h3>Derived coefficients</h3>{_coefficients_table(params)}</div>"
        "</div></section>"
    )
    if robustness is not None:
        sections.append(
            '<section id="robustness"><h2>Robustness: robots within tolerance</h2>'
            f"{_robustness(robustness)}</section>"
        )
    if plots:
        sections.append(f'<section id="plots"><h2>Plots</h2>{_figures(plots)}</section>')
    stamp = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    intro = f"<p>{html.escape(description)}</p>" if description else ""
    script = f"<script>{JS}</script>" if trajectories else ""
    return (
        "<!DOCTYPE html>\n"
        '<html lang="en"><head><meta charset="utf-8">'
        '<meta name="viewport" content="width=device-width, initial-scale=1">'
        f"<title>{html.escape(title)}</title><style>{CSS}</style></head><body>"
        f"<h1>{html.escape(title)}</h1>"
        f'<p class="meta">equilibrist {__version__}, {stamp}. Yu. F. Golubev, '
        "\u201cRobot-equilibrist\u201d, Keldysh Institute preprint, 2002.</p>"
        f"{intro}{''.join(sections)}{script}</body></html>\n"
    )


def write_report(
    path: str | os.PathLike[str],
    params: RobotParams,
    *,
    repro_rows: Sequence[ReproRow] | None = None,
    trajectories: Mapping[str, Trajectory] | None = None,
    plots: Mapping[str, str | os.PathLike[str] | bytes] | None = None,
    robustness: Mapping[str, Any] | None = None,
    title: str = "Robot-equilibrist",
    description: str | None = None,
    fps: float = 60.0,
    max_frames: int = 6000,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
) -> Path:
    """Write one self-contained, offline HTML report.

    Parameters
    ----------
    path
        Output ``.html`` file, written atomically.
    params
        The robot: its parameters and derived coefficients of (1.4), (2.2) are tabled.
    repro_rows
        Rows of :func:`equilibrist.reproduce.reproduce`, tabled with the status coloured.
    trajectories
        ``{name: (t, states, u)}`` recordings (times (n,), states (n, 6), voltages (n,))
        for the animation player; the first one is shown first.
    plots
        ``{caption: PNG path or PNG bytes}``, embedded as base64 (e.g. from
        :func:`~equilibrist.viz.plots.trajectory_png`).
    robustness
        A robust analysis, :meth:`RobustResult.to_json()
        <equilibrist.robust.analysis.RobustResult.to_json>`: a table per controller
        (success, share recoverable, success among those, worst parameters, largest
        tolerance p at the level) and the plot of success against p.
    title, description
        Page heading and an optional introductory paragraph.
    fps, max_frames
        Frames per simulated second stored for the player, and a cap on frames per
        trajectory (the rate is lowered to respect it).
    board_half_length, flywheel_radius, follow
        Drawing options, as for :func:`~equilibrist.viz.animate.write_animation`.

    Returns
    -------
    Path
        ``path``.

    Notes
    -----
    The player exposes ``window.equilibristPlayer`` with ``frame``, ``nFrames``,
    ``drawnFrames`` (incremented on every draw), ``playing``, ``speed``, ``state()``
    (alpha, beta, phi, t, u of the drawn frame), ``play()``, ``pause()``,
    ``setFrame(i)`` and ``select(name)``; its elements are ``#play``, ``#scrub``,
    ``#speed``, ``#trajectory``, ``#canvas``, ``#clock`` and ``#vtext`` (the voltage); the
    canvas carries the clock and the voltage bar too, so a screenshot shows them.
    """
    target = Path(path)
    if target.suffix.lower() not in (".html", ".htm"):
        raise VizError(f"`path` must end in .html: {str(target)!r}")
    if not math.isfinite(fps) or fps <= 0:
        raise VizError(f"`fps` must be > 0: {fps!r}")
    text = report_html(
        params,
        repro_rows=repro_rows,
        trajectories=trajectories,
        plots=plots,
        robustness=robustness,
        title=title,
        description=description,
        fps=fps,
        max_frames=max_frames,
        board_half_length=board_half_length,
        flywheel_radius=flywheel_radius,
        follow=follow,
    )
    return atomic_write_bytes(target, text.encode("utf-8"))
