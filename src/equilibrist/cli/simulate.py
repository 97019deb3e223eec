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
import sys
import warnings
from contextlib import contextmanager
from typing import TYPE_CHECKING

from ..errors import CoarseStepWarning, ParameterError
from ..errors import require as _require
from ..params import RobotParams
from ..registry import get_controller
from ._common import (
    Outputs,
    add_controller_option,
    add_out_option,
    announce_compile,
    controller_gains,
    controller_law,
    robot,
)

if TYPE_CHECKING:
    from ..sim.controllers import Controller, Reference
    from ..sim.measurement import Measurement
    from ..sim.options import Limits, Sampling

__all__ = ["SPELLING", "check_step_once", "loop_setup", "register", "run"]

_MEASUREMENTS = ("ideal", "camera")
_ESTIMATORS = ("fd", "observer")
#: Default camera geometry z'_1, z'_2, h, k: markers at a quarter and three quarters of
#: the 1 m rod of section 7, the camera 2 m away, the image in metres (k = 1).
_CAMERA_GEOMETRY = (0.25, 0.75, 2.0, 1.0)
#: The camera's list options: attribute, option, value names (for the message) and the
#: default when the option is not given.
_CAMERA_LISTS: tuple[tuple[str, str, str, tuple[float, ...]], ...] = (
    ("camera_geometry", "--camera-geometry", "z1,z2,h,k", _CAMERA_GEOMETRY),
    ("camera_deltas", "--camera-deltas", "d1,d2,d3 (rad)", (0.0, 0.0, 0.0)),
    ("camera_bias", "--camera-bias", "d_alpha,d_beta (rad)", (0.0, 0.0)),
    ("camera_scale", "--camera-scale", "dp_alpha,dp_beta", (0.0, 0.0)),
)
#: Options that only make sense with the camera.
_CAMERA_OPTIONS = (
    ("noise", "--noise"),
    ("encoder_noise", "--encoder-noise"),
    *((attr, option) for attr, option, _, _ in _CAMERA_LISTS),
)
#: How the command spells the fields of the run's option groups.
SPELLING = {
    "dt": "--dt",
    "duration": "--duration",
    "rate": "--rate",
    "delay": "--delay",
    "quantization": "--quantization",
    "save_every": "--save-every",
    "board_half_length": "--board-half-length",
    "mu_board": "--mu-board",
    "mu_floor": "--mu-floor",
    "method": "--method",
    "rtol": "--rtol",
    "atol": "--atol",
}
#: ``--save-every`` when not given (fewer for runs shorter than this many steps).
_DEFAULT_SAVE_EVERY = 10
#: ``--out`` when not given.
DEFAULT_OUT = "sim-out"
#: The files ``simulate`` writes; the PNG only without ``--no-plot``.
_OUTPUT_NAMES = ("trajectory.csv", "trajectory.npz", "summary.json", "trajectory.png")
#: Longest run the command accepts, s (a guard against a mistyped duration).
MAX_DURATION = 3600.0
#: Largest RK4 step the command accepts, s.
MAX_DT = 0.1


