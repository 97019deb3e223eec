"""``equilibrist manoeuvre``: the motions of section 1, tracked in closed loop under 12 V.

Sub-commands ``transfer`` (the harmonic transfer (1.9)-(1.11)), ``tilt`` (alpha = const,
case 1), ``slide`` (alpha = 0, case 2) and ``move`` (bring the robot's floor position to
a target, hold it, come back).  Each builds the reference (:mod:`equilibrist.manoeuvre`),
checks it against u0, the no-load speed, the floor, the board's ends and the
recoverable region - refusing with the numbers and the timing that would fit - and runs
it with the controller, sampling and sensors of ``simulate``.
"""

from __future__ import annotations

import argparse
import math

from ..errors import ParameterError
from ..fileio import json_bytes
from ..fmt import fmt
from ..progress import Stages
from ._common import (
    Outputs,
    add_controller_option,
    add_measurement_options,
    add_out_option,
    add_run_options,
    announce_compile,
    check_step_once,
    limits_of,
    loop_setup,
    positive,
    robot,
    sampling_of,
    suite_of,
    trajectory_files,
)

__all__ = ["register"]

#: ``--out`` when not given.
DEFAULT_OUT = "manoeuvre-out"
#: The stages of a manoeuvre with their shares of the run in percent (measured on the
#: 2-core machine: the corrections of the pulses on the full model and the run itself
#: take most of it); the progress bar's ETA follows them.
MANOEUVRE_STAGES: dict[str, float] = {
    "reference": 40.0,
    "closed loop": 40.0,
    "figures and files": 20.0,
}
_NAMES = (
    "trajectory.csv",
    "trajectory.npz",
    "summary.json",
    "trajectory.png",
    "reference.csv",
    "manoeuvre.json",
)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite number, got {text!r}")
    return value


def _nonzero(text: str) -> float:
    value = _number(text)
    if value == 0:
        raise argparse.ArgumentTypeError(f"expected a nonzero number, got {text!r}")
    return value


def _tilt(text: str) -> float:
    from ..names import TILT_LIMIT

    value = _number(text)
    if not 0 < abs(value) < TILT_LIMIT:
        raise argparse.ArgumentTypeError(
            f"expected a tilt with 0 < |alpha| < {TILT_LIMIT:g} rad, got {text!r}"
        )
    return value


def register(sub: argparse._SubParsersAction, common: argparse.ArgumentParser) -> None:
    run_opts = argparse.ArgumentParser(add_help=False)
    add_controller_option(run_opts, default="dlqr")
    add_run_options(run_opts, duration=None, rate=200.0)
    add_measurement_options(run_opts)
    run_opts.add_argument(
        "--settle",
        type=positive(allow_zero=True),
        default=15.0,
        help="seconds the run continues after the motion (default 15)",
    )
    run_opts.add_argument("--no-plot", action="store_true", help="do not write the PNG")
    run_opts.add_argument(
        "--no-progress", action="store_true", help="no progress bar through the stages"
    )
    add_out_option(run_opts, DEFAULT_OUT)
    m = sub.add_parser(
        "manoeuvre",
        help="the motions of section 1 in closed loop: transfer, tilt, slide, move",
        description="A motion of section 1 as a reference trajectory of the nonlinear model "
        "(computed torque), tracked by a registered controller plus the feed-forward, "
        "saturated (4.5), sampled and measured as in simulate; checked against 12 V, "
        "the motor's no-load speed, the floor and the board's ends before it runs.",
    )
    kinds = m.add_subparsers(dest="kind", required=True, parser_class=type(m))
    p = kinds.add_parser("transfer", parents=[common, run_opts], help="(1.9): alpha0 -> -alpha0")
    p.add_argument("--alpha0", type=_tilt, default=0.02, help="initial tilt, rad (default 0.02)")
    p.add_argument(
        "--omega", type=positive(), default=6.5, help="frequency of (1.9), rad/s (default 6.5)"
    )
    p.add_argument("--beta0", type=_number, default=0.0, help="initial beta, rad")
    p.add_argument("--beta-dot0", type=_number, default=0.0, help="initial beta', rad/s")
    p = kinds.add_parser("tilt", parents=[common, run_opts], help="case 1: hold alpha = const")
    p.add_argument("--alpha", type=_tilt, default=0.002, help="tilt to hold, rad (default 0.002)")
    p.add_argument("--hold", type=positive(), default=0.6, help="hold, s (default 0.6)")
    p.add_argument("--ramp", type=positive(), default=0.5, help="tilt and return ramps, s")
    p = kinds.add_parser("slide", parents=[common, run_opts], help="case 2: alpha = 0, beta' const")
    p.add_argument("--beta-dot", type=_nonzero, default=0.05, help="sliding speed beta', rad/s")
    p.add_argument("--slide", type=positive(), default=0.8, help="sliding time, s (default 0.8)")
    p.add_argument("--pulse", type=positive(), default=0.4, help="start and stop pulses, s")
    p = kinds.add_parser("move", parents=[common, run_opts], help="floor position to a target")
    p.add_argument(
        "--to", type=_nonzero, default=0.005, help="floor position of O', m (default 0.005)"
    )
    p.add_argument(
        "--hold",
        type=positive(allow_zero=True),
        default=0.3,
        help="hold, s (0: straight back; default 0.3)",
    )
    p.add_argument(
        "--pulse", type=positive(), default=0.55, help="acceleration pulses, s (default 0.55)"
    )
    m.set_defaults(func=run_command)


