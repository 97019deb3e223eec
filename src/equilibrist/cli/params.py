"""``equilibrist params``: the robot's parameters and derived coefficients."""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from ..errors import OutputError
from ..params import save_params
from ._common import robot

__all__ = ["register"]


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "params",
        parents=[common],
        help="show or write robot parameters",
        description="The parameters (paper's symbols, SI) and the derived coefficients "
        "(1.4), (2.2); with --out, write them as a TOML robot file instead.",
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

    p = robot(args)
    if args.out is not None:
        path = Path(args.out)
        if not str(args.out).strip() or path.is_dir():
            raise OutputError(f"`--out` must be a file path: {args.out!r}")
        with output_folder(path.parent if str(path.parent) else "."):
            save_params(p, path)
        print(f"wrote {path}")
        return 0
    out = {"parameters": p.to_dict(), "derived": p.coefficients()}
    if args.json:
        print(json.dumps(out, indent=2))
        return 0
    for section, values in out.items():
        print(f"[{section}]")
        for k, v in values.items():
            print(f"{k:>14} = {v:.10g}")
    return 0
