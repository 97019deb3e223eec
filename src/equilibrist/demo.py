"""The main job on one robot: what the paper claims, what is true, and the robot moving.

:func:`run_demo` reproduces section 7, measures each controller's region against the
paper's claim (5.18) and the null-controllable limit
(:func:`~equilibrist.findings.region_finding`), runs the paper's design against ours
from a start only ours recovers from, carries out the transfer (1.9) and a move of the
floor position in closed loop under 12 V, and simulates the paper's two designs from a
small push.  Everything is computed first; then the report (one self-contained HTML
file that leads with the findings), the plots and the animations are written together.
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .design.paper import PAPER_FAST_BASE_POLES, k4_zero_design, paper_slow_gains
from .fileio import output_folder, write_files
from .params import RobotParams
from .progress import Stages
from .reproduce import format_table, reproduce

__all__ = ["DEMO_FILES", "DEMO_STAGES", "DemoResult", "run_demo"]


@dataclass(frozen=True)
class DemoResult:
    """What :func:`run_demo` wrote and found.

    Attributes
    ----------
    out_dir, files
        The folder and ``{name: path}`` of every file written.
    outcomes
        Outcome of the small-push run of each paper design.
    table
        The section 7 table as printed.
    findings
        ``(title, text)`` of each finding, in the report's order.
    region, duel, transfer, move, robust
        The computed findings (:mod:`equilibrist.findings`); None where one does not
        exist for the robot (or was not asked for).
    """

    out_dir: Path
    files: dict[str, Path] = field(default_factory=dict)
    outcomes: dict[str, str] = field(default_factory=dict)
    table: str = ""
    findings: tuple[tuple[str, str], ...] = ()
    region: object | None = None
    duel: object | None = None
    transfer: object | None = None
    move: object | None = None
    robust: object | None = None


#: The files the demo may write, in this order (``compare.mp4``, ``transfer.mp4``,
#: ``slow.mp4`` and ``fast.gif`` only with animations; the fast design and the duel only
#: where they exist for the robot).
#: The demo's stages in order, with their shares of the run in percent (measured on the
#: 2-core machine with animations: 380 s under load, 44 % of it the regions); the
#: progress bar's ETA follows them.
DEMO_STAGES: dict[str, float] = {
    "the section 7 table": 0.5,
    "regions of attraction": 45.0,
    "paper against ours": 0.5,
    "the transfer (1.9)": 6.0,
    "the move on the floor": 9.0,
    "robots within +-20 %": 18.0,
    "figures and animations": 24.0,
    "writing the files": 0.5,
}
DEMO_FILES: tuple[str, ...] = (
    "report.html",
    "regions.png",
    "transfer.png",
    "slow.png",
    "fast.png",
    "compare.mp4",
    "transfer.mp4",
    "slow.mp4",
    "fast.gif",
)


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


def _factor(params: RobotParams, exaggeration: float | None, *states) -> float:
    """The given factor, or the automatic one that fits every recording of a scene."""
    from .viz.geometry import choose_exaggeration

    if exaggeration is not None:
        return float(exaggeration)
    return min(choose_exaggeration(params, x) for x in states)


def _panel(run, title: str | None = None):
    """A recording of :mod:`equilibrist.findings` as a panel that says how it ended."""
    from .viz.animate import Panel

    return Panel(title or run.name, run.t, run.states, run.u, note=run.ending)


def _claim_title(section7: bool, claim: float, limit: float) -> str:
    """The headline: the paper's printed claim for section 7, the exact (5.18) for
    another robot (the paper claims nothing about it), against the limit."""
    whose = "The paper's region (5.18)" if section7 else "The region (5.18) for this robot"
    r = claim / limit
    if r >= 1.05:
        return f"{whose} is {r:.1f} times too large"
    if r <= 1 / 1.05:
        return f"{whose} is {1 / r:.1f} times smaller than what can be recovered"
    return f"{whose} is about the limit of what can be recovered"


def _robust_text(robust, params: RobotParams, section7: bool) -> tuple[str, str]:
    """Title and text of the robustness finding."""
    p = robust.tolerance

    def cell(which: str, name: str) -> str | None:
        r = robust.row(which, name)
        if r is None or r["success_recoverable"] is None:
            return None
        lo, hi = r["ci_recoverable"]
        bad = {k: v for k, v in r["counts"].items() if v and k != "converged"}
        why = ", ".join(f"{v} {OUTCOME_WORDS.get(k, k)}" for k, v in bad.items())
        return f"{name} {r['success_recoverable']:.1%} [{lo:.1%}, {hi:.1%}]" + (
            f" ({why})" if why and r["success_recoverable"] < 0.5 else ""
        )

    push = [c for c in (cell("push", n) for n in ROBUST_ORDER) if c]
    text = (
        f"Every design is made for the robot in the file; the robot built differs. On "
        f"{robust.push['monte_carlo']['n']} robots drawn uniformly within +-{p:.0%} on the "
        "twelve uncertain parameters (M, m, J, J_m, J_u, J0, m0, c1, c2, l, a, R), at 1 kHz "
        f"over 40 s, the share of robots recoverable in principle that each design brings "
        f"back from alpha0 = {robust.push_alpha0:g} rad, inside every nominal basin "
        f"[95 % interval]: {'; '.join(push)}."
    )
    far = [c for c in (cell("far", n) for n in ROBUST_ORDER) if c]
    if far:
        text += f" From alpha0 = {robust.far_alpha0:g} rad: {'; '.join(far)}."
    r = robust.row("push", "paper-slow")
    if r is not None:
        k5 = paper_slow_gains(params)[4]
        text += (
            f" The paper's slow design leaves the flywheel c2 - c1 k5 = "
            f"{params.c2 - params.c1 * k5:.3g} N m s of damping"
            + (", so +0.1 % on c2 alone destabilizes it (docs/robustness.md)." if section7 else ".")
        )
    if robust.row("push", "self-tuning") is not None:
        text += (
            " self-tuning learns the robot while it recovers (LQR of a least-squares estimate "
            "of the plant from the measured motion; full state at 500 Hz or more)."
        )
    rows = [robust.row("push", n) for n in ROBUST_ORDER if robust.row("push", n)]

    def score(r: dict) -> tuple[float, float]:
        f = robust.row("far", r["controller"])
        return (r["success_recoverable"] or 0.0, (f or {}).get("success_recoverable") or 0.0)

    best = max(rows, key=score)
    paper = [r for r in rows if r["controller"] in ("paper-slow", "paper-fast")]
    far = robust.row("far", best["controller"])
    title = f"Within +-{p:.0%}: {best['controller']} recovers {best['success_recoverable']:.0%}"
    title += "" if far is None else f" from a small push, {far['success_recoverable']:.0%} from "
    title += "" if far is None else f"{robust.far_alpha0:g} rad"
    if paper:
        worst = max(r["success_recoverable"] or 0.0 for r in paper)
        title += f"; the paper's designs at most {worst:.0%}"
    return title, text


#: Outcome names as words, for counts.
OUTCOME_WORDS = {"timeout": "still settling", "floor": "on the floor", "fallen": "fallen"}
#: Order of the controllers in the robustness finding.
ROBUST_ORDER = ("paper-slow", "paper-fast", "saturation-aware", "robust", "self-tuning")


def _region_texts(region, section7: bool) -> list[tuple[str, str]]:
    lim = region.limits
    (pa, pb), (ea, eb), (na, nb) = lim["paper"], lim["paper_exact"], lim["null_controllable"]
    out = [
        (
            _claim_title(section7, pa if section7 else ea, na),
            f"(5.18) with the coefficients as printed admits |alpha0| < {pa:.4g} rad and "
            f"|beta0| < {pb:.4g} rad (with exact coefficients {ea:.4g} and {eb:.4g}). No "
            f"controller at all brings the robot back from beyond the null-controllable "
            f"limit of the plant with its motor, |alpha0| < {na:.4g} rad, |beta0| < "
            f"{nb:.4g} rad (others zero): (5.18) ignores the motor's back-EMF, which "
            f"caps the flywheel's speed at |c1| u0 / c2 = "
            f"{abs(region.params.c1) * region.params.u0 / region.params.c2:.3g} rad/s.",
        )
    ]
    names = ", ".join(
        f"{n} {a:.4g} rad ({a / na:.1%} of the limit)" for n, (a, _) in region.largest.items()
    )
    best_p, best_o = region.paper_best, region.ours_best
    if best_p is not None and best_o is not None:
        gain = region.largest[best_o][0] / region.largest[best_p][0]
        head = f"Our designs recover {gain:.1f} times further than the paper's"
    else:
        head = "Measured regions"
    missing = "".join(f" {n}: {why}." for n, why in region.missing.items())
    horizons = ", ".join(f"{n} {h:g} s" for n, h in region.horizons.items())
    out.append(
        (
            head,
            f"Largest |alpha0| (others zero) each controller brings back to rest on the "
            f"nonlinear model, saturated at {region.params.u0:g} V, sampled at 1 kHz "
            f"(bisection to 1e-3): {names}. Horizons, three linear settling times: "
            f"{horizons}.{missing}",
        )
    )
    return out


def run_demo(
    params: RobotParams | None = None,
    *,
    out_dir: str | os.PathLike[str] = "equilibrist-out",
    alpha0_slow: float = 0.002,
    alpha0_fast: float = 0.0005,
    animations: bool = True,
    robot_name: str | None = None,
    exaggeration: float | None = None,
    robustness: bool = True,
    progress: bool | Stages = False,
) -> DemoResult:
    """Compute the findings, run the robot, and write the report, plots and animations.

    Everything is computed first and written at the end, all files together
    (:func:`equilibrist.fileio.write_files`): a refused robot or a failed step leaves
    nothing on disk.

    Parameters
    ----------
    params
        The robot (default: section 7).  For another robot the table shows its values
        without comparing them with the paper's printed ones, and the findings are
        that robot's; if it fails criterion (4.6) the k4 = 0 design does not exist,
        and the report says why.
    out_dir
        Output folder (created if missing).
    alpha0_slow, alpha0_fast
        Initial tilt (rad) of the small-push runs of the slow and the fast (k4 = 0)
        paper controller; both start at rest inside each controller's region for the
        section 7 robot.
    animations
        Also write the MP4/GIF files (the report's player has every scene anyway).
    robot_name
        How the report names a robot other than section 7's (e.g. its file).
    exaggeration
        Draw alpha and beta this many times larger in the player and the animations,
        labelled on every frame; None (default) chooses per scene the largest round
        factor that keeps the picture physical
        (:func:`~equilibrist.viz.geometry.choose_exaggeration`), 1 for a fall.
    robustness
        Run the designs on robots within +-20 % of this one
        (:func:`~equilibrist.findings.robustness_finding`, a few seconds) and show it.
    progress
        Show a progress bar through the stages of :data:`DEMO_STAGES` on stderr (or a
        :class:`~equilibrist.progress.Stages` of those stages to report to).

    Raises
    ------
    DesignError
        If even the slow design cannot be realised for this robot.
    """
    from . import findings as fnd
    from .viz.geometry import exaggerate

    params = params or RobotParams()
    if exaggeration is not None:
        exaggerate(np.zeros(6), exaggeration)  # refused before any work
    stages = progress if isinstance(progress, Stages) else Stages(progress, "demo", DEMO_STAGES)
    with stages:
        return _demo(
            stages,
            fnd,
            params,
            out_dir=out_dir,
            alpha0_slow=alpha0_slow,
            alpha0_fast=alpha0_fast,
            animations=animations,
            robot_name=robot_name,
            exaggeration=exaggeration,
            robustness=robustness,
        )


def _demo(
    stages: Stages,
    fnd,
    params: RobotParams,
    *,
    out_dir,
    alpha0_slow,
    alpha0_fast,
    animations,
    robot_name,
    exaggeration,
    robustness,
) -> DemoResult:
    """:func:`run_demo`'s work, stage by stage (:data:`DEMO_STAGES`)."""
    from .design.paper import criterion_46, z_c_bar
    from .reproduce import is_section7
    from .viz import trajectory_png
    from .viz.animate import Panel, animation_bytes, comparison_bytes
    from .viz.region_plot import basins_png
    from .viz.report import Finding, Scene, report_html

    stages.start("the section 7 table")
    section7 = is_section7(params)
    rows = reproduce(params)
    slow_k = paper_slow_gains(params)
    fast = k4_zero_design(params, PAPER_FAST_BASE_POLES) if criterion_46(params) else None

    # ---- the findings
    stages.start("regions of attraction")
    region = fnd.region_finding(params)
    stages.start("paper against ours")
    duel = fnd.duel(params, region)
    stages.start("the transfer (1.9)")
    transfer = fnd.transfer_finding(params, region)
    stages.start("the move on the floor")
    move = fnd.move_finding(params)
    stages.start("robots within +-20 %")
    robust = fnd.robustness_finding(params, region, duel) if robustness else None
    stages.start("figures and animations")

    content: dict[str, bytes] = {}
    scenes: dict[str, Scene] = {}
    findings: list[Finding] = []
    texts = _region_texts(region, section7)
    content["regions.png"] = basins_png(region)
    findings.append(Finding(*texts[0], plot=content["regions.png"]))
    if duel is not None:
        name = f"{duel.paper.name} vs {duel.ours.name} from alpha0 = {duel.start[0]:g} rad"
        k = _factor(params, exaggeration, duel.paper.states, duel.ours.states)
        scenes[name] = Scene(
            (_panel(duel.paper), _panel(duel.ours)),
            exaggeration=k,
            caption=f"Same start, same 12 V: {duel.paper.name} {duel.paper.ending}; "
            f"{duel.ours.name} {duel.ours.ending}.",
        )
        findings.append(Finding(*texts[1], scene=name))
        findings.append(
            Finding(
                f"From alpha0 = {duel.start[0]:g} rad the paper's design fails, ours recovers",
                f"Both start at rest tilted by {duel.start[0]:g} rad "
                f"({np.degrees(duel.start[0]):.2f} degrees), "
                f"{duel.start[0] / region.limits['null_controllable'][0]:.0%} of the "
                f"limit. {duel.paper.name}: {duel.paper.ending} (peak |u| "
                f"{duel.paper.peak_u:.3g} V). {duel.ours.name}: {duel.ours.ending} (peak "
                f"|u| {duel.ours.peak_u:.3g} V).",
                scene=name,
            )
        )
        if animations:
            content["compare.mp4"] = comparison_bytes(
                ".mp4",
                params,
                list(scenes[name].panels),
                fps=15,
                speed=1.0,
                size=(560, 420),
                exaggeration=k,
            )
    else:
        findings.append(Finding(*texts[1]))
    if transfer is not None:
        tr = transfer.run
        name = f"transfer alpha0 = {transfer.alpha0:g} -> {-transfer.alpha0:g} rad"
        k = _factor(params, exaggeration, tr.states)
        scenes[name] = Scene(
            (_panel(tr, f"transfer, {transfer.controller} at {transfer.rate:g} Hz"),),
            exaggeration=k,
            caption=f"The harmonic transfer (1.9) at omega = {transfer.omega:g} rad/s, then "
            "the feedback alone brings the robot to rest.",
        )
        ref = transfer.reference
        content["transfer.png"] = trajectory_png(
            params,
            tr.t,
            tr.states,
            tr.u,
            title=f"{name}, omega = {transfer.omega:g} rad/s: closed loop against the reference",
            reference=None if ref is None else (ref.t, ref.state, ref.u),
            phases=None if ref is None else ref.phases,
        )
        findings.append(
            Finding(
                f"The transfer (1.9) in closed loop within {params.u0:g} V",
                f"alpha0 = {transfer.alpha0:g} -> {-transfer.alpha0:g} rad at omega = "
                f"{transfer.omega:g} rad/s (omega from {transfer.omega_range[0]:.3g} to "
                f"{transfer.omega_range[1]:.3g} rad/s fits 85 % of u0 and of the no-load "
                f"speed), tracked by {transfer.controller} at {transfer.rate:g} Hz with "
                f"{transfer.delay} sample of delay on the nonlinear model: beta increment "
                f"{transfer.increment_closed_loop:.4f} rad against "
                f"{transfer.increment_nonlinear:.4f} for the exact solution of the full "
                f"model ({transfer.error:.1%}) and {transfer.increment_1_11:.4f} by (1.11); "
                f"peak |u| {transfer.peak_u_motion:.3g} V during the motion; {tr.ending}.",
                plot=content["transfer.png"],
                scene=name,
            )
        )
        if animations:  # the whole run: the motion, then the feedback brings it to rest
            content["transfer.mp4"] = animation_bytes(
                ".mp4",
                params,
                tr.t,
                tr.states,
                tr.u,
                fps=20,
                speed=1.0,
                title=f"transfer (1.9), then the feedback alone: {tr.t[-1]:.1f} s",
                exaggeration=k,
            )
    if move is not None:
        mr = move.run
        name = f"move the floor position to {move.target * 1e3:.3g} mm"
        k = _factor(params, exaggeration, mr.states)
        scenes[name] = Scene(
            (_panel(mr, f"move, {fnd.TRANSFER_LOOP[0]} at {fnd.TRANSFER_LOOP[1]:g} Hz"),),
            exaggeration=k,
            caption=f"O' goes to {move.target * 1e3:.3g} mm, stays {move.hold:g} s and comes "
            "back: no other position can be kept.",
        )
        findings.append(
            Finding(
                "The robot moves on the floor, but cannot stay away from 0",
                f"O' is brought to {move.target * 1e3:.3g} mm and held there (mean "
                f"{move.held * 1e3:.4g} mm over {move.hold:g} s), then brought back: "
                f"{mr.ending}. Farther does not fit 85 % of u0 and of the no-load speed "
                f"with {move.pulse:g} s pulses; the robot can be brought back from "
                f"{move.recoverable * 1e3:.3g} mm at most (2 R times the beta limit); the "
                f"board alone would allow {move.board * 1e3:.0f} mm. No position but 0 can "
                "be kept: the floor position is a function of alpha and beta (1.1) and "
                "the only equilibrium is alpha = beta = 0, so holding O' elsewhere needs "
                "the flywheel to keep accelerating; at this target it reaches 85 % of its "
                f"no-load speed after {move.longest_hold:.2g} s.",
                scene=name,
            )
        )

    if robust is not None:
        findings.append(Finding(*_robust_text(robust, params, section7)))

    # ---- the paper's two designs from a small push
    b_slow, t_s, x_s, u_s = _run(params, slow_k, alpha0_slow, region.horizons["paper-slow"])
    content["slow.png"] = trajectory_png(
        params, t_s, x_s, u_s, title=f"paper-slow from alpha0 = {alpha0_slow} rad"
    )
    outcomes = {"paper-slow": b_slow.outcome_names[0]}
    k_s = _factor(params, exaggeration, x_s)
    scenes[f"paper-slow from alpha0 = {alpha0_slow} rad"] = Scene(
        (Panel("paper-slow", t_s, x_s, u_s),), exaggeration=k_s
    )
    who = "Section 7 robot." if section7 else f"Robot {robot_name or '(given)'}."
    intro = (
        f"{who} What the paper claims, what is true, and the robot moving: every number "
        "below was computed by this run, on the nonlinear model (1.6) with the drive "
        "(4.1) and the saturated law (4.5)."
    )
    desc = (
        f"paper-slow (poles -1 ... -1.04) from alpha0 = {alpha0_slow} rad: "
        f"{outcomes['paper-slow']} at t = {b_slow.t_event[0]:.2f} s; "
    )
    if fast is not None:
        b_fast, t_f, x_f, u_f = _run(
            params, fast.gains, alpha0_fast, region.horizons.get("paper-fast", 10.0)
        )
        content["fast.png"] = trajectory_png(
            params, t_f, x_f, u_f, title=f"paper-fast from alpha0 = {alpha0_fast} rad"
        )
        outcomes["paper-fast"] = b_fast.outcome_names[0]
        k_f = _factor(params, exaggeration, x_f)
        scenes[f"paper-fast from alpha0 = {alpha0_fast} rad"] = Scene(
            (Panel("paper-fast", t_f, x_f, u_f),), exaggeration=k_f
        )
        desc += (
            f"paper-fast (k4 = 0, chi = {fast.chi:.4f}) from alpha0 = {alpha0_fast} rad: "
            f"{outcomes['paper-fast']} at t = {b_fast.t_event[0]:.2f} s. "
        )
    else:
        desc += (
            f"no paper-fast: criterion (4.6) fails for this robot (z'_c = {params.z_c:.4g} m "
            f"<= z-bar'_c = {z_c_bar(params):.4g} m), so no design with k4 = 0 exists. "
        )
    desc += "Nonlinear model (1.6), drive (4.1), saturated law (4.5), 1 kHz sampled control."
    if animations:
        content["slow.mp4"] = animation_bytes(
            ".mp4",
            params,
            t_s,
            x_s,
            u_s,
            fps=15,
            speed=2.0,
            title="paper-slow, 2x",
            exaggeration=k_s,
        )
        if fast is not None:
            content["fast.gif"] = animation_bytes(
                ".gif",
                params,
                t_f,
                x_f,
                u_f,
                fps=10,
                speed=0.5,
                size=(480, 360),
                title="paper-fast, half speed",
                exaggeration=k_f,
            )
    pngs = (("paper-slow", "slow.png"), ("paper-fast", "fast.png"))
    plots = {f"{n} from a small push": content[f] for n, f in pngs if f in content}
    findings.append(
        Finding(
            "The paper's two designs from a small push",
            desc,
            scene=f"paper-slow from alpha0 = {alpha0_slow} rad",
        )
    )
    content["report.html"] = report_html(
        params,
        repro_rows=rows,
        scenes=scenes,
        findings=findings,
        plots=plots,
        robustness=None if robust is None else robust.push,
        description=intro,
    ).encode("utf-8")
    stages.start("writing the files")
    order = [n for n in DEMO_FILES if n in content]
    out = Path(out_dir)
    with output_folder(out):
        written = write_files({out / n: content[n] for n in order})
    files = dict(zip(order, written, strict=True))
    return DemoResult(
        out_dir=out,
        files=files,
        outcomes=outcomes,
        table=format_table(rows),
        findings=tuple((f.title, f.text) for f in findings),
        region=region,
        duel=duel,
        transfer=transfer,
        move=move,
        robust=robust,
    )
