"""``equilibrist region``: regions of attraction on the nonlinear saturated model.

Sub-commands ``slice``, ``bisect``, ``montecarlo`` and ``table``; see
:mod:`equilibrist.region.tasks`.  Bad options raise :class:`ParameterError` (one line,
exit code 2 in the CLI).
"""

from __future__ import annotations

import argparse
import csv
import io
import math
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..budget import Estimate, engine_estimate
from ..budget import check as budget_check
from ..errors import ParameterError
from ..fileio import json_bytes
from ..fmt import fmt
from ..names import LIMITS, MAX_STATES, STATE_NAMES
from ..registry import controller_names
from ._common import (
    ALPHA_LIMIT,
    DEFAULT_BOX,
    SPELLING,
    Outputs,
    add_controller_option,
    add_dask_options,
    add_held_option,
    add_out_option,
    add_run_options,
    add_suite_option,
    announce_compile,
    assignments,
    box,
    camera_sampling,
    check_alpha,
    check_step_once,
    controller_law,
    count,
    held_band_of,
    limits_of,
    name_list,
    note,
    robot,
    sampling_of,
    step_checked,
    suite_of,
)

if TYPE_CHECKING:
    import numpy as np

    from ..params import RobotParams
    from ..runner import RunConfig

__all__ = ["register"]

#: ``--rate`` when not given, Hz.
_DEFAULT_RATE = 1000.0

_UNITS = {"alpha": "rad", "beta": "rad", "phi": "rad"}


def _axis(text: str) -> tuple[str, float, float, int]:
    """``name:lo:hi:n`` -> (name, lo, hi, n)."""
    parts = text.split(":")
    try:
        name, lo, hi, n = parts[0], float(parts[1]), float(parts[2]), int(parts[3])
        bad = len(parts) != 4 or not (math.isfinite(lo) and math.isfinite(hi)) or hi <= lo
        if bad or n < 2 or name not in STATE_NAMES:
            raise ValueError
    except (ValueError, IndexError):
        raise argparse.ArgumentTypeError(
            f"expected NAME:LO:HI:N with NAME in {', '.join(STATE_NAMES)}, LO < HI and "
            f"N >= 2, e.g. alpha:-0.01:0.01:200; got {text!r}"
        ) from None
    check_alpha(name, lo, hi)
    return name, lo, hi, n


def _values(text: str) -> dict[str, float]:
    """``NAME=V,...`` -> {name: value} (finite values, each name once)."""
    out = {}
    for k, v in assignments(text).items():
        try:
            out[k] = float(v)
        except ValueError:
            raise argparse.ArgumentTypeError(f"`{k}` must be a number, got {v!r}") from None
        if not math.isfinite(out[k]):
            raise argparse.ArgumentTypeError(f"`{k}` must be finite, got {v!r}")
    return out


def _state(text: str) -> tuple[float, ...]:
    """``NAME=V,...`` -> the full state, coordinates not named 0."""
    values = _values(text)
    return tuple(values.get(k, 0.0) for k in STATE_NAMES)


def _direction(text: str) -> tuple[float, ...]:
    d = _state(text)
    if not any(v != 0 for v in d):
        raise argparse.ArgumentTypeError(
            f"a direction needs a non-zero coordinate, e.g. alpha=1; got {text!r}"
        )
    return d


def _base_values(text: str) -> dict[str, float]:
    values = _values(text)
    check_alpha("alpha", values.get("alpha", 0.0))
    return values


#: ``--out`` when not given.
DEFAULT_OUT = "region-out"


