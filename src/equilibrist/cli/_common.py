"""Shared pieces of the command line: the parser, list options, the robot, the controller
options, the option groups of a run (run, limits, measurement, initial state) and their
checks, and the one output rule.

Every command builds its options from here and no command imports another command, so
a command module is its own options plus a thin call of the library.  The module imports
nothing heavy at its top (no numpy, no compiled core): ``equilibrist --help`` and the
refusal of a bad option need none of it (the library is imported inside the functions
that do the work).

The output rule.  A command that writes files has ``--out FOLDER`` with a documented
default.  :class:`Outputs` checks the folder before any work (it is not a file, the
files' names are not folders, the nearest existing parent takes files), creates it and
its missing parents only when the files are written (or when the work itself needs it,
for resumable chunks), writes the whole set through the package's one atomic writer
(all or none), removes the folders it created if that fails, and prints ``wrote PATH``
for every file.
"""

from __future__ import annotations

import argparse
import contextlib
import math
import os
import sys
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import (
    MAX_GAIN,
    MAX_STD,
    CoarseStepWarning,
    OutputError,
    ParameterError,
    check_magnitude,
    require,
)
from ..fileio import make_folder, remove_folders, write_files
from ..names import ALIGNED_CAMERA, STATE_NAMES
from ..params import RobotParams
from ..registry import (
    controller_names,
    describe_controllers,
    design_gains,
    engine_law,
    get_controller,
)

if TYPE_CHECKING:
    import numpy as np
    from numpy.typing import NDArray

    from ..fileio import Content
    from ..sim.controllers import Controller, Reference
    from ..sim.measurement import Measurement
    from ..sim.options import Limits, Sampling
    from ..tolerance import Tolerances

__all__ = [
    "ALPHA_LIMIT",
    "CAMERA_LISTS",
    "CAMERA_OPTIONS",
    "DEFAULT_BOX",
    "MAX_DT",
    "MAX_DURATION",
    "SPELLING",
    "Outputs",
    "Parser",
    "UsageError",
    "add_controller_option",
    "add_dask_options",
    "add_held_option",
    "add_measurement_options",
    "add_out_option",
    "add_run_options",
    "add_suite_option",
    "assignments",
    "box",
    "camera_lists",
    "camera_sampling",
    "check_alpha",
    "check_initial_state",
    "check_step_once",
    "controller_gains",
    "controller_law",
    "float_list",
    "held_band_of",
    "held_summary",
    "limits_of",
    "loop_setup",
    "name_list",
    "parse_address",
    "robot",
    "sampling_of",
    "step_checked",
    "suite_of",
    "suite_sampling",
    "trajectory_files",
]


class UsageError(Exception):
    """A command-line mistake argparse found: printed as one line, exit code 2."""


class HelpFormatter(argparse.HelpFormatter):
    """argparse's formatter, but lines break at spaces only (names like paper-slow stay
    whole)."""

    def _split_lines(self, text: str, width: int) -> list[str]:
        import textwrap

        return textwrap.wrap(" ".join(text.split()), width, break_on_hyphens=False)


