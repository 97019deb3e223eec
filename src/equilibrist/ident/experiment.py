"""Design a safe identification run: a stabilizing controller plus an excitation.

:func:`design_experiment` builds, for the robot as known before (the prior and its
``[tolerance]`` table), a run that :func:`~.identify.identify` can learn from and that
keeps every robot the tolerance allows upright:

1. **Controller.**  A linear law of the registry designed on the prior, on the
   estimate of a steady-state Kalman observer of the camera and encoder (alpha, beta,
   phi' are measured, alpha', beta' are not).  A Kalman filter whose only model error
   is a voltage disturbance trusts the model's lightly damped swing: on robots whose
   inertias differ by 20 % from the model it was unstable for 74 of 100 (lqr, 200 Hz;
   growth up to 1.4 1/s).  Unmodelled accelerations of the three velocities fix that;
   the smallest level of :data:`ACCELERATION_LADDER` whose closed loop (the robot, the
   observer and the law, linearized and sampled) is stable for every robot drawn from
   the tolerance is taken.
2. **Excitation.**  Added to the law's voltage
   (:class:`~equilibrist.sim.excitation.ExcitedController`).  By default an optimal
   multisine (:mod:`.input_design`): lines on the period's grid in 0.05-2 Hz whose
   powers minimize the largest expected relative standard error of the unknowns on
   every drawn robot within the safety limits, with phases that keep the peaks low; or a
   flat Schroeder multisine (by default in 0.05-1 Hz) or a PRBS.  Every kind fades in
   over ``ramp`` seconds (switched on at once, the lines start a transient of the lightly
   damped closed loop).
3. **Amplitude.**  As large as keeps every drawn robot well inside what it can recover
   from: along the simulated run (noise-free sensors), the null-controllable value
   lam |w . x| / u0 of each robot (:func:`~equilibrist.analysis.null_controllable.
   null_controllable_value`, < 1 exactly where some |u| <= u0 still recovers) stays
   below ``nc_limit``, the voltage below ``u_limit`` u0 and the tilt |alpha| below
   ``alpha_limit``; the same along the sampled linear loop on ``linear_robots`` more
   robots drawn from the tolerance (:func:`~.input_design.linear_peaks`).  The response
   is nearly linear in the amplitude, so one trial run sets it and a second run checks
   it.
4. **What it will tell.**  The expected relative standard errors of the unknowns from
   the Fisher information of the noise-free run under the stated sensor noise, on the
   prior and the worst over the drawn robots.

The result is a :class:`Schedule`: written as JSON by ``equilibrist experiment``,
played on a robot by ``equilibrist simulate --schedule``.
"""

from __future__ import annotations

import functools
import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..fileio import json_bytes
from ..names import DESIGN_KINDS as _DESIGN_KINDS
from ..params import PARAM_FIELDS, RobotParams
from ..progress import Stages
from ..tolerance import Tolerances, sample_robots
from .input_design import (
    fade_in,
    line_gains,
    line_information,
    linear_peaks,
    low_crest_phases,
    optimal_powers,
    synthesize,
)
from .observer_loop import observer_loop_growth

__all__ = [
    "ACCELERATION_LADDER",
    "DEFAULT_RAMP",
    "DESIGN_KINDS",
    "SCHEDULE_FORMAT",
    "Schedule",
    "design_experiment",
    "load_schedule",
    "observer_loop_growth",
]

