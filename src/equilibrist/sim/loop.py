"""The real closed loop: sensors, a controller with its own state, a sampled motor.

:func:`simulate_loop` advances a batch of trajectories of the nonlinear model (1.6)
with the drive (4.1), like :func:`equilibrist.sim.simulate`, but the voltage comes from
a user-supplied :class:`~.controllers.Controller` fed by a
:class:`~.measurement.Measurement` at the control rate:

    y_j = measurement(t_j, x(t_j)),     V_j = controller(t_j, y_j),
    u(t) = Q(clip(V_{j - delay}, -u0, u0))   for t in [t_j, t_{j+1})   (4.5),

with zero-order hold, a delay of whole samples (u = 0 until the first delayed command)
and quantization Q.  Only the controller and the measurement run in Python, once per
sample for the whole batch; between samples the compiled stepping core
(:func:`equilibrist.sim.core.advance`) integrates with the voltage held, checks the
outcomes at every step exactly as the engine does, and pauses each trajectory at the
next sample.  The voltage rule Q(clip(.)) is the core's too
(:func:`~.core.limit_voltage`).  The result is the engine's :class:`~.results.Batch`.

With :class:`~.controllers.StateFeedback` and :class:`~.measurement.IdealMeasurement`
the run equals the compiled engine with the same sampling bit for bit (tested).  A
sample costs some tens of microseconds of Python per call, nearly independent of the
batch size up to a few thousand trajectories; for large sweeps of the paper's
memoryless law use :func:`~equilibrist.sim.simulate`.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError, check_seed
from ..fmt import describe
from ..params import PARAM_FIELDS, RobotParams
from .controllers import Controller
from .core import HELD, Carry, advance, limit_voltage, params_matrix
from .engine import validated_x0
from .measurement import IdealMeasurement, Measurement
from .options import Convergence, Limits, Sampling, plan_run
from .results import UNFINISHED, Batch, Samples, run_options
from .stepcheck import check_step

__all__ = ["simulate_loop"]

_U0 = PARAM_FIELDS.index("u0")


def _check_consistent(controller: object, measurement: object, rate: float, delay: int) -> None:
    period = getattr(controller, "period", None)
    if period is not None and abs(period * rate - 1.0) > 1e-9:
        raise ParameterError(
            f"`rate` must equal the controller's rate 1/period = {1 / period:g} Hz: {rate!r}",
            field="rate",
            value=rate,
        )
    c_delay = getattr(controller, "delay", None)
    if c_delay is not None and c_delay != delay:
        raise ParameterError(
            f"`delay` must equal the controller's delay {c_delay!r} (samples): {delay!r}",
            field="delay",
            value=delay,
        )
    c_out = getattr(controller, "outputs", None)
    m_out = getattr(measurement, "outputs", None)
    if c_out is not None and m_out is not None and tuple(c_out) != tuple(m_out):
        raise ParameterError(
            f"`measurement` gives {tuple(m_out)!r} but the controller expects {tuple(c_out)!r}",
            field="measurement",
        )


def _gains_of(controller: object, n: int) -> NDArray[np.float64]:
    k = getattr(controller, "gains", None)
    if k is None:
        return np.full((n, 5), np.nan)
    k = np.asarray(k, dtype=float)
    try:
        return np.array(np.broadcast_to(k, (n, 5)))
    except ValueError:
        return np.full((n, 5), np.nan)


def simulate_loop(
    params: RobotParams | Sequence[RobotParams],
    x0: ArrayLike,
    controller: Controller,
    *,
    measurement: Measurement | None = None,
    duration: float,
    sampling: Sampling,
    limits: Limits | None = None,
    convergence: Convergence | None = None,
    save_every: int | None = None,
    seed: int | None = 0,
    record_samples: bool = False,
) -> Batch:
    """Simulate N trajectories of (1.6) + (4.1) under a sampled, measured controller.

    At every control sample t_j = j / rate the measurement turns the true states into
    ``y`` (n, m), the controller turns ``y`` into voltages V (n,), and the loop applies
    u = clip(V, -u0, u0) (4.5), rounded to the quantization, ``delay`` samples later,
    held constant between samples.  Between samples RK4 with step ``dt`` integrates
    (1.6).  Outcomes and the convergence test are those of
    :func:`~equilibrist.sim.simulate`, checked at every step.

    Parameters
    ----------
    params
        Robot parameters: one robot for the whole batch (the measurement and the
        controller are usually built for it), or one per trajectory (robots that
        differ from the one the controller was designed for, e.g. the plants of a
        Monte Carlo over robots, :mod:`equilibrist.robust`; the measurement must not
        depend on the robot, e.g. :class:`~.measurement.IdealMeasurement`).
    x0
        Initial states ``(alpha, beta, phi, alpha', beta', phi')``, shape (6,) or (N, 6).
    controller
        Any object with ``reset(n, *, rng)`` and ``__call__(t, y) -> (n,)``
        (:class:`~equilibrist.sim.controllers.Controller`); ``reset`` is called once
        before the run.  Optional ``gains``, ``period``, ``delay`` and ``outputs``
        attributes are recorded (gains) or checked against the sampling and the
        measurement's ``outputs``.
    measurement
        Any object with ``reset(n)`` and ``__call__(t, state) -> (n, m)``
        (:class:`~equilibrist.sim.measurement.Measurement`); default
        :class:`~equilibrist.sim.measurement.IdealMeasurement`, the true reduced state.
    duration
        Simulated time, s; a whole number of steps ``dt``.
    sampling
        RK4 step, control rate (required: a controller with internal state is a
        discrete-time system; the engine has a continuous mode for the memoryless law
        (4.5)), delay in whole samples and quantization (:class:`~.options.Sampling`).
    limits, convergence, save_every
        As for :func:`~equilibrist.sim.simulate`.
    seed
        Seed of the generator passed to ``controller.reset`` (the measurement has its
        own seed).
    record_samples
        Also record, at every control sample, the measurement, the command, the
        applied voltage and the true state (:attr:`Batch.samples
        <equilibrist.sim.results.Batch.samples>`, whose
        :meth:`~equilibrist.sim.results.Samples.log` is the recorded-run format of
        :mod:`equilibrist.runlog`).  Recording observes only: the run is the same.

    Returns
    -------
    Batch
        As from :func:`~equilibrist.sim.simulate`; ``gains`` are the controller's
        ``gains`` attribute or NaN, ``options`` also name the controller and the
        measurement.

    Raises
    ------
    ParameterError
        For invalid options, shapes, or a controller returning the wrong shape (never
        for a trajectory that fails).

    Examples
    --------
    >>> from equilibrist.design.paper import paper_slow_gains
    >>> from equilibrist.sim.controllers import StateFeedback
    >>> b = simulate_loop(RobotParams(), [0.002, 0, 0, 0, 0, 0],
    ...                   StateFeedback(paper_slow_gains()), duration=1.0,
    ...                   sampling=Sampling(rate=100.0))
    >>> b.outcome_names
    ['timeout']
    """
    X0 = validated_x0(x0)
    n = X0.shape[0]
    many = isinstance(params, Sequence) and all(isinstance(p, RobotParams) for p in params)
    if not (isinstance(params, RobotParams) or (many and len(params) == n)):
        raise ParameterError(
            f"`params` must be one RobotParams or a sequence of {n} (one per trajectory), "
            f"got {type(params).__name__}",
            field="params",
        )
    for name, obj in (("controller", controller), ("measurement", measurement)):
        if obj is not None and not (callable(obj) and callable(getattr(obj, "reset", None))):
            raise ParameterError(
                f"`{name}` must have reset() and __call__(t, ...) methods, got "
                f"{type(obj).__name__}",
                field=name,
            )
    if not isinstance(sampling, Sampling):
        raise ParameterError(
            f"`sampling` must be a Sampling with a rate, got {type(sampling).__name__}",
            field="sampling",
        )
    measurement = IdealMeasurement() if measurement is None else measurement
    limits = Limits() if limits is None else limits
    convergence = Convergence() if convergence is None else convergence
    plan = plan_run(duration, sampling, save_every=save_every, n_trajectories=n, require_rate=True)
    check_seed(seed, allow_none=True)
    _check_consistent(controller, measurement, sampling.rate, sampling.delay)

    P = params_matrix(params, n)
    if not sampling.adaptive:
        check_step(P[:1], None, dt=sampling.dt, law=False)
    u0 = P[:, _U0]
    measurement.reset(n)
    controller.reset(n, rng=np.random.default_rng(seed))
    carry = Carry.start(X0)
    records = np.full((n, plan.n_save, 12), np.nan) if plan.n_save else None
    queue: deque[NDArray[np.float64]] = deque()
    every, n_steps, dt = plan.ctrl_every, plan.n_steps, sampling.dt
    seen: list[tuple[float, NDArray, NDArray, NDArray, NDArray, NDArray]] = []
    for first in range(0, n_steps + 1, every):
        running = carry.outcome == UNFINISHED
        if not running.any():
            break
        t = first * dt
        y = measurement(t, carry.X)
        v = np.asarray(controller(t, y), dtype=float)
        if v.shape != (n,):
            raise ParameterError(
                f"the controller must return {n} voltages (shape ({n},)), got shape {v.shape}",
                field="controller",
            )
        queue.append(limit_voltage(v, u0, sampling.quantization))
        if len(queue) > sampling.delay:
            carry.u[running] = queue.popleft()[running]
        if record_samples:
            y = np.array(y, dtype=float)
            seen.append((t, running.copy(), y, v.copy(), carry.u.copy(), carry.X.copy()))
        nxt = first + every
        advance(
            carry,
            P,
            mode=HELD,
            sampling=sampling,
            limits=limits,
            convergence=convergence,
            n_end=n_steps,
            pause_at=nxt if nxt <= n_steps else None,
            rows=np.flatnonzero(running),
            save_every=plan.save_every,
            records=records,
        )
    options = run_options(
        duration,
        sampling,
        limits,
        convergence,
        save_every,
        seed=seed,
        controller=describe(controller),
        measurement=describe(measurement),
    )
    return Batch(
        outcome=carry.outcome,
        t_event=carry.t_event,
        final_state=carry.X,
        records=records,
        gains=_gains_of(controller, n),
        params=P,
        duration=float(duration),
        sampling=sampling,
        limits=limits,
        convergence=convergence,
        save_every=save_every,
        options=options,
        samples=_samples(seen, measurement, sampling) if record_samples else None,
        steps=carry.steps,
    )


def _samples(seen: list, measurement: object, sampling: Sampling) -> Samples:
    """Stack the recorded samples; NaN where a trajectory had stopped."""
    running = np.stack([s[1] for s in seen], axis=1)  # (n, S)
    y = np.stack([s[2] for s in seen], axis=1)
    if y.ndim == 2:
        y = y[:, :, None]
    stopped = ~running
    y[stopped] = np.nan
    command, u = (np.stack([s[j] for s in seen], axis=1) for j in (3, 4))
    state = np.stack([s[5] for s in seen], axis=1)
    for a in (command, u, state):
        a[stopped] = np.nan
    outputs = tuple(getattr(measurement, "outputs", ())) or tuple(
        f"y{j}" for j in range(y.shape[2])
    )
    return Samples(
        t=np.array([s[0] for s in seen]),
        outputs=outputs,
        y=y,
        command=command,
        u=u,
        state=state,
        rate=float(sampling.rate),  # type: ignore[arg-type]
        dt=sampling.dt,
        delay=sampling.delay,
    )