def add_run_options(
    p: argparse.ArgumentParser, *, duration: float | None, rate: float | None
) -> None:
    """``--duration --dt --rate --delay --quantization`` and the limits group.

    ``duration`` None: the default horizon follows the controller
    (:func:`equilibrist.region.theory.default_horizon`).
    """
    what = (
        f"{duration:g}"
        if duration is not None
        else "3 x the linear closed loop's settling time from the null-controllable limit, "
        "10 to 600 s: 59 s for paper-slow, 36 s for lqr"
    )
    p.add_argument(
        "--duration", type=float, default=duration, help=f"simulated time, s (default {what})"
    )
    p.add_argument(
        "--dt",
        type=float,
        default=1e-3,
        help="RK4 step, s (default 1e-3); with --method tsit5 the grid of the control "
        "samples and records",
    )
    p.add_argument(
        "--method",
        default="rk4",
        help="integrator: rk4 (fixed step --dt, default) or tsit5 (error-controlled "
        "steps, tolerances --rtol, --atol)",
    )
    p.add_argument(
        "--rtol",
        type=float,
        default=None,
        help="relative tolerance of tsit5 (default 1e-6)",
    )
    p.add_argument(
        "--atol",
        type=float,
        default=None,
        help="absolute tolerance of tsit5, rad and rad/s (default 1e-9)",
    )
    rate_help = "continuous control" if rate is None else f"{rate:g}"
    p.add_argument(
        "--rate",
        type=float,
        default=rate,
        help=f"control rate, Hz, zero-order hold (default {rate_help}"
        + ("" if rate is None else "; 0: continuous control")
        + ")",
    )
    p.add_argument(
        "--delay", type=int, default=0, help="delay in whole control samples (default 0)"
    )
    p.add_argument(
        "--quantization", type=float, default=0.0, help="voltage step, V (default 0: none)"
    )
    g = p.add_argument_group("limits (when the model stops holding)")
    g.add_argument(
        "--board-half-length",
        type=float,
        default=0.5,
        help="half-length of the board, m (default 0.5; inf: no floor/rolled-off checks)",
    )
    g.add_argument(
        "--mu-board",
        type=float,
        default=0.8,
        help="friction coefficient board-cylinder (default 0.8; inf: never slips)",
    )
    g.add_argument(
        "--mu-floor",
        type=float,
        default=0.8,
        help="friction coefficient cylinder-floor (default 0.8; inf: never slips)",
    )


def sampling_of(args: argparse.Namespace, params: RobotParams) -> Sampling:
    """The :class:`~equilibrist.sim.options.Sampling` of the run options, checked."""
    from ..sim.options import Sampling

    _require(
        "--dt", args.dt, math.isfinite(args.dt) and 0 < args.dt <= MAX_DT, f"in (0, {MAX_DT:g}] s"
    )
    _require(
        "--quantization",
        args.quantization,
        math.isfinite(args.quantization) and 0 <= args.quantization <= params.u0,
        f"in [0, u0 = {params.u0:g}] V",
    )
    rate = args.rate if args.rate else None  # 0 or None: continuous control
    if args.rate is not None:
        ok = math.isfinite(args.rate) and args.rate >= 0
        _require("--rate", args.rate, ok, ">= 0 Hz (0: continuous control)")
    return Sampling(
        dt=args.dt,
        rate=rate,
        delay=args.delay,
        quantization=args.quantization,
        method=args.method,
        rtol=args.rtol,
        atol=args.atol,
        spelling=SPELLING,
    )


def check_step_once(params: RobotParams, gains: object, sampling: Sampling) -> None:
    """Refuse an RK4 ``--dt`` at which the linearized loop is unstable, or print one
    line of warning when it integrates a pole more than 1 % off
    (:func:`equilibrist.sim.stepcheck.check_step`), before any work.

    ``gains`` None: the voltage is not the engine's law (the sampled loop).
    """
    import numpy as np

    from ..sim.core import params_matrix
    from ..sim.stepcheck import check_step

    if sampling.adaptive:
        return
    law = sampling.rate is None and gains is not None
    K = None if gains is None else np.asarray(gains, dtype=float).reshape(1, 5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CoarseStepWarning)
        check_step(params_matrix(params, 1), K, dt=sampling.dt, law=law, spelling=SPELLING)
    for w in caught:
        print(f"equilibrist: warning: {w.message}", file=sys.stderr)