#: Format tag of a schedule file.
SCHEDULE_FORMAT = "equilibrist-schedule 1"
#: Unmodelled accelerations of (alpha'', beta'', phi'') tried for the Kalman observer,
#: rad/s^2, in order: the first that stabilizes every drawn robot is used (more means
#: a robuster and noisier estimate: 0.15, 0.6 and 2.8 V RMS of voltage noise from the
#: camera of the docs' example with lqr at 200 Hz).
ACCELERATION_LADDER: tuple[tuple[float, float, float], ...] = (
    (0.01, 0.1, 0.1),
    (0.1, 1.0, 0.1),
    (1.0, 1.0, 10.0),
)
#: Voltage disturbance of the observer, V (ObserverFeedback's default).
PROCESS_STD = 0.3
#: The stages of :func:`design_experiment` with their shares of the run in percent
#: (measured for the worked example's prior on the 2-core machine: 254 s under load);
#: the progress bar's ETA follows them.
EXPERIMENT_STAGES: dict[str, float] = {
    "observer": 3.0,
    "excitation": 42.0,
    "amplitude": 41.0,
    "expected errors": 14.0,
}
#: RMS of the trial excitation that sets the amplitude, V.
_TRIAL_RMS = 1.0
#: The excitations :func:`design_experiment` makes: the optimal multisine of
#: :mod:`.input_design` and the signals of :mod:`equilibrist.sim.excitation`.
DESIGN_KINDS: tuple[str, ...] = _DESIGN_KINDS
#: Default fade-in of the excitation, s: two periods of the swing of a robot near
#: section 7 on its cylinder (0.43 Hz); switched on at once, the excitation's transient
#: doubled the peak null-controllable value of the optimal design in the first second.
DEFAULT_RAMP = 5.0
#: Robots (those with the largest RMS / limit) whose peaks the optimal design's phases
#: lower.
_PHASE_ROBOTS = 24
#: Default band per kind, Hz.
_DEFAULT_BAND = {"optimal": (0.05, 2.0), "multisine": (0.05, 1.0), "prbs": (0.05, 1.0)}


@dataclass(frozen=True)
class Schedule:
    """An identification run: the controller, its observer and the excitation.

    Attributes
    ----------
    design
        The robot the controller and the observer are built on (the prior).
    controller
        Registry name of the law; ``gains`` its gains on ``design`` at ``rate``.
    rate, dt, duration
        Control rate (Hz), RK4 step (s) and length (s) of the run.
    measurement_std, process_std, acceleration_std
        The Kalman observer's noise model (:class:`~equilibrist.sim.controllers.
        ObserverFeedback`).
    excitation
        The voltage added to the law at each sample, V.
    kind, band, rms, period, hold
        How the excitation was made (``period`` for the multisines, ``hold`` for PRBS);
        ``rms`` is the RMS at full amplitude (after the fade-in).
    ramp
        Fade-in of the excitation, s.
    lines
        The optimal multisine's lines: ``hz``, ``amplitude_v``, ``phase_rad`` (None for
        the other kinds).
    check
        What the design measured: robots, peak null-controllable value and voltage,
        outcomes, expected relative standard errors.
    """

    design: RobotParams
    controller: str
    gains: NDArray[np.float64]
    rate: float
    dt: float
    duration: float
    measurement_std: NDArray[np.float64]
    process_std: float
    acceleration_std: NDArray[np.float64]
    excitation: NDArray[np.float64]
    kind: str
    band: tuple[float, float]
    rms: float
    period: float | None = None
    hold: int | None = None
    check: dict[str, Any] = field(default_factory=dict)
    ramp: float = 0.0
    lines: dict[str, list[float]] | None = None

    def base_controller(self):
        """The stabilizing law on its Kalman observer (no excitation)."""
        from ..sim.controllers import ObserverFeedback

        return ObserverFeedback(
            self.design,
            self.gains,
            rate=self.rate,
            measurement_std=self.measurement_std,
            process_std=self.process_std,
            acceleration_std=self.acceleration_std,
        )

    def make_controller(self):
        """The controller of the run: the law plus the excitation."""
        from ..sim.excitation import ExcitedController

        return ExcitedController(self.base_controller(), self.excitation, rate=self.rate)

    def sampling(self):
        """The run's :class:`~equilibrist.sim.options.Sampling`."""
        from ..sim.options import Sampling

        return Sampling(dt=self.dt, rate=self.rate)

    def to_json(self) -> dict[str, Any]:
        """The schedule as a JSON-ready dict (:func:`load_schedule` reads it back)."""
        return {
            "format": SCHEDULE_FORMAT,
            "controller": self.controller,
            "gains": self.gains.tolist(),
            "rate": self.rate,
            "dt": self.dt,
            "duration": self.duration,
            "observer": {
                "measurement_std": self.measurement_std.tolist(),
                "process_std": self.process_std,
                "acceleration_std": self.acceleration_std.tolist(),
            },
            "design": self.design.to_dict(),
            "excitation": {
                "kind": self.kind,
                "band_hz": list(self.band),
                "rms_v": self.rms,
                "period_s": self.period,
                "hold_samples": self.hold,
                "ramp_s": self.ramp,
                "lines": self.lines,
                "samples": self.excitation.tolist(),
            },
            "check": self.check,
        }

    def json_bytes(self) -> bytes:
        return json_bytes(self.to_json(), indent=1)