class Parser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one line and raise instead of exiting."""

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        # no abbreviations: `--controller` must not silently mean `--controllers`
        kwargs.setdefault("allow_abbrev", False)
        super().__init__(*args, **kwargs)

    def error(self, message: str):  # type: ignore[override]
        sub = self.prog.removeprefix("equilibrist").strip()
        raise UsageError(f"equilibrist: error: {sub + ': ' if sub else ''}{message}")


def float_list(
    count: int | None = None, what: str = "numbers", *, limit: float = math.inf
) -> Callable[[str], list[float]]:
    """An argparse type: comma-separated finite numbers (exactly ``count`` if given), of
    magnitude at most ``limit``."""

    def parse(text: str) -> list[float]:
        parts = [s for s in text.replace(" ", "").split(",") if s]
        try:
            values = [float(v) for v in parts]
        except ValueError:
            values = []
        ok = bool(values) and all(math.isfinite(v) for v in values)
        if not ok or (count is not None and len(values) != count):
            n = f"{count} " if count is not None else ""
            raise argparse.ArgumentTypeError(
                f"expected {n}finite comma-separated {what}, got {text!r}"
            )
        if any(abs(v) > limit for v in values):
            raise argparse.ArgumentTypeError(
                f"expected {what} of magnitude at most {limit:g}, got {text!r}"
            )
        return values

    return parse


def name_list(allowed: Sequence[str], what: str) -> Callable[[str], list[str]]:
    """An argparse type: comma-separated names from ``allowed``, at least one, no repeats."""

    def parse(text: str) -> list[str]:
        names = [s.strip() for s in text.split(",") if s.strip()]
        bad = [n for n in names if n not in allowed]
        if not names or bad or len(set(names)) != len(names):
            raise argparse.ArgumentTypeError(
                f"expected comma-separated {what} from {', '.join(allowed)} (each once), "
                f"got {text!r}"
            )
        return names

    return parse


def positive(kind: type = float, *, allow_zero: bool = False, upper: float | None = None):
    """An argparse type: a finite number > 0 (>= 0 with ``allow_zero``), <= ``upper``."""

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            value = None
        ok = (
            value is not None and math.isfinite(value) and (value >= 0 if allow_zero else value > 0)
        )
        ok = ok and (upper is None or value <= upper)
        if not ok:
            low = ">= 0" if allow_zero else "> 0"
            rng = f"{low} and <= {upper:g}" if upper is not None else low
            word = "an integer" if kind is int else "a finite number"
            raise argparse.ArgumentTypeError(f"expected {word} {rng}, got {text!r}")
        return value

    return parse


def count(text: str) -> int:
    """An argparse type: a whole number, also written like 1e4 (exactly integral)."""
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value == int(value)):
        raise argparse.ArgumentTypeError(
            f"expected a whole number such as 10000 or 1e4, got {text!r}"
        )
    return int(value)


#: Largest parameter file read, bytes (a robot file is a few hundred bytes).
MAX_PARAMS_BYTES = 1 << 20


def robot(args: argparse.Namespace) -> RobotParams:
    """The robot of ``--params FILE`` (a regular file of sane size), or section 7.

    The file's ``[tolerance]`` table is validated too (:func:`robot_and_tolerances`).
    """
    return robot_and_tolerances(args)[0]


def robot_and_tolerances(args: argparse.Namespace) -> tuple[RobotParams, Tolerances]:
    """The robot of ``--params FILE`` and its tolerances (none for section 7)."""
    from ..buildsheet import load_robot_file
    from ..tolerance import Tolerances

    if args.params is None:
        return RobotParams(), Tolerances()
    if not str(args.params).strip():
        raise ParameterError(
            "`--params` must name a TOML robot file, not be empty", field="--params"
        )
    path = Path(args.params)
    try:
        st = path.stat()
    except OSError as err:
        raise ParameterError(
            f"`--params` {str(path)!r}: cannot read it ({err.strerror})", field="--params"
        ) from None
    import stat

    if not stat.S_ISREG(st.st_mode):
        raise ParameterError(
            f"`--params` {str(path)!r} must be a regular file (a TOML robot file)",
            field="--params",
        )
    if st.st_size > MAX_PARAMS_BYTES:
        raise ParameterError(
            f"`--params` {str(path)!r} must be a TOML robot file of at most "
            f"{MAX_PARAMS_BYTES} bytes, it has {st.st_size}",
            field="--params",
        )
    return load_robot_file(path)


def add_out_option(parser: Any, default: str, *, what: str = "output folder") -> None:
    """``--out DIR`` with its documented default: the one output rule of every command
    that writes files (:class:`Outputs` creates it and its missing parents)."""
    help_ = f"{what} (default ./{default})"
    parser.add_argument("--out", default=default, metavar="DIR", help=help_)


def add_dask_options(parser: Any) -> None:
    """``--workers`` and ``--scheduler``: where a chunked run goes (none: this process)."""
    parser.add_argument("--workers", type=int, default=None, help="start a local Dask cluster")
    parser.add_argument("--scheduler", default=None, help="address of a running Dask scheduler")


def add_controller_option(
    parser: argparse.ArgumentParser,
    *,
    default: str = "paper-slow",
    linear_only: bool = True,
    engine_only: bool = False,
) -> None:
    """``--controller NAME`` (registered names) and ``--gains K1,...,K5``.

    ``engine_only``: the laws the engine evaluates itself (linear and engine laws)."""
    sel = {"linear_only": linear_only and not engine_only, "engine_only": engine_only}
    names = controller_names(**sel)
    listing = "; ".join(describe_controllers(**sel).splitlines())
    parser.add_argument(
        "--controller",
        default=default,
        metavar="NAME",
        help=f"registered controller (default {default}): {listing}",
    )
    parser.add_argument(
        "--gains",
        type=float_list(5, "gains k1,k2,k3,k4,k5 (V per SI unit)", limit=MAX_GAIN),
        default=None,
        metavar="K1,...,K5",
        help="five gains of (4.3) instead of --controller, e.g. --gains=-64,4.5,-14.4,0.53,-0.95",
    )
    parser.set_defaults(_controller_names=names)


def controller_law(
    args: argparse.Namespace, params: RobotParams, *, rate: float | None
) -> tuple[str, NDArray[np.float64], Any]:
    """(label, gains, law) of ``--controller``/``--gains`` for the engine: a linear law's
    gains and None, or an engine law's starting gains and its law
    (:func:`equilibrist.registry.engine_law`)."""
    if args.gains is not None:
        label, gains = controller_gains(args, params, rate=rate)
        return label, gains, None
    spec = get_controller(args.controller, option="--controller")
    if not spec.engine:
        raise ParameterError(
            f"`--controller` {args.controller!r} runs in the Python loop and is not offered "
            f"here; engine laws: {', '.join(controller_names(engine_only=True))}",
            field="--controller",
            value=args.controller,
        )
    gains, law = engine_law(args.controller, params, rate=rate, option="--controller")
    return args.controller, gains, law


def controller_gains(
    args: argparse.Namespace, params: RobotParams, *, rate: float | None
) -> tuple[str, NDArray[np.float64]]:
    """(label, gains) of ``--controller``/``--gains`` for ``params`` at ``rate``."""
    if args.gains is not None:
        import numpy as np

        return "gains " + ",".join(f"{g:g}" for g in args.gains), np.asarray(args.gains, float)
    spec = get_controller(args.controller, option="--controller")
    if not spec.linear:
        raise ParameterError(
            f"`--controller` {args.controller!r} runs in the Python loop and is not offered "
            f"here; linear laws: {', '.join(controller_names(linear_only=True))}",
            field="--controller",
            value=args.controller,
        )
    return args.controller, design_gains(args.controller, params, rate=rate, option="--controller")


# ---------------------------------------------------------------------------------------
# The option groups of a run: sampling, limits, measurement and the initial state
# ---------------------------------------------------------------------------------------


#: The camera's list options: attribute, option, value names (for the message) and the
#: default when the option is not given.
CAMERA_LISTS: tuple[tuple[str, str, str, tuple[float, ...]], ...] = (
    ("camera_geometry", "--camera-geometry", "z1,z2,h,k", ALIGNED_CAMERA),
    ("camera_deltas", "--camera-deltas", "d1,d2,d3 (rad)", (0.0, 0.0, 0.0)),
    ("camera_bias", "--camera-bias", "d_alpha,d_beta (rad)", (0.0, 0.0)),
    ("camera_scale", "--camera-scale", "dp_alpha,dp_beta", (0.0, 0.0)),
)


#: Options that only make sense with the camera.
CAMERA_OPTIONS = (
    ("noise", "--noise"),
    ("encoder_noise", "--encoder-noise"),
    *((attr, option) for attr, option, _, _ in CAMERA_LISTS),
)


#: How the command spells the fields of the run's option groups.
SPELLING = {
    "dt": "--dt",
    "force_step": "--force-step",
    "duration": "--duration",
    "rate": "--rate",
    "delay": "--delay",
    "quantization": "--quantization",
    "save_every": "--save-every",
    "board_half_length": "--board-half-length",
    "mu_board": "--mu-board",
    "mu_floor": "--mu-floor",
    "method": "--method",
    "rtol": "--rtol",
    "atol": "--atol",
}


#: Longest run the command accepts, s (a guard against a mistyped duration).
MAX_DURATION = 3600.0


#: Largest RK4 step the command accepts, s.
MAX_DT = 0.1


def add_run_options(
    p: argparse.ArgumentParser,
    *,
    duration: float | None,
    rate: float | None,
    delay: int = 0,
    delay_rule: str = "",
) -> None:
    """``--duration --dt --rate --delay --quantization`` and the limits group.

    ``delay`` is the default of ``--delay`` and ``delay_rule`` what the command allows,
    for its help.

    ``duration`` None: the default horizon follows the controller
    (:func:`equilibrist.region.theory.default_horizon`).
    """
    p.set_defaults(run_defaults=(rate, delay))  # what "not given" is, for sampling_of
    what = (
        f"{duration:g}"
        if duration is not None
        else "3 x the linear closed loop's settling time from the null-controllable limit, "
        "10 to 600 s: 59 s for paper-slow, 36 s for lqr"
    )
    p.add_argument(
        "--duration", type=float, default=duration, help=f"simulated time, s (default {what})"
    )
    p.add_argument(
        "--dt",
        type=float,
        default=1e-3,
        help="RK4 step, s (default 1e-3); with --method tsit5 the grid of the control "
        "samples and records",
    )
    p.add_argument(
        "--method",
        default="rk4",
        help="integrator: rk4 (fixed step --dt, default) or tsit5 (error-controlled "
        "steps, tolerances --rtol, --atol)",
    )
    p.add_argument(
        "--rtol",
        type=float,
        default=None,
        help="relative tolerance of tsit5 (default 1e-6)",
    )
    p.add_argument(
        "--atol",
        type=float,
        default=None,
        help="absolute tolerance of tsit5, rad and rad/s (default 1e-9)",
    )
    rate_help = "continuous control" if rate is None else f"{rate:g}"
    p.add_argument(
        "--rate",
        type=float,
        default=rate,
        help=f"control rate, Hz, zero-order hold (default {rate_help}"
        + ("" if rate is None else "; 0: continuous control")
        + ")",
    )
    p.add_argument(
        "--delay",
        type=int,
        default=delay,
        help=f"delay in whole control samples{delay_rule} (default {delay})",
    )
    p.add_argument(
        "--quantization", type=float, default=0.0, help="voltage step, V (default 0: none)"
    )
    p.add_argument(
        "--force-step",
        action="store_true",
        help="run an RK4 --dt that puts a pole of the loop more than 10 %% off (refused "
        "otherwise; the warning goes to the results files)",
    )
    g = p.add_argument_group("limits (when the model stops holding)")
    g.add_argument(
        "--board-half-length",
        type=float,
        default=0.5,
        help="half-length of the board, m (default 0.5; inf: no floor/rolled-off checks)",
    )
    g.add_argument(
        "--mu-board",
        type=float,
        default=0.8,
        help="friction coefficient board-cylinder (default 0.8; inf: never slips)",
    )
    g.add_argument(
        "--mu-floor",
        type=float,
        default=0.8,
        help="friction coefficient cylinder-floor (default 0.8; inf: never slips)",
    )


def sampling_of(args: argparse.Namespace, params: RobotParams, *, suite: Any = None) -> Sampling:
    """The :class:`~equilibrist.sim.options.Sampling` of the run options, checked (the
    simple checks before the simulation package is imported).

    With a camera ``suite`` (``--sensors``) the rate and delay are the camera's frame
    rate and latency: ``--rate`` and ``--delay`` at the command's defaults stand for
    "not given", any other value must equal the camera's (:func:`suite_sampling`).
    """
    camera_sampling(args, suite)
    require(
        "--dt", args.dt, math.isfinite(args.dt) and 0 < args.dt <= MAX_DT, f"in (0, {MAX_DT:g}] s"
    )
    require(
        "--quantization",
        args.quantization,
        math.isfinite(args.quantization) and 0 <= args.quantization <= params.u0,
        f"in [0, u0 = {params.u0:g}] V",
    )
    rate = args.rate if args.rate else None  # 0 or None: continuous control
    if args.rate is not None:
        ok = math.isfinite(args.rate) and args.rate >= 0
        require("--rate", args.rate, ok, ">= 0 Hz (0: continuous control)")
    from ..sim.options import Sampling

    return Sampling(
        dt=args.dt,
        rate=rate,
        delay=args.delay,
        quantization=args.quantization,
        method=args.method,
        rtol=args.rtol,
        atol=args.atol,
        spelling=SPELLING,
    )


def check_step_once(
    params: RobotParams, gains: object, sampling: Sampling, *, force: bool = False
) -> list[str]:
    """Refuse an RK4 ``--dt`` at which the linearized loop is unstable or a pole is
    more than 10 % off (unless ``force``: ``--force-step``), or print one line of
    warning when it integrates a pole more than 1 % off
    (:func:`equilibrist.sim.stepcheck.check_step`), before any work.

    ``gains`` None: the voltage is not the engine's law (the sampled loop).  Returns
    the warnings, for the command's results files (``"warnings"``).
    """
    import numpy as np

    from ..sim.core import params_matrix
    from ..sim.stepcheck import REFUSE_ERROR_LIMIT, check_step

    if sampling.adaptive:
        return []
    law = sampling.rate is None and gains is not None
    K = None if gains is None else np.asarray(gains, dtype=float).reshape(1, 5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always", CoarseStepWarning)
        check_step(
            params_matrix(params, 1),
            K,
            dt=sampling.dt,
            law=law,
            spelling=SPELLING,
            refuse_above=None if force else REFUSE_ERROR_LIMIT,
        )
    for w in caught:
        print(f"equilibrist: warning: {w.message}", file=sys.stderr)
    return [str(w.message) for w in caught]


@contextlib.contextmanager
def step_checked():
    """Silence the engine's own :class:`CoarseStepWarning` (the command has said it)."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", CoarseStepWarning)
        yield


