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
from dataclasses import dataclass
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
from .animate import EXAGGERATION_COLOR, SATURATED_COLOR, Panel, frame_times, panel_frames
from .drawing import COLORS
from .geometry import (
    GEOMETRY_POINTS,
    exaggerate,
    flywheel_display_radius,
    robot_geometry,
    view_windows,
)

__all__ = [
    "CANVAS_SIZE",
    "SPEEDS",
    "Finding",
    "Scene",
    "player_data",
    "report_html",
    "scene_data",
    "write_report",
]

#: Speeds offered by the player's selector.
SPEEDS: tuple[float, ...] = (0.25, 0.5, 1.0, 2.0)
#: Canvas size of the player in pixels (width, height); the bottom 40 px hold the bar.
CANVAS_SIZE: tuple[int, int] = (960, 520)
_BAR_PX = 40
_PNG_MAGIC = b"\x89PNG\r\n\x1a\n"

Trajectory = tuple[ArrayLike, ArrayLike, ArrayLike]


@dataclass(frozen=True, eq=False)
class Scene:
    """One entry of the player: one recording, or several side by side on one clock.

    Attributes
    ----------
    panels
        The recordings (:class:`~equilibrist.viz.animate.Panel`), drawn left to right;
        a panel that ends early keeps its last state and shows its note.
    exaggeration
        Alpha and beta drawn this many times larger, for every panel
        (:func:`~equilibrist.viz.geometry.exaggerate`); the canvas says so.
    caption
        One line under the player while the scene is selected.
    """

    panels: tuple[Panel, ...]
    exaggeration: float = 1.0
    caption: str = ""


@dataclass(frozen=True)
class Finding:
    """One thing a reader should learn, shown first in the report.

    Attributes
    ----------
    title
        A short heading, e.g. ``"The paper's region is six times too large"``.
    text
        The finding with its numbers (plain text).
    plot
        An optional PNG (bytes) shown with it.
    scene
        The name of a player scene that shows it; the report links to it.
    """

    title: str
    text: str
    plot: bytes | None = None
    scene: str | None = None


def _round(a: ArrayLike, digits: int = 6) -> list[float]:
    return np.round(np.asarray(a, dtype=float).ravel(), digits).tolist()


def _frame_rate(duration: float, fps: float, max_frames: int) -> float:
    if not (isinstance(max_frames, int) and max_frames >= 2):
        raise VizError(f"`max_frames` must be an integer >= 2: {max_frames!r}")
    fps = float(fps)
    if duration * fps + 1 > max_frames:
        fps = (max_frames - 1) / duration
    return fps


def _panel_json(
    params: RobotParams,
    xq: np.ndarray,
    uq: np.ndarray,
    *,
    exaggeration: float,
    aspect: float,
    board_half_length: float,
    flywheel_radius: float | None,
    follow: bool | None,
) -> dict[str, Any]:
    """The drawn points and windows of one recording already resampled to the frames."""
    r_fly = flywheel_display_radius(params) if flywheel_radius is None else flywheel_radius
    geom = robot_geometry(
        params,
        exaggerate(xq, exaggeration),
        board_half_length=board_half_length,
        flywheel_radius=r_fly,
    )
    windows = view_windows(
        params,
        geom,
        board_half_length=board_half_length,
        flywheel_radius=r_fly,
        follow=follow,
        aspect=aspect,
    )
    return {
        "u": _round(uq, 6),
        "alpha": _round(xq[:, 0], 9),
        "beta": _round(xq[:, 1], 9),
        "phi": _round(xq[:, 2], 9),
        "R": params.R,
        "flywheel_radius": r_fly,
        "points": {k: _round(geom[k]) for k in GEOMETRY_POINTS},
        "windows": _round(windows),
    }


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
    fps = _frame_rate(tt[-1] - tt[0], fps, max_frames)
    times = frame_times(tt, fps=fps)
    ((xq, uq, _),) = panel_frames([Panel(name, tt, xs, uu)], times)
    w, h = CANVAS_SIZE
    return {
        "name": name,
        "fps": fps,
        "t0": float(times[0]),
        "n": int(times.size),
        "t": _round(times, 9),
        **_panel_json(
            params,
            xq,
            uq,
            exaggeration=1.0,
            aspect=w / (h - _BAR_PX),
            board_half_length=board_half_length,
            flywheel_radius=flywheel_radius,
            follow=follow,
        ),
    }