def _reference(args: argparse.Namespace, params):
    from .. import manoeuvre as mv

    if args.kind == "transfer":
        return mv.transfer_reference(
            params, alpha0=args.alpha0, omega=args.omega, beta0=args.beta0, beta_dot0=args.beta_dot0
        )
    if args.kind == "tilt":
        return mv.tilt_reference(params, alpha=args.alpha, hold=args.hold, ramp=args.ramp)
    if args.kind == "slide":
        return mv.slide_reference(
            params, beta_dot=args.beta_dot, slide=args.slide, pulse=args.pulse
        )
    return mv.move_reference(params, to=args.to, hold=args.hold, pulse=args.pulse)


def _inward(x: float, *, up: bool) -> float:
    """``x`` to three significant digits, rounded towards the inside of a range."""
    scale = 10.0 ** (2 - math.floor(math.log10(abs(x))))
    return (math.ceil(x * scale) if up else math.floor(x * scale)) / scale


def _proposal(args: argparse.Namespace, params, board: float) -> str:
    """The timing that would fit, searched when the asked one does not."""
    from .. import manoeuvre as mv

    if args.kind == "transfer":
        span = mv.transfer_omega_range(
            params, args.alpha0, beta0=args.beta0, beta_dot0=args.beta_dot0, board_half_length=board
        )
        return (
            f"no omega of 1 to 40 rad/s fits for alpha0 = {args.alpha0:g} rad: "
            "choose a smaller tilt"
            if span is None
            else f"omega in [{_inward(span[0], up=True):g}, {_inward(span[1], up=False):g}] "
            "rad/s fits"
        )
    if args.kind == "tilt":
        h = mv.longest(
            lambda v: mv.tilt_reference(params, alpha=args.alpha, hold=v, ramp=args.ramp),
            0.05, 20.0, board_half_length=board,
        )  # fmt: skip
        return (
            f"no hold fits at alpha = {args.alpha:g} rad: choose a smaller tilt"
            if h is None
            else f"the longest hold at alpha = {args.alpha:g} rad is {_inward(h, up=False):g} s"
        )
    if args.kind == "slide":
        T = mv.longest(
            lambda v: mv.slide_reference(params, beta_dot=args.beta_dot, slide=v, pulse=args.pulse),
            0.05, 20.0, board_half_length=board,
        )  # fmt: skip
        return (
            f"no slide fits at beta' = {args.beta_dot:g} rad/s: choose a slower one"
            if T is None
            else f"the longest slide at beta' = {args.beta_dot:g} rad/s is "
            f"{_inward(T, up=False):g} s"
        )
    far = mv.largest_move(params)
    # on the linear model the loads are proportional to the move, so one reference gives
    # the farthest that fits; the full model's loads are higher by 0.1 % at 20 mm (tested),
    # so 1 % inside it fits there too
    unit = 1e-3
    load = mv.feasibility(
        params,
        mv.linear_move_reference(
            params, to=math.copysign(unit, args.to), hold=args.hold, pulse=args.pulse
        ),
        board_half_length=board,
    ).load
    d = min(far, (1.0 - _LINEAR_MARGIN) * unit / load)
    reach = "none" if d < 1e-4 else f"{_inward(d * 1e3, up=False):g} mm"
    return (
        f"the farthest move that fits with {args.pulse:g} s pulses and a {args.hold:g} s hold "
        f"is {reach} (the robot can be "
        f"brought back from {far * 1e3:.3g} mm at most, the board would allow "
        f"{2 * board * 1e3:.0f} mm, and no position but 0 can be kept: it is no equilibrium)"
    )


#: Relative margin of the linear model's move estimates: a move whose linear loads exceed
#: a limit by more than it is refused without the full model, and the farthest move
#: proposed is this much inside the linear edge (the full model's loads are higher by
#: 0.1 % at 20 mm, tests/test_manoeuvre.py).
_LINEAR_MARGIN = 0.01
#: A move whose linear load (largest share of a limit) is at least this is refused on the
#: linear model at once; nearer the edge the full model decides.
_LINEAR_REFUSAL = 1.1


def _refuse_far_move(args: argparse.Namespace, params, board: float) -> None:
    """Refuse a move far beyond what fits on its linear reference
    (:func:`equilibrist.manoeuvre.linear_move_reference`), before the full model's (the
    reference of the full model takes seconds to build, the linear one a tenth of it).

    A move whose tilt pulses leave the tilts of section 1 is left to the full path, which
    refuses it naming the tilt."""
    import numpy as np

    from .. import manoeuvre as mv

    lin = mv.linear_move_reference(params, to=args.to, hold=args.hold, pulse=args.pulse)
    if np.max(np.abs(lin.state[:, 0])) >= mv.TILT_LIMIT:
        return
    check = mv.feasibility(params, lin, board_half_length=board)
    if check.load >= _LINEAR_REFUSAL:
        raise ParameterError(
            f"`move` does not fit: on the linear model (3.1) it {'; it '.join(check.problems)}; "
            f"{_proposal(args, params, board)}",
            field="move",
        )


