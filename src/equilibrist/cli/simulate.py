"""``equilibrist simulate``: a thin command over :func:`equilibrist.sim.simulate`.

Invalid options raise :class:`~equilibrist.errors.ParameterError` naming the option,
its value and the allowed range, before anything is simulated or written.

A linear law (``--controller`` of the registry, or ``--gains``) with ideal sensors runs
on the batched engine.  With any of the measurement options (``--measurement``,
``--estimator``, ``--noise``, ``--encoder-noise``, ``--camera-*``, ``--seed``), or a
controller with its own state (``mpc``), the run goes through
:func:`equilibrist.sim.loop.simulate_loop` instead: ideal sensors or the section 6
camera (:class:`~equilibrist.sim.measurement.CameraMeasurement`), and the law on the
measured state, on finite-difference velocities or on an observer's estimate
(:mod:`equilibrist.sim.controllers`).  That path needs ``--rate``.
"""

from __future__ import annotations

import argparse
import math

from ..errors import ParameterError
from ..errors import require as _require
from ..registry import get_controller
from ._common import (
    CAMERA_OPTIONS,
    MAX_DURATION,
    SPELLING,
    Outputs,
    add_controller_option,
    add_held_option,
    add_measurement_options,
    add_out_option,
    add_run_options,
    announce_compile,
    check_initial_state,
    check_step_once,
    controller_law,
    held_band_of,
    held_summary,
    limits_of,
    loop_setup,
    robot,
    sampling_of,
    step_checked,
    suite_of,
    trajectory_files,
)

__all__ = ["register", "run"]

#: ``--save-every`` when not given (fewer for runs shorter than this many steps).
_DEFAULT_SAVE_EVERY = 10
#: ``--out`` when not given.
DEFAULT_OUT = "sim-out"
#: The files ``simulate`` writes; the PNG only without ``--no-plot``.
_OUTPUT_NAMES = ("trajectory.csv", "trajectory.npz", "summary.json", "trajectory.png")


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``simulate`` sub-command."""
    p = sub.add_parser(
        "simulate",
        parents=[common],
        help="simulate the nonlinear saturated closed loop (1.6), (4.5)",
        description=(
            "Simulate the closed loop: nonlinear model (1.6) with the drive (4.1), "
            "saturated voltage law (4.5), optionally sampled, delayed and quantized; "
            "writes trajectory.csv, trajectory.npz, summary.json and trajectory.png."
        ),
    )
    add_controller_option(p, linear_only=False)
    for name, helptext in (
        ("--alpha0", "initial board angle, rad (default 0.002)"),
        ("--beta0", "initial rolling angle, rad (default 0)"),
        ("--alpha-dot0", "initial alpha', rad/s (default 0)"),
        ("--beta-dot0", "initial beta', rad/s (default 0)"),
        ("--phi-dot0", "initial flywheel speed phi', rad/s (default 0)"),
    ):
        p.add_argument(
            name, type=float, default=0.002 if name == "--alpha0" else 0.0, help=helptext
        )
    add_run_options(p, duration=20.0, rate=None)
    add_measurement_options(p)
    add_held_option(p)
    p.add_argument(
        "--save-every",
        type=int,
        default=None,
        help=f"record every n-th step (default {_DEFAULT_SAVE_EVERY}, at most the number of steps)",
    )
    g = p.add_argument_group("identification runs")
    g.add_argument(
        "--schedule",
        default=None,
        metavar="FILE",
        help="play an identification run designed by `equilibrist experiment` (its "
        "controller, observer, excitation, rate, step and duration) on the robot of --params",
    )
    g.add_argument(
        "--log",
        default=None,
        metavar="NAME",
        help="also write the recorded run (what identify reads: t, u, the measurement, "
        "the true state) as NAME in --out, .csv or .npz; runs the sampled loop",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``simulate`` and print the outcome and the files written; returns 0.

    Every option is checked, and the output folder too, before the simulation starts;
    the files are written all or none, and the folder is created only then.

    Raises
    ------
    ParameterError
        For an invalid option, naming it, its value and what is allowed.
    OutputError
        If ``--out`` cannot hold the files (nothing is left written).
    """
    params = robot(args)
    schedule = _schedule(args)
    log_name = _log_name(args)
    _require(
        "--duration",
        args.duration,
        math.isfinite(args.duration) and 0 < args.duration <= MAX_DURATION,
        f"in (0, {MAX_DURATION:g}] s",
    )
    if args.gains is None:  # an unknown name is refused before the simulation is imported
        get_controller(args.controller, option="--controller")
    sampling = sampling_of(args, params, suite=suite_of(args))
    band = held_band_of(args)
    limits = limits_of(args)
    x0 = [args.alpha0, args.beta0, 0.0, args.alpha_dot0, args.beta_dot0, args.phi_dot0]
    check_initial_state(args, params, limits)
    from ..sim.options import Convergence, plan_run
    from ..sim.results import Outcome

    plan = plan_run(args.duration, sampling, spelling=SPELLING)
    save_every = args.save_every
    if save_every is None:
        save_every = max(1, min(_DEFAULT_SAVE_EVERY, plan.n_steps))
    plan = plan_run(args.duration, sampling, save_every=save_every, spelling=SPELLING)
    duration = plan.n_steps * sampling.dt
    runtime = (
        args.gains is None and not get_controller(args.controller, option="--controller").engine
    )
    loop = runtime or _uses_loop(args) or schedule is not None or log_name is not None
    law = None
    if loop:
        controller, measurement = loop_setup(args, params, sampling, schedule=schedule)
    else:
        _, gains, law = controller_law(args, params, rate=sampling.rate)
    step_warnings = check_step_once(
        params, None if loop else gains, sampling, force=args.force_step
    )
    names = _OUTPUT_NAMES if not args.no_plot else _OUTPUT_NAMES[:-1]
    out = Outputs(args.out, (*names, *([log_name] if log_name else [])))
    announce_compile(method=sampling.method)
    with step_checked():
        if loop:
            from ..sim.loop import simulate_loop

            batch = simulate_loop(
                params,
                x0,
                controller,
                measurement=measurement,
                duration=duration,
                sampling=sampling,
                limits=limits,
                # an identification run lasts its duration: it never counts as converged
                convergence=Convergence(tol=0.0) if schedule is not None else Convergence(),
                save_every=save_every,
                seed=args.seed if args.seed is not None else 0,
                record_samples=log_name is not None,
            )
        else:
            from ..sim.engine import simulate

            batch = simulate(
                params,
                x0,
                gains=gains,
                duration=duration,
                sampling=sampling,
                limits=limits,
                save_every=save_every,
                law=law,
            )
    name = Outcome(int(batch.outcome[0])).label
    print(f"outcome: {name} at t = {batch.t_event[0]:.3f} s")
    held_info = held_summary(batch, band)
    h = held_info["runs"][0]
    if h["alpha_max"] is None:  # stopped before the window: converged, or failed
        how = "converged" if name == "converged" else f"{name} before the last {band.window:g} s"
        print(f"held: {'yes' if h['held'] else 'no'} ({how})")
    else:
        print(
            f"held: {'yes' if h['held'] else 'no'} (last {band.window:g} s: |alpha| <= "
            f"{h['alpha_max']:.3g} rad, |beta| <= {h['beta_max']:.3g} rad, voltage "
            f"{h['voltage_mean']:.3g} V mean, {h['voltage_rms']:.3g} V RMS fluctuation; "
            f"band {band.alpha_band:g} rad, {band.beta_band:g} rad, {band.voltage_rms:g} V)"
        )
    files = trajectory_files(
        batch, plot=not args.no_plot, warnings=step_warnings, extra={"held": held_info}
    )
    if log_name is not None:
        log = batch.samples.log(source="equilibrist simulate")  # type: ignore[union-attr]
        files[log_name] = log.csv_bytes() if log_name.lower().endswith(".csv") else log.npz_bytes()
    out.write(files)
    return 0