@contextmanager
def step_checked():
    """Silence the engine's own :class:`CoarseStepWarning` (the command has said it)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CoarseStepWarning)
        yield


def limits_of(args: argparse.Namespace) -> Limits:
    """The :class:`~equilibrist.sim.options.Limits` of the limits options, checked."""
    from ..sim.options import Limits

    return Limits(
        board_half_length=args.board_half_length,
        mu_board=args.mu_board,
        mu_floor=args.mu_floor,
        spelling=SPELLING,
    )


def add_measurement_options(p: argparse.ArgumentParser) -> None:
    """The measurement group: ideal sensors or the section 6 camera, the estimator."""
    g = p.add_argument_group(
        "measurement (runs the sampled loop; needs --rate)",
        "Lists whose first value is negative need '=': --camera-deltas=-1e-3,0,0.",
    )
    g.add_argument(
        "--measurement",
        default=None,
        help="ideal sensors of the reduced state, or the section 6 camera for alpha, "
        "beta with an encoder for phi'",
    )
    g.add_argument(
        "--estimator",
        default=None,
        help="velocities the sensors do not give: fd (backward differences) or observer "
        "(steady-state Kalman filter); default fd for the camera, none for ideal sensors",
    )
    g.add_argument(
        "--noise",
        type=float,
        default=None,
        metavar="STD",
        help="camera: Gaussian noise on each image coordinate, image units (metres at the "
        "default k = 1)",
    )
    g.add_argument(
        "--encoder-noise", type=float, default=None, metavar="STD", help="noise on phi', rad/s"
    )
    g.add_argument(
        "--camera-geometry",
        default=None,
        metavar="Z1,Z2,H,K",
        help="marker heights z'1 < z'2 (m), camera distance h (m), image scale k "
        f"(default {','.join(map(str, _CAMERA_GEOMETRY))})",
    )
    g.add_argument(
        "--camera-deltas",
        default=None,
        metavar="D1,D2,D3",
        help="camera misalignment rotations delta1..3 of section 6, rad (the estimate "
        "assumes an aligned camera)",
    )
    g.add_argument(
        "--camera-bias",
        default=None,
        metavar="DA,DB",
        help="constant errors d_alpha, d_beta of the angle estimates, rad",
    )
    g.add_argument(
        "--camera-scale",
        default=None,
        metavar="PA,PB",
        help="proportional errors dp_alpha, dp_beta of the angle estimates (each > -1)",
    )
    g.add_argument("--seed", type=int, default=None, help="seed of the noise (default 0)")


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
    from ..sim.options import Convergence, plan_run
    from ..sim.results import Outcome

    params = robot(args)
    schedule = _schedule(args)
    log_name = _log_name(args)
    _require(
        "--duration",
        args.duration,
        math.isfinite(args.duration) and 0 < args.duration <= MAX_DURATION,
        f"in (0, {MAX_DURATION:g}] s",
    )
    sampling = sampling_of(args, params)
    limits = limits_of(args)
    x0 = [args.alpha0, args.beta0, 0.0, args.alpha_dot0, args.beta_dot0, args.phi_dot0]
    _check_initial_state(args, params, limits)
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
    check_step_once(params, None if loop else gains, sampling)
    names = _OUTPUT_NAMES if not args.no_plot else _OUTPUT_NAMES[:-1]
    out = Outputs(args.out, (*names, *([log_name] if log_name else [])))
    announce_compile()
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
    name = Outcome(int(batch.outcome[0])).name.lower()
    print(f"outcome: {name} at t = {batch.t_event[0]:.3f} s")
    files = _outputs(batch, plot=not args.no_plot)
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


def _check_initial_state(args: argparse.Namespace, params: RobotParams, limits: Limits) -> None:
    """Refuse a start that has already ended: fallen, board on the floor, rolled off.

    The library reports such a start as an outcome at t = 0 (a failed trajectory is
    data); on the command line it is a mistake in the options.  The limits are those of
    the run's outcome checks.
    """
    from ..model.contact import board_clearance

    for opt, v in zip(
        ("--alpha0", "--beta0", "--alpha-dot0", "--beta-dot0", "--phi-dot0"),
        (args.alpha0, args.beta0, args.alpha_dot0, args.beta_dot0, args.phi_dot0),
        strict=True,
    ):
        _require(opt, v, math.isfinite(v), "finite")
    alpha0, beta0 = args.alpha0, args.beta0
    R, L = params.R, limits.board_half_length
    if R * abs(beta0) >= L:  # the core's ROLLED_OFF
        raise ParameterError(
            f"`--beta0` = {beta0!r} puts the contact point off the board; with board "
            f"half-length {L:g} m and R = {R:g} m |beta0| must be < {L / R:.4g} rad",
            field="--beta0",
            value=beta0,
        )
    _require("--alpha0", alpha0, abs(alpha0) < limits.fall_angle, "in (-pi/2, pi/2) rad")
    if math.isfinite(L) and board_clearance(params, alpha0, beta0, board_half_length=L) <= 0.0:
        # R (1 + cos a) + R b sin a - L |sin a| > 0  <=>  tan(|a|/2) < R / (L -+ R b)
        upper = 2.0 * math.atan(R / (L - R * beta0))
        lower = -2.0 * math.atan(R / (L + R * beta0))
        allowed = (
            f"|alpha0| must be < {upper:.4g} rad"
            if beta0 == 0.0
            else f"at `--beta0` = {beta0:g} alpha0 must be in ({lower:.4g}, {upper:.4g}) rad"
        )
        raise ParameterError(
            f"`--alpha0` = {alpha0!r} puts the board end through the floor; with board "
            f"half-length {L:g} m {allowed}",
            field="--alpha0",
            value=alpha0,
        )


def _outputs(batch, *, plot: bool) -> dict[str, bytes]:
    """The run's files as bytes, in the order they are reported."""
    from ..sim.io import csv_bytes, npz_bytes, summary_bytes

    files = {
        "trajectory.csv": csv_bytes(batch),
        "trajectory.npz": npz_bytes(batch),
        "summary.json": summary_bytes(batch),
    }
    if plot:
        from ..viz.batch_plot import batch_png, require_matplotlib

        try:
            require_matplotlib()
        except ImportError as err:  # pragma: no cover - depends on the environment
            print(f"note: no plot written ({err})")
        else:
            files["trajectory.png"] = batch_png(batch)
    return files