def run_command(args: argparse.Namespace) -> int:
    """Build, check and run the manoeuvre; print its figures, write the outputs."""
    from ..registry import get_controller

    params = robot(args)
    if args.gains is None and not get_controller(args.controller, option="--controller").linear:
        raise ParameterError(
            f"`--controller` {args.controller!r} cannot track a reference: a manoeuvre is "
            "tracked by a linear law plus the feed-forward of section 1",
            field="--controller",
            value=args.controller,
        )
    if args.duration is not None:
        raise ParameterError(
            "`--duration` is set by the manoeuvre and --settle, not given", field="--duration"
        )
    if args.kind == "move" and args.board_half_length > 0:  # else refused with the limits
        # before the run's options load the simulation package: a refusal in a second
        _refuse_far_move(args, params, args.board_half_length)
    sampling = sampling_of(args, params, suite=suite_of(args))
    if sampling.rate is None:
        raise ParameterError(
            "`--rate` must be > 0 Hz: a manoeuvre is tracked by a sampled controller",
            field="--rate",
        )
    limits = limits_of(args)
    step_warnings = check_step_once(params, None, sampling, force=args.force_step)
    out = Outputs(args.out, _NAMES if not args.no_plot else _NAMES[:3] + _NAMES[4:])
    stages = Stages(not args.no_progress, f"manoeuvre {args.kind}", MANOEUVRE_STAGES)
    with stages:
        return _run(args, params, sampling, limits, out, stages, step_warnings)


def _run(args, params, sampling, limits, out, stages: Stages, step_warnings: list) -> int:
    """The manoeuvre's stages (:data:`MANOEUVRE_STAGES`): the reference with its
    corrections on the full model, the closed-loop run, the figures and files."""
    import numpy as np

    from .. import manoeuvre as mv

    stages.start("reference")
    try:
        ref = _reference(args, params)
    except ParameterError as err:
        if args.kind != "move" or err.field != "to" or abs(args.to) < mv.move_resolution(params):
            raise
        # a move beyond the tilts of section 1: say how far one can go
        raise ParameterError(
            f"{err}; {_proposal(args, params, limits.board_half_length)}",
            field="--to",
            value=args.to,
        ) from None
    check = mv.feasibility(params, ref, board_half_length=limits.board_half_length)
    if not check.ok:
        raise ParameterError(
            f"`{args.kind}` does not fit: it {'; it '.join(check.problems)}; "
            f"{_proposal(args, params, limits.board_half_length)}",
            field=args.kind,
        )
    if args.measurement == "camera" and args.estimator is None:
        # differences lag T/2 and amplify the image noise: the reference's fast
        # motion needs the observer (with fd the transfer ends on the floor)
        args.estimator = "observer"
    controller, measurement = loop_setup(args, params, sampling, reference=ref)
    announce_compile()
    stages.start("closed loop")
    res = mv.run(
        ref,
        controller,
        sampling=sampling,
        measurement=measurement,
        limits=limits,
        settle=args.settle,
    )
    f = res.figures
    print(f"{args.kind}: {fmt(ref.summary)}")
    print(
        f"closed loop: {f['outcome']} at t = {f['t_event']:.3f} s; peak |u| "
        f"{f['peak_u_motion']:.3g} V during the motion ({f['peak_u']:.3g} V in the run); "
        f"tracking error {f['tracking_error']:.3g} rad; floor position up to "
        f"{f['peak_floor_position'] * 1e3:.3g} mm"
    )
    for key in ("beta_increment", "beta_ddot_hold", "beta_dot_slide", "held_position"):
        if key in f:
            print(f"{key}: {f[key]:.6g}")
    stages.start("figures and files")
    files = trajectory_files(res.batch, plot=not args.no_plot, warnings=step_warnings)
    cols = np.column_stack([ref.t, ref.state, ref.u])
    header = "t,alpha,beta,phi,alpha_dot,beta_dot,phi_dot,u_ff\n"
    files["reference.csv"] = (
        header + "\n".join(",".join(repr(float(v)) for v in row) for row in cols) + "\n"
    ).encode()
    files["manoeuvre.json"] = json_bytes(
        {
            "kind": args.kind,
            "reference": ref.summary,
            "phases": ref.phases,
            "feasibility": {
                "u_peak": check.u_peak,
                "phi_dot_peak": check.phi_dot_peak,
                "clearance": check.clearance,
                "overhang": check.overhang,
                "recoverable": check.recoverable,
            },
            "closed_loop": f,
            "warnings": step_warnings,
        }
    )
    out.write(files)
    return 0