def register(
    subparsers: argparse._SubParsersAction, common_parent: argparse.ArgumentParser
) -> argparse.ArgumentParser:
    """Add ``region`` with its sub-commands; returns the ``region`` parser."""
    sim = argparse.ArgumentParser(add_help=False)
    add_run_options(sim, duration=None, rate=_DEFAULT_RATE)
    add_out_option(sim, DEFAULT_OUT)
    add_dask_options(sim)
    sim.add_argument("--no-progress", action="store_true", help="no progress bar")
    sim.add_argument(
        "--max-hours",
        type=float,
        default=12.0,
        help="refuse a run estimated to take longer on this machine, hours (default 12; "
        "not checked with --scheduler)",
    )

    region = subparsers.add_parser(
        "region",
        help="regions of attraction on the nonlinear saturated model",
        description="Where does a controller really hold the robot? Outcomes of many "
        "initial states on the nonlinear model (1.6) with the saturated law (4.5), beside "
        "the paper's region (5.18) and the exact null-controllable region.",
    )
    sub = region.add_subparsers(dest="region_command", required=True, parser_class=type(region))

    p = sub.add_parser("slice", parents=[common_parent, sim], help="2-D grid of outcomes")
    add_controller_option(p, engine_only=True)
    axis_help = (
        "grid axis: coordinate NAME (" + ", ".join(STATE_NAMES) + ") from LO to HI in N "
        "points (rad, rad/s; |alpha| < pi/2)"
    )
    p.add_argument(
        "--x",
        type=_axis,
        default=("alpha", -0.01, 0.01, 200),
        metavar="NAME:LO:HI:N",
        help=axis_help + " (default alpha:-0.01:0.01:200)",
    )
    p.add_argument(
        "--y",
        type=_axis,
        default=("beta", -0.2, 0.2, 200),
        metavar="NAME:LO:HI:N",
        help=axis_help + " (default beta:-0.2:0.2:200)",
    )
    p.add_argument(
        "--base",
        type=_base_values,
        default={},
        metavar="NAME=V,...",
        help="values of the coordinates that are not slice axes, e.g. phi_dot=1 (default all zero)",
    )
    p.set_defaults(region_func=_cmd_slice)

    p = sub.add_parser("bisect", parents=[common_parent, sim], help="largest recoverable scale")
    add_controller_option(p, engine_only=True)
    p.add_argument(
        "--direction",
        type=_direction,
        action="append",
        metavar="NAME=V,...",
        help="non-zero direction, e.g. alpha=1 (repeatable; default alpha=1 and beta=1)",
    )
    p.add_argument(
        "--s-max",
        type=float,
        default=None,
        help="largest scale tried (default twice the null-controllable limit)",
    )
    p.add_argument(
        "--bracket-width",
        type=float,
        default=None,
        metavar="REL",
        help="final bracket width relative to its upper end, in (0, 1) (default 1e-3)",
    )
    p.add_argument(
        "--tolerance",
        dest="old_bracket_width",
        type=float,
        default=None,
        metavar="REL",
        help="deprecated spelling of --bracket-width (elsewhere --tolerance is a parameter "
        "spread); warns",
    )
    p.set_defaults(region_func=_cmd_bisect)

    p = sub.add_parser("montecarlo", parents=[common_parent, sim], help="recoverable fraction")
    add_controller_option(p, engine_only=True)
    p.add_argument(
        "--box",
        type=box,
        default=box(DEFAULT_BOX),
        metavar="NAME=LO:HI,...",
        help=f"sampling box; coordinates not named are fixed at 0 (default {DEFAULT_BOX})",
    )
    p.add_argument(
        "--n",
        type=count,
        default=10000,
        help=f"number of samples, 1 to {MAX_STATES:.0e} (default 10000)",
    )
    p.add_argument(
        "--seed", type=int, default=0, help="seed of the samples, integer >= 0 (default 0)"
    )
    p.add_argument(
        "--tolerance",
        default=None,
        metavar="P|table",
        help="give every sample its own robot, drawn within +-P (uniform, 0 < P < 1) of the "
        "twelve uncertain parameters, or from the robot file's [tolerance] table ('table'); "
        "the controller stays designed on the nominal robot (default: the nominal robot)",
    )
    add_suite_option(
        p,
        what="runs the samples through it in the sampled loop (the noise-free ideal suite "
        "stays on the engine) and reports held beside converged; a camera suite sets "
        "--rate and --delay (left at their defaults, or given as the camera's)",
    )
    add_held_option(p)
    p.set_defaults(region_func=_cmd_montecarlo)

    p = sub.add_parser(
        "table", parents=[common_parent, sim], help="largest |alpha0|, |beta0| vs theory"
    )
    p.add_argument(
        "--controllers",
        type=name_list(controller_names(engine_only=True), "controllers"),
        default=["paper-slow", "paper-fast"],
        metavar="NAME,...",
        help="comma-separated registered engine laws (default paper-slow,paper-fast); "
        "replaces --controller/--gains",
    )
    p.set_defaults(region_func=_cmd_table)
    region.set_defaults(func=_run, resumable=True)
    return region