def limits_of(args: argparse.Namespace) -> Limits:
    """The :class:`~equilibrist.sim.options.Limits` of the limits options, checked."""
    from ..sim.options import Limits

    return Limits(
        board_half_length=args.board_half_length,
        mu_board=args.mu_board,
        mu_floor=args.mu_floor,
        spelling=SPELLING,
    )


def add_measurement_options(p: argparse.ArgumentParser) -> None:
    """The measurement group: ideal sensors or the section 6 camera, the estimator."""
    g = p.add_argument_group(
        "measurement (runs the sampled loop; needs --rate)",
        "Lists whose first value is negative need '=': --camera-deltas=-1e-3,0,0.",
    )
    g.add_argument(
        "--measurement",
        default=None,
        help="ideal sensors of the reduced state, or the section 6 camera for alpha, "
        "beta with an encoder for phi'",
    )
    g.add_argument(
        "--estimator",
        default=None,
        help="velocities the sensors do not give: robust (Kalman filter tuned for the "
        "model error over the tolerance, the default), observer (tuned for the nominal "
        "robot) or fd (backward differences)",
    )
    add_suite_option(g)
    g.add_argument(
        "--noise",
        type=float,
        default=None,
        metavar="STD",
        help="camera: Gaussian noise on each image coordinate, image units (metres at the "
        "default k = 1)",
    )
    g.add_argument(
        "--encoder-noise", type=float, default=None, metavar="STD", help="noise on phi', rad/s"
    )
    g.add_argument(
        "--camera-geometry",
        default=None,
        metavar="Z1,Z2,H,K",
        help="marker heights z'1 < z'2 (m), camera distance h (m), image scale k "
        f"(default {','.join(map(str, ALIGNED_CAMERA))})",
    )
    g.add_argument(
        "--camera-deltas",
        default=None,
        metavar="D1,D2,D3",
        help="camera misalignment rotations delta1..3 of section 6, rad (the estimate "
        "assumes an aligned camera)",
    )
    g.add_argument(
        "--camera-bias",
        default=None,
        metavar="DA,DB",
        help="constant errors d_alpha, d_beta of the angle estimates, rad",
    )
    g.add_argument(
        "--camera-scale",
        default=None,
        metavar="PA,PB",
        help="proportional errors dp_alpha, dp_beta of the angle estimates (each > -1)",
    )
    g.add_argument("--seed", type=int, default=None, help="seed of the noise (default 0)")


