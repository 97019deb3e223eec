"""``equilibrist identify``: the robot's parameters from a recorded run.

A thin command over :func:`equilibrist.ident.identify`: the log (CSV or NPZ of
:mod:`equilibrist.runlog`), the prior robot (``--params``; its ``[tolerance]`` table
names the parameters to estimate, the others are known), the files of the fit.
"""

from __future__ import annotations

import argparse

from ..errors import ParameterError
from ..fileio import json_bytes
from ._common import Outputs, add_out_option, name_list, positive, robot_and_tolerances

__all__ = ["DEFAULT_OUT", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "identify-out"
#: The files ``identify`` writes; the PNG only without ``--no-plot``.
_OUTPUT_NAMES = ("identified.toml", "identification.json", "report.md", "residuals.csv", "fit.png")


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``identify`` sub-command."""
    from ..names import IDENTIFY_SEGMENT as DEFAULT_SEGMENT
    from ..names import IDENTIFY_UNKNOWN as DEFAULT_UNKNOWN
    from ..params import PARAM_FIELDS

    p = sub.add_parser(
        "identify",
        parents=[common],
        help="identify the robot's parameters from a recorded run",
        description=(
            "Fit the model (1.6) with the drive (4.1) to a recorded run: an equation-error "
            "fit on state-variable-filtered signals, then an output-error fit that "
            "simulates the recorded voltage by multiple shooting. The parameters named in "
            "the prior's [tolerance] table are estimated, the others are known (without a "
            f"table: {', '.join(DEFAULT_UNKNOWN)}). Writes identified.toml (with a "
            "[tolerance] table of the standard errors), identification.json, report.md, "
            "residuals.csv and fit.png."
        ),
    )
    p.add_argument("log", metavar="LOG", help="the recorded run (.csv or .npz)")
    p.add_argument(
        "--estimate",
        type=name_list([f for f in PARAM_FIELDS if f != "u0"], "parameters"),
        default=None,
        metavar="NAMES",
        help="parameters to estimate instead of the prior's [tolerance] names, e.g. "
        "J,J_m,J_u,J0,c1,c2",
    )
    p.add_argument(
        "--segment",
        type=positive(float, upper=60.0),
        default=DEFAULT_SEGMENT,
        help=f"multiple-shooting segment, s (default {DEFAULT_SEGMENT:g})",
    )
    p.add_argument(
        "--cutoff",
        type=positive(float),
        default=1.0,
        metavar="HZ",
        help="corner of the equation-error stage's state-variable filter, Hz (default 1)",
    )
    p.add_argument(
        "--no-offsets",
        action="store_true",
        help="do not estimate constant offsets of the three sensors",
    )
    p.add_argument("--no-plot", action="store_true", help="do not write fit.png")
    p.add_argument("--no-progress", action="store_true", help="no progress bar through the fit")
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run ``identify``: check everything, fit, print the estimates, write the files."""
    import math

    from ..ident.identify import DEFAULT_UNKNOWN, identify
    from ..runlog import load_log
    from ..tolerance import robot_toml

    prior, tolerances = robot_and_tolerances(args)
    if args.estimate is not None:
        free = tuple(args.estimate)
        source = "--estimate"
    elif tolerances:
        free = tolerances.names
        source = "the prior's [tolerance] table"
    else:
        free = DEFAULT_UNKNOWN
        source = "default: the prior has no [tolerance] table"
    if "u0" in free:
        raise ParameterError(
            "`u0` cannot be estimated: it is the voltage limit and does not enter the motion "
            "(1.6); remove it from the prior's [tolerance] table or name --estimate",
            field="--estimate",
        )
    log = load_log(args.log)
    names = _OUTPUT_NAMES if not args.no_plot else _OUTPUT_NAMES[:-1]
    out = Outputs(args.out, names)
    print(f"estimating {', '.join(free)} ({source}); the other parameters are known")
    result = identify(
        log,
        prior,
        free=free,
        segment=args.segment,
        cutoff=2.0 * math.pi * args.cutoff,
        offsets=not args.no_offsets,
        progress=not args.no_progress,
        prior_tolerances=tolerances or None,
    )
    ci = result.interval(0.95)
    head = ("parameter", "prior", "eq. error", "estimate", "s.e.")
    print(f"{head[0]:>10} {head[1]:>12} {head[2]:>12} {head[3]:>12} {head[4]:>9}  95 % interval")
    for i, n in enumerate(result.free):
        print(
            f"{n:>10} {getattr(prior, n):12.6g} {result.equation_error.values[i]:12.6g} "
            f"{result.values[i]:12.6g} {result.std_errors[i] / abs(result.values[i]):8.3%}  "
            f"[{ci[i, 0]:.6g}, {ci[i, 1]:.6g}]"
        )
    print(
        f"noise alpha {result.noise_std[0]:.3g} rad, beta {result.noise_std[1]:.3g} rad, "
        f"phi' {result.noise_std[2]:.3g} rad/s; {result.info['seconds']:.1f} s"
    )
    for w in result.warnings:
        print(f"warning: {w}")
    files = {
        "identified.toml": _doubt_comment(result.doubt_note())
        + robot_toml(result.params, result.tolerances()),
        "identification.json": json_bytes(result.to_json()),
        "report.md": result.to_markdown().encode(),
        "residuals.csv": result.residuals_csv(),
    }
    if not args.no_plot:
        from ..viz.batch_plot import require_matplotlib

        try:
            require_matplotlib()
        except ImportError as err:  # pragma: no cover - depends on the environment
            print(f"note: no plot written ({err})")
        else:
            from ..viz.ident_plot import fit_png

            files["fit.png"] = fit_png(result)
    out.write(files)
    return 0


def _doubt_comment(note: str) -> bytes:
    """``note`` as TOML comment lines heading identified.toml ('' for none)."""
    if not note:
        return b""
    import textwrap

    lines = textwrap.wrap(f"identify: {note}", 86)
    return ("".join(f"# {line}\n" for line in lines) + "\n").encode()
