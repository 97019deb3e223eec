"""The real closed loop: sensors, a controller with its own state, a sampled motor.

:func:`simulate_loop` advances a batch of trajectories of the nonlinear model (1.6)
with the drive (4.1) by fixed-step RK4, like :func:`equilibrist.sim.simulate`, but the
voltage comes from a user-supplied :class:`~.controllers.Controller` fed by a
:class:`~.measurement.Measurement` at the control rate:

    y_j = measurement(t_j, x(t_j)),     V_j = controller(t_j, y_j),
    u(t) = Q(clip(V_{j - delay}, -u0, u0))   for t in [t_j, t_{j+1})   (4.5),

with zero-order hold, a delay of whole samples (u = 0 until the first delayed command)
and quantization Q.  The time loop runs in Python over the whole batch at once; each
step evaluates the same compiled right-hand side and contact forces as the engine
(``backend="compiled"``) or the numpy model :func:`equilibrist.model.dynamics.rhs` and
:func:`equilibrist.sim.contact.contact_forces` (``backend="numpy"``).  Outcomes are
detected at every step exactly as in the engine, and the result is the engine's
:class:`~.engine.Batch`, so :mod:`~equilibrist.sim.io` and :mod:`~equilibrist.sim.plot`
work on it.

With :class:`~.controllers.StateFeedback` and :class:`~.measurement.IdealMeasurement`
the run equals the compiled engine with the same ``rate``, ``delay`` and
``quantization`` (tested to 1e-10).  A step costs about 0.1 ms of Python and numpy
overhead, nearly independent of the batch size up to a few thousand trajectories
(20 s at ``dt`` = 1 ms: about 2 s); for large sweeps of the paper's memoryless law
use :func:`~equilibrist.sim.simulate`.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, Literal

import numba
import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError, check_seed
from ..model.dynamics import rhs as model_rhs
from ..params import RobotParams
from .contact import board_clearance, contact_forces
from .controllers import Controller, limit_voltage
from .engine import (
    DEFAULT_BOARD_HALF_LENGTH,
    DEFAULT_MU,
    RECORD_COLUMNS,
    Batch,
    Outcome,
    compiled_contact_forces,
    compiled_rhs,
    params_matrix,
    validated_run_options,
    validated_x0,
)
from .measurement import IdealMeasurement, Measurement

__all__ = ["BACKENDS", "simulate_loop"]

#: Trajectories per numba thread in the compiled right-hand side.  The loop calls the
#: kernel five times per step; for small batches the cost of waking the thread pool
#: dominates (ten times slower on a loaded machine), so small batches run on one thread.
_ROWS_PER_THREAD = 256

#: Columns of the full state tested against the convergence ball (all but phi).
_BALL = [0, 1, 3, 4, 5]

#: Right-hand side implementations: the engine's compiled kernel or the numpy model.
BACKENDS: tuple[str, ...] = ("compiled", "numpy")


class _Physics:
    """x' and contact forces for the batch under the voltage ``u``, one backend.

    ``compiled``: the engine's kernel through :func:`~.engine.compiled_rhs` and
    :func:`~.engine.compiled_contact_forces`; ``numpy``: the model functions.
    """

    def __init__(self, params: RobotParams, n: int, backend: str) -> None:
        self.params = params
        self.compiled = backend == "compiled"
        self.P = params_matrix(params, n)

    def rhs(self, X: NDArray, u: NDArray) -> NDArray:
        if self.compiled:
            return compiled_rhs(self.P, X, u)
        return model_rhs(self.params, X, u)

    def forces(self, X: NDArray, u: NDArray) -> NDArray:
        if self.compiled:
            return compiled_contact_forces(self.P, X, u)
        return np.stack(contact_forces(self.params, X, u), axis=-1)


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
    params: RobotParams,
    x0: ArrayLike,
    controller: Controller,
    *,
    measurement: Measurement | None = None,
    duration: float,
    dt: float = 1e-3,
    rate: float,
    delay: int = 0,
    quantization: float = 0.0,
    board_half_length: float = DEFAULT_BOARD_HALF_LENGTH,
    mu_board: float = DEFAULT_MU,
    mu_floor: float = DEFAULT_MU,
    converge_tol: float = 1e-3,
    converge_tol_phi_dot: float = 1e-2,
    hold_time: float = 0.5,
    fall_angle: float = math.pi / 2,
    diverge_limit: float = 1e6,
    save_every: int | None = None,
    seed: int | None = 0,
    backend: Literal["compiled", "numpy"] = "compiled",
) -> Batch:
    """Simulate N trajectories of (1.6) + (4.1) under a sampled, measured controller.

    At every control sample t_j = j / rate the measurement turns the true states into
    ``y`` (n, m), the controller turns ``y`` into voltages V (n,), and the loop applies
    u = clip(V, -u0, u0) (4.5), rounded to ``quantization``, ``delay`` samples later,
    held constant between samples.  Between samples RK4 with step ``dt`` integrates
    (1.6).  Outcomes and the convergence test are those of
    :func:`~equilibrist.sim.simulate`, checked at every step.

    Parameters
    ----------
    params
        Robot parameters (one robot for the whole batch: the measurement and the
        controller are built for it).
    x0
        Initial states ``(alpha, beta, phi, alpha', beta', phi')``, shape (6,) or (N, 6).
    controller
        Any object with ``reset(n, *, rng)`` and ``__call__(t, y) -> (n,)``
        (:class:`~equilibrist.sim.controllers.Controller`); ``reset`` is called once
        before the run.  Optional ``gains``, ``period``, ``delay`` and ``outputs``
        attributes are recorded (gains) or checked against ``rate``, ``delay`` and the
        measurement's ``outputs``.
    measurement
        Any object with ``reset(n)`` and ``__call__(t, state) -> (n, m)``
        (:class:`~equilibrist.sim.measurement.Measurement`); default
        :class:`~equilibrist.sim.measurement.IdealMeasurement`, the true reduced state.
    duration
        Simulated time, s; a whole number of steps ``dt``.
    dt
        RK4 step, s.
    rate
        Control rate, Hz; ``1/(rate dt)`` must be a whole number >= 1.  A controller
        with internal state is a discrete-time system, so there is no continuous mode
        here (the engine has one for the memoryless law (4.5)).
    delay
        Whole control samples between a measurement and its voltage.
    quantization
        Voltage resolution, V (0: none).
    board_half_length, mu_board, mu_floor, converge_tol, converge_tol_phi_dot, \
hold_time, fall_angle, diverge_limit, save_every
        As for :func:`~equilibrist.sim.simulate`.
    seed
        Seed of the generator passed to ``controller.reset`` (the measurement has its
        own seed).
    backend
        ``"compiled"`` (default): the engine's numba right-hand side and contact forces;
        ``"numpy"``: :func:`equilibrist.model.dynamics.rhs` and
        :func:`equilibrist.sim.contact.contact_forces` (slower, same physics).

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
    ...                   StateFeedback(paper_slow_gains()), duration=1.0, rate=100.0)
    >>> b.outcome_names
    ['timeout']
    """
    if not isinstance(params, RobotParams):
        raise ParameterError(
            f"`params` must be one RobotParams, got {type(params).__name__}", field="params"
        )
    X0 = validated_x0(x0)
    n = X0.shape[0]
    if backend not in BACKENDS:
        raise ParameterError(
            f"`backend` must be one of {', '.join(BACKENDS)}: {backend!r}",
            field="backend",
            value=backend,
        )
    for name, obj in (("controller", controller), ("measurement", measurement)):
        if obj is not None and not (callable(obj) and callable(getattr(obj, "reset", None))):
            raise ParameterError(
                f"`{name}` must have reset() and __call__(t, ...) methods, got "
                f"{type(obj).__name__}",
                field=name,
            )
    measurement = IdealMeasurement() if measurement is None else measurement

    timing = validated_run_options(
        dt=dt,
        duration=duration,
        rate=rate,
        delay=delay,
        quantization=quantization,
        board_half_length=board_half_length,
        mu_board=mu_board,
        mu_floor=mu_floor,
        converge_tol=converge_tol,
        converge_tol_phi_dot=converge_tol_phi_dot,
        hold_time=hold_time,
        fall_angle=fall_angle,
        diverge_limit=diverge_limit,
        save_every=save_every,
        require_rate=True,
        n_trajectories=n,
    )
    n_steps, ctrl_every = timing.n_steps, timing.ctrl_every
    save_every_i, n_save = timing.save_every, timing.n_save
    check_seed(seed, allow_none=True)
    delay = int(delay)
    _check_consistent(controller, measurement, rate, delay)

    physics = _Physics(params, n, backend)
    measurement.reset(n)
    controller.reset(n, rng=np.random.default_rng(seed))
    threads = numba.get_num_threads()  # thread-local setting, restored below
    try:
        numba.set_num_threads(max(1, min(threads, n // _ROWS_PER_THREAD)))
        return _run(
            physics,
            X0,
            controller,
            measurement,
            n_steps=n_steps,
            dt=dt,
            ctrl_every=ctrl_every,
            delay=delay,
            quantization=quantization,
            board_half_length=board_half_length,
            mu_board=mu_board,
            mu_floor=mu_floor,
            converge_tol=converge_tol,
            converge_tol_phi_dot=converge_tol_phi_dot,
            hold=round(hold_time / dt),
            fall_angle=fall_angle,
            diverge_limit=diverge_limit,
            save_every=save_every_i,
            n_save=n_save,
            options={
                "duration": duration,
                "dt": dt,
                "rate": rate,
                "delay": delay,
                "quantization": quantization,
                "board_half_length": board_half_length,
                "mu_board": mu_board,
                "mu_floor": mu_floor,
                "converge_tol": converge_tol,
                "converge_tol_phi_dot": converge_tol_phi_dot,
                "hold_time": hold_time,
                "fall_angle": fall_angle,
                "diverge_limit": diverge_limit,
                "save_every": save_every,
                "seed": seed,
                "backend": backend,
                "controller": repr(controller),
                "measurement": repr(measurement),
            },
        )
    finally:
        numba.set_num_threads(threads)


def _run(
    physics: _Physics,
    X0: NDArray[np.float64],
    controller: Controller,
    measurement: Measurement,
    *,
    n_steps: int,
    dt: float,
    ctrl_every: int,
    delay: int,
    quantization: float,
    board_half_length: float,
    mu_board: float,
    mu_floor: float,
    converge_tol: float,
    converge_tol_phi_dot: float,
    hold: int,
    fall_angle: float,
    diverge_limit: float,
    save_every: int,
    n_save: int,
    options: dict[str, Any],
) -> Batch:
    """The time loop of :func:`simulate_loop` (options already validated)."""
    p = physics.params
    n = X0.shape[0]
    check_floor = math.isfinite(board_half_length)
    h2, h6 = 0.5 * dt, dt / 6.0

    X = np.ascontiguousarray(X0.copy())
    u = np.zeros(n)
    queue: deque[NDArray[np.float64]] = deque()
    active = np.ones(n, dtype=bool)
    code = np.full(n, int(Outcome.TIMEOUT), dtype=np.int8)
    t_hit = np.full(n, n_steps * dt)
    inside = np.zeros(n, dtype=np.int64)
    t_enter = np.zeros(n)
    rec = np.full((n, n_save, len(RECORD_COLUMNS)), np.nan) if n_save else None
    severity = [
        int(o)
        for o in (
            Outcome.DIVERGED,
            Outcome.FALLEN,
            Outcome.FLOOR,
            Outcome.ROLLED_OFF,
            Outcome.LIFT,
            Outcome.SLIP,
        )
    ]
    no_event = np.zeros(n, dtype=bool)
    ball_tol = np.array([converge_tol] * 4 + [converge_tol_phi_dot])

    with np.errstate(all="ignore"):  # stopped (possibly non-finite) rows ride along
        for step in range(n_steps + 1):
            t = step * dt
            if step % ctrl_every == 0:
                y = measurement(t, X)
                v = np.asarray(controller(t, y), dtype=float)
                if v.shape != (n,):
                    raise ParameterError(
                        f"the controller must return {n} voltages (shape ({n},)), got "
                        f"shape {v.shape}",
                        field="controller",
                    )
                queue.append(limit_voltage(v, p.u0, quantization))
                if len(queue) > delay:
                    u = np.where(active, queue.popleft(), u)
            k1 = physics.rhs(X, u)
            F = physics.forces(X, u)
            if n_save and step % save_every == 0:
                j = step // save_every
                rows = np.column_stack([np.full(n, t), X, u, F])
                rec[active, j, :] = rows[active]

            # events, most severe first; a trajectory stops at its first event
            al, be = X[:, 0], X[:, 1]
            ax = np.abs(X)
            s = X.sum(axis=1) + k1[:, 3:].sum(axis=1)
            nb, tb, nf, tf = F[:, 0], F[:, 1], F[:, 2], F[:, 3]
            events = [
                ~np.isfinite(s) | (ax[:, 3:].max(axis=1) > diverge_limit),
                ax[:, 0] >= fall_angle,
                (
                    board_clearance(p, al, be, board_half_length=board_half_length) <= 0.0
                    if check_floor
                    else no_event
                ),
                p.R * ax[:, 1] >= board_half_length if check_floor else no_event,
                (nb <= 0.0) | (nf <= 0.0),
                (np.abs(tb) > mu_board * nb) | (np.abs(tf) > mu_floor * nf),
            ]
            hit = active & np.logical_or.reduce(events)
            quiet = active & ~hit
            ball = quiet & (ax[:, _BALL] <= ball_tol).all(axis=1)
            t_enter[ball & (inside == 0)] = t
            inside = np.where(ball, inside + 1, np.where(quiet, 0, inside))
            converged = ball & (inside > hold)
            stop = hit | converged
            if stop.any():
                new = np.select(events, severity, default=int(Outcome.TIMEOUT))
                code[hit] = new[hit]
                code[converged] = int(Outcome.CONVERGED)
                t_hit[hit] = t
                t_hit[converged] = t_enter[converged]
            active &= ~stop
            if step == n_steps or not active.any():
                break

            # RK4 with the voltage held over the step (zero-order hold)
            k2 = physics.rhs(X + h2 * k1, u)
            k3 = physics.rhs(X + h2 * k2, u)
            k4 = physics.rhs(X + dt * k3, u)
            X_new = X + h6 * (k1 + 2.0 * k2 + 2.0 * k3 + k4)
            X = np.ascontiguousarray(np.where(active[:, None], X_new, X))

    return Batch(
        outcome=code,
        t_event=t_hit,
        final_state=X,
        records=rec,
        gains=_gains_of(controller, n),
        params=physics.P,
        options=options,
    )
