"""Command line: a thin layer over the public API, one module per command.

User mistakes (bad options, bad parameter files, impossible designs) print one line
``equilibrist: error: ...`` to stderr and exit with code 2, never a traceback.
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence

from ..errors import EquilibristError, EquilibristWarning

_show_warning = warnings.showwarning


def _one_line_warning(message, category, filename, lineno, file=None, line=None):
    """The package's warnings as one line on stderr; other warnings as Python shows them."""
    if issubclass(category, EquilibristWarning):
        print(f"equilibrist: warning: {message}", file=sys.stderr if file is None else file)
    else:
        _show_warning(message, category, filename, lineno, file, line)


# installed before the commands are imported: importing the compiled core may warn
warnings.showwarning = _one_line_warning

from . import (  # noqa: E402
    check,
    commission,
    compare,
    demo,
    design,
    experiment,
    export_c,
    export_mjcf,
    hil,
    hil_client,
    identify,
    manoeuvre,
    params,
    region,
    reproduce,
    robust,
    simulate,
)
from ._common import Parser, UsageError  # noqa: E402

__all__ = ["build_parser", "main"]

#: The commands in the order ``--help`` lists them.
COMMANDS = (
    demo,
    reproduce,
    params,
    design,
    simulate,
    manoeuvre,
    region,
    compare,
    robust,
    experiment,
    identify,
    check,
    commission,
    export_c,
    export_mjcf,
    hil,
    hil_client,
)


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
    args = None
    try:
        args = parser.parse_args(argv)
        from ..budget import check_options

        check_options(args)  # the limits every command shares, before any work
        # a NumPy scalar that reaches a message through repr() reads 0.5, not
        # np.float64(0.5) (values in messages go through equilibrist.fmt; this is the net)
        with _plain_scalars():
            return args.func(args)
    except UsageError as err:
        print(f"{err}", file=sys.stderr)
        return 2
    except EquilibristError as err:
        print(f"equilibrist: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # e.g. `equilibrist reproduce | head`
        return 0
    except KeyboardInterrupt:
        print(f"equilibrist: interrupted; {_kept(args)}", file=sys.stderr)
        return 130


def _plain_scalars():
    """NumPy's scalar repr of before 2.0 (``0.5``) while a command runs."""
    import numpy as np

    return np.printoptions(legacy="1.25")


def _kept(args: argparse.Namespace | None) -> str:
    """What an interrupted command leaves: resumable work, or nothing."""
    if args is not None and getattr(args, "resumable", False):
        return (
            f"the finished work in {args.out} is kept: run the same command again to resume "
            "where it stopped"
        )
    return "nothing was written"


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
