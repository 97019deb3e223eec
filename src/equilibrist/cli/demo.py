"""``equilibrist demo``: the main job on one robot (the quick start's first command)."""

from __future__ import annotations

import argparse

from ._common import Outputs, announce_compile, robot

__all__ = ["register"]

#: ``--out`` when not given.
DEFAULT_OUT = "equilibrist-out"


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "demo",
        parents=[common],
        help="reproduce, design, simulate a recovery, write report/plots/animation",
        description="Reproduce section 7, design both paper controllers, simulate a "
        "recovery from a small push on the nonlinear saturated model and write the HTML "
        "report, plots and animations, all together.",
    )
    p.add_argument(
        "--out", default=DEFAULT_OUT, metavar="DIR", help=f"output folder (default ./{DEFAULT_OUT})"
    )
    p.add_argument("--no-animation", action="store_true", help="skip the MP4/GIF (faster)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..demo import DEMO_FILES, run_demo

    params = robot(args)
    Outputs(args.out, DEMO_FILES)  # checked before any work
    announce_compile()
    from ..reproduce import is_section7

    res = run_demo(
        params, out_dir=args.out, animations=not args.no_animation, robot_name=args.params
    )
    if is_section7(params):
        print("Golubev (2002), section 7: printed values against equilibrist")
    else:
        print(f"The section 7 quantities for the robot of {args.params}")
    print(res.table)
    print()
    for name, outcome in res.outcomes.items():
        print(f"{name}: {outcome}")
    for path in res.files.values():
        print(f"wrote {path}")
    return 0