def scene_data(
    params: RobotParams,
    scene: Scene,
    *,
    name: str = "scene",
    fps: float = 60.0,
    max_frames: int = 6000,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
) -> dict[str, Any]:
    """The JSON-ready frames of a :class:`Scene` for the HTML player.

    All panels are resampled to common frame times (as :func:`player_data` does for
    one) from their common start to the latest end; each panel's drawn points and
    camera windows are computed from the exaggerated states, its angles and voltage
    are stored as they are.  Returns ``name, caption, exaggeration, fps, t0, n, t`` and
    ``panels``, a list of ``{title, note, t_end, u, alpha, beta, phi, R,
    flywheel_radius, points, windows}``.
    """
    from .animate import _common_times

    panels = list(scene.panels)
    exaggerate(np.zeros(6), scene.exaggeration)  # the factor is checked first
    probe = _common_times(panels, fps=1.0, speed=1.0)  # validates every panel
    t_end = max(float(np.asarray(p.t, dtype=float)[-1]) for p in panels)
    fps = _frame_rate(t_end - float(probe[0]), fps, max_frames)
    times = _common_times(panels, fps=fps, speed=1.0)
    w, h = CANVAS_SIZE
    aspect = w / len(panels) / (h - _BAR_PX)
    out = []
    for panel, (xq, uq, _) in zip(panels, panel_frames(panels, times), strict=True):
        d = _panel_json(
            params,
            xq,
            uq,
            exaggeration=scene.exaggeration,
            aspect=aspect,
            board_half_length=board_half_length,
            flywheel_radius=flywheel_radius,
            follow=follow,
        )
        end = float(np.asarray(panel.t, dtype=float)[-1])
        out.append({"title": panel.title, "note": panel.note, "t_end": end, **d})
    return {
        "name": name,
        "caption": scene.caption,
        "exaggeration": float(scene.exaggeration),
        "fps": fps,
        "t0": float(times[0]),
        "n": int(times.size),
        "t": _round(times, 9),
        "panels": out,
    }


# ---------------------------------------------------------------------------- tables
def _fmt(x: float | None, spec: str = ".6g") -> str:
    if x is None or x != x:  # no value, or NaN: a quantity that does not exist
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
    from ..reproduce import summary_line

    out.append(f'<p class="meta">{html.escape(summary_line(list(rows)))}</p>')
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