def check_initial_state(args: argparse.Namespace, params: RobotParams, limits: Limits) -> None:
    """Refuse a start that has already ended: fallen, board on the floor, rolled off.

    The library reports such a start as an outcome at t = 0 (a failed trajectory is
    data); on the command line it is a mistake in the options.  The limits are those of
    the run's outcome checks.
    """
    from ..model.contact import board_clearance

    for opt, v in zip(
        ("--alpha0", "--beta0", "--alpha-dot0", "--beta-dot0", "--phi-dot0"),
        (args.alpha0, args.beta0, args.alpha_dot0, args.beta_dot0, args.phi_dot0),
        strict=True,
    ):
        require(opt, v, math.isfinite(v), "finite")
    alpha0, beta0 = args.alpha0, args.beta0
    R, L = params.R, limits.board_half_length
    if R * abs(beta0) >= L:  # the core's ROLLED_OFF
        raise ParameterError(
            f"`--beta0` = {beta0!r} puts the contact point off the board; with board "
            f"half-length {L:g} m and R = {R:g} m |beta0| must be < {L / R:.4g} rad",
            field="--beta0",
            value=beta0,
        )
    require("--alpha0", alpha0, abs(alpha0) < limits.fall_angle, "in (-pi/2, pi/2) rad")
    if math.isfinite(L) and board_clearance(params, alpha0, beta0, board_half_length=L) <= 0.0:
        # R (1 + cos a) + R b sin a - L |sin a| > 0  <=>  tan(|a|/2) < R / (L -+ R b)
        upper = 2.0 * math.atan(R / (L - R * beta0))
        lower = -2.0 * math.atan(R / (L + R * beta0))
        allowed = (
            f"|alpha0| must be < {upper:.4g} rad"
            if beta0 == 0.0
            else f"at `--beta0` = {beta0:g} alpha0 must be in ({lower:.4g}, {upper:.4g}) rad"
        )
        raise ParameterError(
            f"`--alpha0` = {alpha0!r} puts the board end through the floor; with board "
            f"half-length {L:g} m {allowed}",
            field="--alpha0",
            value=alpha0,
        )


