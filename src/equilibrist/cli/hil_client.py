"""``equilibrist hil-client``: a controller against ``equilibrist hil``, in Python.

A thin command over :func:`equilibrist.hil.client.run_client`: the registered design at
``--rate`` on the observer that the exported C runs (its Python twin,
:func:`equilibrist.export.c.controller_for_export`), or with ``--compiled FOLDER`` the
exported C itself through the system compiler, answering the server's sensor packets
until the run ends.  No POSIX C client is needed: it runs wherever Python does.
"""

from __future__ import annotations

import argparse
import math

from ..errors import require
from ._common import add_controller_option, parse_address, robot

__all__ = ["register", "run"]


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    """Add the ``hil-client`` sub-command."""
    p = sub.add_parser(
        "hil-client",
        parents=[common],
        help="run a controller against equilibrist hil (Python client, any OS)",
        description=(
            "Connect to `equilibrist hil` at HOST:PORT, send a hello and answer every "
            "sensor packet (alpha, beta, phi') with the voltage of the controller: the "
            "registered design on the exported observer, or --compiled FOLDER (the "
            "output of export-c, built with the system C compiler)."
        ),
    )
    p.add_argument("address", metavar="HOST:PORT", help="the server, e.g. 127.0.0.1:9000")
    add_controller_option(p, default="lqr", linear_only=True)
    p.add_argument("--rate", type=float, required=True, help="control rate, Hz")
    p.add_argument(
        "--delay", type=int, default=1, help="samples of delay the observer models (default 1)"
    )
    p.add_argument(
        "--compiled",
        metavar="FOLDER",
        default=None,
        help="run the exported C of FOLDER (eq_controller.c) instead of its Python twin",
    )
    p.add_argument(
        "--wait", type=float, default=30.0, help="seconds to wait for the run (default 30)"
    )
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    """Run the client; returns 0 when the server ended the run."""
    from ..export.c import controller_for_export
    from ..hil.client import run_client
    from ..sim.measurement import CAMERA_OUTPUTS

    params = robot(args)
    host, port = parse_address(args.address, option="HOST:PORT")
    require("HOST:PORT", args.address, port > 0, "a server's port (not 0)")
    require(
        "--rate", args.rate, math.isfinite(args.rate) and 0 < args.rate <= 1e5, "in (0, 1e5] Hz"
    )
    require("--delay", args.delay, 0 <= args.delay <= 1000, "an integer in [0, 1000]")
    require("--wait", args.wait, math.isfinite(args.wait) and args.wait > 0, "> 0 (s)")
    if args.compiled is not None:
        from ..export.compiled import CompiledController

        controller = CompiledController(
            args.compiled, outputs=CAMERA_OUTPUTS, rate=args.rate, delay=args.delay
        )
    else:
        controller = controller_for_export(
            args.controller if args.gains is None else None,
            params,
            rate=args.rate,
            estimator="observer",
            gains=args.gains,
            delay=args.delay,
            option="--controller",
        )
    result = run_client((host, port), controller, wait=args.wait)
    how = "the run ended" if result.ended else "the server went silent"
    print(f"answered {result.answered} samples (last {result.last_seq}); {how}")
    return 0 if result.ended else 1
