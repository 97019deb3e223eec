"""The controller registry: one table from a controller's name to its design.

Every command and the Python API look controllers up here, so a name means the same
everywhere (``lqr`` is always the continuous design, ``dlqr`` always the sampled one).
A controller is either *linear* - static gains k of the law (4.3) with the saturation
(4.5), which the batched engine evaluates itself - or a *runtime* controller with its
own state (MPC), which runs in :func:`~equilibrist.sim.simulate_loop`, or an
*engine law* with memory that the engine evaluates itself at the control samples (the
``self-tuning`` law, :mod:`~equilibrist.design.selftuning`; in the Python loop it runs the
same compiled step).  A linear law
seen through sensors that do not give the whole reduced state runs there too, on the
estimate of a steady-state Kalman observer (:func:`make_controller`).

New controllers register with :func:`register_controller`.

Examples
--------
>>> from equilibrist import RobotParams
>>> controller_names()  # doctest: +NORMALIZE_WHITESPACE
('paper-slow', 'paper-fast', 'lqr', 'dlqr', 'saturation-aware', 'robust',
 'robust-integral', 'robust-output', 'mpc', 'self-tuning')
>>> k = design_gains("paper-slow", RobotParams())
>>> round(float(k[0]), 3)
-64.058
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

from .errors import DesignError, ParameterError
from .names import REDUCED_STATE_NAMES
from .params import RobotParams

if TYPE_CHECKING:  # numpy is imported where gains are made: the names need none of it
    import numpy as np
    from numpy.typing import ArrayLike, NDArray

__all__ = [
    "CONTROLLERS",
    "ESTIMATORS",
    "ControllerSpec",
    "controller_names",
    "describe_controllers",
    "design_gains",
    "design_law",
    "engine_law",
    "get_controller",
    "make_controller",
    "register_controller",
]


@dataclass(frozen=True)
class ControllerSpec:
    """One registered controller.

    Attributes
    ----------
    name
        Its name in commands and the API, e.g. ``"paper-slow"``.
    description
        One line for ``--help`` and the docs.
    gains
        ``gains(params, rate) -> k`` (5,) for a linear law (``rate`` is the control
        rate in Hz or None for continuous control); None for a runtime controller.
    runtime
        ``runtime(params, rate=..., delay=..., quantization=..., outputs=...,
        measurement_std=...) -> Controller`` for a controller with its own state; None
        for a linear law.
    needs_rate
        Whether the design needs the control rate (a sampled design).
    law
        ``law(params, rate) -> SelfTuningLaw`` for an engine law with memory
        (:class:`~equilibrist.design.selftuning.SelfTuningLaw`); None otherwise.
    """

    name: str
    description: str
    gains: Callable[[RobotParams, float | None], NDArray[np.float64]] | None = None
    runtime: Callable[..., object] | None = None
    needs_rate: bool = False
    law: Callable[[RobotParams, float | None], Any] | None = None

    @property
    def linear(self) -> bool:
        """Static gains the batched engine can evaluate itself."""
        return self.gains is not None

    @property
    def engine(self) -> bool:
        """The batched engine evaluates it itself: a linear law or an engine law."""
        return self.gains is not None or self.law is not None


def _paper_slow(params: RobotParams, rate: float | None) -> NDArray[np.float64]:
    from .design.paper import paper_slow_gains

    return paper_slow_gains(params)


def _paper_fast(params: RobotParams, rate: float | None) -> NDArray[np.float64]:
    from .design.paper import paper_fast_gains

    return paper_fast_gains(params)


def _lqr(params: RobotParams, rate: float | None) -> NDArray[np.float64]:
    from .design.lqr import lqr

    return lqr(params).gains


def _dlqr(params: RobotParams, rate: float | None) -> NDArray[np.float64]:
    from .design.lqr import dlqr

    if rate is None:
        raise DesignError("`dlqr` is a sampled design: it needs the control rate (Hz)")
    return dlqr(params, rate=rate).gains


def _saturation_aware(params: RobotParams, rate: float | None) -> NDArray[np.float64]:
    from .design.saturation import saturation_aware_gains

    return saturation_aware_gains(params)


def _robust(params: RobotParams, rate: float | None) -> NDArray[np.float64]:
    from .design.robust import robust_gains

    return robust_gains(params, rate)


def _robust_integral(params: RobotParams, **options: object) -> object:
    from .design.integral import flywheel_integral_gain
    from .design.robust import robust_gains
    from .sim.integral import IntegralFeedback

    rate = float(options["rate"])  # type: ignore[arg-type]
    k = robust_gains(params, rate)
    outputs = tuple(options.get("outputs", REDUCED_STATE_NAMES))  # type: ignore[arg-type]
    observer = None
    if outputs != REDUCED_STATE_NAMES:
        # a partial measurement: the robust filter estimates the state (not differences)
        observer = _robust_observer(params, k, options)
    return IntegralFeedback(
        k,
        flywheel_integral_gain(params, k),
        rate=rate,
        u0=params.u0,
        outputs=outputs,
        observer=observer,
    )


def _robust_observer(
    params: RobotParams, k: NDArray, options: dict, *, reference: Any = None
) -> object:
    """The robust-tuned Kalman filter of the law k (``make_controller``'s default)."""
    import numpy as np

    from .design.output_feedback import ROBUST_FILTER
    from .sim.controllers import ObserverFeedback

    return ObserverFeedback(
        params,
        k,
        rate=float(options["rate"]),
        delay=int(options.get("delay", 0)),
        quantization=float(options.get("quantization", 0.0)),
        outputs=tuple(options["outputs"]),
        measurement_std=options.get("measurement_std"),
        process_std=ROBUST_FILTER[0],
        acceleration_std=np.asarray(ROBUST_FILTER[1]),
        reference=reference,
    )


def _self_tuning(params: RobotParams, rate: float | None) -> object:
    from .design.selftuning import cached_law

    return cached_law(params, rate)


def _robust_output(params: RobotParams, **options: object) -> object:
    import numpy as np

    from .design.output_feedback import shipped_design
    from .sim.controllers import ObserverFeedback

    rate, delay = float(options["rate"]), int(options["delay"])  # type: ignore[arg-type]
    d = shipped_design(params, rate, delay)
    outputs = tuple(options.get("outputs") or d.outputs)  # type: ignore[arg-type]
    std = options.get("measurement_std")
    if std is None:
        if outputs != d.outputs:
            raise ParameterError(
                f"`measurement_std` is needed for outputs {outputs!r} (the design was told "
                f"the noise of {d.outputs!r})",
                field="measurement_std",
            )
        std = d.measurement_std
    return ObserverFeedback(
        params,
        np.asarray(d.gains),
        rate=rate,
        delay=delay,
        quantization=float(options.get("quantization", 0.0)),  # type: ignore[arg-type]
        outputs=outputs,
        measurement_std=std,  # type: ignore[arg-type]
        process_std=d.process_std,
        acceleration_std=np.asarray(d.acceleration_std),
    )


def _mpc(params: RobotParams, **options: object) -> object:
    from .sim.mpc import MPCController

    return MPCController(params, **options)  # type: ignore[arg-type]


#: The registered controllers, in the order commands list them.
CONTROLLERS: dict[str, ControllerSpec] = {
    spec.name: spec
    for spec in (
        ControllerSpec(
            "paper-slow",
            "the paper's calm design, poles -1 ... -1.04 (sect. 7)",
            gains=_paper_slow,
        ),
        ControllerSpec(
            "paper-fast",
            "the paper's k4 = 0 design, chi (-15 ... -19) (4.8)",
            gains=_paper_fast,
        ),
        ControllerSpec("lqr", "continuous LQR, Bryson's weights", gains=_lqr),
        ControllerSpec(
            "dlqr", "LQR of the plant sampled at the control rate", gains=_dlqr, needs_rate=True
        ),
        ControllerSpec(
            "saturation-aware",
            "full voltage on the unstable mode, calm elsewhere (docs/controllers.md)",
            gains=_saturation_aware,
        ),
        ControllerSpec(
            "robust",
            "gains chosen on robots sampled within +-0.2 (relative) of 12 parameters "
            "(docs/robustness.md)",
            gains=_robust,
        ),
        ControllerSpec(
            "robust-integral",
            "robust gains + integral action on the flywheel speed (bias compensation)",
            runtime=_robust_integral,
            needs_rate=True,
        ),
        ControllerSpec(
            "robust-output",
            "gains and Kalman filter designed together on robots within +-0.2 (relative) for "
            "the camera (100 Hz, one frame; docs/sensors.md)",
            runtime=_robust_output,
            needs_rate=True,
        ),
        ControllerSpec(
            "mpc",
            "constrained MPC (OSQP), |u| <= u0 as a hard constraint",
            runtime=_mpc,
            needs_rate=True,
        ),
        ControllerSpec(
            "self-tuning",
            "LQR of the plant estimated from the measured motion, re-designed as it learns "
            "(robots within the tolerances; docs/robustness.md)",
            needs_rate=True,
            law=_self_tuning,
        ),
    )
}


def controller_names(*, linear_only: bool = False, engine_only: bool = False) -> tuple[str, ...]:
    """Registered names in table order (only the linear laws with ``linear_only``, only
    those the engine evaluates itself - linear and engine laws - with ``engine_only``)."""
    return tuple(
        n
        for n, s in CONTROLLERS.items()
        if (s.linear or not linear_only) and (s.engine or not engine_only)
    )


def describe_controllers(*, linear_only: bool = False, engine_only: bool = False) -> str:
    """``name: description`` for every registered controller, one per line."""
    return "\n".join(
        f"{n}: {CONTROLLERS[n].description}"
        for n in controller_names(linear_only=linear_only, engine_only=engine_only)
    )


def get_controller(name: str, *, option: str = "controller") -> ControllerSpec:
    """The registered controller ``name``.

    Raises
    ------
    ParameterError
        Naming ``option`` (how the caller spells the argument), the value and the
        registered names.
    """
    spec = CONTROLLERS.get(name) if isinstance(name, str) else None
    if spec is None:
        raise ParameterError(
            f"`{option}` must be one of {', '.join(CONTROLLERS)}: {name!r}",
            field=option,
            value=name,
        )
    return spec


def register_controller(spec: ControllerSpec) -> None:
    """Add a controller to the registry (a new name; the built-in ones cannot be replaced).

    Raises
    ------
    ParameterError
        If the name is taken or the spec has neither ``gains`` nor ``runtime``.
    """
    if spec.name in CONTROLLERS:
        raise ParameterError(
            f"a controller named {spec.name!r} is registered already", field="name", value=spec.name
        )
    if sum(f is not None for f in (spec.gains, spec.runtime, spec.law)) != 1:
        raise ParameterError(
            f"controller {spec.name!r} must have exactly one of `gains`, `runtime` and `law`",
            field="spec",
        )
    CONTROLLERS[spec.name] = spec


def design_gains(
    name: str, params: RobotParams, *, rate: float | None = None, option: str = "controller"
) -> NDArray[np.float64]:
    """Gains k1..k5 of the linear law ``name`` for ``params`` (at ``rate`` Hz if sampled).

    Raises
    ------
    ParameterError
        For an unknown name or a runtime controller (it has no gains).
    DesignError
        If the design fails for this robot (e.g. criterion (4.6) for ``paper-fast``).
    """
    spec = get_controller(name, option=option)
    if spec.gains is None:
        where = (
            "it adapts its gains while it runs"
            if spec.law is not None
            else "it runs in the Python loop"
        )
        raise ParameterError(
            f"`{option}` {name!r} has no static gains ({where}); "
            f"linear laws: {', '.join(controller_names(linear_only=True))}",
            field=option,
            value=name,
        )
    import numpy as np

    return np.asarray(spec.gains(params, rate), dtype=float)


def design_law(
    name: str, params: RobotParams, *, rate: float | None = None, option: str = "controller"
) -> Any:
    """The :class:`~equilibrist.design.selftuning.SelfTuningLaw` of the engine law ``name``.

    Raises
    ------
    ParameterError
        For an unknown name or a controller that is not an engine law.
    DesignError
        If the law cannot be made for this robot or rate.
    """
    spec = get_controller(name, option=option)
    if spec.law is None:
        raise ParameterError(
            f"`{option}` {name!r} is not an engine law with memory", field=option, value=name
        )
    return spec.law(params, rate)


def engine_law(
    name: str, params: RobotParams, *, rate: float | None = None, option: str = "controller"
) -> tuple[NDArray[np.float64], Any]:
    """(gains, law) for :func:`~equilibrist.sim.simulate` (``gains=``, ``law=``): a
    linear law's gains and None, or an engine law's starting gains and the law.

    Raises
    ------
    ParameterError
        For an unknown name or a runtime controller (it runs in the Python loop).
    DesignError
        If the design fails for this robot or rate.

    Examples
    --------
    >>> k, law = engine_law("lqr", RobotParams())
    >>> law is None
    True
    >>> import numpy as np
    >>> k, law = engine_law("self-tuning", RobotParams(), rate=1000.0)
    >>> bool(np.array_equal(k, law.initial_gains))
    True
    """
    import numpy as np

    spec = get_controller(name, option=option)
    if spec.law is not None:
        law = spec.law(params, rate)
        return np.asarray(law.initial_gains, dtype=float), law
    if spec.gains is None:
        raise ParameterError(
            f"`{option}` {name!r} runs in the Python loop, not on the engine; engine laws: "
            f"{', '.join(controller_names(engine_only=True))}",
            field=option,
            value=name,
        )
    return np.asarray(spec.gains(params, rate), dtype=float), None


def make_controller(
    name: str,
    params: RobotParams,
    *,
    rate: float,
    delay: int = 0,
    quantization: float = 0.0,
    outputs: Sequence[str] = REDUCED_STATE_NAMES,
    measurement_std: ArrayLike | None = None,
    estimator: str = "robust",
    gains: ArrayLike | None = None,
    reference: Any = None,
    option: str = "controller",
) -> object:
    """A controller object for :func:`~equilibrist.sim.simulate_loop`.

    A linear law becomes :class:`~equilibrist.sim.controllers.StateFeedback` when
    ``outputs`` is the whole reduced state, otherwise (4.3) on the estimate of
    ``estimator``: ``"robust"`` (the default: the steady-state Kalman filter
    :class:`~equilibrist.sim.controllers.ObserverFeedback` with the model-error tuning
    designed over the tolerance, :data:`~equilibrist.design.output_feedback.
    ROBUST_FILTER` - its voltage disturbance and unmodelled accelerations), ``"observer"``
    (the same filter tuned for the nominal robot only: 0.3 V, no accelerations) or
    ``"fd"`` (:class:`~equilibrist.sim.controllers.FiniteDifferenceFeedback`, backward
    differences; never a default: under noise it multiplies the noise by sqrt(2)/T).
    A runtime controller is built with these options.

    ``gains`` (k1..k5 of (4.3)) replace the design of ``name`` by fixed gains.  A linear
    law tracks ``reference`` (a :class:`~equilibrist.sim.controllers.Reference`, e.g. a
    :class:`~equilibrist.manoeuvre.Manoeuvre`) with its feed-forward taken ahead by the
    loop's delay, ``delay / rate`` s; the other controllers regulate to the upright
    robot and refuse a reference.
    """
    import numpy as np

    from .sim.controllers import FiniteDifferenceFeedback, ObserverFeedback, StateFeedback

    outputs = tuple(outputs)
    sampled = {"rate": rate, "delay": delay, "quantization": quantization}
    measured = {"outputs": outputs, "measurement_std": measurement_std}
    if gains is None:
        spec = get_controller(name, option=option)
        if reference is not None and not spec.linear:
            raise ParameterError(
                f"`{option}` {name!r} cannot track a reference: a reference is tracked by a "
                f"linear law plus its feed-forward; linear laws: "
                f"{', '.join(controller_names(linear_only=True))}",
                field=option,
                value=name,
            )
        if spec.runtime is not None:
            return spec.runtime(params, **sampled, **measured)
        if spec.law is not None:
            from .sim.selftuning import SelfTuningFeedback

            law = spec.law(params, rate)
            if measurement_std is not None and outputs == REDUCED_STATE_NAMES:
                std = np.asarray(measurement_std, dtype=float)
                law = law.with_sensor_noise(std[2:5], angle_std=std[0:2])
            return SelfTuningFeedback(law, delay=delay, quantization=quantization, outputs=outputs)
        k = design_gains(name, params, rate=rate, option=option)
    else:
        k = np.asarray(gains, dtype=float)
    tracking = {"reference": reference, "lead": delay / rate}
    if outputs == REDUCED_STATE_NAMES:
        return StateFeedback(k, **tracking)
    if estimator == "fd":
        return FiniteDifferenceFeedback(k, rate=rate, outputs=outputs, **tracking)
    if estimator not in ESTIMATORS:
        raise ParameterError(
            f"`estimator` must be one of {', '.join(ESTIMATORS)}: {estimator!r}",
            field="estimator",
            value=estimator,
        )
    if estimator == "robust":
        return _robust_observer(params, k, {**sampled, **measured}, reference=reference)
    return ObserverFeedback(params, k, **sampled, **measured, reference=reference)


#: Estimators of :func:`make_controller` for a partial measurement (the first is the default).
ESTIMATORS: tuple[str, ...] = ("robust", "observer", "fd")