def trajectory_files(
    batch,
    *,
    plot: bool,
    warnings: list[str] | None = None,
    extra: dict[str, Any] | None = None,
) -> dict[str, bytes]:
    """The run's files as bytes, in the order they are reported; ``warnings`` and
    ``extra`` entries (e.g. ``held``) go to summary.json."""
    from ..sim.io import csv_bytes, npz_bytes, summary_bytes

    files = {
        "trajectory.csv": csv_bytes(batch),
        "trajectory.npz": npz_bytes(batch),
        "summary.json": summary_bytes(batch, warnings=warnings or [], extra=extra),
    }
    if plot:
        from ..viz.batch_plot import batch_png, require_matplotlib

        try:
            require_matplotlib()
        except ImportError as err:  # pragma: no cover - depends on the environment
            print(f"note: no plot written ({err})")
        else:
            files["trajectory.png"] = batch_png(batch)
    return files


def _floats(option: str, text: str, count: int, what: str) -> tuple[float, ...]:
    parts = [s for s in text.replace(" ", "").split(",") if s]
    try:
        values = [float(s) for s in parts]
    except ValueError:
        values = []
    if len(values) != count or not all(math.isfinite(v) for v in values):
        raise ParameterError(
            f"`{option}` must be {count} finite comma-separated numbers {what}: {text!r}",
            field=option,
            value=text,
        )
    return tuple(values)


def camera_lists(args: argparse.Namespace) -> dict[str, tuple[float, ...]]:
    """Values of the camera's list options (:data:`CAMERA_LISTS`), defaults filled in."""
    return {
        attr: default
        if getattr(args, attr) is None
        else _floats(option, getattr(args, attr), len(default), what)
        for attr, option, what, default in CAMERA_LISTS
    }


#: ``--measurement`` and ``--estimator`` of the sampled loop (:func:`loop_setup`).
_MEASUREMENTS = ("ideal", "camera")
_ESTIMATORS = ("robust", "observer", "fd")