def load_schedule(path: str | os.PathLike[str]) -> Schedule:
    """Read a schedule written by ``equilibrist experiment``.

    Raises
    ------
    ParameterError
        For an unreadable file, another format, or invalid contents (one line naming
        the field).
    """
    p = Path(path)
    try:
        data = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise ParameterError(f"cannot read schedule {str(p)!r}: {err}", field="schedule") from None
    where = str(p)
    _check_schema(data, SCHEDULE_SCHEMA, where)
    try:
        if data.get("format") != SCHEDULE_FORMAT:
            raise ParameterError(
                f"{where}: `format` must be {SCHEDULE_FORMAT!r}: {data.get('format')!r}",
                field="format",
            )
        obs, exc = data["observer"], data["excitation"]
        design = RobotParams.from_mapping(data["design"], source=f"{where} [design]")
        schedule = Schedule(
            design=design,
            controller=str(data["controller"]),
            gains=_finite(data["gains"], 5, "gains", where),
            rate=float(data["rate"]),
            dt=float(data["dt"]),
            duration=float(data["duration"]),
            measurement_std=_finite(obs["measurement_std"], 3, "measurement_std", where),
            process_std=float(obs["process_std"]),
            acceleration_std=_finite(obs["acceleration_std"], 3, "acceleration_std", where),
            excitation=_finite(exc["samples"], None, "excitation.samples", where),
            kind=str(exc["kind"]),
            band=(float(exc["band_hz"][0]), float(exc["band_hz"][1])),
            rms=float(exc["rms_v"]),
            period=exc.get("period_s"),
            hold=exc.get("hold_samples"),
            check=dict(data.get("check", {})),
            ramp=float(exc.get("ramp_s", 0.0)),
            lines=exc.get("lines"),
        )
        schedule.sampling()  # rate and dt fit together
        schedule.base_controller()  # the observer can be built
    except (KeyError, TypeError, IndexError, AttributeError) as err:
        raise ParameterError(
            f"{where}: not a valid schedule (missing or malformed {err})", field="schedule"
        ) from None
    n = round(schedule.duration * schedule.rate) + 1
    if schedule.excitation.size != n:
        raise ParameterError(
            f"{where}: the excitation has {schedule.excitation.size} samples, the run "
            f"{n} ({schedule.duration:g} s at {schedule.rate:g} Hz)",
            field="excitation",
        )
    return schedule


def _number(lo: float, hi: float, *, integer: bool = False, optional: bool = False):
    """Schema entry: a JSON number in [lo, hi] (an integer if asked; null if optional)."""
    return ("number", lo, hi, integer, optional)


def _numbers(n: int | None, lo: float, hi: float):
    """Schema entry: a list of ``n`` (any count: None) JSON numbers in [lo, hi]."""
    return ("numbers", n, lo, hi)


#: What a schedule file holds: every field, its type and its range.  Ranges are those
#: a run can have (rates to 100 kHz, steps to 0.1 s, runs to an hour, stds to
#: errors.MAX_STD, gains to errors.MAX_GAIN, excitations within 1000 V before the
#: drive's saturation).
SCHEDULE_SCHEMA: dict[str, Any] = {
    "format": ("string",),
    "controller": ("string",),
    "gains": _numbers(5, -1e6, 1e6),
    "rate": _number(1e-3, 1e5),
    "dt": _number(1e-9, 0.1),
    "duration": _number(1e-3, 3600.0),
    "observer": {
        "measurement_std": _numbers(3, 0.0, 1e3),
        "process_std": _number(1e-12, 1e3),
        "acceleration_std": _numbers(3, 0.0, 1e3),
    },
    "design": ("table",),
    "excitation": {
        "kind": ("string",),
        "band_hz": _numbers(2, 0.0, 1e5),
        "rms_v": _number(0.0, 1e3),
        "period_s": _number(1e-6, 3600.0, optional=True),
        "hold_samples": _number(1, 1e9, integer=True, optional=True),
        "ramp_s": _number(0.0, 3600.0, optional=True),
        "lines": ("table", True),
        "samples": _numbers(None, -1e3, 1e3),
    },
    "check": ("table", True),
}
#: Fields a schedule may leave out.
_SCHEDULE_OPTIONAL = frozenset({"check", "excitation.ramp_s", "excitation.lines"})


