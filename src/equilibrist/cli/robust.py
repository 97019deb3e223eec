"""``equilibrist robust`` and ``equilibrist robust-design``: robots that are not nominal.

``robust`` runs :func:`equilibrist.robust.analysis.robust_analysis` (Monte Carlo over
robots drawn from the robot file's ``[tolerance]`` table, initial states and sensor
errors, on the engine, resumable, optionally on Dask) and writes robust.json,
robust.md, robust.csv (one row per run), sweep.csv and robust.png (success against the
uniform tolerance p).  ``robust-design`` runs the scenario optimization of the ``robust``
gains (:func:`equilibrist.robust.design.design_robust`) for the robot file and stores
them where the registry finds them (:func:`equilibrist.design.robust.store_design`).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from typing import Any

from ..errors import ParameterError
from ..fileio import json_bytes
from ..registry import controller_names
from ._common import (
    DEFAULT_BOX,
    Outputs,
    add_dask_options,
    add_held_option,
    add_out_option,
    add_run_options,
    add_suite_option,
    box,
    camera_sampling,
    check_step_once,
    count,
    float_list,
    held_band_of,
    limits_of,
    name_list,
    note,
    robot_and_tolerances,
    sampling_of,
    suite_of,
)

__all__ = ["register"]

#: Controllers of ``robust --sensors`` when none are named.
FEEDBACK_CONTROLLERS = ("robust", "robust-output", "robust-integral")
#: ``--out`` when not given.
DEFAULT_OUT = "robust-out"
DEFAULT_DESIGN_OUT = "robust-design-out"


def _fraction(text: str) -> float:
    try:
        v = float(text)
    except ValueError:
        v = math.nan
    if not (math.isfinite(v) and 0 < v < 1):
        raise argparse.ArgumentTypeError(
            f"expected a relative tolerance in (0, 1), e.g. 0.2 for +-20 %, got {text!r}"
        )
    return v


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    from ..names import MAX_STATES
    from ..names import ROBUST_CONTROLLERS as DEFAULT_CONTROLLERS
    from ..names import ROBUST_SWEEP as DEFAULT_SWEEP

    p = sub.add_parser(
        "robust",
        parents=[common],
        help="Monte Carlo over robots within tolerance: success, sensitivity, margins",
        description="How do controllers designed for the robot in the file fare on robots "
        "drawn from its [tolerance] table (default: +-20 % uniform on M, m, J, J_m, J_u, J0, "
        "m0, c1, c2, l, a, R of the section 7 robot)? Success with exact intervals, outcome "
        "classes, the share recoverable in principle and the success among those, the "
        "parameters that hurt most, linear margins at the plant input, and success against "
        "a uniform tolerance p. Chunks are kept in OUT/chunks, so an interrupted run resumes.",
    )
    add_run_options(p, duration=40.0, rate=1000.0)
    p.add_argument(
        "--controllers",
        type=name_list(controller_names(), "registered controllers"),
        default=None,
        metavar="NAME,...",
        help="comma-separated registered laws; without --sensors the engine runs them "
        f"(linear and self-tuning; default {','.join(DEFAULT_CONTROLLERS)}), with "
        f"--sensors any law (default {','.join(FEEDBACK_CONTROLLERS)})",
    )
    add_suite_option(
        p,
        what="see the robots through it in the sampled loop and report held and converged "
        "with Wilson intervals (robust.json, robust.md); a camera suite sets the rate and delay",
    )
    add_held_option(p)
    p.add_argument(
        "--tolerance",
        type=_fraction,
        default=None,
        metavar="P",
        help="uniform +-P on the twelve parameters instead of the file's [tolerance] table",
    )
    p.add_argument(
        "--n", type=count, default=2000, help=f"robots, 1 to {MAX_STATES:.0e} (default 2000)"
    )
    p.add_argument("--seed", type=int, default=1, help="seed of the draws, >= 0 (default 1)")
    p.add_argument(
        "--alpha0", type=float, default=0.02, help="initial tilt from rest, rad (default 0.02)"
    )
    p.add_argument(
        "--box",
        type=box,
        default=None,
        metavar="NAME=LO:HI,...",
        help=f"draw each run's initial state in this box instead of --alpha0, e.g. {DEFAULT_BOX}",
    )
    p.add_argument(
        "--camera",
        action="store_true",
        help="the static errors of the section 6 camera of `compare` (misalignment: alpha "
        "bias -1 mrad, beta +15 mrad; 2 %% / 1 %% scale errors); use with --rate 100 --delay 1. "
        "A bias leaves the flywheel spinning (erratum E4), so a run then counts as converged "
        "inside compare's loose ball (|angles|, |rates| <= 0.02, |phi'| <= 3 rad/s for 2 s)",
    )
    p.add_argument(
        "--sweep",
        type=float_list(None, "tolerances p in (0, 1)"),
        default=list(DEFAULT_SWEEP),
        metavar="P,...",
        help=f"uniform tolerances of the success-against-p curve (default "
        f"{','.join(f'{v:g}' for v in DEFAULT_SWEEP)}; 0 alone: no sweep)",
    )
    p.add_argument(
        "--sweep-n", type=count, default=1000, help="robots per sweep point (default 1000)"
    )
    p.add_argument(
        "--level",
        type=float,
        default=0.99,
        help="success level among recoverable runs for the largest p (default 0.99)",
    )
    p.add_argument(
        "--margins-n", type=count, default=200, help="robots for the margin spread (default 200)"
    )
    add_out_option(p, DEFAULT_OUT)
    add_dask_options(p)
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)

    d = sub.add_parser(
        "robust-design",
        parents=[common],
        help="choose the `robust` gains for a robot file by scenario optimization (minutes)",
        description="Differential evolution over the five gains, each candidate scored on "
        "robots drawn from the file's [tolerance] table on the nonlinear saturated model "
        "(docs/robustness.md). The result is written to OUT/design.json and stored in the "
        "design cache, where `--controller robust` finds it for this robot.",
    )
    d.add_argument(
        "--tolerance",
        type=_fraction,
        default=None,
        metavar="P",
        help="uniform +-P on the twelve parameters instead of the file's table",
    )
    d.add_argument(
        "--n-train",
        type=count,
        default=None,
        help="training robots (default 400; with --sensors 150)",
    )
    d.add_argument(
        "--maxiter",
        type=count,
        default=None,
        help="generations (default 40; with --sensors: Nelder-Mead evaluations per restart, "
        "default 1500)",
    )
    d.add_argument(
        "--seed", type=int, default=None, help="seed of the training robots (with --sensors 11)"
    )
    add_suite_option(
        d,
        what="design the robust-output law for it instead: gains and Kalman filter together "
        "over the tolerance, told the suite's noise at its frame rate (a camera suite with "
        "one frame of latency; design_output_feedback, minutes); written to design.json "
        "and stored where --controller robust-output finds it for this robot",
    )
    d.add_argument(
        "--max-hours",
        type=float,
        default=24.0,
        help="refuse a design estimated to take longer (default 24)",
    )
    add_out_option(d, DEFAULT_DESIGN_OUT)
    d.add_argument(
        "--sampled",
        action="store_true",
        help="the design for slow sampled control (used below 500 Hz): also keep the 100 Hz "
        "loop with one frame of delay stable over robots within half the tolerance",
    )
    d.add_argument("--no-store", action="store_true", help="do not store the design in the cache")
    d.add_argument(
        "--no-progress", action="store_true", help="no progress bar over the generations"
    )
    d.set_defaults(func=run_design)


def _tolerances(args: argparse.Namespace):
    from ..design.robust import ROBUST_PARAMETERS, default_tolerances
    from ..tolerance import uniform_tolerances

    params, tol = robot_and_tolerances(args)
    if args.tolerance is not None:
        tol = uniform_tolerances(args.tolerance, ROBUST_PARAMETERS).check(params)
    elif not tol:
        if args.params is not None:
            raise ParameterError(
                f"`--params` {args.params!r} has no [tolerance] table: add one or give "
                "--tolerance P",
                field="--params",
            )
        tol = default_tolerances()
    return params, tol


def _csv(header: list[str], rows: list[list[Any]]) -> bytes:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    return buf.getvalue().encode()


def run(args: argparse.Namespace) -> int:
    """Run ``equilibrist robust``; every option and ``--out`` are checked before any work."""

    from ..errors import check_seed
    from ..names import MAX_STATES
    from ..robust.analysis import DEFAULT_CONTROLLERS, MonteCarlo, robust_analysis

    params, tol = _tolerances(args)
    check_seed(args.seed, "--seed")
    if args.sensors is not None:
        return _run_sensors(args, params, tol)
    held_band_of(args, through_suite=False)
    if args.controllers is None:
        args.controllers = list(DEFAULT_CONTROLLERS)
    not_engine = [c for c in args.controllers if c not in controller_names(engine_only=True)]
    if not_engine:
        raise ParameterError(
            f"`--controllers` {not_engine[0]!r} runs in the Python loop, not on the engine: "
            f"give --sensors NAME, or engine laws from "
            f"{', '.join(controller_names(engine_only=True))}",
            field="--controllers",
            value=not_engine[0],
        )
    for name, v in (("--n", args.n), ("--sweep-n", args.sweep_n)):
        if not 1 <= v <= MAX_STATES:
            raise ParameterError(f"`{name}` must be in [1, {MAX_STATES:.0e}]: {v}", field=name)
    if args.margins_n < 0:
        raise ParameterError(f"`--margins-n` must be >= 0: {args.margins_n}", field="--margins-n")
    if abs(args.alpha0) >= math.pi / 2 or not math.isfinite(args.alpha0):
        raise ParameterError(f"`--alpha0` must be in (-pi/2, pi/2) rad: {args.alpha0!r}")
    sweep = [] if args.sweep == [0.0] else args.sweep
    for v in sweep:
        if not 0 < v < 1:
            raise ParameterError(f"`--sweep` values must be in (0, 1): {v!r}", field="--sweep")
    if not 0 < args.level <= 1:
        raise ParameterError(f"`--level` must be in (0, 1]: {args.level!r}", field="--level")
    if args.workers is not None and args.workers < 1:
        raise ParameterError(f"`--workers` must be >= 1: {args.workers!r}", field="--workers")
    from ..robust.analysis import check_robots

    check_robots(args.n, len(sweep), args.sweep_n, spelling={"n": "--n", "sweep_n": "--sweep-n"})
    sampling = sampling_of(args, params)
    step_warnings = check_step_once(params, None, sampling, force=args.force_step)
    errors = None
    convergence = None
    if args.camera:
        from ..scenarios import LOOSE_BALL, default_camera

        convergence = LOOSE_BALL
        errors = default_camera(params).biased(params).engine_errors()
    try:
        mc = MonteCarlo(
            n=args.n,
            seed=args.seed,
            initial=(args.alpha0, 0.0, 0.0, 0.0, 0.0, 0.0),
            box=None if args.box is None else (tuple(args.box[0]), tuple(args.box[1])),
            errors=errors,
            duration=args.duration,
            sampling=sampling,
            limits=limits_of(args),
            **({} if convergence is None else {"convergence": convergence}),
        )
    except ParameterError as err:  # the options were checked above but for the box
        raise ParameterError(f"`--box`/`--duration`: {err}", field=err.field) from None
    out = Outputs(
        args.out,
        ("robust.json", "robust.md", "robust.csv", "sweep.csv", "robust.png", "robust.html"),
    )
    with out.working() as folder:  # a refusal inside leaves no folder behind
        res = robust_analysis(
            params,
            tol,
            controllers=args.controllers,
            monte_carlo=mc,
            sweep=sweep,
            sweep_n=args.sweep_n,
            level=args.level,
            n_margins=args.margins_n,
            out_dir=folder / "chunks",
            workers=args.workers,
            scheduler=args.scheduler,
            progress=not args.no_progress,
        )
    from ..viz.report import report_html
    from ..viz.robust_plot import sweep_png

    text = res.to_markdown()
    print(text)
    header, rows = res.csv_rows()
    sweep_rows = [
        [
            r["controller"],
            pt["p"],
            pt["n"],
            pt["n_recoverable"],
            pt["success"],
            pt["success_recoverable"],
            *pt["ci_recoverable"],
        ]
        for r in res.rows
        for pt in r["sweep"]
    ]
    out.write(
        {
            "robust.json": json_bytes({**res.to_json(), "warnings": step_warnings}),
            "robust.md": (text + "\n").encode(),
            "robust.csv": _csv(header, rows),
            "sweep.csv": _csv(
                [
                    "controller",
                    "p",
                    "n",
                    "n_recoverable",
                    "success",
                    "success_recoverable",
                    "ci_low",
                    "ci_high",
                ],
                sweep_rows,
            ),
            "robust.png": sweep_png(res),
            "robust.html": report_html(
                params,
                robustness=res.to_json(),
                title="Robot-equilibrist: robots within tolerance",
            ).encode("utf-8"),
        }
    )
    return 0


def _run_sensors(args: argparse.Namespace, params, tol) -> int:
    """``robust --sensors NAME``: :func:`~equilibrist.robust.feedback.feedback_analysis`."""
    from ..robust.feedback import feedback_analysis

    suite = suite_of(args)
    band = held_band_of(args)
    if abs(args.alpha0) >= math.pi / 2 or not math.isfinite(args.alpha0):
        raise ParameterError(f"`--alpha0` must be in (-pi/2, pi/2) rad: {args.alpha0!r}")
    for option, given in (("--box", args.box is not None), ("--camera", args.camera)):
        if given:
            raise ParameterError(
                f"`{option}` is not used with --sensors (the suite is the sensors; the start "
                "is --alpha0)",
                field=option,
            )
    camera_sampling(args, suite)
    from ..names import MAX_STATES
    from ..robust.analysis import check_robots

    if not 1 <= args.n <= MAX_STATES:
        raise ParameterError(f"`--n` must be in [1, {MAX_STATES:.0e}]: {args.n}", field="--n")
    check_robots(args.n, 0, 0, spelling={"n": "--n"})  # the robots are drawn at once
    controllers = args.controllers or list(FEEDBACK_CONTROLLERS)
    out = Outputs(args.out, ("robust.json", "robust.md"))
    res = feedback_analysis(
        params,
        tol,
        suite,
        controllers=controllers,
        n=args.n,
        seed=args.seed,
        alpha0=args.alpha0,
        duration=args.duration,
        rate=args.rate,
        delay=args.delay,
        progress=not args.no_progress,
        band=band,
    )
    text = res.to_markdown()
    print(text)
    out.write(
        {
            "robust.json": json_bytes(res.to_json()),
            "robust.md": (text + "\n").encode(),
        }
    )
    return 0


def _design_sensors(args: argparse.Namespace, params, tol, suite) -> int:
    """``robust-design --sensors NAME``:
    :func:`~equilibrist.design.output_feedback.design_output_feedback` for the suite."""
    from ..errors import check_seed, require

    require(
        "--sensors",
        suite.name,
        suite.camera is not None and suite.camera.latency_frames == 1,
        "a camera suite with one frame of latency (the co-design models one sample)",
    )
    if args.sampled:
        raise ParameterError(
            "`--sampled` is not used with --sensors (the output-feedback design is for the "
            "suite's camera rate and its frame of latency)",
            field="--sampled",
        )
    seed = 11 if args.seed is None else check_seed(args.seed, "--seed")
    out = Outputs(args.out, ("design.json",))
    import time

    from ..design.output_feedback import design_output_feedback
    from ..registry import design_gains
    from ..scenarios import told_std

    rate = float(suite.camera.rate)
    from ..errors import DesignError

    try:
        center = design_gains("robust", params, rate=rate, option="--params")
    except DesignError:  # no sampled robust design stored for this robot: start from dlqr
        note(
            f"no sampled `robust` design for this robot: the search starts from dlqr at {rate:g} Hz"
        )
        center = design_gains("dlqr", params, rate=rate, option="--params")
    t0 = time.perf_counter()
    note("designing the gains and the filter together (Nelder-Mead; minutes at the defaults)")
    res = design_output_feedback(
        params,
        tol,
        center=center,
        rate=rate,
        outputs=suite.outputs,
        measurement_std=told_std(suite, params),
        n_train=150 if args.n_train is None else args.n_train,
        seed=seed,
        max_evaluations=1500 if args.maxiter is None else args.maxiter,
        tolerance_text=json_bytes(tol.to_toml(), indent=None).decode().strip(),
    )
    stable, worst, volts = res.score
    print(
        "robust-output gains k = "
        + ", ".join(f"{g:.6g}" for g in res.gains)
        + f" for {suite.name}; training: {stable:.1%} of robots linearly stable, worst "
        f"spectral radius {worst:.4f}, nominal noise voltage {volts:.3g} V RMS, "
        f"{time.perf_counter() - t0:.0f} s"
    )
    data = {"law": "robust-output", "sensors": suite.to_toml(), **res.to_json()}
    out.write({"design.json": json_bytes(data)})
    if not args.no_store:
        from ..design.output_feedback import store_design

        path = store_design(params, res)
        if params == type(params)():
            print(
                f"stored {path} (the section 7 robot keeps the shipped design for "
                "--controller robust-output; build this law from design.json)"
            )
        else:
            print(f"stored {path} (--controller robust-output uses it for this robot)")
    return 0


def run_design(args: argparse.Namespace) -> int:
    """Run ``equilibrist robust-design``: optimize, write design.json, store the gains."""
    from dataclasses import replace

    from ..design.robust import store_design
    from ..robust.design import SAMPLED_OPTIONS, DesignOptions, design_robust

    params, tol = _tolerances(args)
    suite = suite_of(args)
    if suite is not None:
        return _design_sensors(args, params, tol, suite)
    changes = {
        k: v
        for k, v in (("n_train", args.n_train), ("maxiter", args.maxiter), ("seed", args.seed))
        if v is not None
    }
    try:
        opts = replace(SAMPLED_OPTIONS if args.sampled else DesignOptions(), **changes)
    except ParameterError as err:
        name = "--" + str(err.field).replace("_", "-")
        raise ParameterError(f"`{name}`: {err}", field=name) from None
    from ..budget import check as budget_check
    from ..robust.design import design_estimate

    if not (math.isfinite(args.max_hours) and args.max_hours > 0):
        raise ParameterError(f"`--max-hours` must be > 0: {args.max_hours!r}", field="--max-hours")
    budget_check(
        design_estimate(opts),
        option="--n-train` x `--maxiter",
        value=f"{opts.n_train} x {opts.maxiter}",
        max_hours=args.max_hours,
        dask=False,
    )
    out = Outputs(args.out, ("design.json",))

    from ..runner import ProgressBar

    with ProgressBar(not args.no_progress, "robust-design", total=opts.maxiter, unit="gen") as bar:

        def progress(gen: int, score: float) -> None:
            bar.describe(f"robust-design: training score {score:.4f}")
            bar.advance(1)

        res = design_robust(params, tol, options=opts, progress=progress)
    data = res.to_json()
    print(
        "robust gains k = "
        + ", ".join(f"{g:.6g}" for g in res.gains)
        + f"; training score {res.score:.4f}, worst linear decay {res.linear_worst:.3g} 1/s, "
        f"{res.seconds:.0f} s"
    )
    out.write({"design.json": json_bytes(data)})
    if not args.no_store:
        path = store_design(params, data, "sampled" if args.sampled else "fast")
        print(f"stored {path}")
    return 0
