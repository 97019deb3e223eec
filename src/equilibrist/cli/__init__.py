"""Command line: a thin layer over the public API, one module per command.

User mistakes (bad options, bad parameter files, impossible designs) print one line
``equilibrist: error: ...`` to stderr and exit with code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence

from ..errors import EquilibristError
from . import compare, demo, design, params, region, reproduce, robust, simulate
from ._common import Parser, UsageError

__all__ = ["build_parser", "main"]

#: The commands in the order ``--help`` lists them.
COMMANDS = (demo, reproduce, params, design, simulate, region, compare, robust)


def build_parser() -> argparse.ArgumentParser:
    """The ``equilibrist`` parser with every command."""
    from .. import __version__

    common = Parser(add_help=False)
    common.add_argument(
        "--params", metavar="FILE", help="robot parameters (TOML); default: section 7 robot"
    )
    parser = Parser(
        prog="equilibrist",
        description="The robot-equilibrist of Golubev (2002): model, analysis, design.",
    )
    parser.add_argument("--version", action="version", version=f"equilibrist {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for command in COMMANDS:
        command.register(sub, common)
    return parser


#: Options whose value is a comma-separated list that may start with "-" (negative
#: poles); argparse would take "-1,-2,..." for an option, so "--poles -1,..." is joined
#: into "--poles=-1,..." before parsing.
_LIST_OPTIONS = frozenset(
    {
        "--poles",
        "--gains",
        "--camera-deltas",
        "--camera-bias",
        "--camera-scale",
        "--camera-geometry",
        "--direction",
        "--base",
        "--box",
        "--sweep",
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
    except UsageError as err:
        print(f"{err}", file=sys.stderr)
        return 2
    except EquilibristError as err:
        print(f"equilibrist: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `equilibrist reproduce | head`
        return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
