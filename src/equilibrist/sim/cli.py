"""``equilibrist simulate``: a thin command over :func:`equilibrist.sim.simulate`.

Hook it into the main parser with :func:`register`; :func:`run` executes the parsed
arguments.  Invalid options raise :class:`~equilibrist.errors.ParameterError` naming the
option, its value and the allowed range.
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from ..params import RobotParams

__all__ = ["gains_from_option", "register", "run"]

_CONTROLLERS = ("paper-slow", "paper-fast")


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
