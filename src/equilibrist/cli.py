"""Command line: a thin layer over the public API.

User mistakes (bad options, bad parameter files, impossible designs) print one line
``equilibrist: error: ...`` to stderr and exit with code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence

import numpy as np

from .errors import DesignError, EquilibristError
from .params import RobotParams, load_params, save_params

__all__ = ["main"]


class _Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and raise instead of exiting."""

    def error(self, message: str):  # type: ignore[override]
        sub = self.prog.removeprefix("equilibrist").strip()
        raise _UsageError(f"equilibrist: error: {sub + ': ' if sub else ''}{message}")


class _UsageError(Exception):
    pass


def _float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.replace(" ", "").split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"expected comma-separated numbers like -1,-1.01,-1.02,-1.03,-1.04, got {text!r}"
        ) from None
    return values


def _params(args: argparse.Namespace) -> RobotParams:
    return load_params(args.params) if args.params is not None else RobotParams()


def _cmd_reproduce(args: argparse.Namespace) -> int:
    from .reproduce import format_table, reproduce

    rows = reproduce(_params(args))
    if args.json:
        print(json.dumps([r.to_dict() for r in rows], indent=2))
    else:
        print("Golubev (2002), section 7: printed values against equilibrist")
        print(format_table(rows))
        n_err = sum(r.status == "erratum" for r in rows)
        print(f"\n{len(rows) - n_err} match, {n_err} erratum (see docs/errata.md)")
    return 0


def _cmd_params(args: argparse.Namespace) -> int:
    p = _params(args)
    if args.write is not None:
        save_params(p, args.write)
        print(f"wrote {args.write}")
        return 0
    out = {"parameters": p.to_dict(), "derived": p.coefficients()}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        for section, values in out.items():
            print(f"[{section}]")
            for k, v in values.items():
                print(f"{k:>14} = {v:.10g}")
    return 0


def _cmd_design(args: argparse.Namespace) -> int:
    from .design.paper import (
        PAPER_FAST_BASE_POLES,
        PAPER_SLOW_POLES,
        k4_zero_design,
        paper_gains,
    )
    from .model.linear import closed_loop_matrix

    p = _params(args)
    if args.k4_zero:
        base = list(PAPER_FAST_BASE_POLES) if args.poles is None else args.poles
        res = k4_zero_design(p, base)
        gains, poles, chi = res.gains, list(res.poles), res.chi
    else:
        poles = list(PAPER_SLOW_POLES) if args.poles is None else args.poles
        gains, chi = paper_gains(p, poles), None
    ev = np.linalg.eigvals(closed_loop_matrix(p, gains))
    achieved = np.sort(ev.real)
    # The closed form is exact, but a closed loop with gains of 1e300 cannot be
    # evaluated in floating point: refuse what the eigenvalues do not confirm.
    want = np.sort(np.asarray(poles, dtype=float))
    mismatch = np.max(np.abs(achieved - want) / np.abs(want)) if np.all(np.isfinite(ev)) else np.inf
    if not mismatch <= 1e-3 or np.any(ev.real >= 0):
        raise DesignError(
            f"`--poles` {sorted(float(x) for x in poles)} cannot be realised in floating "
            f"point: the closed loop's eigenvalues are {achieved.tolist()} (gains up to "
            f"{np.max(np.abs(gains)):.3g} V per unit); choose poles of moderate size"
        )
    out = {
        "gains": {f"k{i + 1}": float(g) for i, g in enumerate(gains)},
        "poles_requested": sorted(float(x) for x in poles),
        "poles_achieved": [float(x) for x in achieved],
        "chi": chi,
    }
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        if chi is not None:
            print(f"chi = {chi:.6g}")
        for k, v in out["gains"].items():
            print(f"{k} = {v:.6g}")
        print("closed-loop poles:", ", ".join(f"{x:.6g}" for x in achieved))
    return 0


def _cmd_demo(args: argparse.Namespace) -> int:
    from .demo import run_demo

    res = run_demo(_params(args), out_dir=args.out, animations=not args.no_animation)
    print("Golubev (2002), section 7: printed values against equilibrist")
    print(res.table)
    print()
    for name, outcome in res.outcomes.items():
        print(f"{name}: {outcome}")
    for path in res.files.values():
        print(f"wrote {path}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    common = _Parser(add_help=False)
    common.add_argument(
        "--params", metavar="FILE", help="robot parameters (TOML); default: section 7 robot"
    )
    parser = _Parser(
        prog="equilibrist",
        description="The robot-equilibrist of Golubev (2002): model, analysis, design.",
    )
    from . import __version__

    parser.add_argument("--version", action="version", version=f"equilibrist {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    p = sub.add_parser(
        "demo",
        parents=[common],
        help="reproduce, design, simulate a recovery, write report/plots/animation",
    )
    p.add_argument(
        "--out", default="equilibrist-out", help="output folder (default ./equilibrist-out)"
    )
    p.add_argument("--no-animation", action="store_true", help="skip the MP4/GIF (faster)")
    p.set_defaults(func=_cmd_demo)

    p = sub.add_parser("reproduce", parents=[common], help="section 7 numbers vs the paper")
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    p.set_defaults(func=_cmd_reproduce)

    p = sub.add_parser("params", parents=[common], help="show or write robot parameters")
    p.add_argument("--write", metavar="FILE", help="write the parameters as TOML")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_params)

    p = sub.add_parser("design", parents=[common], help="the paper's closed-form gains")
    p.add_argument(
        "--poles",
        type=_float_list,
        metavar="L1,...,L5",
        help="five distinct negative real poles (default: -1,-1.01,...,-1.04); with "
        "--k4-zero the base poles lambda-bar (default: -15,...,-19)",
    )
    p.add_argument("--k4-zero", action="store_true", help="scale the poles so that k4 = 0 (4.8)")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=_cmd_design)

    from .sim.cli import register as register_simulate
    from .sim.cli import run as run_simulate

    p = register_simulate(sub, common)
    p.set_defaults(func=lambda args: run_simulate(args, _params(args)))

    from .region.cli import register as register_region

    p = register_region(sub, common)
    p.set_defaults(func=lambda args: args.region_func(args, _params(args)))

    from .compare import register as register_compare
    from .compare import run as run_compare

    p = register_compare(sub, common)
    p.set_defaults(func=lambda args: run_compare(args, _params(args)))
    return parser


#: Options whose value is a comma-separated list that may start with "-" (negative
#: poles); argparse would take "-1,-2,..." for an option, so "--poles -1,..." is joined
#: into "--poles=-1,..." before parsing.
_LIST_OPTIONS = frozenset(
    {
        "--poles",
        "--controller",
        "--camera-deltas",
        "--camera-bias",
        "--camera-scale",
        "--camera-geometry",
        "--direction",
        "--base",
        "--box",
    }
)


def _join_list_values(argv: Sequence[str]) -> list[str]:
    out: list[str] = []
    it = iter(argv)
    for tok in it:
        if tok in _LIST_OPTIONS:
            nxt = next(it, None)
            out.append(tok if nxt is None else f"{tok}={nxt}")
        else:
            out.append(tok)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of the ``equilibrist`` command; returns the exit code."""
    parser = build_parser()
    argv = _join_list_values(sys.argv[1:] if argv is None else argv)
    try:
        args = parser.parse_args(argv)
        return args.func(args)
    except _UsageError as err:
        print(f"{err}", file=sys.stderr)
        return 2
    except EquilibristError as err:
        print(f"equilibrist: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `equilibrist reproduce | head`
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
