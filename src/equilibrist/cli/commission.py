"""``equilibrist commission``: build sheet -> ... -> a C controller on the robot, one command.

A thin command over :func:`equilibrist.commission.commission`.  ``--params`` is the
build sheet; ``--truth`` a robot file of the true robot to simulate the runs on (or
``--run`` a recorded identification run of the schedule, ``--held`` a recorded
held-robot run).  Finished stages are kept in ``--out``/stages: the same command again
resumes.  Exit code 0 when the verdict passes, 1 when it does not.
"""

from __future__ import annotations

import argparse

from ..errors import ParameterError
from ._common import Outputs, add_out_option, positive

__all__ = ["DEFAULT_OUT", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "commission-out"


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``commission`` sub-command."""
    p = sub.add_parser(
        "commission",
        parents=[common],
        help="the whole path from the build sheet to a C controller that balances",
        description=(
            "Build sheet (--params) -> prior with its tolerance -> sign check -> experiment "
            "-> the recorded run (--run, or simulated on --truth) -> identify -> design on "
            "the identified robot with its identified tolerance -> export-c with the "
            "Cortex-M skeleton -> the compiled C in the loop on the true robot with the "
            "camera -> verdict.  Writes prior.toml, identified.toml, schedule.json, the C "
            "files, commission.json and report.md; resumes from --out/stages."
        ),
    )
    p.add_argument("--truth", metavar="FILE", default=None, help="the true robot (robot file)")
    p.add_argument("--run", metavar="LOG", default=None, help="a recorded identification run")
    p.add_argument("--held", metavar="LOG", default=None, help="a recorded held-robot run")
    p.add_argument("--runs", type=positive(int), default=100, help="closed-loop runs (default 100)")
    p.add_argument(
        "--run-seconds",
        type=positive(float, upper=3600.0),
        default=40.0,
        help="length of each closed-loop run, s (default 40)",
    )
    p.add_argument(
        "--duration",
        type=positive(float, upper=3600.0),
        default=60.0,
        help="length of the identification run, s (default 60)",
    )
    p.add_argument(
        "--design-robots",
        type=positive(int),
        default=10,
        help="robots that check the experiment (default 10)",
    )
    p.add_argument("--seed", type=int, default=0, help="seed of the noise (default 0)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run, resumable=True)


def run(args: argparse.Namespace) -> int:
    """Run the chain; print the verdict; write the files."""
    from ..buildsheet import load_sheet
    from ..commission import CommissionOptions, commission
    from ..export.c import FILE_NAMES
    from ..export.mcu import MCU_FILE_NAMES
    from ..runlog import load_log
    from ..runner import ProgressBar
    from ._common import robot_and_tolerances

    if args.params is None:
        raise ParameterError(
            "`--params` must name the build sheet (a robot file with a [drive] table)",
            field="--params",
        )
    robot_and_tolerances(args)  # the usual checks of --params (a regular file, its size)
    sheet = load_sheet(args.params)
    truth = None
    if args.truth is not None:
        from ..buildsheet import load_robot_file

        truth = load_robot_file(args.truth)[0]
    run_log = None if args.run is None else load_log(args.run)
    held = None if args.held is None else load_log(args.held)
    if truth is None and run_log is None:
        raise ParameterError(
            "give `--truth` (a robot to simulate the runs on) or `--run` (a recorded run)",
            field="--truth",
        )
    options = CommissionOptions(
        runs=args.runs,
        run_seconds=args.run_seconds,
        duration=args.duration,
        design_robots=args.design_robots,
        seed=args.seed,
    )
    names = (
        "prior.toml",
        "identified.toml",
        "schedule.json",
        "commission.json",
        "report.md",
        *FILE_NAMES,
        *MCU_FILE_NAMES,
    )
    out = Outputs(args.out, names)
    stages = out.create() / "stages"
    steps = 7 + -(-options.runs // 25)
    with ProgressBar(not args.no_progress, "commission", total=steps, unit="step") as bar:
        seen = set()

        def progress(stage: str, done: int, total: int) -> None:
            bar.describe(stage)
            key = (stage, done)
            if done > 0 and key not in seen:
                seen.add(key)
                bar.advance(1)

        result = commission(
            sheet,
            truth=truth,
            run_log=run_log,
            held_log=held,
            options=options,
            cache=stages,
            progress=progress,
        )
    print(("PASS: " if result.passed else "FAIL: ") + result.summary["verdict"]["text"])
    files = {k.removeprefix("c/"): v for k, v in result.files.items()}
    out.write({k: v for k, v in files.items() if k in names})
    return 0 if result.passed else 1
