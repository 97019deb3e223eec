"""GIF and MP4 animations of a recorded trajectory, real time or slowed.

The trajectory is resampled to the frame times by linear interpolation and each frame
is drawn by :class:`~equilibrist.viz.drawing.RobotArtist` (the kinematics (1.1)), with a
clock and a bar showing the motor voltage u as a fraction of the limit u0 (4.5).  Files
are written atomically through imageio (GIF by Pillow, MP4 by the ffmpeg binary that
ships inside the ``imageio-ffmpeg`` wheel); matplotlib draws off screen on its Agg
canvas, so no display and no pyplot state are involved.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..fileio import atomic_write_bytes
from ..params import RobotParams
from ._common import VizError, check_trajectory, require
from .drawing import COLORS, RobotArtist
from .geometry import exaggerate, robot_geometry, view_windows

__all__ = [
    "ANIMATION_FORMATS",
    "EXAGGERATION_COLOR",
    "SATURATED_COLOR",
    "Panel",
    "comparison_bytes",
    "frame_times",
    "panel_frames",
    "render_comparison",
    "render_frames",
    "resample",
    "write_animation",
]

#: File suffixes :func:`write_animation` can write.
ANIMATION_FORMATS: tuple[str, ...] = (".gif", ".mp4")
#: Colour of the voltage bar while the drive is saturated, |u| = u0 (4.5).
SATURATED_COLOR = "#d62728"
_BAR_COLOR = "#2b7bba"
#: Colour of the label that says the angles are drawn larger than they are.
EXAGGERATION_COLOR = "#c25e00"
#: |u| >= (1 - this) u0 counts as saturated (the clip of (4.5) is exact, interpolation
#: between two clipped samples too; this only absorbs rounding).
_SATURATION_RTOL = 1e-9


def frame_times(t: ArrayLike, *, fps: float, speed: float = 1.0) -> NDArray[np.float64]:
    """Simulation times of the frames of a video played at ``fps`` frames per second.

    One second of video covers ``speed`` seconds of simulation (``speed=0.5`` is half
    speed), so the frames are ``speed / fps`` apart from ``t[0]`` to at most ``t[-1]``.
    """
    if not (np.isfinite(fps) and fps > 0.0):
        raise VizError(f"`fps` must be > 0: {fps!r}")
    if not (np.isfinite(speed) and speed > 0.0):
        raise VizError(f"`speed` must be > 0: {speed!r}")
    tt = np.asarray(t, dtype=float)
    step = speed / fps
    n = int(np.floor((tt[-1] - tt[0]) / step * (1.0 + 1e-12))) + 1
    return tt[0] + step * np.arange(n)


def resample(
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    times: ArrayLike,
    *,
    extra: Mapping[str, ArrayLike] | None = None,
) -> tuple[NDArray, NDArray, dict[str, NDArray]]:
    """Linear interpolation of states, voltage and extra columns to ``times``.

    Returns ``(states (m, 6), u (m,), extra)``; ``times`` outside ``[t[0], t[-1]]`` are
    rejected rather than extrapolated.
    """
    tt, xs, uu, cols = check_trajectory(t, states, u, extra=extra)
    tq = np.asarray(times, dtype=float)
    if tq.ndim != 1 or tq.size == 0:
        raise VizError(f"`times` must be a non-empty 1-D array, got shape {tq.shape}")
    span = 1e-9 * max(1.0, abs(tt[-1] - tt[0]))
    if tq.min() < tt[0] - span or tq.max() > tt[-1] + span:
        raise VizError(
            f"`times` must lie in [{tt[0]:g}, {tt[-1]:g}] (the recorded span), "
            f"got [{tq.min():g}, {tq.max():g}]"
        )
    xq = np.stack([np.interp(tq, tt, xs[:, j]) for j in range(6)], axis=-1)
    uq = np.interp(tq, tt, uu)
    return xq, uq, {k: np.interp(tq, tt, v) for k, v in cols.items()}


@dataclass(frozen=True, eq=False)
class Panel:
    """One recording of a side-by-side animation or of a scene of the HTML player.

    Attributes
    ----------
    title
        What the panel shows, e.g. ``"paper-slow"``.
    t, states, u
        The recording: times (n,), states (n, 6) of (1.6) and voltages (n,).
    note
        Shown once the recording has ended while another panel goes on, e.g.
        ``"board on the floor at t = 1.35 s"``; the panel keeps its last state.
    """

    title: str
    t: ArrayLike
    states: ArrayLike
    u: ArrayLike
    note: str = ""


def panel_frames(
    panels: Sequence[Panel], times: ArrayLike
) -> list[tuple[NDArray, NDArray, NDArray[np.bool_]]]:
    """Each panel resampled to the common ``times``: ``(states, u, ended)`` per panel.

    A panel is held at its last recorded state after it ends (``ended`` is True there);
    ``times`` before a panel's start are rejected, as by :func:`resample`.
    """
    out = []
    tq = np.asarray(times, dtype=float)
    for k, panel in enumerate(panels):
        tt, xs, uu, _ = check_trajectory(
            panel.t, panel.states, panel.u, finite=True, name=f"panel {k} ({panel.title!r})"
        )
        ended = tq > tt[-1] * (1.0 + 1e-12) + 1e-12
        xq, uq, _ = resample(tt, xs, uu, np.minimum(tq, tt[-1]))
        out.append((xq, uq, ended))
    return out


def _common_times(panels: Sequence[Panel], *, fps: float, speed: float) -> NDArray[np.float64]:
    if not panels:
        raise VizError("`panels` must hold at least one recording")
    spans = []
    for k, p in enumerate(panels):
        name = "trajectory" if len(panels) == 1 else f"panel {k} ({p.title!r})"
        tt = check_trajectory(p.t, p.states, p.u, finite=True, name=name)[0]
        spans.append((float(tt[0]), float(tt[-1])))
    starts = [s for s, _ in spans]
    ends = [e for _, e in spans]
    if max(starts) - min(starts) > 1e-9 * max(1.0, abs(max(starts))):
        raise VizError(f"the panels must start at the same time, got t0 = {starts}")
    return frame_times(np.array([starts[0], max(ends)]), fps=fps, speed=speed)


def _even(n: int) -> int:
    return n + (n % 2)


class _FrameRenderer:
    """One off-screen figure: robot axes, clock text and voltage bar."""

    ROBOT_BOX = (0.02, 0.16, 0.96, 0.76)
    BAR_BOX = (0.22, 0.05, 0.56, 0.045)

    def __init__(
        self,
        params: RobotParams,
        *,
        size: tuple[int, int],
        dpi: float | None,
        board_half_length: float,
        flywheel_radius: float | None,
        title: str | None,
        speed: float,
        exaggeration: float = 1.0,
    ) -> None:
        require("matplotlib")
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
        from matplotlib.patches import Rectangle

        w, h = size
        if dpi is None:
            dpi = w / 6.4  # text and lines keep their share of the frame at any size
        self.params = params
        self.size = (int(w), int(h))
        self.fig = Figure(figsize=(w / dpi, h / dpi), dpi=dpi, facecolor="white")
        self.canvas = FigureCanvasAgg(self.fig)
        # the title (and the exaggeration label) take the top line, the clock the next
        top = 0.89 if title or exaggeration != 1.0 else 0.95
        box = self.ROBOT_BOX
        self.ax = self.fig.add_axes((box[0], box[1], box[2], box[3] - (0.95 - top)))
        self.ax.set_axis_off()
        self.robot = RobotArtist(
            self.ax, params, board_half_length=board_half_length, flywheel_radius=flywheel_radius
        )
        self.aspect = (box[2] * w) / ((box[3] - (0.95 - top)) * h)
        rate = "real time" if speed == 1.0 else f"{speed:g}x speed"
        self.clock = self.fig.text(
            0.03, 0.95, "", fontsize=12, family="monospace", va="top", color=COLORS["text"]
        )
        self.fig.text(0.97, 0.95, rate, fontsize=9, ha="right", va="top", color="#666666")
        if title:
            self.fig.text(0.5, 0.95, title, fontsize=11, ha="center", va="top")
        if exaggeration != 1.0:
            self.fig.text(
                0.97,
                0.905,
                f"angles drawn x{exaggeration:g}",
                fontsize=9,
                ha="right",
                va="top",
                color=EXAGGERATION_COLOR,
                weight="bold",
            )
        self.status = self.fig.text(
            0.5, top - 0.07, "", fontsize=11, ha="center", va="center", color=SATURATED_COLOR
        )
        self._window: tuple[float, ...] | None = None
        self._background: Any = None
        bar = self.fig.add_axes(self.BAR_BOX)
        bar.set_xlim(-1.0, 1.0)
        bar.set_ylim(0.0, 1.0)
        bar.set_yticks([])
        bar.set_xticks([-1.0, 0.0, 1.0], ["-u0", "0", "+u0"], fontsize=8)
        bar.tick_params(length=2, pad=1)
        # drawn over the bar on every frame (blitting draws in list order, not z-order)
        self._over_bar = [bar.axvline(0.0, color="#333333", lw=0.8), *bar.spines.values()]
        self.bar = Rectangle((0.0, 0.0), 0.0, 1.0, color=_BAR_COLOR)
        bar.add_patch(self.bar)
        self.volt = self.fig.text(
            self.BAR_BOX[0] + self.BAR_BOX[2] + 0.015,
            0.07,
            "",
            fontsize=9,
            va="center",
            family="monospace",
        )
        self.fig.text(self.BAR_BOX[0] - 0.015, 0.07, "u/u0", fontsize=9, ha="right", va="center")

    def frame(
        self, time: float, state: NDArray, u: float, window: NDArray, status: str = ""
    ) -> NDArray:
        self.status.set_text(status)
        moving = [a for a in self.robot.update(state) if a is not self.robot.hatch]
        self.clock.set_text(f"t = {time:7.3f} s")
        frac = float(np.clip(u / self.params.u0, -1.0, 1.0))
        saturated = abs(u) >= (1.0 - _SATURATION_RTOL) * self.params.u0
        self.bar.set_width(frac)
        self.bar.set_color(SATURATED_COLOR if saturated else _BAR_COLOR)
        self.volt.set_text(f"{u:+6.2f} V" + (" sat" if saturated else ""))
        self.volt.set_color(SATURATED_COLOR if saturated else COLORS["text"])
        # Blitting: what does not move (floor, hatch, axes of the bar, the fixed texts)
        # is drawn once per camera window and restored; only the moving artists are
        # drawn on it, in z-order.  Measured: 0.027 s a frame at 640 x 480 against 0.037
        # for a full draw, and the same picture pixel for pixel (tested).
        window = tuple(float(v) for v in window)
        dynamic = [*moving, self.bar, *self._over_bar, self.clock, self.volt, self.status]
        if window != self._window:
            self.robot.set_window(window)
            for a in dynamic:
                a.set_animated(True)
            self.canvas.draw()  # animated artists are skipped: the background only
            self._background = self.canvas.copy_from_bbox(self.fig.bbox)
            self._window = window
        self.canvas.restore_region(self._background)
        for a in dynamic:
            a.set_animated(True)
            (a.axes or self.fig).draw_artist(a)
        img = np.asarray(self.canvas.buffer_rgba())[..., :3]
        h, w = img.shape[:2]
        # libx264 with yuv420p needs even sides; pad by repeating the last row/column
        if (h % 2) or (w % 2):
            img = np.pad(img, ((0, _even(h) - h), (0, _even(w) - w), (0, 0)), mode="edge")
        return np.ascontiguousarray(img)


def render_frames(
    params: RobotParams,
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    *,
    fps: float = 25.0,
    speed: float = 1.0,
    size: tuple[int, int] = (640, 480),
    dpi: float | None = None,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
    title: str | None = None,
    exaggeration: float = 1.0,
) -> Iterator[NDArray[np.uint8]]:
    """Yield the RGB frames (h, w, 3) of the animation; see :func:`write_animation`."""
    panel = Panel(title or "", t, states, u)
    yield from _render(
        params,
        [panel],
        fps=fps,
        speed=speed,
        size=size,
        dpi=dpi,
        board_half_length=board_half_length,
        flywheel_radius=flywheel_radius,
        follow=follow,
        titles=[title],
        exaggeration=exaggeration,
    )


def render_comparison(
    params: RobotParams,
    panels: Sequence[Panel],
    *,
    fps: float = 25.0,
    speed: float = 1.0,
    size: tuple[int, int] = (640, 480),
    dpi: float | None = None,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
    exaggeration: float = 1.0,
) -> Iterator[NDArray[np.uint8]]:
    """Yield frames with the panels side by side on one clock (each ``size`` pixels).

    Every panel is drawn as by :func:`render_frames`, titled by its ``title``, with the
    same exaggeration for all; a panel that has ended keeps its last state and shows
    its ``note``.  The panels must start at the same time.
    """
    yield from _render(
        params,
        list(panels),
        fps=fps,
        speed=speed,
        size=size,
        dpi=dpi,
        board_half_length=board_half_length,
        flywheel_radius=flywheel_radius,
        follow=follow,
        titles=[p.title for p in panels],
        exaggeration=exaggeration,
    )


def _render(
    params: RobotParams,
    panels: list[Panel],
    *,
    fps: float,
    speed: float,
    size: tuple[int, int],
    dpi: float | None,
    board_half_length: float,
    flywheel_radius: float | None,
    follow: bool | None,
    titles: list[str | None],
    exaggeration: float,
) -> Iterator[NDArray[np.uint8]]:
    if len(size) != 2 or min(size) < 16:
        raise VizError(f"`size` must be (width, height) in pixels, each >= 16: {size!r}")
    exaggerate(np.zeros(6), exaggeration)  # checks the factor before any drawing
    times = _common_times(panels, fps=fps, speed=speed)
    sampled = panel_frames(panels, times)
    drawn = []
    for (xq, uq, ended), panel, title in zip(sampled, panels, titles, strict=True):
        renderer = _FrameRenderer(
            params,
            size=size,
            dpi=dpi,
            board_half_length=board_half_length,
            flywheel_radius=flywheel_radius,
            title=title,
            speed=speed,
            exaggeration=exaggeration,
        )
        geom = robot_geometry(
            params,
            exaggerate(xq, exaggeration),
            board_half_length=board_half_length,
            flywheel_radius=flywheel_radius,
        )
        windows = view_windows(
            params,
            geom,
            board_half_length=board_half_length,
            flywheel_radius=flywheel_radius,
            follow=follow,
            aspect=renderer.aspect,
        )
        drawn.append((renderer, exaggerate(xq, exaggeration), uq, ended, windows, panel.note))
    for i in range(times.size):
        images = [
            r.frame(float(times[i]), x[i], float(u[i]), w[i], note if ended[i] else "")
            for r, x, u, ended, w, note in drawn
        ]
        yield images[0] if len(images) == 1 else np.ascontiguousarray(np.hstack(images))


def write_animation(
    path: str | os.PathLike[str],
    params: RobotParams,
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    *,
    fps: float = 25.0,
    speed: float = 1.0,
    size: tuple[int, int] = (640, 480),
    dpi: float | None = None,
    board_half_length: float = 0.5,
    flywheel_radius: float | None = None,
    follow: bool | None = None,
    title: str | None = None,
    exaggeration: float = 1.0,
) -> Path:
    """Write a GIF or MP4 (by the suffix of ``path``) of a recorded trajectory.

    Parameters
    ----------
    path
        Output file, ``.gif`` or ``.mp4``; written atomically (a temporary file in the
        same folder, renamed into place when complete).
    params
        Robot parameters (kinematics (1.1) and the voltage limit u0).
    t, states, u
        The recording: times (n,), states (n, 6) of (1.6) and voltages (n,).
    fps
        Frames per second of the video.  GIF frame delays are whole centiseconds, so
        fps that divide 100 (25, 50, 20, 10) play exactly.
    speed
        Simulated seconds per second of video: 1 is real time, 0.25 four times slowed.
    size
        ``(width, height)`` in pixels (odd sides are padded to even for MP4).
    dpi
        Resolution of the matplotlib figure, which sets text and line sizes relative
        to ``size``; default ``width / 6.4`` (100 for 640 pixels), so a small video is
        a scaled-down large one.
    board_half_length, flywheel_radius
        See :class:`~equilibrist.viz.drawing.RobotArtist`.
    follow
        Camera mode of :func:`~equilibrist.viz.geometry.view_windows`.
    title
        Text at the top of every frame.
    exaggeration
        Draw alpha and beta this many times larger than they are
        (:func:`~equilibrist.viz.geometry.exaggerate`; e.g. from
        :func:`~equilibrist.viz.geometry.choose_exaggeration`), so a tilt of a few
        milliradians is seen; every frame then says ``angles drawn xN``.  The clock,
        the voltage and the flywheel are not scaled.

    Returns
    -------
    Path
        ``path``.

    Raises
    ------
    VizError
        On inconsistent arrays, an unknown suffix or invalid options.
    OutputError
        If the file cannot be written.
    """
    target = Path(path)
    suffix = target.suffix.lower()
    if suffix not in ANIMATION_FORMATS:
        raise VizError(f"`path` must end in {' or '.join(ANIMATION_FORMATS)}: {str(target)!r}")
    data = animation_bytes(
        suffix,
        params,
        t,
        states,
        u,
        fps=fps,
        speed=speed,
        size=size,
        dpi=dpi,
        board_half_length=board_half_length,
        flywheel_radius=flywheel_radius,
        follow=follow,
        title=title,
        exaggeration=exaggeration,
    )
    return atomic_write_bytes(target, data)


def animation_bytes(
    suffix: str,
    params: RobotParams,
    t: ArrayLike,
    states: ArrayLike,
    u: ArrayLike,
    **options: Any,
) -> bytes:
    """The bytes of the animation :func:`write_animation` writes, for ``suffix`` ``.gif``
    or ``.mp4`` (``options`` as there).

    The video is encoded in a private temporary folder (ffmpeg writes to a file) and
    read back, so that the caller can write it together with other outputs.
    """
    if suffix not in ANIMATION_FORMATS:
        raise VizError(f"`suffix` must be {' or '.join(ANIMATION_FORMATS)}: {suffix!r}")
    return _encode(suffix, render_frames(params, t, states, u, **options), options.get("fps", 25.0))


def comparison_bytes(
    suffix: str, params: RobotParams, panels: Sequence[Panel], **options: Any
) -> bytes:
    """The bytes of a side-by-side animation (:func:`render_comparison`; ``options``
    as there), ``.gif`` or ``.mp4``."""
    if suffix not in ANIMATION_FORMATS:
        raise VizError(f"`suffix` must be {' or '.join(ANIMATION_FORMATS)}: {suffix!r}")
    frames = render_comparison(params, panels, **options)
    return _encode(suffix, frames, options.get("fps", 25.0))


def _encode(suffix: str, frames: Iterator[NDArray], fps: float) -> bytes:
    import tempfile

    with tempfile.TemporaryDirectory(prefix="equilibrist-") as folder:
        tmp = Path(folder) / f"animation{suffix}"
        if suffix == ".gif":
            _write_gif(tmp, frames, fps=fps)
        else:
            _write_mp4(tmp, frames, fps=fps)
        return tmp.read_bytes()


def _write_gif(path: Path, frames: Iterator[NDArray], *, fps: float) -> None:
    iio = require("imageio.v3")
    # Pillow needs the frames at once; the clock differs in every frame, so Pillow's
    # merging of identical consecutive frames never drops one.
    stack = np.stack(list(frames))
    iio.imwrite(path, stack, plugin="pillow", extension=".gif", duration=1000.0 / fps, loop=0)


def _write_mp4(path: Path, frames: Iterator[NDArray], *, fps: float) -> None:
    imageio = require("imageio.v2")
    require("imageio_ffmpeg")
    writer: Any = imageio.get_writer(
        path,
        format="FFMPEG",
        mode="I",
        fps=fps,
        codec="libx264",
        pixelformat="yuv420p",
        macro_block_size=1,
        ffmpeg_log_level="error",
    )
    try:
        for frame in frames:  # streamed: long videos need no more memory than short ones
            writer.append_data(frame)
    finally:
        writer.close()