def _run(args: argparse.Namespace) -> int:
    params = robot(args)
    # the step is checked once per controller, in _config, before any work
    with step_checked():
        return args.region_func(args, params)


def _config(args: argparse.Namespace, params: RobotParams, controller: str | None = None):
    """The :class:`~equilibrist.runner.RunConfig` of the run options, checked."""
    from ..region.theory import default_horizon
    from ..runner import RunConfig
    from ..sim.options import Convergence, plan_run

    duration = args.duration
    for name, value, ok, allowed in (
        (
            "--duration",
            duration,
            duration is None or (math.isfinite(duration) and duration > 0),
            "> 0 s",
        ),
        ("--workers", args.workers, args.workers is None or args.workers >= 1, ">= 1"),
    ):
        if not ok:
            raise ParameterError(f"`{name}` must be {allowed}: {value!r}", field=name, value=value)
    sampling = sampling_of(args, params)
    limits = limits_of(args)
    if args.scheduler is not None:
        from ..runner import check_scheduler_address

        check_scheduler_address(args.scheduler)
    given = args
    if controller is not None:
        args = argparse.Namespace(**{**vars(args), "controller": controller, "gains": None})
    label, gains, law = controller_law(args, params, rate=sampling.rate)
    # the step's warnings go to every results file of the command (_json_bytes)
    given.step_warnings = [
        *getattr(given, "step_warnings", []),
        *check_step_once(params, gains, sampling, force=args.force_step),
    ]
    if duration is None:
        conv = Convergence()
        horizon, settle = default_horizon(
            params, gains, tol=conv.tol, tol_phi_dot=conv.tol_phi_dot, hold_time=conv.hold_time
        )
        # a whole number of steps
        duration = max(sampling.dt, round(horizon / sampling.dt) * sampling.dt)
        why = (
            f"3 x the linear closed loop's settling time {settle:.3g} s from the "
            "null-controllable limit"
            if math.isfinite(settle)
            else "the longest default: the linear closed loop does not settle"
        )
        # said once every option is checked (a refused run prints one line only)
        given.pending_notes = [
            *getattr(given, "pending_notes", []),
            f"{label}: horizon {duration:g} s ({why}); --duration sets it",
        ]
    plan_run(duration, sampling, spelling=SPELLING)
    return RunConfig(
        params=params,
        gains=tuple(float(g) for g in gains),
        duration=duration,
        sampling=sampling,
        limits=limits,
        law=law,
    )


def _run_options(args: argparse.Namespace, chunks: Path | None) -> dict[str, Any]:
    return {
        "out_dir": chunks,
        "workers": args.workers,
        "scheduler": args.scheduler,
        "progress": not args.no_progress,
    }


def _json_bytes(args: argparse.Namespace, data: Any) -> bytes:
    """A results file: ``data`` with the run's ``warnings`` (the numbers included)."""
    return json_bytes({**data, "warnings": getattr(args, "step_warnings", [])})


