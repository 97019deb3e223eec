"""``equilibrist params``: the robot's parameters and derived coefficients."""

from __future__ import annotations

import argparse
from pathlib import Path

from ..errors import OutputError
from ..fileio import json_bytes
from ._common import robot_and_tolerances

__all__ = ["register"]


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "params",
        parents=[common],
        help="show or write robot parameters",
        description="The parameters (paper's symbols, SI), their tolerances (the robot "
        "file's [tolerance] table) and the derived coefficients (1.4), (2.2); with --out, "
        "write the robot file instead.",
    )
    p.add_argument(
        "--out",
        metavar="FILE",
        default=None,
        help="write the parameters as TOML to FILE (missing folders are created); "
        "default: print them",
    )
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def _sheet_summary(path: str | None) -> dict | None:
    """How a build sheet's robot was derived (None for a robot file or no file)."""
    if path is None:
        return None
    from ..buildsheet import derive, is_sheet, parse_sheet
    from ..params import read_toml

    data = read_toml(path)
    if not is_sheet(data):
        return None
    return derive(parse_sheet(data, source=str(path))).summary()


def run(args: argparse.Namespace) -> int:
    from ..fileio import output_folder
    from ..tolerance import save_robot

    p, tol = robot_and_tolerances(args)
    if args.out is not None:
        path = Path(args.out)
        if not str(args.out).strip() or path.is_dir():
            raise OutputError(f"`--out` must be a file path: {args.out!r}")
        with output_folder(path.parent if str(path.parent) else "."):
            save_robot(p, tol, path)
        print(f"wrote {path}")
        return 0
    out = {"parameters": p.to_dict(), "tolerance": tol.to_toml(), "derived": p.coefficients()}
    sheet = _sheet_summary(args.params)
    if sheet is not None:
        out = {"build sheet": sheet, **out}
    if args.json:
        print(json_bytes(out).decode(), end="")
        return 0
    for section, values in out.items():
        print(f"[{section}]")
        if section == "build sheet":
            for k, v in values.items():
                print(f"{k:>26} = {v:.6g}" if isinstance(v, float) else f"{k:>26} = {v}")
            continue
        if section == "tolerance":
            if not values:
                print(f"    (none: {_without_table(args.params)})")
            for e in tol.entries:
                x = getattr(p, e.name)
                h = e.half_width(x)
                kind = "+-" if e.distribution == "uniform" else "sigma "
                rel = f" ({e.bound:.3g} relative)" if e.relative else ""
                print(f"{e.name:>14} = {x:.10g} {kind}{h:.6g}{rel}, {e.distribution}")
            continue
        for k, v in values.items():
            print(f"{k:>14} = {v:.10g}")
    return 0


def _without_table(path: str | None) -> str:
    """What the commands that read the [tolerance] table use when there is none."""
    from ..design.robust import DEFAULT_TOLERANCE, ROBUST_PARAMETERS
    from ..ident.identify import DEFAULT_UNKNOWN

    robust = (
        f"`robust` uses +-{100 * DEFAULT_TOLERANCE:g} % uniform on "
        f"{', '.join(ROBUST_PARAMETERS)} for the section 7 robot"
        if path is None
        else "`robust` needs --tolerance P for this file"
    )
    return f"{robust}; `identify` estimates {', '.join(DEFAULT_UNKNOWN)}"
