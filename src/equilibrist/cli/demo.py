"""``equilibrist demo``: the main job on one robot (the quick start's first command)."""

from __future__ import annotations

import argparse
import math

from ._common import Outputs, add_out_option, announce_compile, robot

__all__ = ["register"]

#: ``--out`` when not given.
DEFAULT_OUT = "equilibrist-out"


def _factor(text: str) -> float | None:
    """``auto`` or a number >= 1."""
    if text.strip().lower() == "auto":
        return None
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value >= 1.0):
        raise argparse.ArgumentTypeError(f"expected auto or a number >= 1, got {text!r}")
    return value


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "demo",
        parents=[common],
        help="what the paper claims, what is true, the robot moving: report, plots, animations",
        description="Reproduce section 7; measure each controller's region against the "
        "paper's claim (5.18) and the null-controllable limit; run the paper's design "
        "against ours from a start only ours recovers from; carry out the transfer (1.9) "
        "and a move of the floor position in closed loop under 12 V; write the HTML "
        "report (findings first), plots and animations, all together.",
    )
    add_out_option(p, DEFAULT_OUT)
    p.add_argument("--no-animation", action="store_true", help="skip the MP4/GIF (faster)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar through the stages")
    p.add_argument(
        "--exaggerate",
        type=_factor,
        default=None,
        metavar="auto|N",
        help="draw alpha and beta N times larger in the player and the animations, labelled "
        "on every frame (default auto: per scene the largest of 1, 2, 5, 10, ... that keeps "
        "the picture physical; 1 for a fall)",
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from ..demo import DEMO_FILES, run_demo

    params = robot(args)
    Outputs(args.out, DEMO_FILES)  # checked before any work
    announce_compile(n_trajectories=1000)  # the regions run large batches: both workers
    from ..reproduce import is_section7

    res = run_demo(
        params,
        out_dir=args.out,
        animations=not args.no_animation,
        robot_name=args.params,
        exaggeration=args.exaggerate,
        progress=not args.no_progress,
    )
    if is_section7(params):
        print("Golubev (2002), section 7: printed values against equilibrist")
    else:
        print(f"The section 7 quantities for the robot of {args.params}")
    print(res.table)
    print()
    for n, (title, _) in enumerate(res.findings, start=1):
        print(f"{n}. {title}")
    print()
    for name, outcome in res.outcomes.items():
        print(f"{name}: {outcome}")
    for path in res.files.values():
        print(f"wrote {path}")
    return 0