def _slice_csv(res: Any, names: dict[int, str]) -> Iterator[bytes]:
    """The slice as CSV, streamed in blocks of rows (a large grid never sits in memory
    as text)."""
    yield f"{res.axes[0]},{res.axes[1]},outcome\r\n".encode()
    xs, ys = res.x_values, res.y_values
    block = max(1, 200_000 // len(ys))
    for i0 in range(0, len(xs), block):
        buf = io.StringIO()
        w = csv.writer(buf)
        for i in range(i0, min(i0 + block, len(xs))):
            a = f"{xs[i]:.10g}"
            w.writerows(
                [a, f"{b:.10g}", names[int(c)]] for b, c in zip(ys, res.outcome[i], strict=True)
            )
        yield buf.getvalue().encode()


#: Bytes of CSV a slice point takes at most (two %.10g numbers, an outcome name).
_CSV_BYTES_PER_POINT = 48


def _slice_base(args: argparse.Namespace) -> np.ndarray:
    """``--base`` as a full state; naming a slice axis in it is a mistake."""
    import numpy as np

    axes = {args.x[0]: "--x", args.y[0]: "--y"}
    for name in args.base:
        if name in axes:
            raise ParameterError(
                f"`--base` sets {name}, which is the `{axes[name]}` axis of the slice; "
                "drop it from `--base`",
                field="--base",
                value=name,
            )
    base = np.zeros(6)
    for name, v in args.base.items():
        base[STATE_NAMES.index(name)] = v
    return base


def _cmd_slice(args: argparse.Namespace, params: RobotParams) -> int:

    from ..region.tasks import region_slice
    from ..region.theory import coordinate_index, slab_lines
    from ..sim import Outcome
    from ..viz.region_plot import slice_png

    if args.x[0] == args.y[0]:
        raise ParameterError(f"`--x` and `--y` must be different coordinates, both are {args.x[0]}")
    n = args.x[3] * args.y[3]
    if n > MAX_STATES:
        raise ParameterError(
            f"`--x` x `--y` is a grid of {args.x[3]} x {args.y[3]} = {n:.3g} points; "
            f"at most {MAX_STATES:.0e}",
            field="--x",
            value=n,
        )
    base = _slice_base(args)
    cfg = _config(args, params)
    out = Outputs(args.out, ("slice.csv", "slice.json", "slice.png"))
    cost = engine_estimate(n, cfg.steps, bytes_per_trajectory=160)
    budget_check(
        Estimate(cost.seconds, cost.memory, disk=_CSV_BYTES_PER_POINT * n),
        option="--x` x `--y",
        value=n,
        max_hours=_max_hours(args),
        out=args.out,
    )
    _start(args, n)
    with out.working() as folder:
        res = region_slice(
            cfg, x=args.x, y=args.y, base=base, **_run_options(args, folder / "chunks")
        )
    names = {int(o): o.label for o in Outcome}
    axes = (coordinate_index(res.axes[0]), coordinate_index(res.axes[1]))
    theory = {}
    for kind in LIMITS:
        c2, lo, hi = slab_lines(params, kind, axes=axes, base=res.base)
        theory[kind] = {"line_coefficients": c2.tolist(), "bounds": [lo, hi]}
    label = args.controller if args.gains is None else "gains"
    files = {
        "slice.csv": _slice_csv(res, names),
        "slice.json": _json_bytes(
            args,
            {
                "axes": list(res.axes),
                "base": res.base.tolist(),
                "counts": res.counts(),
                "converged_fraction": res.converged_fraction,
                "theory": theory,
                "config": cfg.to_json(),
            },
        ),
        "slice.png": slice_png(res, title=f"{label}: outcome of each start"),
    }
    print(
        f"{res.converged_fraction:.2%} converged; "
        + ", ".join(f"{k} {v}" for k, v in res.counts().items() if v)
    )
    _horizon_hint(cfg, [k for k, v in res.counts().items() if v and k != "converged"])
    out.write(files)
    return 0


def _default_directions() -> tuple[list[np.ndarray], list[str]]:
    import numpy as np

    a, b = np.zeros(6), np.zeros(6)
    a[0], b[1] = 1.0, 1.0
    return [a, b], ["alpha", "beta"]


def _label(d: np.ndarray) -> str:
    return ",".join(f"{STATE_NAMES[i]}={v:g}" for i, v in enumerate(d) if v != 0) or "0"


#: bisection's final bracket width relative to its upper end (``--bracket-width``)
BRACKET_WIDTH = 1e-3


def _bracket_width(args: argparse.Namespace) -> float:
    """``--bracket-width``, or its deprecated spelling ``--tolerance`` with a warning
    (``--tolerance`` is a parameter spread in every other command)."""
    width, name = args.bracket_width, "--bracket-width"
    if args.old_bracket_width is not None:
        if width is not None:
            raise ParameterError(
                "give `--bracket-width` only (`--tolerance` is its deprecated spelling)",
                field="--tolerance",
            )
        width, name = args.old_bracket_width, "--tolerance"
    if width is None:
        return BRACKET_WIDTH
    if not (math.isfinite(width) and 0 < width < 1):
        raise ParameterError(
            f"`{name}` must be in (0, 1) (bracket width relative to its upper end): {fmt(width)}",
            field=name,
            value=width,
        )
    if name == "--tolerance":
        note(
            "warning: `region bisect --tolerance` is deprecated: the bracket width is "
            "`--bracket-width` (elsewhere --tolerance is a parameter spread)"
        )
    return width


def _bisect(cfg: RunConfig, dirs: list[np.ndarray], s_max, args) -> Any:
    import numpy as np

    from ..region.tasks import largest_recoverable

    if s_max is None:
        from ..region.theory import limit_along

        # twice the exact linear limit (no controller can do better on the linear plant)
        s_max = [2.0 * min(limit_along(cfg.params, "null_controllable", d), 1e3) for d in dirs]
    return largest_recoverable(
        cfg,
        np.array(dirs),
        s_max=s_max,
        tolerance=getattr(args, "bracket_width", BRACKET_WIDTH),
        workers=args.workers,
        scheduler=args.scheduler,
        progress=not args.no_progress,
    )


def _bracket_text(lo: float, hi: float | None) -> str:
    """``0.00122 [0.00122, 0.001225]``: the value and the bracket holding the boundary."""
    upper = "none up to s_max" if hi is None or not math.isfinite(hi) else f"{hi:.5g}"
    return f"{lo:.4g} [{lo:.5g}, {upper}]"


def _cmd_bisect(args: argparse.Namespace, params: RobotParams) -> int:
    if args.s_max is not None and not (math.isfinite(args.s_max) and args.s_max > 0):
        raise ParameterError(f"`--s-max` must be > 0: {args.s_max!r}", field="--s-max")
    dirs_given = args.direction or _default_directions()[0]
    if args.s_max is not None:
        for d in dirs_given:
            if abs(d[0]) * args.s_max >= ALPHA_LIMIT:
                raise ParameterError(
                    f"`--s-max` = {args.s_max:g} puts alpha at {abs(d[0]) * args.s_max:g} rad "
                    f"along {_label(d)}; the robot lies on the floor at pi/2, so --s-max must "
                    f"be < {ALPHA_LIMIT / abs(d[0]):.6g} for it",
                    field="--s-max",
                    value=args.s_max,
                )
    args.bracket_width = _bracket_width(args)
    cfg = _config(args, params)
    out = Outputs(args.out, ("bisect.json",))
    _start(args, 1000)
    dirs, labels = (
        (args.direction, [_label(d) for d in args.direction])
        if args.direction
        else _default_directions()
    )
    res = _bisect(cfg, dirs, args.s_max, args)
    rows = res.table(labels)
    for r in rows:
        print(
            f"{r['direction']:>20}: largest recoverable "
            f"{_bracket_text(r['largest_recoverable'], r['first_failure'])} "
            f"(fails with: {r['failure_outcome']}); "
            f"null-controllable {r['limit_null_controllable']:.5g}, "
            f"(5.18) {r['limit_paper']:.5g}"
        )
    _horizon_hint(cfg, [r["failure_outcome"] for r in rows])
    out.write(
        {
            "bisect.json": _json_bytes(
                args, {"rows": rows, "bracket_width": args.bracket_width, "config": cfg.to_json()}
            )
        }
    )
    return 0


def _start(args: argparse.Namespace, n_trajectories: int) -> None:
    """Every option is checked: say what was chosen, and that the core compiles if so."""
    for text in getattr(args, "pending_notes", []):
        note(text)
    announce_compile(n_trajectories=n_trajectories, method=getattr(args, "method", "rk4"))


def _max_hours(args: argparse.Namespace) -> float | None:
    """The time limit of the run: none on a Dask cluster (its size is unknown here)."""
    if args.max_hours is not None and not (math.isfinite(args.max_hours) and args.max_hours > 0):
        raise ParameterError(
            f"`--max-hours` must be > 0: {args.max_hours!r}",
            field="--max-hours",
            value=args.max_hours,
        )
    return None if args.scheduler is not None else args.max_hours


def _horizon_hint(cfg: RunConfig, failures: list[str]) -> None:
    """Say so when every failure is a timeout: the horizon, not the robot, set the limit."""
    failed = [f for f in failures if f != "none up to s_max"]
    if failed and all(f == "timeout" for f in failed):
        note(
            f"every failure is a timeout: the runs were still settling at the horizon "
            f"({cfg.duration:g} s), so the horizon sets these limits, not the controller; "
            f"try --duration {2 * cfg.duration:g}"
        )


def _cmd_montecarlo(args: argparse.Namespace, params: RobotParams) -> int:
    import numpy as np

    from ..region.tasks import recoverable_fraction

    if not 1 <= args.n <= MAX_STATES:
        raise ParameterError(
            f"`--n` must be between 1 and {MAX_STATES:.0e}: {args.n}", field="--n", value=args.n
        )
    if args.seed < 0:
        raise ParameterError(f"`--seed` must be >= 0: {args.seed}", field="--seed", value=args.seed)
    suite = suite_of(args)
    band = held_band_of(args, through_suite=suite is not None)  # before any work
    camera_sampling(args, suite)
    if suite is not None and suite.full_state and not suite.noisy:
        suite = None  # exact whole-state sensors: the engine measures them
    cfg = _config(args, params)
    tolerances = _montecarlo_tolerances(args, params)
    out = Outputs(args.out, ("montecarlo.json",))
    if suite is not None:
        return _sensed_montecarlo(args, params, cfg, tolerances, suite, out, band)
    budget_check(
        engine_estimate(args.n, cfg.steps, bytes_per_trajectory=120),
        option="--n",
        value=args.n,
        max_hours=_max_hours(args),
    )
    _start(args, args.n)
    lo, hi = (np.asarray(v, dtype=float) for v in args.box)
    extra = {}
    if tolerances is not None:
        from ..params import PARAM_FIELDS
        from ..runner import RowInputs
        from ..tolerance import sample_robots

        robots = sample_robots(params, tolerances, args.n, seed=args.seed)
        matrix = np.array([[getattr(r, f) for f in PARAM_FIELDS] for r in robots])
        extra["rows"] = RowInputs(params=matrix)
    with out.working() as folder:
        res = recoverable_fraction(
            cfg,
            lows=lo,
            highs=hi,
            n=args.n,
            seed=args.seed,
            **_run_options(args, folder / "chunks"),
            **extra,
        )
    print(
        f"recoverable fraction {res.fraction:.4f} ({res.converged}/{res.n}), "
        f"{res.confidence:.0%} CI [{res.ci_low:.4f}, {res.ci_high:.4f}]; "
        + ", ".join(f"{k} {v}" for k, v in res.counts.items() if v)
    )
    _horizon_hint(cfg, [k for k, v in res.counts.items() if v and k != "converged"])
    data = {
        "box_low": lo.tolist(),
        "box_high": hi.tolist(),
        "n": res.n,
        "seed": res.seed,
        "fraction": res.fraction,
        "ci": [res.ci_low, res.ci_high],
        "confidence": res.confidence,
        "counts": res.counts,
        "config": cfg.to_json(),
        "tolerances": None if tolerances is None else tolerances.to_toml(),
    }
    out.write({"montecarlo.json": _json_bytes(args, data)})
    return 0


def _sensed_montecarlo(args, params, cfg, tolerances, suite, out, band) -> int:
    """``region montecarlo --sensors NAME``: :func:`~equilibrist.region.tasks.sensed_fraction`."""
    import numpy as np

    from ..region.tasks import sensed_fraction
    from ..scenarios import loop_controller

    controller = loop_controller(
        args.controller,
        params,
        suite,
        cfg.sampling,
        gains=None if args.gains is None else cfg.gains,
        option="--controller",
    )
    robots = None
    if tolerances is not None:
        from ..tolerance import sample_robots

        robots = sample_robots(params, tolerances, args.n, seed=args.seed)
    lo, hi = (np.asarray(v, dtype=float) for v in args.box)
    with out.working():
        res, held = sensed_fraction(
            cfg,
            suite,
            controller,
            lows=lo,
            highs=hi,
            n=args.n,
            seed=args.seed,
            robots=robots,
            progress=not args.no_progress,
            band=band,
        )
    print(
        f"through {suite.name}: held {held['share']:.4f} ({held['count']}/{held['n']}), "
        f"{res.confidence:.0%} CI [{held['ci'][0]:.4f}, {held['ci'][1]:.4f}]; converged "
        f"{res.fraction:.4f} ({res.converged}/{res.n}) into the ball "
        f"(tol {held['convergence']['tol']:g}, phi' {held['convergence']['tol_phi_dot']:g} "
        f"rad/s, held {held['convergence']['hold_time']:g} s); "
        + ", ".join(f"{k} {v}" for k, v in res.counts.items() if v)
    )
    data = {
        "box_low": lo.tolist(),
        "box_high": hi.tolist(),
        "n": res.n,
        "seed": res.seed,
        "path": "loop",
        "sensors": suite.to_toml(),
        "held": held,
        "fraction": res.fraction,
        "ci": [res.ci_low, res.ci_high],
        "confidence": res.confidence,
        "counts": res.counts,
        "config": cfg.to_json(),
        "tolerances": None if tolerances is None else tolerances.to_toml(),
    }
    out.write({"montecarlo.json": _json_bytes(args, data)})
    return 0


def _montecarlo_tolerances(args: argparse.Namespace, params: RobotParams):
    """The tolerances of ``--tolerance`` (None: the nominal robot for every sample)."""
    if args.tolerance is None:
        return None
    from ..design.robust import ROBUST_PARAMETERS
    from ..tolerance import uniform_tolerances
    from ._common import robot_and_tolerances

    if args.tolerance == "table":
        _, tol = robot_and_tolerances(args)
        if not tol:
            raise ParameterError(
                "`--tolerance table` needs a robot file with a [tolerance] table (--params)",
                field="--tolerance",
            )
        return tol
    try:
        p = float(args.tolerance)
    except ValueError:
        p = math.nan
    if not (math.isfinite(p) and 0 < p < 1):
        raise ParameterError(
            f"`--tolerance` must be a relative bound in (0, 1) or 'table': {args.tolerance!r}",
            field="--tolerance",
            value=args.tolerance,
        )
    return uniform_tolerances(p, ROBUST_PARAMETERS).check(params)


def _cmd_table(args: argparse.Namespace, params: RobotParams) -> int:
    dirs, labels = _default_directions()
    controllers = args.controllers
    configs = {ctl: _config(args, params, ctl) for ctl in controllers}  # all checked first
    out = Outputs(args.out, ("table.json",))
    _start(args, 1000)
    results = {ctl: _bisect(cfg, dirs, None, args) for ctl, cfg in configs.items()}
    for ctl, res in results.items():
        _horizon_hint(configs[ctl], list(res.failure))
    first = results[controllers[0]]
    header = (
        "| direction | "
        + " | ".join(controllers)
        + " | (5.18) as printed | (5.18) exact | null-controllable |"
    )
    print(header)
    print("|" + "---|" * (len(controllers) + 4))
    table = []
    for d, lab in enumerate(labels):
        vals = [float(results[c].largest[d]) for c in controllers]
        highs = [float(results[c].first_failure[d]) for c in controllers]
        lim = [float(first.limits[k][d]) for k in ("paper", "paper_exact", "null_controllable")]
        print(
            f"| \\|{lab}0\\| (rad) | "
            + " | ".join(_bracket_text(v, h) for v, h in zip(vals, highs, strict=True))
            + " | "
            + " | ".join(f"{v:.4g}" for v in lim)
            + " |"
        )
        table.append(
            {
                "direction": lab,
                **dict(zip(controllers, vals, strict=True)),
                "brackets": {
                    c: [v, h if math.isfinite(h) else None]
                    for c, v, h in zip(controllers, vals, highs, strict=True)
                },
                **dict(zip(LIMITS, lim, strict=True)),
            }
        )
    out.write(
        {
            "table.json": _json_bytes(
                args,
                {
                    "rows": table,
                    "duration": {c: configs[c].duration for c in controllers},
                    "rate": args.rate,
                    "dt": args.dt,
                },
            )
        }
    )
    return 0
