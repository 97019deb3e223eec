"""``equilibrist check``: the signs and zeros of a built robot from a held-robot run.

A thin command over :func:`equilibrist.check.check_log` (and, with ``--simulate``,
:func:`equilibrist.held.simulate_held`, which writes such a run for a robot with the
faults named by ``--fault``).  Exit code 0 when the signs and zeros agree with the model,
1 when they do not (the report says what to flip or offset), 2 for a usage mistake.
"""

from __future__ import annotations

import argparse

from ..errors import ParameterError
from ..fileio import json_bytes
from ._common import Outputs, positive, robot

__all__ = ["DEFAULT_OUT", "register", "run"]

#: ``--out`` of ``--simulate`` when not given.
DEFAULT_OUT = "check-out"


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``check`` sub-command."""
    from ..names import HELD_FAULTS as FAULTS

    p = sub.add_parser(
        "check",
        parents=[common],
        help="check the signs and zeros of a built robot from a held-robot run",
        description=(
            "Read a held-robot run (the board held level in a soft clamp; drive off, on at "
            "0 V, a voltage doublet) and say whether the voltage, encoder, camera and angle "
            "signs and zero offsets agree with the model of --params, and if not which to "
            "flip or offset.  Exit code 0: they agree; 1: they do not.  With --simulate, "
            "write such a run of the robot of --params instead (held.csv in --out)."
        ),
    )
    p.add_argument("log", metavar="LOG", nargs="?", help="the held-robot run (.csv or .npz)")
    p.add_argument("--json", action="store_true", help="print the report as JSON")
    p.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help=f"write check.json and check.txt there (with --simulate: held.csv; default "
        f"./{DEFAULT_OUT})",
    )
    p.add_argument(
        "--simulate",
        action="store_true",
        help="write a simulated held-robot run of the robot of --params (held.csv)",
    )
    p.add_argument(
        "--fault",
        action="append",
        default=[],
        metavar="NAME[=VALUE]",
        help=f"with --simulate: a mistake of the robot, one of {', '.join(FAULTS)} (repeatable)",
    )
    p.add_argument("--seed", type=int, default=0, help="with --simulate: noise seed (default 0)")
    p.add_argument(
        "--noise",
        type=positive(float, allow_zero=True),
        default=0.02,
        help="with --simulate: image noise, image units (default 0.02)",
    )
    p.add_argument(
        "--encoder-noise",
        type=positive(float, allow_zero=True),
        default=0.01,
        help="with --simulate: encoder noise, rad/s (default 0.01)",
    )
    p.set_defaults(func=run)


def _faults(specs: list[str]):
    from dataclasses import fields, replace

    from ..held import Faults

    out = Faults()
    for spec in specs:
        name, _, value = spec.partition("=")
        try:
            v = float(value) if value else None
        except ValueError:
            raise ParameterError(
                f"`--fault` {spec!r}: the value must be a number", field="--fault"
            ) from None
        one = Faults.one(name.strip(), v)
        changed = {
            f.name: getattr(one, f.name)
            for f in fields(one)
            if getattr(one, f.name) != getattr(Faults(), f.name)
        }
        out = replace(out, **changed)
    return out


def run(args: argparse.Namespace) -> int:
    """Run ``check``; returns 0 (agrees), 1 (disagrees) or writes the simulated run."""
    params = robot(args)
    if args.simulate:
        from ..held import simulate_held

        if args.log is not None:
            raise ParameterError(
                "`--simulate` writes a run; give no LOG with it", field="--simulate"
            )
        faults = _faults(args.fault)
        out = Outputs(args.out or DEFAULT_OUT, ("held.csv",))
        log = simulate_held(
            params,
            faults=faults,
            noise_std=args.noise,
            encoder_noise_std=args.encoder_noise,
            seed=args.seed,
        )
        out.write({"held.csv": log.csv_bytes()})
        return 0
    if args.fault:
        raise ParameterError("`--fault` is used with --simulate only", field="--fault")
    if args.log is None:
        raise ParameterError(
            "`LOG` is required (the held-robot run), or --simulate to write one", field="LOG"
        )
    from ..check import check_log
    from ..runlog import load_log

    log = load_log(args.log)
    out = None if args.out is None else Outputs(args.out, ("check.json", "check.txt"))
    report = check_log(log, params)
    text = "\n".join(report.lines()) + "\n"
    doc = json_bytes(report.to_dict()).decode()
    print(doc if args.json else text, end="")
    if out is not None:
        out.write({"check.json": doc.encode(), "check.txt": text.encode()})
    return 0 if report.passed else 1
