"""Presentation: drawings, animations, plots and the HTML report.

Everything takes plain arrays - times ``t`` (n,), states ``(n, 6)`` of (1.6) and
voltages ``u`` (n,) - plus :class:`~equilibrist.RobotParams`, so it works on any
recording.  Where each part of the robot is drawn comes from one place,
:func:`equilibrist.viz.geometry.robot_geometry`, built on the kinematics (1.1).
Importing this package imports neither matplotlib nor imageio; they are loaded when a
function needs them (install with ``pip install matplotlib imageio imageio-ffmpeg``).
"""

from ._common import VizError
from .animate import animation_bytes, frame_times, render_frames, resample, write_animation
from .batch_plot import batch_png, plot_run
from .drawing import RobotArtist, draw_robot
from .geometry import flywheel_display_radius, robot_geometry, view_windows
from .plots import trajectory_figure, trajectory_png, write_trajectory_plot
from .report import player_data, report_html, write_report

__all__ = [
    "RobotArtist",
    "VizError",
    "animation_bytes",
    "batch_png",
    "draw_robot",
    "flywheel_display_radius",
    "frame_times",
    "player_data",
    "plot_run",
    "render_frames",
    "report_html",
    "resample",
    "robot_geometry",
    "trajectory_figure",
    "trajectory_png",
    "view_windows",
    "write_animation",
    "write_report",
    "write_trajectory_plot",
]
