"""``equilibrist simulate``: a thin command over :func:`equilibrist.sim.simulate`.

Hook it into the main parser with :func:`register`; :func:`run` executes the parsed
arguments.  Invalid options raise :class:`~equilibrist.errors.ParameterError` naming the
option, its value and the allowed range.

With any of the measurement options (``--measurement``, ``--estimator``, ``--noise``,
``--encoder-noise``, ``--camera-*``, ``--seed``) the run goes through
:func:`equilibrist.sim.loop.simulate_loop` instead: ideal sensors or the section 6
camera (:class:`~equilibrist.sim.measurement.CameraMeasurement`), and the paper's law
on the measured state, on finite-difference velocities or on an observer's estimate
(:mod:`equilibrist.sim.controllers`).  That path needs ``--rate``.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import re
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import OutputError, ParameterError
from ..errors import require as _require
from ..params import RobotParams

if TYPE_CHECKING:
    from .controllers import Controller
    from .engine import Batch, RunTiming
    from .measurement import Measurement

__all__ = ["gains_from_option", "loop_setup", "register", "run"]

_CONTROLLERS = ("paper-slow", "paper-fast", "lqr", "saturation-aware")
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
#: Options of the library's run checks, by the name the library gives them.
_RUN_OPTIONS = {
    "dt": "--dt",
    "duration": "--duration",
    "rate": "--rate",
    "delay": "--delay",
    "quantization": "--quantization",
    "save_every": "--save-every",
}
#: ``--save-every`` when not given (fewer for runs shorter than this many steps).
_DEFAULT_SAVE_EVERY = 10
#: The files ``simulate`` writes, in this order; the PNG last, and only with matplotlib.
_OUTPUT_NAMES = ("trajectory.csv", "trajectory.npz", "summary.json", "trajectory.png")


def register(
    subparsers: argparse._SubParsersAction, common_parent: argparse.ArgumentParser
) -> argparse.ArgumentParser:
    """Add the ``simulate`` sub-command; returns its parser (``func`` default set to run)."""
    p = subparsers.add_parser(
        "simulate",
        parents=[common_parent],
        help="simulate the nonlinear saturated closed loop (1.6), (4.5)",
        description=(
            "Simulate the closed loop: nonlinear model (1.6) with the drive (4.1), "
            "saturated voltage law (4.5), optionally sampled, delayed and quantized; "
            "writes trajectory.csv, trajectory.npz, summary.json and trajectory.png."
        ),
    )
    p.add_argument(
        "--controller",
        default="paper-slow",
        help=(
            "paper-slow, paper-fast or five gains k1,k2,k3,k4,k5 (V per SI unit), "
            "e.g. --controller -64,4.5,-14.4,0.53,-0.95"
        ),
    )
    for name, helptext in (
        ("--alpha0", "initial board angle, rad"),
        ("--beta0", "initial rolling angle, rad"),
        ("--alpha-dot0", "initial alpha', rad/s"),
        ("--beta-dot0", "initial beta', rad/s"),
        ("--phi-dot0", "initial flywheel speed phi', rad/s"),
    ):
        p.add_argument(
            name, type=float, default=0.002 if name == "--alpha0" else 0.0, help=helptext
        )
    p.add_argument("--duration", type=float, default=20.0, help="simulated time, s")
    p.add_argument("--dt", type=float, default=1e-3, help="RK4 step, s")
    p.add_argument(
        "--rate", type=float, default=None, help="control rate, Hz (default: continuous)"
    )
    p.add_argument("--delay", type=int, default=0, help="delay in whole control samples")
    p.add_argument("--quantization", type=float, default=0.0, help="voltage step, V")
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
    p.add_argument(
        "--save-every",
        type=int,
        default=None,
        help=f"record every n-th step (default {_DEFAULT_SAVE_EVERY}, at most the number of steps)",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    p.add_argument("--out", default="sim-out", help="output directory (default ./sim-out)")
    p.set_defaults(func=run)
    return p


def gains_from_option(text: str, params: RobotParams) -> NDArray[np.float64]:
    """Gains for ``--controller``: a preset name or five comma-separated numbers."""
    from ..design.paper import paper_fast_gains, paper_slow_gains

    if text == "paper-slow":
        return paper_slow_gains(params)
    if text == "paper-fast":
        return paper_fast_gains(params)
    if text == "lqr":
        from ..design.lqr import lqr

        return lqr(params).gains
    if text == "saturation-aware":
        from ..design.saturation import saturation_aware_gains

        return saturation_aware_gains(params)
    parts = [s for s in text.replace(" ", "").split(",") if s]
    try:
        k = np.array([float(s) for s in parts])
    except ValueError:
        k = np.array([])
    if k.shape != (5,) or not np.all(np.isfinite(k)):
        raise ParameterError(
            f"`--controller` must be one of {', '.join(_CONTROLLERS)} or five finite "
            f"comma-separated gains k1,k2,k3,k4,k5: {text!r}",
            field="controller",
            value=text,
        )
    return k


def run(args: argparse.Namespace, params: RobotParams) -> int:
    """Run ``simulate`` and print the outcome and the files written; returns 0.

    Every option is checked, and the output folder created, before the simulation
    starts; the files are written all or none.

    Raises
    ------
    ParameterError
        For an invalid option, naming it, its value and what is allowed.
    OutputError
        If ``--out`` cannot hold the files (nothing is left written).
    """
    from .engine import Outcome, simulate

    gains = gains_from_option(args.controller, params)
    x0 = [args.alpha0, args.beta0, 0.0, args.alpha_dot0, args.beta_dot0, args.phi_dot0]
    _check_initial_state(args, params)
    _require("--dt", args.dt, math.isfinite(args.dt) and 0 < args.dt <= 0.1, "in (0, 0.1] s")
    _require(
        "--duration",
        args.duration,
        math.isfinite(args.duration) and 0 < args.duration <= 3600,
        "in (0, 3600] s",
    )
    _require(
        "--quantization",
        args.quantization,
        math.isfinite(args.quantization) and 0 <= args.quantization <= params.u0,
        f"in [0, u0 = {params.u0:g}] V",
    )
    _require("--out", args.out, str(args.out).strip() != "", "a folder path, not empty")
    timing = _run_timing(args)
    duration = timing.n_steps * args.dt
    save_every = timing.save_every
    loop = _uses_loop(args)
    if loop:
        controller, measurement = loop_setup(args, params, gains)
    out = Path(args.out)
    names = _OUTPUT_NAMES if not args.no_plot else _OUTPUT_NAMES[:-1]
    created = _prepare_out(out, names)
    try:
        if loop:
            from .loop import simulate_loop

            batch = simulate_loop(
                params,
                x0,
                controller,
                measurement=measurement,
                duration=duration,
                dt=args.dt,
                rate=args.rate,
                delay=args.delay,
                quantization=args.quantization,
                save_every=save_every,
                seed=args.seed if args.seed is not None else 0,
            )
        else:
            batch = simulate(
                params,
                x0,
                gains=gains,
                duration=duration,
                dt=args.dt,
                rate=args.rate,
                delay=args.delay,
                quantization=args.quantization,
                save_every=save_every,
            )
        written = _write_outputs(batch, out, plot=not args.no_plot)
    except BaseException:
        for folder in reversed(created):  # only folders this call made, and only if empty
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise
    name = Outcome(int(batch.outcome[0])).name.lower()
    print(f"outcome: {name} at t = {batch.t_event[0]:.3f} s")
    for path in written:
        print(f"wrote {path}")
    return 0


def _check_initial_state(args: argparse.Namespace, params: RobotParams) -> None:
    """Refuse a start that has already ended: fallen, board on the floor, rolled off.

    The library reports such a start as an outcome at t = 0 (a failed trajectory is
    data); on the command line it is a mistake in the options.  The limits are those of
    the engine's events for the default board, :data:`~.engine.DEFAULT_BOARD_HALF_LENGTH`.
    """
    from .contact import board_clearance
    from .engine import DEFAULT_BOARD_HALF_LENGTH

    for opt, v in zip(
        ("--alpha0", "--beta0", "--alpha-dot0", "--beta-dot0", "--phi-dot0"),
        (args.alpha0, args.beta0, args.alpha_dot0, args.beta_dot0, args.phi_dot0),
        strict=True,
    ):
        _require(opt, v, math.isfinite(v), "finite")
    alpha0, beta0 = args.alpha0, args.beta0
    R, L = params.R, DEFAULT_BOARD_HALF_LENGTH
    if R * abs(beta0) >= L:  # the engine's ROLLED_OFF
        raise ParameterError(
            f"`--beta0` = {beta0!r} puts the contact point off the board; with board "
            f"half-length {L:g} m and R = {R:g} m |beta0| must be < {L / R:.4g} rad",
            field="--beta0",
            value=beta0,
        )
    _require("--alpha0", alpha0, abs(alpha0) < math.pi / 2, "in (-pi/2, pi/2) rad")
    if board_clearance(params, alpha0, beta0, board_half_length=L) <= 0.0:  # FLOOR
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


def _run_timing(args: argparse.Namespace) -> RunTiming:
    """The library's checks of the run's timing, with the command line's option names."""
    from .engine import DEFAULT_BOARD_HALF_LENGTH, DEFAULT_MU, validated_run_options

    def check(save_every: int | None) -> RunTiming:
        # placeholders for the options the command does not set: only timing is checked
        return validated_run_options(
            dt=args.dt,
            duration=args.duration,
            rate=args.rate,
            delay=args.delay,
            quantization=args.quantization,
            board_half_length=DEFAULT_BOARD_HALF_LENGTH,
            mu_board=DEFAULT_MU,
            mu_floor=DEFAULT_MU,
            converge_tol=0.0,
            converge_tol_phi_dot=0.0,
            hold_time=0.0,
            fall_angle=math.pi / 2,
            diverge_limit=math.inf,
            save_every=save_every,
        )

    try:
        if args.save_every is not None:
            return check(args.save_every)
        steps = check(None).n_steps
        return check(max(1, min(_DEFAULT_SAVE_EVERY, steps)))
    except ParameterError as err:
        if err.field not in _RUN_OPTIONS:
            raise
        text = re.sub(r"`(\w+)`", lambda m: f"`{_RUN_OPTIONS.get(m[1], m[1])}`", str(err))
        raise ParameterError(text, field=_RUN_OPTIONS[err.field], value=err.value) from None