def loop_setup(
    args: argparse.Namespace,
    params: RobotParams,
    sampling: Sampling,
    *,
    reference: Reference | None = None,
    schedule=None,
) -> tuple[Controller, Measurement]:
    """Controller and measurement for the sampled loop from the measurement options.

    With a ``schedule`` (:class:`~equilibrist.ident.experiment.Schedule`) the controller
    is the schedule's, built on its design robot; without the camera the sensors are
    then ideal alpha, beta and phi' (what its observer expects).

    Returns
    -------
    controller, measurement
        For :func:`equilibrist.sim.loop.simulate_loop`.

    Raises
    ------
    ParameterError
        Naming the option, its value and what is allowed.
    """
    from ..scenarios import EXACT_CAMERA_OUTPUTS, IDEAL, camera_sensors

    require(
        "--rate",
        args.rate,
        sampling.rate is not None,
        "given (Hz) with the measurement options or a controller with its own state: "
        "the sensors and the controller are sampled",
    )
    kind = "ideal" if args.measurement is None else args.measurement
    require("--measurement", kind, kind in _MEASUREMENTS, f"one of {', '.join(_MEASUREMENTS)}")
    estimator = args.estimator
    require(
        "--estimator",
        estimator,
        estimator is None or estimator in _ESTIMATORS,
        f"one of {', '.join(_ESTIMATORS)}",
    )
    if kind != "camera":
        for attr, option in CAMERA_OPTIONS:
            value = getattr(args, attr)
            require(option, value, value is None, "used with --measurement camera only")
    if args.seed is not None:
        require("--seed", args.seed, args.seed >= 0, "an integer >= 0")
    seed = 0 if args.seed is None else args.seed
    for attr, option in (("noise", "--noise"), ("encoder_noise", "--encoder-noise")):
        value = getattr(args, attr)
        if value is not None:
            require(option, value, math.isfinite(value) and value >= 0, "a finite number >= 0")
            check_magnitude(option, value, MAX_STD, "a standard deviation")

    suite_name = getattr(args, "sensors", None)
    if suite_name is not None:
        return _suite_setup(
            args, params, sampling, suite_name, estimator, seed, reference, schedule
        )
    if kind == "camera":
        lists = camera_lists(args)
        try:
            sensors = camera_sensors(
                geometry=lists["camera_geometry"],
                deltas=lists["camera_deltas"],
                bias=lists["camera_bias"],
                scale=lists["camera_scale"],
                noise_std=args.noise or 0.0,
                encoder_noise_std=args.encoder_noise or 0.0,
            )
        except ParameterError as err:
            option = {"geometry": "--camera-geometry", "deltas": "--camera-deltas"}.get(
                str(err.field), "--camera-scale"
            )
            text = getattr(args, option[2:].replace("-", "_"))
            raise ParameterError(
                f"`{option}` must describe a valid camera: {text!r} ({err})",
                field=option,
                value=text,
            ) from None
        estimator = estimator or "robust"
    elif schedule is not None or estimator is not None:
        sensors = EXACT_CAMERA_OUTPUTS
    else:
        sensors = IDEAL
    measurement = sensors.measurement(params, seed=seed)
    return _loop_controller(
        args, params, sensors, sampling, measurement, estimator, reference, schedule
    )


def _loop_controller(args, params, sensors, sampling, measurement, estimator, reference, schedule):
    """The controller of the loop (the schedule's when one is played) and ``measurement``."""
    from ..scenarios import loop_controller

    if schedule is not None:
        return schedule.make_controller(), measurement
    gains = None
    if args.gains is not None:
        gains = controller_gains(args, params, rate=sampling.rate)[1]
    controller = loop_controller(
        args.controller,
        params,
        sensors,
        sampling,
        gains=gains,
        estimator=estimator,
        reference=reference,
        option="--controller",
    )
    return controller, measurement


def _suite_setup(args, params, sampling, name, estimator, seed, reference, schedule):
    """``--sensors NAME``: the suite's measurement and the controller for it (the robust
    filter unless ``--estimator`` names another)."""
    from ..sensors import measurement as suite_measurement

    require("--sensors", name, args.measurement is None, "used without --measurement")
    for attr, option in CAMERA_OPTIONS:
        value = getattr(args, attr)
        require(option, value, value is None, "used with --measurement camera only")
    suite = suite_of(args)
    rate = sampling.rate
    if suite.camera is not None:
        cam = suite.camera
        require(
            "--rate", rate, rate == cam.rate, f"{cam.rate:g} for --sensors {name} (its frame rate)"
        )
        require(
            "--delay",
            sampling.delay,
            sampling.delay == cam.latency_frames,
            f"{cam.latency_frames} for --sensors {name} (its latency, frames)",
        )
    measurement = suite_measurement(params, suite, rate=rate, seed=seed)
    return _loop_controller(
        args, params, suite, sampling, measurement, estimator, reference, schedule
    )


#: |alpha| must stay below this: at pi/2 the robot lies on the floor beside the board.
ALPHA_LIMIT = math.pi / 2


def check_alpha(name: str, *values: float) -> None:
    """Refuse (an argparse error) values of ``alpha`` at or beyond :data:`ALPHA_LIMIT`."""
    if name == "alpha" and any(abs(v) >= ALPHA_LIMIT for v in values):
        raise argparse.ArgumentTypeError(
            f"`alpha` must stay within (-pi/2, pi/2) = (-1.5708, 1.5708) rad: "
            f"{', '.join(f'{v:g}' for v in values)}"
        )


def assignments(text: str) -> dict[str, str]:
    """``NAME=VALUE,...`` -> {name: text} for state coordinates, each named once."""
    out: dict[str, str] = {}
    for item in filter(None, text.replace(" ", "").split(",")):
        if "=" not in item:
            raise argparse.ArgumentTypeError(f"expected NAME=VALUE items, got {item!r}")
        k, v = item.split("=", 1)
        if k not in STATE_NAMES:
            raise argparse.ArgumentTypeError(
                f"unknown coordinate {k!r}; allowed: {', '.join(STATE_NAMES)}"
            )
        if k in out:
            raise argparse.ArgumentTypeError(f"`{k}` is given twice in {text!r}")
        out[k] = v
    return out


