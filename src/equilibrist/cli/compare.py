"""``equilibrist compare``: the comparison experiment (:func:`equilibrist.compare.compare`)
as a command: it prints the markdown table and writes it with the JSON into ``--out``."""

from __future__ import annotations

import argparse
import math
from dataclasses import replace

from ..fileio import json_bytes
from ..registry import controller_names
from ._common import (
    Outputs,
    add_out_option,
    add_suite_option,
    announce_compile,
    count,
    name_list,
    robot,
    suite_of,
)

__all__ = ["register"]

#: ``--out`` when not given.
DEFAULT_OUT = "compare-out"


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    from ..effort import ENGINE_EFFORT, LOOP_EFFORT
    from ..names import COMPARE_CONTROLLERS as CONTROLLERS
    from ..names import COMPARE_SCENARIOS as SCENARIOS

    p = sub.add_parser(
        "compare",
        parents=[common],
        help="paper vs LQR vs saturation-aware vs MPC: regions, fractions, pushes",
        description="Largest recoverable alpha0/beta0, recoverable fraction of a box and a "
        "standard push for each controller, ideal and with a real camera (100 Hz, one "
        "sample delay). MPC and observer runs are budgeted (Python loops). Finished rows "
        "are kept in OUT/rows, so an interrupted run resumes.",
    )
    p.add_argument(
        "--controllers",
        type=name_list(controller_names(), "controllers"),
        default=list(CONTROLLERS),
        metavar="NAME,...",
        help=f"comma-separated registered controllers (default {','.join(CONTROLLERS)})",
    )
    p.add_argument(
        "--scenarios",
        type=name_list(SCENARIOS, "scenarios"),
        default=["ideal", "camera"],
        metavar="NAME,...",
        help=f"comma-separated, from {', '.join(SCENARIOS)} (default ideal,camera)",
    )
    add_suite_option(
        p,
        what="adds the scenario sensors:NAME, the suite's measurement in the sampled loop "
        "at its camera's rate and delay",
    )
    p.add_argument(
        "--rate",
        type=float,
        default=1000.0,
        help="ideal-scenario rate of linear laws, Hz (default 1000)",
    )
    p.add_argument(
        "--mpc-rate", type=float, default=200.0, help="ideal-scenario rate of MPC, Hz (default 200)"
    )
    p.add_argument(
        "--n-box",
        type=count,
        default=ENGINE_EFFORT.n_box,
        help=f"box samples on the engine (default {ENGINE_EFFORT.n_box})",
    )
    p.add_argument(
        "--n-box-loop",
        type=count,
        default=LOOP_EFFORT.n_box,
        help=f"box samples in the Python loop (default {LOOP_EFFORT.n_box})",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=ENGINE_EFFORT.duration,
        help=f"horizon on the engine, s (default {ENGINE_EFFORT.duration:g})",
    )
    p.add_argument(
        "--loop-duration",
        type=float,
        default=LOOP_EFFORT.duration,
        help=f"horizon in the Python loop, s (default {LOOP_EFFORT.duration:g})",
    )
    p.add_argument(
        "--seed",
        type=int,
        default=0,
        help="seed of the box samples and the camera noise, integer >= 0 (default 0)",
    )
    what = "output folder: compare.md, compare.json and the finished rows in rows/"
    add_out_option(p, DEFAULT_OUT, what=what)
    p.add_argument(
        "--tolerance",
        type=float,
        default=None,
        metavar="P",
        help="add a robustness section: success of the linear laws on robots drawn within "
        "+-P (uniform, 0 < P < 1) of the twelve uncertain parameters and against p = 0.05 "
        "... 0.3 (equilibrist robust); also writes robustness.png",
    )
    p.add_argument(
        "--robust-n", type=count, default=500, help="robots per p of that section (default 500)"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument(
        "--max-hours",
        type=float,
        default=12.0,
        help="refuse a comparison estimated to take longer on this machine, hours (default 12)",
    )
    p.set_defaults(func=run, resumable=True)


def _budget(base, option: str, **changes):
    """``base`` with ``changes``; errors name the command-line option."""
    from ..errors import ParameterError

    try:
        return replace(base, **changes)
    except ParameterError as err:
        raise ParameterError(
            f"`{option[err.field]}` must be as the budget allows: {err}",
            field=option[err.field],
            value=err.value,
        ) from None


def run(args: argparse.Namespace) -> int:
    """Run ``equilibrist compare``: print the markdown table, write it and the JSON.

    Every option and the output folder are checked before anything is simulated.
    """
    from ..budget import Estimate
    from ..budget import check as budget_check
    from ..compare import ENGINE_EFFORT, LOOP_EFFORT, check_rate, compare, estimate_parts
    from ..errors import ParameterError, check_seed

    params = robot(args)
    suite = suite_of(args)
    check_rate("--rate", args.rate)
    check_rate("--mpc-rate", args.mpc_rate)
    check_seed(args.seed, "--seed")
    engine = _budget(
        ENGINE_EFFORT,
        {"n_box": "--n-box", "duration": "--duration"},
        n_box=args.n_box,
        duration=args.duration,
    )
    loop = _budget(
        LOOP_EFFORT,
        {"n_box": "--n-box-loop", "duration": "--loop-duration"},
        n_box=args.n_box_loop,
        duration=args.loop_duration,
    )
    if not (math.isfinite(args.max_hours) and args.max_hours > 0):
        raise ParameterError(
            f"`--max-hours` must be > 0: {args.max_hours!r}",
            field="--max-hours",
            value=args.max_hours,
        )
    parts = estimate_parts(
        args.controllers,
        args.scenarios,
        rate=args.rate,
        mpc_rate=args.mpc_rate,
        engine_budget=engine,
        loop_budget=loop,
        suite=suite,
    )
    # each budget's memory names its own count; the time of both, the larger's options
    sides = {
        "engine": ("--n-box", engine.n_box, "--duration", engine.duration),
        "loop": ("--n-box-loop", loop.n_box, "--loop-duration", loop.duration),
    }
    for side, (option, value, _, _) in sides.items():
        budget_check(Estimate(0.0, parts[side].memory), option=option, value=value, max_hours=None)
    n_opt, n_value, d_opt, d_value = sides[max(parts, key=lambda k: parts[k].seconds)]
    budget_check(
        Estimate(sum(p.seconds for p in parts.values()), max(p.memory for p in parts.values())),
        option=f"{n_opt}` x `{d_opt}",
        value=f"{n_value} x {d_value:g} s",
        max_hours=args.max_hours,
    )
    tolerances = None
    if args.tolerance is not None:
        from ..design.robust import ROBUST_PARAMETERS
        from ..tolerance import uniform_tolerances

        if not (math.isfinite(args.tolerance) and 0 < args.tolerance < 1):
            raise ParameterError(
                f"`--tolerance` must be in (0, 1): {args.tolerance!r}", field="--tolerance"
            )
        if args.robust_n < 1:
            raise ParameterError(f"`--robust-n` must be >= 1: {args.robust_n}", field="--robust-n")
        tolerances = uniform_tolerances(args.tolerance, ROBUST_PARAMETERS).check(params)
        from ..robust.analysis import DEFAULT_SWEEP, check_robots

        check_robots(
            args.robust_n,
            len(DEFAULT_SWEEP),
            args.robust_n,
            spelling={"n": "--robust-n", "sweep_n": "--robust-n"},
        )
    out = Outputs(args.out, ("compare.md", "compare.json", "robustness.png"))
    announce_compile(n_trajectories=1000)
    rows = out.create() / "rows"
    res = compare(
        params,
        controllers=args.controllers,
        scenarios=args.scenarios,
        rate=args.rate,
        mpc_rate=args.mpc_rate,
        engine_budget=engine,
        loop_budget=loop,
        seed=args.seed,
        cache_dir=rows,
        progress=not args.no_progress,
        tolerances=tolerances,
        robust_n=args.robust_n,
        suite=suite,
    )
    text = res.to_markdown()
    print(text)
    files = {
        "compare.md": (text + "\n").encode(),
        "compare.json": json_bytes(res.to_json()),
    }
    if res.robustness is not None:
        from ..viz.robust_plot import sweep_png

        files["robustness.png"] = sweep_png(res.robustness)
    out.write(files)
    return 0