def _bad(where: str, name: str, allowed: str, shown: object = None, *, value=None):
    """The one-line refusal of a schedule field (the value shortened to 60 characters)."""
    shown = value if shown is None else shown
    text = repr(shown)
    text = text if len(text) <= 60 else text[:57] + "..."
    return ParameterError(f"{where}: `{name}` must be {allowed}: {text}", field=name, value=shown)


def _check_schema(data: object, schema: dict[str, Any], where: str, prefix: str = "") -> None:
    """Refuse a schedule that does not follow ``schema``, in one line naming the field,
    its value and what is allowed (before any of it is used)."""
    if not isinstance(data, dict):
        what = f"`{prefix.rstrip('.')}`" if prefix else "the file"
        raise ParameterError(
            f"{where}: {what} must be a JSON object, got {type(data).__name__}",
            field=prefix.rstrip(".") or "schedule",
        )
    for key, rule in schema.items():
        name = prefix + key
        if key not in data:
            if name in _SCHEDULE_OPTIONAL:
                continue
            raise ParameterError(
                f"{where}: not a valid schedule (missing or malformed field `{name}`: it is "
                "missing)",
                field=name,
            )
        value = data[key]
        if isinstance(rule, dict):
            _check_schema(value, rule, where, name + ".")
            continue
        kind = rule[0]
        bad = functools.partial(_bad, where, name, value=value)

        if kind == "string":
            if not isinstance(value, str):
                raise bad("a string")
        elif kind == "table":
            optional = len(rule) > 1 and rule[1]
            if not (isinstance(value, dict) or (optional and value is None)):
                raise bad("a table (JSON object)")
        elif kind == "number":
            _, lo, hi, integer, optional = rule
            if value is None and optional:
                continue
            real = isinstance(value, int | float) and not isinstance(value, bool)
            if not (real and math.isfinite(value) and lo <= value <= hi) or (
                integer and not float(value).is_integer()
            ):
                raise bad(f"{'an integer' if integer else 'a number'} in [{lo:g}, {hi:g}]")
        else:
            _, n, lo, hi = rule
            if not isinstance(value, list) or (n is not None and len(value) != n):
                raise bad(f"{n if n is not None else 'a list of'} finite numbers")
            for i, v in enumerate(value):
                real = isinstance(v, int | float) and not isinstance(v, bool)
                if not (real and math.isfinite(v) and lo <= v <= hi):
                    raise bad(f"finite numbers in [{lo:g}, {hi:g}] (entry {i})", v)


def _finite(values: object, n: int | None, name: str, where: str) -> NDArray[np.float64]:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or (n is not None and a.size != n) or not np.all(np.isfinite(a)):
        want = f"{n} finite numbers" if n is not None else "a list of finite numbers"
        raise ParameterError(f"{where}: `{name}` must be {want}", field=name)
    return a


def _check_positive(name: str, value: object, *, upper: float | None = None) -> float:
    ok = isinstance(value, int | float) and not isinstance(value, bool)
    ok = ok and math.isfinite(value) and value > 0 and (upper is None or value <= upper)
    if not ok:
        extra = f" and <= {upper:g}" if upper is not None else ""
        raise ParameterError(f"`{name}` must be > 0{extra}: {value!r}", field=name, value=value)
    return float(value)


