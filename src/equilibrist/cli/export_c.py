"""``equilibrist export-c``: the sampled controller as dependency-free C99.

A thin command over :mod:`equilibrist.export.c`: the registered design (or ``--gains``)
at ``--rate``, with its estimator, written as ``eq_controller.h``, ``eq_controller.c``,
an example ``main.c`` and (for the camera's outputs alpha, beta, phi') a
``hil_client.c`` for ``equilibrist hil``.  Every option is checked, and the folder too,
before anything is designed or written.
"""

from __future__ import annotations

import argparse
import math

from ..errors import require
from ._common import Outputs, add_controller_option, add_out_option, float_list, robot

__all__ = ["DEFAULT_OUT", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "c-out"
#: Highest control rate accepted, Hz (a guard against a mistyped rate).
MAX_RATE = 1e6


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``export-c`` sub-command."""
    from ..export.c import ESTIMATORS

    p = sub.add_parser(
        "export-c",
        parents=[common],
        help="the sampled controller as dependency-free C99",
        description=(
            "Write the sampled controller as C99: its gains (4.3), the voltage rule (4.5) "
            "with quantization, and its estimator (full state, finite differences or the "
            "steady-state Kalman observer); fixed-size state, no dynamic memory, double "
            "precision or single with -DEQ_SINGLE.  Writes eq_controller.h, "
            "eq_controller.c, main.c and, for alpha, beta, phi' measurements, hil_client.c."
        ),
    )
    add_controller_option(p, linear_only=True)
    p.add_argument("--rate", type=float, required=True, help="control rate, Hz")
    p.add_argument(
        "--estimator",
        default="observer",
        help=f"one of {', '.join(ESTIMATORS)}: state (y is the whole reduced state "
        "alpha, beta, alpha', beta', phi'), fd (y = alpha, beta, phi'; backward "
        "differences), observer (y = alpha, beta, phi'; steady-state Kalman filter; "
        "default)",
    )
    p.add_argument(
        "--delay",
        type=int,
        default=0,
        help="whole samples between a measurement and its voltage, modelled by the "
        "observer (default 0; equilibrist hil needs >= 1)",
    )
    p.add_argument(
        "--quantization", type=float, default=0.0, help="voltage step of the drive, V (default 0)"
    )
    p.add_argument(
        "--measurement-std",
        type=float_list(3, "noise levels of alpha, beta (rad), phi' (rad/s)"),
        default=None,
        metavar="SA,SB,SP",
        help="observer: noise standard deviations of alpha, beta, phi' (default 1e-4,1e-3,1e-2)",
    )
    p.add_argument(
        "--process-std",
        type=float,
        default=0.3,
        help="observer: voltage disturbance standing for model error, V (default 0.3)",
    )
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write the C files; returns 0.

    Raises
    ------
    ParameterError
        For an option that is not allowed or a controller that cannot be exported.
    OutputError
        If ``--out`` cannot hold the files (nothing is left written).
    """
    from ..export.c import (
        ESTIMATORS,
        FILE_NAMES,
        c_sources,
        controller_for_export,
        exportable,
        tables_of,
    )

    params = robot(args)
    rate = args.rate
    require(
        "--rate", rate, math.isfinite(rate) and 0 < rate <= MAX_RATE, f"in (0, {MAX_RATE:g}] Hz"
    )
    est = args.estimator
    require("--estimator", est, est in ESTIMATORS, f"one of {', '.join(ESTIMATORS)}")
    require("--delay", args.delay, args.delay >= 0, "an integer >= 0 (samples)")
    require(
        "--delay",
        args.delay,
        args.delay <= 1000,
        "at most 1000 samples (the queue is a fixed array)",
    )
    if est != "observer":
        require("--delay", args.delay, args.delay == 0, "0 unless --estimator observer")
        require(
            "--measurement-std",
            args.measurement_std,
            args.measurement_std is None,
            "used with --estimator observer only",
        )
    q = args.quantization
    require(
        "--quantization",
        q,
        math.isfinite(q) and 0 <= q <= params.u0,
        f"in [0, u0 = {params.u0:g}] V",
    )
    ps = args.process_std
    require("--process-std", ps, math.isfinite(ps) and ps > 0, "> 0 (V)")
    if args.measurement_std is not None:
        ms = args.measurement_std
        require("--measurement-std", ms, all(s >= 0 for s in ms), "three numbers >= 0")
    if args.gains is None:
        exportable(args.controller, option="--controller")
    out = Outputs(args.out, FILE_NAMES)
    label = args.controller if args.gains is None else "gains " + ",".join(map(repr, args.gains))
    controller = controller_for_export(
        args.controller if args.gains is None else None,
        params,
        rate=rate,
        estimator=est,
        gains=args.gains,
        delay=args.delay,
        quantization=q,
        measurement_std=args.measurement_std,
        process_std=ps,
        option="--controller",
    )
    quant = None if est == "observer" else q
    tables = tables_of(controller, params=params, rate=rate, quantization=quant)
    files = c_sources(tables, label=label)
    out.write({name: files[name] for name in FILE_NAMES if name in files})
    return 0
