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
import math
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..params import RobotParams

if TYPE_CHECKING:
    from .controllers import Controller
    from .measurement import Measurement

__all__ = ["gains_from_option", "loop_setup", "register", "run"]

_CONTROLLERS = ("paper-slow", "paper-fast", "lqr", "saturation-aware")
_MEASUREMENTS = ("ideal", "camera")
_ESTIMATORS = ("fd", "observer")
#: Default camera geometry z'_1, z'_2, h, k: markers at a quarter and three quarters of
#: the 1 m rod of section 7, the camera 2 m away, the image in metres (k = 1).
_CAMERA_GEOMETRY = (0.25, 0.75, 2.0, 1.0)
#: Options that only make sense with the camera.
_CAMERA_OPTIONS = (
    ("noise", "--noise"),
    ("encoder_noise", "--encoder-noise"),
    ("camera_geometry", "--camera-geometry"),
    ("camera_deltas", "--camera-deltas"),
    ("camera_bias", "--camera-bias"),
    ("camera_scale", "--camera-scale"),
)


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
    p.add_argument("--save-every", type=int, default=10, help="record every n-th step")
    p.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    p.add_argument("--out", type=Path, default=Path("sim-out"), help="output directory")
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


def _require(option: str, value: object, ok: bool, allowed: str) -> None:
    if not ok:
        raise ParameterError(f"`{option}` must be {allowed}: {value!r}", field=option, value=value)


def run(args: argparse.Namespace, params: RobotParams) -> int:
    """Run ``simulate`` and print the outcome and the files written; returns 0."""
    from .engine import Outcome, simulate
    from .io import write_csv, write_npz, write_summary

    gains = gains_from_option(args.controller, params)
    x0 = [args.alpha0, args.beta0, 0.0, args.alpha_dot0, args.beta_dot0, args.phi_dot0]
    for opt, v in zip(
        ("--alpha0", "--beta0", "--alpha-dot0", "--beta-dot0", "--phi-dot0"),
        (args.alpha0, args.beta0, args.alpha_dot0, args.beta_dot0, args.phi_dot0),
        strict=True,
    ):
        _require(opt, v, math.isfinite(v), "finite")
    _require("--alpha0", args.alpha0, abs(args.alpha0) < math.pi / 2, "in (-pi/2, pi/2) rad")
    _require("--dt", args.dt, math.isfinite(args.dt) and 0 < args.dt <= 0.1, "in (0, 0.1] s")
    _require(
        "--duration",
        args.duration,
        math.isfinite(args.duration) and 0 < args.duration <= 3600,
        "in (0, 3600] s",
    )
    if args.rate is not None:
        ok = math.isfinite(args.rate) and args.rate > 0
        ratio = 1.0 / (args.rate * args.dt) if ok else 0.0
        ok = ok and round(ratio) >= 1 and abs(ratio - round(ratio)) <= 1e-9 * ratio
        _require(
            "--rate",
            args.rate,
            ok,
            f"> 0 Hz with 1/(rate dt) a whole number >= 1 (at --dt {args.dt:g}: "
            f"{1 / args.dt:g}, {1 / (2 * args.dt):g}, {1 / (3 * args.dt):g}, ... Hz)",
        )
    _require("--delay", args.delay, args.delay >= 0, "an integer >= 0 (samples)")
    _require(
        "--delay",
        args.delay,
        args.delay == 0 or args.rate is not None,
        "0 without --rate (delay is counted in control samples)",
    )
    _require(
        "--quantization",
        args.quantization,
        math.isfinite(args.quantization) and 0 <= args.quantization <= params.u0,
        f"in [0, u0 = {params.u0:g}] V",
    )
    _require("--save-every", args.save_every, args.save_every >= 1, "an integer >= 1")
    steps = round(args.duration / args.dt)
    _require(
        "--duration",
        args.duration,
        abs(steps * args.dt - args.duration) <= 1e-9 * args.duration,
        f"a whole number of --dt {args.dt:g} s steps",
    )

    if _uses_loop(args):
        from .loop import simulate_loop

        controller, measurement = loop_setup(args, params, gains)
        batch = simulate_loop(
            params,
            x0,
            controller,
            measurement=measurement,
            duration=steps * args.dt,
            dt=args.dt,
            rate=args.rate,
            delay=args.delay,
            quantization=args.quantization,
            save_every=args.save_every,
            seed=args.seed if args.seed is not None else 0,
        )
    else:
        batch = simulate(
            params,
            x0,
            gains=gains,
            duration=steps * args.dt,
            dt=args.dt,
            rate=args.rate,
            delay=args.delay,
            quantization=args.quantization,
            save_every=args.save_every,
        )
    out = Path(args.out)
    written = [
        write_csv(batch, out / "trajectory.csv"),
        write_npz(batch, out / "trajectory.npz"),
        write_summary(batch, out / "summary.json"),
    ]
    if not args.no_plot:
        try:
            from .plot import plot_run

            written.append(plot_run(batch, out / "trajectory.png"))
        except ImportError as err:
            print(f"note: no plot written ({err})")
    name = Outcome(int(batch.outcome[0])).name.lower()
    print(f"outcome: {name} at t = {batch.t_event[0]:.3f} s")
    for path in written:
        print(f"wrote {path}")
    return 0


def _uses_loop(args: argparse.Namespace) -> bool:
    names = ("measurement", "estimator", "seed", *(a for a, _ in _CAMERA_OPTIONS))
    return any(getattr(args, a, None) is not None for a in names)


def _floats(option: str, text: str, count: int, what: str) -> list[float]:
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
    return values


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
    kind = args.measurement or "ideal"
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
        z1, z2, h, k = (
            _CAMERA_GEOMETRY
            if args.camera_geometry is None
            else _floats("--camera-geometry", args.camera_geometry, 4, "z1,z2,h,k")
        )
        d1, d2, d3 = (
            (0.0, 0.0, 0.0)
            if args.camera_deltas is None
            else _floats("--camera-deltas", args.camera_deltas, 3, "d1,d2,d3 (rad)")
        )
        da, db = (
            (0.0, 0.0)
            if args.camera_bias is None
            else _floats("--camera-bias", args.camera_bias, 2, "d_alpha,d_beta (rad)")
        )
        pa, pb = (
            (0.0, 0.0)
            if args.camera_scale is None
            else _floats("--camera-scale", args.camera_scale, 2, "dp_alpha,dp_beta")
        )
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
