"""``equilibrist reproduce``: section 7, the paper's printed numbers against ours."""

from __future__ import annotations

import argparse

from ..fileio import json_bytes
from ._common import robot

__all__ = ["register"]


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "reproduce",
        parents=[common],
        help="section 7 numbers vs the paper",
        description="Every number printed in section 7 beside the computed one, with its "
        "status (match or erratum, docs/errata.md).",
    )
    p.add_argument("--json", action="store_true", help="print a JSON list of rows")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..reproduce import format_table, is_section7, reproduce, summary_line

    params = robot(args)
    rows = reproduce(params)
    if args.json:
        print(json_bytes([r.to_dict() for r in rows]).decode(), end="")
        return 0
    if is_section7(params):
        print("Golubev (2002), section 7: printed values against equilibrist")
    else:
        print(f"The section 7 quantities for the robot of {args.params}")
    print(format_table(rows))
    print(f"\n{summary_line(rows)}")
    return 0