def _findings(findings: Sequence[Finding], scenes: Iterable[str]) -> str:
    known = set(scenes)
    out = ['<section id="findings"><h2>What this report shows</h2><ol class="findings">']
    for i, f in enumerate(findings):
        if f.scene is not None and f.scene not in known:
            raise VizError(
                f"finding {f.title!r} names scene {f.scene!r}, which is not in the player"
            )
        link = (
            f' <button type="button" class="show-scene" data-scene="{html.escape(f.scene)}">'
            "show in the player</button>"
            if f.scene is not None
            else ""
        )
        fig = ""
        if f.plot is not None:
            b64 = base64.b64encode(_png_bytes(f.title, f.plot)).decode("ascii")
            fig = (
                f'<figure id="finding-{i}-plot"><img alt="{html.escape(f.title)}" '
                f'src="data:image/png;base64,{b64}"></figure>'
            )
        out.append(
            f'<li id="finding-{i}"><h3>{html.escape(f.title)}</h3>'
            f"<p>{html.escape(f.text)}{link}</p>{fig}</li>"
        )
    out.append("</ol></section>")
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
        '<span id="clock">t = 0.000 s</span><span id="vtext"></span>'
        '<span id="exaggeration"></span></div>'
        f'<canvas id="canvas" width="{w}" height="{h}"></canvas>'
        '<p id="caption" class="meta"></p></div>'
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
    scenes: Mapping[str, Scene] | None = None,
    findings: Sequence[Finding] | None = None,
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
    all_scenes: dict[str, Scene] = dict(scenes or {})
    for name, (t, x, u) in (trajectories or {}).items():
        if str(name) in all_scenes:
            raise VizError(f"{name!r} is both a trajectory and a scene: give it once")
        all_scenes[str(name)] = Scene((Panel(str(name), t, x, u),))
    sections = []
    if findings:
        sections.append(_findings(findings, all_scenes))
    if all_scenes:
        data = {
            "u0": params.u0,
            "hatch": 0.05,
            "colors": COLORS,
            "saturated_color": SATURATED_COLOR,
            "exaggeration_color": EXAGGERATION_COLOR,
            "order": list(all_scenes),
            "scenes": {
                str(name): scene_data(
                    params,
                    scene,
                    name=str(name),
                    fps=fps,
                    max_frames=max_frames,
                    board_half_length=board_half_length,
                    flywheel_radius=flywheel_radius,
                    follow=follow,
                )
                for name, scene in all_scenes.items()
            },
        }
        sections.append(
            '<section id="animation"><h2>Animation</h2>'
            '<p class="meta">The robot drawn to scale from the kinematics (1.1): cylinder '
            "with a mark turning by psi = alpha - beta, board DE, rod O'B, flywheel with a "
            "spoke at its absolute angle alpha + phi; the bar is the voltage u/u0, red "
            "while saturated (4.5). Where the angles are too small to see, a scene draws "
            "alpha and beta larger and says so on the canvas (angles drawn xN); the "
            "clock, the voltage and the numbers are not scaled. Space toggles play.</p>"
            f"{_player(data['order'])}"
            '<script type="application/json" id="equilibrist-data">'
            f"{_json_for_script(data)}</script></section>"
        )
    if repro_rows is not None:
        rows = list(repro_rows)
        heading = (
            "Section 7, number by number"
            if any(r.status != "computed" for r in rows)
            else "The section 7 quantities for this robot"
        )
        sections.append(
            f'<section id="reproduction"><h2>{heading}</h2>{_repro_table(rows)}</section>'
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
    script = f"<script>{JS}</script>" if all_scenes else ""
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
    scenes: Mapping[str, Scene] | None = None,
    findings: Sequence[Finding] | None = None,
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
        for the animation player, each a scene of one panel drawn to scale.
    scenes
        ``{name: Scene}``: recordings side by side on one clock, optionally with
        exaggerated angles (:class:`Scene`).  The player lists the scenes first, then
        the trajectories; the first is shown first.
    findings
        What a reader should learn (:class:`Finding`), shown first, each with its
        numbers, an optional picture and a link to the scene that shows it.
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
    ``drawnFrames`` (incremented on every draw), ``playing``, ``speed``,
    ``trajectory`` (the scene shown), ``exaggeration``, ``state()`` (alpha, beta, phi,
    t, u of the drawn frame of the first panel, true values, and ``panels``: the same
    and ``ended`` for each panel), ``play()``, ``pause()``, ``setFrame(i)`` and
    ``select(name)``; its elements are ``#play``, ``#scrub``, ``#speed``,
    ``#trajectory``, ``#canvas``, ``#clock``, ``#vtext`` (the voltage),
    ``#exaggeration`` and ``#caption``; the canvas carries the clock, the voltage bars
    and the exaggeration too, so a screenshot shows them.  Buttons
    ``.show-scene[data-scene]`` of the findings select their scene.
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
        scenes=scenes,
        findings=findings,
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