def _prepare_out(out: Path, names: tuple[str, ...]) -> list[Path]:
    """Create ``--out`` (and missing parents) to hold the files ``names``.

    Returns the folders made, outermost first, for removal should the run fail.

    Raises
    ------
    OutputError
        If ``out`` is a file, cannot be created, or holds a folder where a file goes.
    """
    missing = [folder for folder in (out, *out.parents) if not folder.exists()][::-1]
    if out.exists() and not out.is_dir():
        raise OutputError(f"`--out` must be a folder: {str(out)!r} is a file")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        for folder in reversed(missing):
            with contextlib.suppress(OSError):
                folder.rmdir()
        raise OutputError(
            f"`--out` must be a folder that can be created: {str(out)!r} ({err.strerror})"
        ) from None
    for name in names:
        if (out / name).is_dir():
            for folder in reversed(missing):
                with contextlib.suppress(OSError):
                    folder.rmdir()
            raise OutputError(
                f"`--out` must be a folder where {name} can be written: "
                f"{str(out / name)!r} is a folder"
            )
    return missing


def _write_outputs(batch: Batch, out: Path, *, plot: bool) -> list[Path]:
    """Write the run's files into ``out``, all or none (see :func:`.io.write_together`)."""
    from .io import write_csv, write_npz, write_summary, write_together

    jobs = [
        (out / "trajectory.csv", lambda p: write_csv(batch, p)),
        (out / "trajectory.npz", lambda p: write_npz(batch, p)),
        (out / "summary.json", lambda p: write_summary(batch, p)),
    ]
    if plot:
        from .plot import plot_run, require_matplotlib

        try:
            require_matplotlib()
        except ImportError as err:
            print(f"note: no plot written ({err})")
        else:
            jobs.append((out / "trajectory.png", lambda p: plot_run(batch, p)))
    try:
        return write_together(jobs)
    except OutputError as err:
        raise OutputError(f"`--out` {str(out)!r}: {err}") from None


