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
2. **Excitation.**  A Schroeder multisine (or a PRBS) added to the law's voltage
   (:class:`~equilibrist.sim.excitation.ExcitedController`), by default in 0.05-1 Hz:
   the tilt responds there (the gravity-inertia corner of the section 7 robot is near
   0.5 Hz), and the Fisher information of simulated runs put the parameters' expected
   errors two to ten times lower than for bands reaching 5-10 Hz at the same safety
   margin (docs/identification.md).
3. **Amplitude.**  As large as keeps every drawn robot well inside what it can recover
   from: along the simulated run (noise-free sensors), the null-controllable value
   lam |w . x| / u0 of each robot (:func:`~equilibrist.analysis.null_controllable.
   null_controllable_value`, < 1 exactly where some |u| <= u0 still recovers) stays
   below ``nc_limit`` and the voltage below ``u_limit`` u0.  The response is nearly
   linear in the amplitude, so one trial run sets it and a second run checks it.
4. **What it will tell.**  The expected relative standard errors of the unknowns from
   the Fisher information of the nominal run under the stated sensor noise.

The result is a :class:`Schedule`: written as JSON by ``equilibrist experiment``,
played on a robot by ``equilibrist simulate --schedule``.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..params import PARAM_FIELDS, RobotParams
from ..tolerance import Tolerances, sample_robots

__all__ = [
    "ACCELERATION_LADDER",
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
#: RMS of the trial excitation that sets the amplitude, V.
_TRIAL_RMS = 1.0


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
        How the excitation was made (``period`` for the multisine, ``hold`` for PRBS).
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
                "samples": self.excitation.tolist(),
            },
            "check": self.check,
        }

    def json_bytes(self) -> bytes:
        return (json.dumps(self.to_json(), indent=1) + "\n").encode("utf-8")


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


def _finite(values: object, n: int | None, name: str, where: str) -> NDArray[np.float64]:
    a = np.asarray(values, dtype=float)
    if a.ndim != 1 or (n is not None and a.size != n) or not np.all(np.isfinite(a)):
        want = f"{n} finite numbers" if n is not None else "a list of finite numbers"
        raise ParameterError(f"{where}: `{name}` must be {want}", field=name)
    return a


def _loop_matrix(robot: RobotParams, observer) -> NDArray[np.float64]:
    """The sampled linear closed loop of ``robot`` under ``observer``'s law, (10, 10).

    State (x_j, x-bar_j): the robot's reduced state and the observer's prior;
    x-hat_j = x-bar_j + M (C x_j - C x-bar_j), u_j = k . x-hat_j, then
    x_{j+1} = A_d x_j + B_d u_j (the robot, ZOH) and x-bar_{j+1} = A_m x-hat_j +
    B_m u_j (the observer's model).
    """
    from scipy.signal import cont2discrete

    from ..model.linear import voltage_state_space

    A, B = voltage_state_space(robot)
    Ad, Bd, _, _, _ = cont2discrete((A, B, np.eye(5), np.zeros((5, 1))), observer.period)
    M, C, k = observer.M, observer.C, observer.gains
    H = np.eye(5) - M @ C
    F = observer.A_d + np.outer(observer.B_d, k)
    Z = np.zeros((10, 10))
    Z[:5, :5] = Ad + np.outer(Bd[:, 0], k @ M @ C)
    Z[:5, 5:] = np.outer(Bd[:, 0], k @ H)
    Z[5:, :5] = F @ M @ C
    Z[5:, 5:] = F @ H
    return Z


