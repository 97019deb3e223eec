"""``equilibrist design``: the paper's closed-form gains (3.7), (4.4), (4.8)."""

from __future__ import annotations

import argparse

from ..fileio import json_bytes
from ._common import float_list, robot

__all__ = ["register"]


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    p = sub.add_parser(
        "design",
        parents=[common],
        help="the paper's closed-form gains",
        description="Gains placing the linear closed loop at five distinct negative real "
        "poles (3.7), (4.4), checked against the eigenvalues of the closed loop.",
    )
    p.add_argument(
        "--poles",
        type=float_list(5, "poles"),
        metavar="L1,...,L5",
        help="five distinct negative real poles (default: -1,-1.01,...,-1.04); with "
        "--k4-zero the base poles lambda-bar (default: -15,...,-19)",
    )
    p.add_argument("--k4-zero", action="store_true", help="scale the poles so that k4 = 0 (4.8)")
    p.add_argument("--json", action="store_true", help="print JSON")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from ..design.paper import PAPER_FAST_BASE_POLES, PAPER_SLOW_POLES, k4_zero_design, paper_gains
    from ..model.linear import closed_loop_matrix

    p = robot(args)
    if args.k4_zero:
        res = k4_zero_design(p, PAPER_FAST_BASE_POLES if args.poles is None else args.poles)
        gains, poles, chi = res.gains, list(res.poles), res.chi
    else:
        poles = list(PAPER_SLOW_POLES) if args.poles is None else args.poles
        gains, chi = paper_gains(p, poles), None  # checks the eigenvalues (DesignError)
    achieved = np.sort(np.linalg.eigvals(closed_loop_matrix(p, gains)).real)
    out = {
        "gains": {f"k{i + 1}": float(g) for i, g in enumerate(gains)},
        "poles_requested": sorted(float(x) for x in poles),
        "poles_achieved": [float(x) for x in achieved],
        "chi": chi,
    }
    if args.json:
        print(json_bytes(out).decode(), end="")
        return 0
    if chi is not None:
        print(f"chi = {chi:.6g}")
    for k, v in out["gains"].items():
        print(f"{k} = {v:.6g}")
    print("closed-loop poles:", ", ".join(f"{x:.6g}" for x in achieved))
    return 0