def _uses_loop(args: argparse.Namespace) -> bool:
    names = ("measurement", "estimator", "seed", *(a for a, _ in _CAMERA_OPTIONS))
    return any(getattr(args, a, None) is not None for a in names)


def loop_setup(
    args: argparse.Namespace,
    params: RobotParams,
    sampling: Sampling,
    *,
    reference: Reference | None = None,
    schedule=None,
) -> tuple[Controller, Measurement]:
    """Controller and measurement for the sampled loop from the measurement options.

    With a ``schedule`` (:class:`~equilibrist.ident.experiment.Schedule`) the controller
    is the schedule's, built on its design robot; without the camera the sensors are
    then ideal alpha, beta and phi' (what its observer expects).

    Returns
    -------
    controller, measurement
        For :func:`equilibrist.sim.loop.simulate_loop`.

    Raises
    ------
    ParameterError
        Naming the option, its value and what is allowed.
    """
    from ..analysis.camera import CameraSetup, MeasurementErrors
    from ..model.linear import REDUCED_STATE_NAMES
    from ..registry import make_controller
    from ..sim.controllers import FiniteDifferenceFeedback, ObserverFeedback, StateFeedback
    from ..sim.measurement import CAMERA_OUTPUTS, CameraMeasurement, IdealMeasurement

    _require(
        "--rate",
        args.rate,
        sampling.rate is not None,
        "given (Hz) with the measurement options or a controller with its own state: "
        "the sensors and the controller are sampled",
    )
    rate = sampling.rate
    kind = "ideal" if args.measurement is None else args.measurement
    _require("--measurement", kind, kind in _MEASUREMENTS, f"one of {', '.join(_MEASUREMENTS)}")
    estimator = args.estimator
    _require(
        "--estimator",
        estimator,
        estimator is None or estimator in _ESTIMATORS,
        f"one of {', '.join(_ESTIMATORS)}",
    )
    if kind != "camera":
        for attr, option in _CAMERA_OPTIONS:
            value = getattr(args, attr)
            _require(option, value, value is None, "used with --measurement camera only")
    if args.seed is not None:
        _require("--seed", args.seed, args.seed >= 0, "an integer >= 0")
    seed = 0 if args.seed is None else args.seed
    for attr, option in (("noise", "--noise"), ("encoder_noise", "--encoder-noise")):
        value = getattr(args, attr)
        if value is not None:
            _require(option, value, math.isfinite(value) and value >= 0, "a finite number >= 0")

    noise_alpha_beta = (0.0, 0.0)
    encoder_noise = args.encoder_noise or 0.0
    if kind == "camera":
        lists = _camera_lists(args)
        z1, z2, h, k = lists["camera_geometry"]
        d1, d2, d3 = lists["camera_deltas"]
        da, db = lists["camera_bias"]
        pa, pb = lists["camera_scale"]
        option = "--camera-geometry"
        try:
            camera = CameraSetup(z1=z1, z2=z2, h=h, k=k)
            option = "--camera-deltas"
            camera = CameraSetup(z1=z1, z2=z2, h=h, k=k, delta1=d1, delta2=d2, delta3=d3)
            option = "--camera-scale"
            errors = MeasurementErrors(d_alpha=da, d_beta=db, dp_alpha=pa, dp_beta=pb)
        except ParameterError as err:
            text = getattr(args, option[2:].replace("-", "_"))
            raise ParameterError(
                f"`{option}` must describe a valid camera: {text!r} ({err})",
                field=option,
                value=text,
            ) from None
        measurement: Measurement = CameraMeasurement(
            params,
            camera,
            errors=errors,
            noise_std=args.noise or 0.0,
            encoder_noise_std=encoder_noise,
            seed=seed,
        )
        noise_alpha_beta = measurement.angle_noise_std()
        estimator = estimator or "fd"
    elif schedule is not None:
        measurement = IdealMeasurement(outputs=CAMERA_OUTPUTS)
    elif estimator is None:
        measurement = IdealMeasurement()
    else:
        measurement = IdealMeasurement(outputs=CAMERA_OUTPUTS)
    if schedule is not None:
        return schedule.make_controller(), measurement
    # the filter needs some noise to trust the model; floors well below any real sensor
    std = (max(noise_alpha_beta[0], 1e-5), max(noise_alpha_beta[1], 1e-4), max(encoder_noise, 1e-3))
    if args.gains is None and not get_controller(args.controller, option="--controller").linear:
        outputs = measurement.outputs
        controller = make_controller(
            args.controller,
            params,
            rate=rate,
            delay=sampling.delay,
            quantization=sampling.quantization,
            outputs=outputs,
            measurement_std=None if outputs == REDUCED_STATE_NAMES else std,
            option="--controller",
        )
        return controller, measurement
    _, gains = controller_gains(args, params, rate=rate)
    lead = sampling.delay / rate
    if estimator is None:
        return StateFeedback(gains, reference=reference, lead=lead), measurement
    if estimator == "fd":
        fd = FiniteDifferenceFeedback(gains, rate=rate, reference=reference, lead=lead)
        return fd, measurement
    controller = ObserverFeedback(
        params,
        gains,
        rate=rate,
        delay=sampling.delay,
        quantization=sampling.quantization,
        measurement_std=std,
        reference=reference,
    )
    return controller, measurement


def _floats(option: str, text: str, count: int, what: str) -> tuple[float, ...]:
    parts = [s for s in text.replace(" ", "").split(",") if s]
    try:
        values = [float(s) for s in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ParameterError(
            f"`{option}` must be {count} finite comma-separated numbers {what}: {text!r}",
            field=option,
            value=text,
        )
    return tuple(values)


def _camera_lists(args: argparse.Namespace) -> dict[str, tuple[float, ...]]:
    """Values of the camera's list options (:data:`_CAMERA_LISTS`), defaults filled in."""
    return {
        attr: default
        if getattr(args, attr) is None
        else _floats(option, getattr(args, attr), len(default), what)
        for attr, option, what, default in _CAMERA_LISTS
    }