def design_experiment(
    prior: RobotParams,
    tolerances: Tolerances,
    *,
    controller: str = "lqr",
    rate: float = 200.0,
    duration: float = 60.0,
    dt: float = 1e-3,
    kind: str = "optimal",
    band: tuple[float, float] | None = None,
    period: float = 20.0,
    rms: float | None = None,
    ramp: float | None = None,
    sensor_std: ArrayLike = (2.8e-4, 2.1e-3, 1e-3),
    robots: int = 20,
    linear_robots: int = 300,
    seed: int = 0,
    nc_limit: float = 0.5,
    u_limit: float = 0.75,
    alpha_limit: float = 0.05,
    free: tuple[str, ...] | None = None,
    progress: bool | Stages = False,
) -> Schedule:
    """Design a safe identification run for the robot ``prior`` (see the module).

    Parameters
    ----------
    prior, tolerances
        The robot as known and how well (its ``[tolerance]`` table; empty: only the
        prior is checked).
    controller
        A linear law of the registry (:func:`~equilibrist.registry.design_gains`).
    rate, duration, dt
        Control rate (Hz), length (s) and RK4 step (s) of the run.
    kind, band, period
        ``"optimal"`` (:mod:`.input_design`: lines in ``band`` Hz spaced 1/``period``,
        powers and phases designed; default band 0.05-2 Hz), ``"multisine"`` (the same
        grid, equal amplitudes, Schroeder's phases; default band 0.05-1 Hz) or
        ``"prbs"`` (bits of 1 / (2 band[1]) s).
    rms
        RMS of the excitation at full amplitude, V (None: the largest the safety limits
        allow).
    ramp
        Fade-in of the excitation, s (a raised cosine; 0: switched on at once; None:
        :data:`DEFAULT_RAMP` or a quarter of the run if that is shorter).
    sensor_std
        Noise of the measured alpha, beta (rad) and phi' (rad/s): the observer's model,
        the optimal design and the expected errors.
    robots, seed
        Robots drawn from the tolerance for the nonlinear checks (the prior is always
        one).
    linear_robots
        Further robots drawn from the tolerance on which the sampled linear closed loop
        (:func:`~.input_design.linear_peaks`, 0.2 % from the nonlinear one) checks the
        observer's stability and the limits, and which the optimal design's limits
        cover: a few nonlinear runs do not cover the tolerance (with 10, a quarter of
        300 further robots broke the limits of an optimal design).
    nc_limit, u_limit, alpha_limit
        Largest null-controllable value lam |w . x| / u0 along the run (< 1 is
        recoverable), largest |u| / u0 and largest tilt |alpha| (rad: it keeps the
        board far from the floor - a 1 m board on a 5 cm cylinder touches it near
        0.2 rad - and the motion where the linear observer was checked).
    free
        The unknowns the optimal design serves and whose expected errors are reported
        (default: the tolerance's names, or :data:`~.identify.DEFAULT_UNKNOWN`).
    progress
        Show a progress bar through :data:`EXPERIMENT_STAGES` on stderr (or a
        :class:`~equilibrist.progress.Stages` of those stages to report to).

    Raises
    ------
    ParameterError
        For bad options, a runtime controller, unknowns the motion cannot separate
        (optimal design), or no safe design (no observer setting stabilizes every
        drawn robot, or no amplitude keeps them inside the limits).
    """
    from ..registry import design_gains, get_controller
    from ..sim.controllers import ObserverFeedback
    from ..sim.excitation import multisine, prbs
    from .identify import DEFAULT_UNKNOWN
    from .structure import check_free

    rate = _check_positive("rate", rate)
    duration = _check_positive("duration", duration, upper=3600.0)
    dt = _check_positive("dt", dt, upper=0.1)
    nc_limit = _check_positive("nc_limit", nc_limit, upper=1.0)
    u_limit = _check_positive("u_limit", u_limit, upper=1.0)
    alpha_limit = _check_positive("alpha_limit", alpha_limit, upper=math.pi / 2)
    if ramp is None:
        ramp = min(DEFAULT_RAMP, duration / 4.0)
    if isinstance(ramp, bool) or not isinstance(ramp, int | float) or not 0 <= ramp <= duration:
        raise ParameterError(
            f"`ramp` must be a number of seconds in [0, duration = {duration:g}]: {ramp!r}",
            field="ramp",
            value=ramp,
        )
    if kind not in DESIGN_KINDS:
        raise ParameterError(
            f"`kind` must be one of {', '.join(DESIGN_KINDS)}: {kind!r}", field="kind", value=kind
        )
    band = _DEFAULT_BAND[kind] if band is None else band
    if isinstance(robots, bool) or not isinstance(robots, int) or not 0 <= robots <= 1000:
        raise ParameterError(
            f"`robots` must be an integer in [0, 1000]: {robots!r}", field="robots"
        )
    ok = isinstance(linear_robots, int) and not isinstance(linear_robots, bool)
    if not (ok and 0 <= linear_robots <= 100_000):
        raise ParameterError(
            f"`linear_robots` must be an integer in [0, 100000]: {linear_robots!r}",
            field="linear_robots",
        )
    std = np.asarray(sensor_std, dtype=float)
    if std.shape != (3,) or not np.all(np.isfinite(std)) or np.any(std < 0):
        raise ParameterError(
            f"`sensor_std` must be 3 finite numbers >= 0: {np.asarray(sensor_std).tolist()!r}",
            field="sensor_std",
        )
    spec = get_controller(controller)
    if not spec.linear:
        raise ParameterError(
            f"`controller` {controller!r} has no static gains; an identification run needs a "
            "linear law on the Kalman observer",
            field="controller",
            value=controller,
        )
    unknown = tuple(free) if free is not None else (tolerances.names or DEFAULT_UNKNOWN)
    check_free(unknown)
    from ..sim.options import Sampling, plan_run

    sampling = Sampling(dt=dt, rate=rate)
    plan = plan_run(duration, sampling)
    n_samples = plan.n_steps // plan.ctrl_every + 1
    stages = (
        progress
        if isinstance(progress, Stages)
        else Stages(bool(progress), "experiment", EXPERIMENT_STAGES)
    )
    with stages:
        gains = design_gains(controller, prior, rate=rate)
        drawn = [prior]
        linear = []
        if tolerances and robots + linear_robots > 0:
            extra = sample_robots(prior, tolerances, robots + linear_robots, seed=seed)
            drawn += extra[:robots]
            linear = extra[robots:]
        # 1. the observer: the least robust setting that stabilizes every drawn robot
        stages.start("observer")
        observer = None
        worst = math.inf
        for q in ACCELERATION_LADDER:
            candidate = ObserverFeedback(
                prior,
                gains,
                rate=rate,
                measurement_std=std,
                process_std=PROCESS_STD,
                acceleration_std=q,
            )
            worst = max(observer_loop_growth(r, candidate) for r in drawn + linear)
            if worst < 0:
                observer, accel = candidate, q
                break
        if observer is None:
            raise ParameterError(
                f"no Kalman observer setting makes `{controller}` stable on all "
                f"{len(drawn) + len(linear)} robots "
                f"drawn from the prior's tolerance (worst growth rate {worst:.3g} 1/s): choose "
                "another controller or narrow the tolerance",
                field="controller",
                value=controller,
            )
        # 2. the excitation's shape, at unit RMS (full amplitude)
        stages.start("excitation")
        hold = None
        lines = None
        if kind in ("optimal", "multisine"):
            period = _check_positive("period", period)
            shape = multisine(n_samples, rate=rate, rms=1.0, band=band, period=period)
            if kind == "optimal":
                limits = (u_limit * prior.u0, nc_limit, alpha_limit)
                freqs, amps, phases = _optimal_lines(
                    drawn, linear, observer, band, period, n_samples, rate, std, unknown, limits
                )
                unit = math.sqrt(float(np.sum(amps**2)) / 2.0)
                lines = {"hz": freqs, "amplitude_v": amps / unit, "phase_rad": phases}
                shape = synthesize(
                    n_samples, rate=rate, freqs=freqs, amplitudes=amps, phases=phases
                )
                shape = shape / unit
        else:
            lo, hi = float(band[0]), float(band[1])
            if not 0 <= lo < hi < rate / 2:
                raise ParameterError(
                    f"`band` must be 0 <= low < high < rate / 2: {band!r}", field="band"
                )
            hold = max(1, round(rate / (2.0 * hi)))
            shape = prbs(n_samples, rms=1.0, hold=hold, seed=seed)
            period = None
        shape = shape * fade_in(n_samples, rate=rate, seconds=float(ramp))

        # 3. its amplitude: the linear loop on every robot scales with it exactly
        stages.start("amplitude")
        unit_peaks = linear_peaks(drawn + linear, observer, shape).max(axis=0)

        def trial(amplitude: float) -> dict[str, Any]:
            result = _safety(prior, drawn, observer, shape * amplitude, sampling, duration)
            lin_u, lin_nc, lin_alpha = unit_peaks * amplitude
            result.update(linear_u=lin_u, linear_nc=lin_nc, linear_alpha=lin_alpha)
            return result

        def over(result: dict[str, Any]) -> bool:
            return bool(
                result["failed"]
                or max(result["peak_nc"], result["linear_nc"]) > nc_limit
                or max(result["peak_u"], result["linear_u"]) > u_limit * prior.u0
                or max(result["peak_alpha"], result["linear_alpha"]) > alpha_limit
            )

        if rms is None:
            probe = trial(_TRIAL_RMS)
            if probe["failed"]:
                raise ParameterError(
                    f"`{controller}` loses {probe['failed']} of {len(drawn)} robots drawn from the "
                    f"tolerance even under a {_TRIAL_RMS:g} V excitation: narrow the tolerance",
                    field="controller",
                )
            scale = min(
                nc_limit / max(probe["peak_nc"], probe["linear_nc"]),
                u_limit * prior.u0 / max(probe["peak_u"], probe["linear_u"]),
                alpha_limit / max(probe["peak_alpha"], probe["linear_alpha"]),
            )
            amplitude = 0.95 * _TRIAL_RMS * scale
        else:
            amplitude = _check_positive("rms", rms)
        result = trial(amplitude)
        for _ in range(6):
            if not over(result):
                break
            if rms is not None:
                nc = max(result["peak_nc"], result["linear_nc"])
                u = max(result["peak_u"], result["linear_u"])
                al = max(result["peak_alpha"], result["linear_alpha"])
                raise ParameterError(
                    f"`rms` = {rms!r} V is not safe: peak null-controllable value {nc:.3g} (limit "
                    f"{nc_limit:g}), peak |u| {u:.3g} V (limit {u_limit * prior.u0:g} V), peak "
                    f"|alpha| {al:.3g} rad (limit {alpha_limit:g} rad), {result['failed']} robots "
                    "lost",
                    field="rms",
                    value=rms,
                )
            amplitude *= 0.8
            result = trial(amplitude)
        else:
            raise ParameterError(
                "no excitation amplitude keeps every drawn robot inside the limits", field="rms"
            )
        stages.start("expected errors")
        expected = [
            _expected_errors(r, x, u, sampling, std, unknown)
            for r, x, u in zip(drawn, result["state"], result["u"], strict=True)
        ]
        worst_expected = None
        if all(e is not None for e in expected):
            worst_expected = {n: max(e[n] for e in expected) for n in unknown}
        check = {
            "robots": len(drawn),
            "seed": seed,
            "observer_acceleration_std": list(accel),
            "worst_linear_growth_rate": worst,
            "peak_null_controllable_value": result["peak_nc"],
            "nc_limit": nc_limit,
            "peak_voltage": result["peak_u"],
            "u_limit": u_limit * prior.u0,
            "peak_alpha": result["peak_alpha"],
            "alpha_limit": alpha_limit,
            "peak_beta": result["peak_beta"],
            "peak_phi_dot": result["peak_phi_dot"],
            "lost": result["failed"],
            "linear_robots": len(drawn) + len(linear),
            "linear_peak_null_controllable_value": float(result["linear_nc"]),
            "linear_peak_voltage": float(result["linear_u"]),
            "linear_peak_alpha": float(result["linear_alpha"]),
            "expected_relative_std_error": expected[0],
            "worst_expected_relative_std_error": worst_expected,
        }
        if lines is not None:
            lines = {
                "hz": lines["hz"].tolist(),
                "amplitude_v": (lines["amplitude_v"] * amplitude).tolist(),
                "phase_rad": lines["phase_rad"].tolist(),
            }
        return Schedule(
            design=prior,
            controller=controller,
            gains=np.asarray(gains, dtype=float),
            rate=rate,
            dt=dt,
            duration=plan.n_steps * dt,
            measurement_std=std,
            process_std=PROCESS_STD,
            acceleration_std=np.asarray(accel, dtype=float),
            excitation=shape * amplitude,
            kind=kind,
            band=(float(band[0]), float(band[1])),
            rms=float(amplitude),
            period=period,
            hold=hold,
            check=check,
            ramp=float(ramp),
            lines=lines,
        )


