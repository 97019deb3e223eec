"""``equilibrist export-mjcf``: the robot as a MuJoCo model (MJCF).

A thin command over :func:`equilibrist.export.mjcf.mjcf`; it writes
``equilibrist.xml`` and needs no MuJoCo installed (the model is text).  Every option is
checked, and the folder too, before anything is written.
"""

from __future__ import annotations

import argparse
import math

from ..errors import ParameterError, require
from ._common import Outputs, add_out_option, robot

__all__ = ["DEFAULT_OUT", "register", "run"]

#: ``--out`` when not given.
DEFAULT_OUT = "mjcf-out"
#: The file the command writes.
FILE_NAME = "equilibrist.xml"
#: How the command spells the fields of :class:`~equilibrist.export.mjcf.MjcfOptions`.
SPELLING = {
    "timestep": "--timestep",
    "collision": "--collision",
    "board_half_length": "--board-half-length",
    "mu_board": "--mu-board",
    "mu_floor": "--mu-floor",
}


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``export-mjcf`` sub-command."""
    from ..export.mjcf import COLLISIONS, MjcfOptions

    d = MjcfOptions()
    p = sub.add_parser(
        "export-mjcf",
        parents=[common],
        help="the robot as a MuJoCo model (MJCF)",
        description=(
            "Write the robot as a planar MuJoCo model: cylinder and board rolling on "
            "friction contacts, flywheel and geared motor rotor, the drive c1 u and the "
            "back-EMF c2 phi'; contact settings that roll without measurable slip "
            "(docs/export.md).  Writes equilibrist.xml."
        ),
    )
    p.add_argument(
        "--timestep",
        type=float,
        default=d.timestep,
        help=f"MuJoCo step, s (default {d.timestep:g})",
    )
    p.add_argument(
        "--collision",
        default=d.collision,
        help=f"how the cylinder collides: {' or '.join(COLLISIONS)} (default {d.collision}: "
        "exact in the plane of motion)",
    )
    p.add_argument(
        "--board-half-length",
        type=float,
        default=d.board_half_length,
        help=f"half-length of the board, m (default {d.board_half_length:g})",
    )
    p.add_argument(
        "--mu-board",
        type=float,
        default=d.mu_board,
        help=f"friction board-cylinder (default {d.mu_board:g})",
    )
    p.add_argument(
        "--mu-floor",
        type=float,
        default=d.mu_floor,
        help=f"friction cylinder-floor (default {d.mu_floor:g})",
    )
    p.add_argument(
        "--alpha0", type=float, default=0.0, help="keyframe 'initial': alpha, rad (default 0)"
    )
    p.add_argument(
        "--beta0", type=float, default=0.0, help="keyframe 'initial': beta, rad (default 0)"
    )
    add_out_option(p, DEFAULT_OUT)
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Write ``equilibrist.xml``; returns 0.

    Raises
    ------
    ParameterError
        For an option that is not allowed.
    OutputError
        If ``--out`` cannot hold the file.
    """
    from ..export.mjcf import MjcfOptions, mjcf

    params = robot(args)
    values = {name: getattr(args, name) for name in SPELLING}
    try:
        options = MjcfOptions(**values)
    except ParameterError as err:
        shown = SPELLING.get(err.field or "", err.field)
        raise ParameterError(
            str(err).replace(f"`{err.field}`", f"`{shown}`"), field=shown, value=err.value
        ) from None
    for opt, v in (("--alpha0", args.alpha0), ("--beta0", args.beta0)):
        require(opt, v, math.isfinite(v) and abs(v) < math.pi / 2, "in (-pi/2, pi/2) rad")
    out = Outputs(args.out, (FILE_NAME,))
    text = mjcf(params, options=options, initial=[args.alpha0, args.beta0, 0.0, 0.0, 0.0, 0.0])
    out.write({FILE_NAME: text.encode()})
    return 0
