"""``equilibrist reproduce``: section 7, the paper's printed numbers against ours."""

from __future__ import annotations

import argparse
import json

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
    from ..reproduce import format_table, reproduce

    rows = reproduce(robot(args))
    if args.json:
        print(json.dumps([r.to_dict() for r in rows], indent=2))
        return 0
    print("Golubev (2002), section 7: printed values against equilibrist")
    print(format_table(rows))
    n_err = sum(r.status == "erratum" for r in rows)
    print(f"\n{len(rows) - n_err} match, {n_err} erratum (see docs/errata.md)")
    return 0