def _optimal_lines(drawn, linear, observer, band, period, n_samples, rate, std, unknown, limits):
    """Frequencies, amplitudes (any common scale) and phases of the optimal multisine
    (:mod:`.input_design`): the information on the drawn robots, the limits on those and
    the linearly checked ones."""
    from .identify import DEFAULT_SEGMENT
    from .structure import identifiability

    structure = identifiability(drawn[0], unknown)
    if not structure.identifiable:
        raise ParameterError(
            f"the motion cannot determine {', '.join(unknown)} together: "
            f"{'; '.join(structure.describe())} (relative changes) leave(s) every motion "
            "unchanged; no excitation helps - fix at least one parameter of each "
            "combination in the prior",
            field="free",
        )
    lo, hi = float(band[0]), float(band[1])
    k = np.arange(math.ceil(lo * period - 1e-9), math.floor(hi * period + 1e-9) + 1)
    freqs = k[k > 0] / period
    L = round(DEFAULT_SEGMENT * rate) + 1
    K = max(1, (n_samples - 1) // (L - 1))
    g = np.array([line_gains(r, observer, freqs) for r in drawn])  # (R, 3, n)
    info = (
        np.array(
            [
                line_information(
                    r, freqs, rate=rate, sensor_std=std, free=unknown, segment_samples=L, segments=K
                )
                for r in drawn
            ]
        )
        * (np.abs(g[:, 0]) ** 2)[:, :, None, None]
    )
    lim = np.asarray(limits, dtype=float)[None, :, None]
    cost = np.abs(g) ** 2 / 2.0 / lim**2
    amps = np.sqrt(optimal_powers(info, cost))
    # peaks over one period (or the run), 16 samples per cycle of the highest line
    span = min(period, (n_samples - 1) / rate)
    times = np.arange(0.0, span, 1.0 / (16.0 * freqs.max()))
    phases, _, _ = low_crest_phases(freqs, amps, (g / lim).reshape(-1, freqs.size), times)
    return freqs, amps, phases


def _safety(prior, drawn, observer, excitation, sampling, duration) -> dict[str, Any]:
    """Run the excited loop on every drawn robot (noise-free sensors): the peaks."""
    from ..analysis.null_controllable import null_controllable_value
    from ..scenarios import EXACT_CAMERA_OUTPUTS
    from ..sim.excitation import ExcitedController
    from ..sim.loop import simulate_loop
    from ..sim.options import Convergence

    batch = simulate_loop(
        list(drawn),
        np.zeros((len(drawn), 6)),
        ExcitedController(observer, excitation, rate=sampling.rate),
        measurement=EXACT_CAMERA_OUTPUTS.measurement(prior),
        duration=duration,
        sampling=sampling,
        convergence=Convergence(tol=0.0),
        record_samples=True,
    )
    s = batch.samples
    x = s.state[:, :, [0, 1, 3, 4, 5]]
    nc = max(
        float(np.nanmax(np.abs(null_controllable_value(r, x[i])))) for i, r in enumerate(drawn)
    )
    return {
        "failed": int(np.sum(batch.outcome != 0)),
        "peak_nc": nc,
        "peak_u": float(np.nanmax(np.abs(s.u))),
        "peak_alpha": float(np.nanmax(np.abs(s.state[:, :, 0]))),
        "peak_beta": float(np.nanmax(np.abs(s.state[:, :, 1]))),
        "peak_phi_dot": float(np.nanmax(np.abs(s.state[:, :, 5]))),
        "state": x,
        "u": s.u,
    }


def _expected_errors(robot, x, u, sampling, std, unknown):
    """Expected relative standard errors of ``unknown`` from the Fisher information
    (:func:`~.output_error.information`) of the noise-free run ``x`` (reduced states),
    ``u`` (voltages) of ``robot`` under white sensor noise ``std``."""
    from .identify import DEFAULT_SEGMENT
    from .output_error import ShootingProblem, information
    from .structure import identifiability

    if not identifiability(robot, unknown).identifiable:
        return None
    L = round(DEFAULT_SEGMENT * sampling.rate) + 1
    K = (x.shape[0] - 1) // (L - 1)
    if K < 1:
        return None
    starts = np.arange(K) * (L - 1)
    idx = starts[:, None] + np.arange(L)
    problem = ShootingProblem(
        y=x[:, [0, 1, 4]][idx],
        U=u[idx[:, :-1]],
        prior=np.array([getattr(robot, f) for f in PARAM_FIELDS]),
        free=tuple(unknown),
        dt=sampling.dt,
        every=sampling.ctrl_every,
        W=np.diag(1.0 / np.maximum(np.asarray(std, float), 1e-12)),
        x0=x[starts],
        state_scale=np.std(x, axis=0) + 1e-9,
        offsets=True,
    )
    F = information(problem, np.zeros(problem.n_outer))
    try:
        rel = np.sqrt(np.diag(np.linalg.inv(F)))
    except np.linalg.LinAlgError:
        return None
    if not np.all(np.isfinite(rel)):
        return None
    return dict(zip(unknown, rel.tolist(), strict=True))