def observer_loop_growth(robot: RobotParams, observer) -> float:
    """Growth rate (1/s) of the slowest-decaying mode of the sampled linear closed loop
    of ``robot`` under an :class:`~equilibrist.sim.controllers.ObserverFeedback`
    designed on another robot: ln(spectral radius) / T, < 0 when stable."""
    r = float(np.max(np.abs(np.linalg.eigvals(_loop_matrix(robot, observer)))))
    return math.log(r) / observer.period if r > 0 else -math.inf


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
    kind: str = "multisine",
    band: tuple[float, float] = (0.05, 1.0),
    period: float = 20.0,
    rms: float | None = None,
    sensor_std: ArrayLike = (2.8e-4, 2.1e-3, 1e-3),
    robots: int = 20,
    seed: int = 0,
    nc_limit: float = 0.5,
    u_limit: float = 0.75,
    free: tuple[str, ...] | None = None,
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
        ``"multisine"`` (lines in ``band`` Hz spaced 1/``period``) or ``"prbs"`` (bits of
        1 / (2 band[1]) s).
    rms
        RMS of the excitation, V (None: the largest the safety limits allow).
    sensor_std
        Noise of the measured alpha, beta (rad) and phi' (rad/s): the observer's model
        and the expected errors.
    robots, seed
        Robots drawn from the tolerance for the checks (the prior is always one).
    nc_limit, u_limit
        Largest null-controllable value lam |w . x| / u0 along the run (< 1 is
        recoverable) and largest |u| / u0.
    free
        The unknowns whose expected errors are reported (default: the tolerance's
        names, or :data:`~.identify.DEFAULT_UNKNOWN`).

    Raises
    ------
    ParameterError
        For bad options, a runtime controller, or no safe design (no observer setting
        stabilizes every drawn robot, or no amplitude keeps them inside the limits).
    """
    from ..registry import design_gains, get_controller
    from ..sim.controllers import ObserverFeedback
    from ..sim.excitation import EXCITATIONS, multisine, prbs
    from .identify import DEFAULT_UNKNOWN

    rate = _check_positive("rate", rate)
    duration = _check_positive("duration", duration, upper=3600.0)
    dt = _check_positive("dt", dt, upper=0.1)
    nc_limit = _check_positive("nc_limit", nc_limit, upper=1.0)
    u_limit = _check_positive("u_limit", u_limit, upper=1.0)
    if kind not in EXCITATIONS:
        raise ParameterError(
            f"`kind` must be one of {', '.join(EXCITATIONS)}: {kind!r}", field="kind", value=kind
        )
    if isinstance(robots, bool) or not isinstance(robots, int) or not 0 <= robots <= 1000:
        raise ParameterError(
            f"`robots` must be an integer in [0, 1000]: {robots!r}", field="robots"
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
    from ..sim.options import Sampling, plan_run

    sampling = Sampling(dt=dt, rate=rate)
    plan = plan_run(duration, sampling)
    n_samples = plan.n_steps // plan.ctrl_every + 1
    gains = design_gains(controller, prior, rate=rate)
    drawn = [prior]
    if tolerances and robots > 0:
        drawn += sample_robots(prior, tolerances, robots, seed=seed)
    # 1. the observer: the least robust setting that stabilizes every drawn robot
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
        worst = max(observer_loop_growth(r, candidate) for r in drawn)
        if worst < 0:
            observer, accel = candidate, q
            break
    if observer is None:
        raise ParameterError(
            f"no Kalman observer setting makes `{controller}` stable on all {len(drawn)} robots "
            f"drawn from the prior's tolerance (worst growth rate {worst:.3g} 1/s): choose "
            "another controller or narrow the tolerance",
            field="controller",
            value=controller,
        )
    # 2.-3. the excitation and its amplitude
    if kind == "multisine":
        period = _check_positive("period", period)
        shape = multisine(n_samples, rate=rate, rms=1.0, band=band, period=period)
        hold = None
    else:
        lo, hi = float(band[0]), float(band[1])
        if not 0 <= lo < hi < rate / 2:
            raise ParameterError(
                f"`band` must be 0 <= low < high < rate / 2: {band!r}", field="band"
            )
        hold = max(1, round(rate / (2.0 * hi)))
        shape = prbs(n_samples, rms=1.0, hold=hold, seed=seed)
        period = None

    def trial(amplitude: float) -> dict[str, Any]:
        return _safety(prior, drawn, observer, shape * amplitude, sampling, duration)

    if rms is None:
        probe = trial(_TRIAL_RMS)
        if probe["failed"]:
            raise ParameterError(
                f"`{controller}` loses {probe['failed']} of {len(drawn)} robots drawn from the "
                f"tolerance even under a {_TRIAL_RMS:g} V excitation: narrow the tolerance",
                field="controller",
            )
        scale = min(nc_limit / probe["peak_nc"], u_limit * prior.u0 / probe["peak_u"])
        amplitude = 0.95 * _TRIAL_RMS * scale
    else:
        amplitude = _check_positive("rms", rms, upper=prior.u0)
    result = trial(amplitude)
    for _ in range(6):
        if not (
            result["failed"]
            or result["peak_nc"] > nc_limit
            or result["peak_u"] > u_limit * prior.u0
        ):
            break
        if rms is not None:
            raise ParameterError(
                f"`rms` = {rms!r} V is not safe: peak null-controllable value "
                f"{result['peak_nc']:.3g} (limit {nc_limit:g}), peak |u| {result['peak_u']:.3g} V "
                f"(limit {u_limit * prior.u0:g} V), {result['failed']} robots lost",
                field="rms",
                value=rms,
            )
        amplitude *= 0.8
        result = trial(amplitude)
    else:
        raise ParameterError(
            "no excitation amplitude keeps every drawn robot inside the limits", field="rms"
        )
    unknown = tuple(free) if free is not None else (tolerances.names or DEFAULT_UNKNOWN)
    expected = _expected_errors(
        prior, observer, shape * amplitude, sampling, duration, std, unknown
    )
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
        "peak_phi_dot": result["peak_phi_dot"],
        "lost": result["failed"],
        "expected_relative_std_error": expected,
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
    )


def _safety(prior, drawn, observer, excitation, sampling, duration) -> dict[str, Any]:
    """Run the excited loop on every drawn robot (noise-free sensors): the peaks."""
    from ..analysis.null_controllable import null_controllable_value
    from ..sim.excitation import ExcitedController
    from ..sim.loop import simulate_loop
    from ..sim.measurement import CAMERA_OUTPUTS, IdealMeasurement
    from ..sim.options import Convergence

    batch = simulate_loop(
        list(drawn),
        np.zeros((len(drawn), 6)),
        ExcitedController(observer, excitation, rate=sampling.rate),
        measurement=IdealMeasurement(outputs=CAMERA_OUTPUTS),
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
        "peak_phi_dot": float(np.nanmax(np.abs(s.state[:, :, 5]))),
    }


def _expected_errors(prior, observer, excitation, sampling, duration, std, unknown):
    """Expected relative standard errors of ``unknown`` from the nominal run's Fisher
    information (:func:`~.output_error.information`) under white sensor noise ``std``."""
    from ..sim.excitation import ExcitedController
    from ..sim.loop import simulate_loop
    from ..sim.measurement import CAMERA_OUTPUTS, IdealMeasurement
    from ..sim.options import Convergence
    from .identify import DEFAULT_SEGMENT
    from .output_error import ShootingProblem, information
    from .structure import check_free, identifiability

    check_free(unknown)
    if not identifiability(prior, unknown).identifiable:
        return None
    batch = simulate_loop(
        prior,
        np.zeros(6),
        ExcitedController(observer, excitation, rate=sampling.rate),
        measurement=IdealMeasurement(outputs=CAMERA_OUTPUTS),
        duration=duration,
        sampling=sampling,
        convergence=Convergence(tol=0.0),
        record_samples=True,
    )
    s = batch.samples
    x = s.state[0][:, [0, 1, 3, 4, 5]]
    L = round(DEFAULT_SEGMENT * sampling.rate) + 1
    K = (x.shape[0] - 1) // (L - 1)
    starts = np.arange(K) * (L - 1)
    idx = starts[:, None] + np.arange(L)
    problem = ShootingProblem(
        y=x[:, [0, 1, 4]][idx],
        U=s.u[0][idx[:, :-1]],
        prior=np.array([getattr(prior, f) for f in PARAM_FIELDS]),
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
    return dict(zip(unknown, rel.tolist(), strict=True))
