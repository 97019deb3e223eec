"""Options of a closed-loop run, in three frozen groups validated once.

* :class:`Sampling` - how the controller sees and drives the robot: the time grid ``dt``
  (the RK4 step, or the grid of samples and records of error-controlled ``tsit5``
  steps with tolerances ``rtol``, ``atol``), control ``rate`` (zero-order hold; None:
  continuous), ``delay`` in samples and the voltage ``quantization``;
* :class:`Limits` - when the model (1.6) stops describing the robot: the board's
  half-length (floor, rolled off), the friction coefficients (slip), the fall angle and
  the divergence limit;
* :class:`Convergence` - when a run counts as converged: a ball and a hold time.

Each group checks its own fields on construction.  Whether a run fits together (a whole
number of steps, a control period within the run, the records within memory) is
checked by :func:`plan_run`.  Both take ``spelling``, a map from a field's name to the
name the caller shows the user (a command line spells ``dt`` as ``--dt``), so that a
message names what the user typed; the group does not keep it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import InitVar, dataclass, fields

import numpy as np

from ..errors import ParameterError
from ..names import DEFAULT_BOARD_HALF_LENGTH, DEFAULT_MU

__all__ = [
    "ATOL_RANGE",
    "DEFAULT_ATOL",
    "DEFAULT_BOARD_HALF_LENGTH",
    "DEFAULT_MU",
    "DEFAULT_RTOL",
    "MAX_RECORD_BYTES",
    "MAX_STEPS",
    "METHODS",
    "RTOL_RANGE",
    "Convergence",
    "Limits",
    "RunPlan",
    "Sampling",
    "plan_run",
]

#: Most RK4 steps one run may take (a guard against a mistyped ``dt``, not a limit of
#: the method: 1e9 steps of the compiled kernel take minutes per trajectory).
MAX_STEPS = 1_000_000_000
#: Most memory the records (and the delay buffer) of one run may take, bytes.
MAX_RECORD_BYTES = 4 * 2**30
#: Integrators of the stepping core: fixed-step classical Runge-Kutta ``"rk4"`` (step
#: ``dt``) and ``"tsit5"``, Tsitouras' 5(4) pair with error-controlled steps.
METHODS: tuple[str, ...] = ("rk4", "tsit5")
#: Default tolerances of ``"tsit5"``: each step's error estimate is kept below
#: ``atol + rtol |x|`` per state component (RMS norm), as in scipy and diffrax.
DEFAULT_RTOL = 1e-6
DEFAULT_ATOL = 1e-9
#: Accepted ranges of ``rtol`` and ``atol``: below the lower ends rounding error
#: dominates the estimate (scipy warns below 100 machine epsilons); above the upper ends
#: the steps are too coarse to resolve the convergence ball (1e-3 rad by default).
RTOL_RANGE = (1e-13, 1e-2)
ATOL_RANGE = (1e-15, 1e-3)
#: Doubles per record row: len(equilibrist.sim.results.RECORD_COLUMNS) (t, the state,
#: u and four contact forces; the results module checks it).
RECORD_WIDTH = 12


class _Speller:
    """``name`` as the caller spells it, in backticks."""

    def __init__(self, spelling: Mapping[str, str] | None) -> None:
        self.spelling = spelling or {}

    def __call__(self, name: str) -> str:
        return f"`{self.spelling.get(name, name)}`"

    def require(self, name: str, value: object, ok: bool, allowed: str) -> None:
        if not ok:
            shown = self.spelling.get(name, name)
            raise ParameterError(
                f"`{shown}` must be {allowed}: {value!r}", field=shown, value=value
            )


def _fields(group: object) -> dict[str, object]:
    """The fields of an option group as a dict (its fields are plain values: no deep
    copy, which made :func:`dataclasses.asdict` a third of a small run's cost)."""
    return {f.name: getattr(group, f.name) for f in fields(group)}  # type: ignore[arg-type]


def _is_real(value: object) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


def _is_int(value: object) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


@dataclass(frozen=True)
class Sampling:
    """How the controller sees and drives the robot.

    Attributes
    ----------
    dt
        RK4 step, s; with ``method="tsit5"`` the time grid of the control samples, the
        records and the duration (the integrator chooses its own steps between them).
    rate
        Control rate, Hz: sampled-data control with zero-order hold, ``1/(rate dt)`` a
        whole number.  None: continuous control (the engine's law re-evaluated at every
        Runge-Kutta stage).
    delay
        Whole control samples between a measurement and its voltage (sampled control
        only); the motor is off (u = 0) until the first delayed sample arrives.
    quantization
        Voltage resolution, V (0: none); applied after the saturation (4.5).  Under
        continuous control it makes the law discontinuous, which error-controlled steps
        cannot integrate efficiently: ``tsit5`` then needs a ``rate``.
    method
        ``"rk4"`` (fixed step ``dt``, the default) or ``"tsit5"`` (error-controlled
        steps, :data:`METHODS`).
    rtol, atol
        Relative and absolute tolerances of ``tsit5`` (defaults :data:`DEFAULT_RTOL`,
        :data:`DEFAULT_ATOL`; ranges :data:`RTOL_RANGE`, :data:`ATOL_RANGE`); None with
        ``rk4``, whose accuracy is set by ``dt``.

    Raises
    ------
    ParameterError
        Naming the field (as ``spelling`` spells it), its value and what is allowed.
    """

    dt: float = 1e-3
    rate: float | None = None
    delay: int = 0
    quantization: float = 0.0
    method: str = "rk4"
    rtol: float | None = None
    atol: float | None = None
    spelling: InitVar[Mapping[str, str] | None] = None

    def __post_init__(self, spelling: Mapping[str, str] | None) -> None:
        say = _Speller(spelling)
        dt, rate = self.dt, self.rate
        say.require("dt", dt, _is_real(dt) and math.isfinite(dt) and dt > 0, "> 0 (s)")
        if rate is not None:
            ok = _is_real(rate) and math.isfinite(rate) and rate > 0
            say.require("rate", rate, ok, "> 0 (Hz) or None (continuous control)")
            # 1/(rate dt) may overflow (or rate dt underflow to 0): test the product first
            product = rate * dt
            ratio = 1.0 / product if product > 0 else math.inf
            every = round(ratio) if math.isfinite(ratio) else 0
            say.require(
                "rate",
                rate,
                every >= 1 and abs(ratio - every) <= 1e-9 * ratio,
                f"such that 1/(rate dt) is a whole number >= 1 ({say('dt')} = {dt!r} s, so "
                f"rate in {{{1 / dt:g}, {1 / (2 * dt):g}, {1 / (3 * dt):g}, ...}} Hz)",
            )
            object.__setattr__(self, "rate", float(rate))
        say.require("delay", self.delay, _is_int(self.delay) and self.delay >= 0, "an integer >= 0")
        say.require(
            "delay",
            self.delay,
            self.delay == 0 or rate is not None,
            f"0 for continuous control (give {say('rate')})",
        )
        q = self.quantization
        say.require("quantization", q, _is_real(q) and math.isfinite(q) and q >= 0, ">= 0 (V)")
        object.__setattr__(self, "dt", float(dt))
        object.__setattr__(self, "delay", int(self.delay))
        object.__setattr__(self, "quantization", float(q))
        self._check_method(say)

    def _check_method(self, say: _Speller) -> None:
        method = self.method
        say.require("method", method, method in METHODS, f"one of {', '.join(METHODS)}")
        if method == "rk4":
            for name in ("rtol", "atol"):
                value = getattr(self, name)
                say.require(
                    name,
                    value,
                    value is None,
                    f"None with {say('method')} = 'rk4' (tolerances belong to 'tsit5'; "
                    f"the accuracy of rk4 is set by {say('dt')})",
                )
            return
        for name, default, (lo, hi) in (
            ("rtol", DEFAULT_RTOL, RTOL_RANGE),
            ("atol", DEFAULT_ATOL, ATOL_RANGE),
        ):
            value = default if getattr(self, name) is None else getattr(self, name)
            ok = _is_real(value) and lo <= value <= hi
            say.require(name, value, ok, f"in [{lo:g}, {hi:g}]")
            object.__setattr__(self, name, float(value))
        say.require(
            "quantization",
            self.quantization,
            self.quantization == 0.0 or self.rate is not None,
            f"0 with {say('method')} = 'tsit5' under continuous control (a quantized "
            f"law is discontinuous in the state; give {say('rate')} or use rk4)",
        )

    @property
    def adaptive(self) -> bool:
        """True for error-controlled steps (``method="tsit5"``)."""
        return self.method == "tsit5"

    @property
    def ctrl_every(self) -> int:
        """Grid steps ``dt`` per control sample (0: continuous control)."""
        return 0 if self.rate is None else round(1.0 / (self.rate * self.dt))

    @property
    def period(self) -> float | None:
        """Control period, s (None: continuous control)."""
        return None if self.rate is None else 1.0 / self.rate

    def to_dict(self) -> dict[str, object]:
        return _fields(self)


@dataclass(frozen=True)
class Limits:
    """When the model (1.6) stops describing the robot (the outcome checks).

    Attributes
    ----------
    board_half_length
        Half-length L of the board centred at O', m; ``inf`` disables the floor and
        rolled-off checks.
    mu_board, mu_floor
        Friction coefficients at the board-cylinder and cylinder-floor contacts
        (``inf``: never slip).
    fall_angle
        |alpha| at which the robot counts as fallen, rad, in (0, pi/2].
    diverge_limit
        A rate above this (rad/s) counts as divergence.
    """

    board_half_length: float = DEFAULT_BOARD_HALF_LENGTH
    mu_board: float = DEFAULT_MU
    mu_floor: float = DEFAULT_MU
    fall_angle: float = math.pi / 2
    diverge_limit: float = 1e6
    spelling: InitVar[Mapping[str, str] | None] = None

    def __post_init__(self, spelling: Mapping[str, str] | None) -> None:
        say = _Speller(spelling)
        L = self.board_half_length
        say.require("board_half_length", L, _is_real(L) and L > 0, "> 0 (m; inf allowed)")
        for name in ("mu_board", "mu_floor"):
            mu = getattr(self, name)
            say.require(name, mu, _is_real(mu) and mu >= 0, ">= 0 (inf allowed)")
        fa = self.fall_angle
        say.require("fall_angle", fa, _is_real(fa) and 0 < fa <= math.pi / 2, "in (0, pi/2] (rad)")
        big = self.diverge_limit
        say.require("diverge_limit", big, _is_real(big) and big > 0, "> 0 (rad/s)")
        for name in ("board_half_length", "mu_board", "mu_floor", "fall_angle", "diverge_limit"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def to_dict(self) -> dict[str, object]:
        return _fields(self)


@dataclass(frozen=True)
class Convergence:
    """When a run counts as converged.

    Attributes
    ----------
    tol, tol_phi_dot
        The ball |alpha|, |beta|, |alpha'|, |beta'| <= ``tol`` and |phi'| <=
        ``tol_phi_dot`` (rad, rad/s); ``tol = 0`` effectively never converges.
    hold_time
        Time the state must stay in the ball, s.
    """

    tol: float = 1e-3
    tol_phi_dot: float = 1e-2
    hold_time: float = 0.5
    spelling: InitVar[Mapping[str, str] | None] = None

    def __post_init__(self, spelling: Mapping[str, str] | None) -> None:
        say = _Speller(spelling)
        for name in ("tol", "tol_phi_dot"):
            v = getattr(self, name)
            say.require(name, v, _is_real(v) and v >= 0, ">= 0")
        h = self.hold_time
        say.require("hold_time", h, _is_real(h) and math.isfinite(h) and h >= 0, ">= 0 (s)")
        for name in ("tol", "tol_phi_dot", "hold_time"):
            object.__setattr__(self, name, float(getattr(self, name)))

    def to_dict(self) -> dict[str, object]:
        return _fields(self)


@dataclass(frozen=True)
class RunPlan:
    """Step counts of a run whose options fit together (from :func:`plan_run`)."""

    n_steps: int
    ctrl_every: int
    """RK4 steps per control sample (0: continuous control)."""
    save_every: int
    """Steps between records (0: record nothing)."""
    n_save: int


def plan_run(
    duration: float,
    sampling: Sampling,
    *,
    save_every: int | None = None,
    n_trajectories: int = 1,
    require_rate: bool = False,
    spelling: Mapping[str, str] | None = None,
) -> RunPlan:
    """Check that a run fits together and count its steps.

    At most :data:`MAX_STEPS` steps, ``duration`` a whole number of steps ``dt``, one
    control period within the run, the first delayed sample within the run,
    ``save_every`` at most the number of steps, and the records (and delay buffers) of
    ``n_trajectories`` trajectories within :data:`MAX_RECORD_BYTES`.

    Raises
    ------
    ParameterError
        Naming the option (as ``spelling`` spells it), its value and what is allowed.
    """
    say = _Speller(spelling)
    dt, rate, delay = sampling.dt, sampling.rate, sampling.delay
    ok = _is_real(duration) and math.isfinite(duration) and duration >= 0
    say.require("duration", duration, ok, ">= 0 (s)")
    steps = duration / dt
    say.require(
        "duration",
        duration,
        steps <= MAX_STEPS,
        f"at most {MAX_STEPS:,} steps of {say('dt')} = {dt!r} s, i.e. <= {MAX_STEPS * dt:g} s "
        f"(it is {steps:.3g} steps)",
    )
    n_steps = round(steps)
    say.require(
        "duration",
        duration,
        abs(n_steps * dt - duration) <= 1e-9 * max(duration, dt),
        f"a whole number of steps {say('dt')} = {dt!r} s",
    )
    if rate is None:
        say.require("rate", rate, not require_rate, "given (Hz): this run is sampled")
        ctrl_every = 0
    else:
        ctrl_every = sampling.ctrl_every
        say.require(
            "rate",
            rate,
            ctrl_every <= max(n_steps, 1),
            f">= {1 / (max(n_steps, 1) * dt):g} Hz so that one control period fits in the "
            f"run ({say('duration')} = {duration!r} s)",
        )
    if delay > 0:
        say.require(
            "delay",
            delay,
            delay * ctrl_every < n_steps,
            f"<= {max((n_steps - 1) // ctrl_every, 0)} samples so that the first delayed "
            f"voltage arrives within the run ({say('duration')} = {duration!r} s at "
            f"{say('rate')} = {rate!r} Hz)",
        )
        say.require(
            "delay",
            delay,
            n_trajectories * (delay + 1) * 8 <= MAX_RECORD_BYTES,
            f"<= {MAX_RECORD_BYTES // (8 * n_trajectories) - 1} samples so that the delay "
            f"buffer, {n_trajectories} x {delay + 1} doubles, fits in "
            f"{MAX_RECORD_BYTES / 2**30:g} GiB",
        )
    if save_every is None:
        return RunPlan(n_steps=n_steps, ctrl_every=ctrl_every, save_every=0, n_save=0)
    ok = _is_int(save_every) and save_every >= 1
    say.require("save_every", save_every, ok, "an integer >= 1 or None")
    say.require(
        "save_every",
        save_every,
        save_every <= max(n_steps, 1),
        f"<= the number of steps, {max(n_steps, 1)} ({say('duration')} = {duration!r} s, "
        f"{say('dt')} = {dt!r} s)",
    )
    n_save = n_steps // int(save_every) + 1
    max_rows = MAX_RECORD_BYTES // (n_trajectories * RECORD_WIDTH * 8)
    if n_save > max_rows:
        # n_steps // s + 1 <= max_rows holds from s = n_steps // max_rows + 1 on
        least = n_steps // max_rows + 1 if max_rows >= 2 else None
        say.require(
            "save_every",
            save_every,
            False,
            (f">= {least}" if least is not None else "None (record nothing)")
            + f" so that the records, {n_trajectories} x {n_save} x {RECORD_WIDTH} "
            f"doubles (trajectories x rows x columns), fit in {MAX_RECORD_BYTES / 2**30:g} GiB",
        )
    return RunPlan(
        n_steps=n_steps, ctrl_every=ctrl_every, save_every=int(save_every), n_save=n_save
    )