def _uses_loop(args: argparse.Namespace) -> bool:
    names = ("measurement", "estimator", "seed", *(a for a, _ in _CAMERA_OPTIONS))
    return any(getattr(args, a, None) is not None for a in names)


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


def loop_setup(
    args: argparse.Namespace, params: RobotParams, gains: NDArray[np.float64]
) -> tuple[Controller, Measurement]:
    """Controller and measurement for the sampled loop from the measurement options.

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
    from .controllers import FiniteDifferenceFeedback, ObserverFeedback, StateFeedback
    from .measurement import CAMERA_OUTPUTS, CameraMeasurement, IdealMeasurement

    _require(
        "--rate",
        args.rate,
        args.rate is not None,
        "given (Hz) with the measurement options: the sensors and the estimator are sampled",
    )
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
        measurement = CameraMeasurement(
            params,
            camera,
            errors=errors,
            noise_std=args.noise or 0.0,
            encoder_noise_std=encoder_noise,
            seed=seed,
        )
        noise_alpha_beta = measurement.angle_noise_std()
        estimator = estimator or "fd"
    elif estimator is None:
        return StateFeedback(gains), IdealMeasurement()
    else:
        measurement = IdealMeasurement(outputs=CAMERA_OUTPUTS)
    if estimator == "fd":
        return FiniteDifferenceFeedback(gains, rate=args.rate), measurement
    # the filter needs some noise to trust the model; floors well below any real sensor
    std = (max(noise_alpha_beta[0], 1e-5), max(noise_alpha_beta[1], 1e-4), max(encoder_noise, 1e-3))
    controller = ObserverFeedback(
        params,
        gains,
        rate=args.rate,
        delay=args.delay,
        quantization=args.quantization,
        measurement_std=std,
    )
    return controller, measurement