def box(text: str) -> tuple[tuple[float, ...], tuple[float, ...]]:
    """An argparse type: ``NAME=LO:HI,...`` -> (lows, highs) of the full state, the
    coordinates not named fixed at 0 (``--box`` of ``region montecarlo`` and ``robust``)."""
    lo, hi = [0.0] * 6, [0.0] * 6
    for k, v in assignments(text).items():
        try:
            a, b = (float(s) for s in v.split(":"))
        except ValueError:
            raise argparse.ArgumentTypeError(f"`{k}` must be LO:HI, got {v!r}") from None
        if not (math.isfinite(a) and math.isfinite(b) and a <= b):
            raise argparse.ArgumentTypeError(f"`{k}` needs finite LO <= HI, got {v!r}")
        check_alpha(k, a, b)
        i = STATE_NAMES.index(k)
        lo[i], hi[i] = a, b
    return tuple(lo), tuple(hi)


#: ``--box`` of ``region montecarlo`` when not given.
DEFAULT_BOX = (
    "alpha=-0.002:0.002,beta=-0.05:0.05,alpha_dot=-0.01:0.01,beta_dot=-0.05:0.05,phi_dot=-1:1"
)


class Outputs:
    """The files one command writes into ``--out``, checked before any work.

    Parameters
    ----------
    folder
        The ``--out`` folder.
    names
        The file names (relative to ``folder``) the command may write.

    Raises
    ------
    OutputError
        If ``folder`` is a file, a name is a folder, or no existing parent takes files.
    """

    def __init__(self, folder: str | os.PathLike[str], names: Sequence[str]) -> None:
        text = str(folder)
        if not text.strip():
            raise OutputError("`--out` must be a folder path, not empty")
        self.folder = Path(folder)
        if self.folder.exists() and not self.folder.is_dir():
            raise OutputError(f"`--out` must be a folder: {text!r} is a file")
        for name in names:
            if (self.folder / name).is_dir():
                raise OutputError(
                    f"`--out` must be a folder where {name} can be written: "
                    f"{str(self.folder / name)!r} is a folder"
                )
        existing = next(p for p in (self.folder, *self.folder.parents) if p.exists())
        if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
            raise OutputError(
                f"`--out` {text!r} cannot be created or written: {str(existing)!r} is not a "
                "writable folder"
            )
        self.names = tuple(names)
        self._made: list[Path] = []

    def create(self) -> Path:
        """Create the folder now (for work that writes into it as it goes)."""
        try:
            self._made += make_folder(self.folder)
        except OutputError as err:
            raise OutputError(f"`--out`: {err}") from None
        return self.folder

    @contextlib.contextmanager
    def working(self) -> Iterator[Path]:
        """Create the folder for work that writes into it as it goes (resumable
        chunks); if the work fails, remove the folders created that it left empty."""
        folder = self.create()
        try:
            yield folder
        except BaseException:
            self.discard()
            raise

    def discard(self) -> None:
        """Remove the folders this object created, if they are empty."""
        remove_folders(self._made)
        self._made = []

    def write(self, files: Mapping[str, Content], *, echo: bool = True) -> list[Path]:
        """Write ``{name: content}`` into the folder, all or none; print ``wrote PATH``."""
        unknown = sorted(set(files) - set(self.names))
        if unknown:  # pragma: no cover - a programming error of the command
            raise AssertionError(f"undeclared outputs {unknown}")
        self.create()
        try:
            paths = write_files({self.folder / name: data for name, data in files.items()})
        except OutputError as err:
            self.discard()
            raise OutputError(f"`--out` {str(self.folder)!r}: {err}") from None
        except BaseException:
            self.discard()
            raise
        if echo:
            for path in paths:
                print(f"wrote {path}")
        return paths


def note(text: str) -> None:
    """One line of information on stderr (not part of a command's output)."""
    print(f"equilibrist: {text}", file=sys.stderr, flush=True)


def announce_compile(n_trajectories: int = 1, method: str = "rk4") -> None:
    """Compile the simulation core for ``method`` steps before the command's work, if it
    is not compiled yet, saying so (instead of 20 s of silence in the middle of a run);
    the worker for large batches too when ``n_trajectories`` is large."""
    from ..sim.kernel import SERIAL_BELOW
    from ..sim.warmup import prepare

    prepare((method,), parallel=n_trajectories >= SERIAL_BELOW, say=note)


def add_suite_option(
    p: argparse.ArgumentParser | argparse._ArgumentGroup,
    flag: str = "--sensors",
    *,
    what: str = "a camera suite fixes --rate and --delay to its frame rate and latency",
) -> None:
    """The sensor-suite option (:func:`equilibrist.sensors.resolve_suite`): a preset name
    or ``file`` for the robot file's ``[sensors]`` table; read with :func:`suite_of`."""
    from ..names import SENSOR_SUITES

    p.add_argument(
        flag,
        dest=flag.lstrip("-").replace("-", "_"),
        default=None,
        metavar="NAME",
        help=f"a sensor suite: {', '.join(SENSOR_SUITES)}, or file (the robot file's "
        f"[sensors] table; docs/sensors.md); {what}",
    )


#: ``--held-band`` when not given: :class:`~equilibrist.sim.held.HeldBand`'s defaults.
HELD_BAND_TEXT = "5e-3,0.03,1,10"


