"""The main job on one robot: reproduce, design, simulate, and show the result.

:func:`run_demo` reproduces section 7, designs both paper controllers, simulates a
recovery from a small push on the nonlinear saturated model (1 kHz sampled control),
and writes the HTML report, plots and animations to one folder.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .design.paper import PAPER_FAST_BASE_POLES, k4_zero_design, paper_slow_gains
from .fileio import output_folder, write_files
from .params import RobotParams
from .reproduce import format_table, reproduce

__all__ = ["DemoResult", "run_demo"]


@dataclass(frozen=True)
class DemoResult:
    """Paths written by :func:`run_demo` and the simulated outcomes."""

    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    outcomes: dict[str, str] = field(default_factory=dict)
    table: str = ""


#: The files the demo writes, in this order.
DEMO_FILES: tuple[str, ...] = ("slow.png", "fast.png", "slow.mp4", "fast.gif", "report.html")


def _run(params: RobotParams, gains, alpha0: float, duration: float):
    from .sim import Sampling, simulate

    x0 = np.array([alpha0, 0.0, 0.0, 0.0, 0.0, 0.0])
    batch = simulate(
        params, x0, gains=gains, duration=duration, sampling=Sampling(rate=1000.0), save_every=10
    )
    tr = batch.trajectory(0)
    states = np.column_stack(
        [tr[c] for c in ("alpha", "beta", "phi", "alpha_dot", "beta_dot", "phi_dot")]
    )
    return batch, tr["t"], states, tr["u"]


def run_demo(
    params: RobotParams | None = None,
    *,
    out_dir: str | os.PathLike[str] = "equilibrist-out",
    alpha0_slow: float = 0.002,
    alpha0_fast: float = 0.0005,
    animations: bool = True,
    robust_n: int = 300,
) -> DemoResult:
    """Reproduce, design, simulate and write the report, plots and animations.

    Parameters
    ----------
    params
        The robot (default: section 7).
    out_dir
        Output folder (created if missing).
    alpha0_slow, alpha0_fast
        Initial tilt (rad) for the slow and the fast (k4 = 0) paper controller; both
        start at rest.  The defaults lie inside each controller's region (see
        ``equilibrist region table``).
    animations
        Also write ``slow.mp4`` and ``fast.gif``.
    robust_n
        Robots per tolerance of the report's robustness section (+-5 ... 30 % uniform
        on the twelve uncertain parameters, :func:`~equilibrist.robust.robust_analysis`;
        a few seconds); 0: no such section.
    """
    from .viz import animation_bytes, report_html, trajectory_png

    params = params or RobotParams()
    rows = reproduce(params)
    slow_k = paper_slow_gains(params)
    fast = k4_zero_design(params, PAPER_FAST_BASE_POLES)
    b_slow, t_s, x_s, u_s = _run(params, slow_k, alpha0_slow, 40.0)
    b_fast, t_f, x_f, u_f = _run(params, fast.gains, alpha0_fast, 3.0)
    content: dict[str, bytes] = {}
    content["slow.png"] = trajectory_png(
        params, t_s, x_s, u_s, title=f"paper-slow from alpha0 = {alpha0_slow} rad"
    )
    content["fast.png"] = trajectory_png(
        params, t_f, x_f, u_f, title=f"paper-fast from alpha0 = {alpha0_fast} rad"
    )
    if animations:
        content["slow.mp4"] = animation_bytes(
            ".mp4", params, t_s, x_s, u_s, fps=20, speed=2.0, title="paper-slow, 2x"
        )
        content["fast.gif"] = animation_bytes(
            ".gif",
            params,
            t_f,
            x_f,
            u_f,
            fps=15,
            speed=0.25,
            size=(480, 360),
            title="paper-fast, 4x slowed",
        )
    outcomes = {"paper-slow": b_slow.outcome_names[0], "paper-fast": b_fast.outcome_names[0]}
    desc = (
        f"Section 7 robot. paper-slow (poles -1 ... -1.04) from alpha0 = {alpha0_slow} rad: "
        f"{outcomes['paper-slow']} at t = {b_slow.t_event[0]:.2f} s; paper-fast (k4 = 0, "
        f"chi = {fast.chi:.4f}) from alpha0 = "
        f"{alpha0_fast} rad: {outcomes['paper-fast']} at t = {b_fast.t_event[0]:.2f} s. "
        "Nonlinear model (1.6), drive (4.1), saturated law (4.5), 1 kHz sampled control."
    )
    robustness = None
    if robust_n:
        from .design.robust import default_tolerances
        from .robust.analysis import MonteCarlo, robust_analysis

        names = ["paper-slow", "lqr"] + (["robust"] if params == RobotParams() else [])
        robustness = robust_analysis(
            params,
            default_tolerances(),
            controllers=names,
            monte_carlo=MonteCarlo(n=robust_n),
            sweep_n=robust_n,
            n_margins=min(50, robust_n),
        ).to_json()
    content["report.html"] = report_html(
        params,
        repro_rows=rows,
        trajectories={"paper-slow": (t_s, x_s, u_s), "paper-fast": (t_f, x_f, u_f)},
        plots={"paper-slow": content["slow.png"], "paper-fast": content["fast.png"]},
        robustness=robustness,
        description=desc,
    ).encode("utf-8")
    out = Path(out_dir)
    with output_folder(out):
        written = write_files({out / name: data for name, data in content.items()})
    files = dict(zip(content, written, strict=True))
    return DemoResult(out_dir=out, files=files, outcomes=outcomes, table=format_table(rows))