#: Options the schedule sets, with their defaults (given otherwise, they must agree).
_SCHEDULE_SETS = (("--rate", "rate", None), ("--dt", "dt", 1e-3), ("--duration", "duration", 20.0))


def _schedule(args: argparse.Namespace):
    """The schedule of ``--schedule`` (None without it), its settings applied to ``args``.

    The schedule fixes the controller, the observer, the rate, the step and the
    duration; ``--rate``, ``--dt`` and ``--duration`` may be given only with its values,
    ``--gains``, ``--controller``, ``--estimator``, ``--delay`` and ``--quantization`` not
    at all.
    """
    if args.schedule is None:
        return None
    from ..ident.experiment import load_schedule

    if not str(args.schedule).strip():
        raise ParameterError("`--schedule` must name a schedule file", field="--schedule")
    schedule = load_schedule(args.schedule)
    for option, given in (
        ("--gains", args.gains is not None),
        ("--controller", args.controller != "paper-slow"),
        ("--estimator", args.estimator is not None),
        ("--delay", args.delay != 0),
        ("--quantization", args.quantization != 0.0),
    ):
        if given:
            raise ParameterError(
                f"`{option}` cannot be used with --schedule: the schedule sets the controller "
                "and its sampling",
                field=option,
            )
    for option, attr, default in _SCHEDULE_SETS:
        value, wanted = getattr(args, attr), getattr(schedule, attr)
        if value is not None and value != default and not math.isclose(value, wanted):
            raise ParameterError(
                f"`{option}` = {value!r} disagrees with the schedule's {wanted!r}; leave it out",
                field=option,
                value=value,
            )
        setattr(args, attr, wanted)
    return schedule


def _log_name(args: argparse.Namespace) -> str | None:
    """``--log``: a plain file name ending in .csv or .npz (it goes into --out)."""
    name = args.log
    if name is None:
        return None
    from pathlib import PurePath

    ok = (
        bool(str(name).strip())
        and PurePath(name).name == name
        and name not in (".", "..")
        and name.lower().endswith((".csv", ".npz"))
        and name not in _OUTPUT_NAMES
    )
    _require(
        "--log",
        name,
        ok,
        "a file name ending in .csv or .npz, without folders (it is written into --out) "
        f"and none of {', '.join(_OUTPUT_NAMES)}",
    )
    return name


def _uses_loop(args: argparse.Namespace) -> bool:
    names = ("measurement", "estimator", "seed", "sensors", *(a for a, _ in CAMERA_OPTIONS))
    return any(getattr(args, a, None) is not None for a in names)