def add_held_option(p: argparse.ArgumentParser | argparse._ArgumentGroup) -> None:
    """``--held-band ALPHA,BETA,VRMS,WINDOW``: what ``held`` means (read with
    :func:`held_band_of`; :class:`~equilibrist.sim.held.HeldBand`)."""
    p.add_argument(
        "--held-band",
        default=None,
        metavar="ALPHA,BETA,VRMS,WINDOW",
        help="held = no failure and, over the last WINDOW s, |alpha| <= ALPHA rad, |beta| <= "
        "BETA rad and the voltage fluctuation RMS <= VRMS V (default "
        f"{HELD_BAND_TEXT}; docs/sensors.md)",
    )


def held_band_of(args: argparse.Namespace, *, through_suite: bool = True) -> Any:
    """The :class:`~equilibrist.sim.held.HeldBand` of ``--held-band`` (its defaults when
    not given).  ``through_suite`` False: the run sees no sensor suite, so the option
    has nothing to judge and is refused when given.

    Raises
    ------
    ParameterError
        Naming ``--held-band``, its text and what is allowed.
    """
    from ..sim.held import HeldBand

    text = getattr(args, "held_band", None)
    if text is None:
        return HeldBand()
    if not through_suite:
        raise ParameterError(
            "`--held-band` is used with --sensors only (held is judged through a suite)",
            field="--held-band",
        )
    what = "(ALPHA rad, BETA rad, VRMS V, WINDOW s, each > 0)"
    values = _floats("--held-band", str(text), 4, what)
    if not all(v > 0 for v in values):
        raise ParameterError(
            f"`--held-band` must be 4 finite comma-separated numbers {what}: {text!r}",
            field="--held-band",
            value=text,
        )
    return HeldBand(*values)


def held_summary(batch: Any, band: Any) -> dict[str, Any]:
    """``held`` of the runs of ``batch`` for summary.json and the printed line: per run
    held, its figures over the window, and the band."""
    from dataclasses import asdict

    from ..sim.held import held

    def value(v: Any) -> Any:  # a run that stopped (converged) has no window: null
        if v.dtype == bool:
            return bool(v)
        return float(v) if math.isfinite(float(v)) else None

    h = held(batch, band)
    rows = [{k: value(v[i]) for k, v in h.items()} for i in range(len(h["held"]))]
    return {"band": asdict(band), "runs": rows}


def suite_of(args: argparse.Namespace, flag: str = "--sensors") -> Any:
    """The :class:`~equilibrist.sensors.SensorSuite` the option ``flag`` names (None when
    not given): the one conversion of a suite name every command uses.
    Raises
    ------
    ParameterError
        For an unknown name, or ``file`` without a robot file with a ``[sensors]`` table.
    """
    name = getattr(args, flag.lstrip("-").replace("-", "_"), None)
    if name is None:
        return None
    from ..sensors import resolve_suite

    return resolve_suite(name, getattr(args, "params", None), option=flag)


def camera_sampling(args: argparse.Namespace, suite: Any) -> None:
    """Set ``args.rate`` and ``args.delay`` to a camera ``suite``'s frame rate and
    latency: the command's defaults of ``--rate`` and ``--delay`` (``run_defaults`` of
    :func:`add_run_options`) stand for "not given", any other value must equal the
    camera's (:func:`suite_sampling`).  Nothing changes without a camera suite.

    Raises
    ------
    ParameterError
        For a rate or delay other than the camera's, naming both.
    """
    if suite is None or suite.camera is None:
        return
    rate0, delay0 = getattr(args, "run_defaults", (None, 0))
    args.rate, args.delay = suite_sampling(
        suite,
        None if args.rate is None or args.rate == rate0 else args.rate,
        None if args.delay == delay0 else args.delay,
    )


def suite_sampling(
    suite: Any, rate: float | None, delay: int | None, flag: str = "--sensors"
) -> tuple[float | None, int | None]:
    """The rate (Hz) and delay (samples) of a loop with ``suite``: a camera suite's frame
    rate and latency, which ``rate`` and ``delay`` (None: not given) must then equal; a
    whole-state suite takes them as given.

    Raises
    ------
    ParameterError
        For a rate or delay other than the camera's, naming both.
    """
    if suite is None or suite.camera is None:
        return rate, delay
    cam = suite.camera
    for option, value, want, what in (
        ("--rate", rate, cam.rate, "its frame rate"),
        ("--delay", delay, cam.latency_frames, "its latency, frames"),
    ):
        require(
            option,
            value,
            value is None or value == want,
            f"{want:g} for {flag} {suite.name} ({what}) or not given",
        )
    return float(cam.rate), int(cam.latency_frames)


def parse_address(text: str, *, option: str) -> tuple[str, int]:
    """(host, port) of ``HOST:PORT`` or ``[IPV6]:PORT`` (port 0: any free port).

    Raises
    ------
    ParameterError
        Naming ``option``, the value and the form allowed.
    """
    import ipaddress

    host, sep, port = str(text).rpartition(":")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    ok = bool(sep and host and port.isdigit() and int(port) <= 65535)
    if ok:
        try:
            ipaddress.ip_address(host)
        except ValueError:
            ok = host == "localhost"
    if not ok:
        raise ParameterError(
            f"`{option}` must be HOST:PORT with an IP address (or localhost) and a port in "
            f"0..65535, e.g. 127.0.0.1:9000: {text!r}",
            field=option,
            value=text,
        )
    return ("127.0.0.1" if host == "localhost" else host), int(port)
