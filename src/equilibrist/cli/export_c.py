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

from ..errors import MAX_STD, check_magnitude, require
from ._common import (
    Outputs,
    add_controller_option,
    add_out_option,
    add_suite_option,
    float_list,
    note,
    robot,
    suite_of,
    suite_sampling,
)

__all__ = ["DEFAULT_OUT", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "c-out"
#: Highest control rate accepted, Hz (a guard against a mistyped rate).
MAX_RATE = 1e6
#: Said after an export with --delay 0, the default: `hil` applies a voltage one
#: sample after its measurement (its --delay >= 1), which only the observers model.
HIL_DELAY_NOTE = (
    "this controller assumes each voltage acts at its own sample (--delay 0); "
    "`equilibrist hil` applies it one sample later (hil --delay >= 1): for hil, export "
    "with --estimator observer (or robust) --delay 1"
)


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``export-c`` sub-command."""
    from ..names import EXPORT_ESTIMATORS as ESTIMATORS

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
    p.add_argument(
        "--rate",
        type=float,
        default=None,
        help="control rate, Hz (required unless a camera suite's --sensors sets it)",
    )
    add_suite_option(
        p,
        what="the estimator reads its outputs (a gyro's alpha' too) and is told its noise; "
        "a camera suite sets --rate and --delay, a whole-state suite takes --estimator state",
    )
    p.add_argument(
        "--estimator",
        default=None,
        help=f"one of {', '.join(ESTIMATORS)}: state (y is the whole reduced state "
        "alpha, beta, alpha', beta', phi'), fd (y = alpha, beta, phi'; backward "
        "differences), observer (y = alpha, beta, phi'; steady-state Kalman filter; "
        "default), robust (the same filter tuned for the model error over the tolerance, "
        "docs/sensors.md; the default with a camera suite, state with a whole-state one)",
    )
    p.add_argument(
        "--delay",
        type=int,
        default=None,
        help="whole samples between a measurement and its voltage, modelled by the "
        "observer (default 0, or a camera suite's latency; equilibrist hil needs >= 1)",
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
    p.add_argument(
        "--target",
        choices=("posix", "mcu"),
        default="posix",
        help="posix (default): the controller with a POSIX example; mcu: also a "
        "bare-metal Cortex-M skeleton eq_mcu.h, eq_mcu.c (SysTick tick, duty through the "
        "measured supply, latched safety cut-off)",
    )
    p.add_argument(
        "--cpu-hz",
        type=float,
        default=168e6,
        help="mcu: core clock, Hz (default 168e6)",
    )
    p.add_argument(
        "--tilt-limit",
        type=float,
        default=0.15,
        help="mcu: |alpha| that cuts the motor, rad (default 0.15)",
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
        OBSERVERS,
        c_sources,
        controller_for_export,
        exportable,
        tables_of,
    )

    params = robot(args)
    suite = suite_of(args)
    rate, delay = suite_sampling(suite, args.rate, args.delay)
    delay = 0 if delay is None else delay
    require("--rate", rate, rate is not None, "given (or a camera suite's --sensors)")
    require(
        "--rate", rate, math.isfinite(rate) and 0 < rate <= MAX_RATE, f"in (0, {MAX_RATE:g}] Hz"
    )
    est = args.estimator
    if est is None:
        est = "observer" if suite is None else "state" if suite.full_state else "robust"
    require("--estimator", est, est in ESTIMATORS, f"one of {', '.join(ESTIMATORS)}")
    outputs, told = None, args.measurement_std
    if suite is not None:
        from ..scenarios import told_std

        require(
            "--measurement-std",
            told,
            told is None,
            "left out with --sensors (the suite's noise is the estimator's)",
        )
        allowed = ("state",) if suite.full_state else ("fd", *OBSERVERS)
        require(
            "--estimator", est, est in allowed, f"{' or '.join(allowed)} for --sensors {suite.name}"
        )
        if not suite.full_state:
            outputs = suite.outputs
            told = told_std(suite, params) if est in OBSERVERS else None
    require("--delay", delay, delay >= 0, "an integer >= 0 (samples)")
    require(
        "--delay",
        delay,
        delay <= 1000,
        "at most 1000 samples (the queue is a fixed array)",
    )
    if est not in OBSERVERS:
        require("--delay", delay, delay == 0, "0 unless --estimator observer or robust")
        require(
            "--measurement-std",
            args.measurement_std,
            args.measurement_std is None,
            "used with --estimator observer or robust only",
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
    check_magnitude("--process-std", ps, MAX_STD, "a standard deviation (V)")
    if args.measurement_std is not None:
        ms = args.measurement_std
        require("--measurement-std", ms, all(s >= 0 for s in ms), "three numbers >= 0")
        check_magnitude("--measurement-std", ms, MAX_STD, "standard deviations")
    if args.gains is None:
        exportable(args.controller, option="--controller")
    mcu = None
    if args.target == "mcu":
        from ..export.mcu import MCU_FILE_NAMES, McuOptions

        mcu = McuOptions(cpu_hz=args.cpu_hz, tilt_limit=args.tilt_limit)
        mcu.tick_cycles(rate)
    out = Outputs(args.out, FILE_NAMES + (MCU_FILE_NAMES if mcu is not None else ()))
    label = args.controller if args.gains is None else "gains " + ",".join(map(repr, args.gains))
    controller = controller_for_export(
        args.controller if args.gains is None else None,
        params,
        rate=rate,
        estimator=est,
        gains=args.gains,
        delay=delay,
        quantization=q,
        measurement_std=told,
        process_std=ps,
        option="--controller",
        outputs=outputs,
    )
    quant = None if est in OBSERVERS else q
    tables = tables_of(controller, params=params, rate=rate, quantization=quant)
    files = c_sources(tables, label=label)
    if mcu is not None:
        from ..export.mcu import mcu_sources, step_operations

        files.update(mcu_sources(tables, mcu))
        ops = step_operations(tables)
        n = mcu.tick_cycles(rate)
        print(
            f"mcu: tick every {n} cycles at {mcu.cpu_hz / 1e6:g} MHz (budget {mcu.budget:.0%}); "
            f"{ops['arithmetic']} floating-point operations a tick ({ops['mul']} mul, "
            f"{ops['add']} add, {ops['div']} div, {ops['floor']} floor) and {ops['compare']} "
            "compares"
        )
    out.write(files)
    if delay == 0:
        note(HIL_DELAY_NOTE)
    return 0
