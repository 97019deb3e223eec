"""``equilibrist params``: the robot's parameters and derived coefficients."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import OutputError
from ..tolerance import save_robot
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


def run(args: argparse.Namespace) -> int:
    from ..fileio import output_folder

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
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for section, values in out.items():
        print(f"[{section}]")
        if section == "tolerance":
            if not values:
                print("    (none: every parameter exact)")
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
