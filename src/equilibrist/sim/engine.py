"""Batched closed-loop engine: nonlinear (1.6), saturated (4.5), sampled with zero-order
hold, delayed, quantized, measured with the error structure of section 6, and checked
for loss of contact.

One call advances N trajectories together, each with its own initial state and, if
wanted, its own robot parameters, gains and measurement errors; the compiled stepping
core (:mod:`equilibrist.sim.core`, numba, parallel over trajectories) evaluates the law
itself, so the whole run is one call into compiled code.  Every trajectory ends with an
:class:`~.results.Outcome` and the time it happened: a robot that falls is a result,
not an error.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..analysis.camera import MeasurementErrors
from ..design.selftuning import SelfTuningLaw
from ..errors import MAX_GAIN, ParameterError, check_magnitude
from ..params import RobotParams
from .core import CONTINUOUS, SAMPLED, Carry, advance, params_matrix
from .options import Convergence, Limits, Sampling, plan_run
from .results import Batch, run_options
from .stepcheck import check_step

__all__ = ["simulate", "validated_x0"]


def validated_x0(x0: ArrayLike) -> NDArray[np.float64]:
    """Initial states as a C-contiguous (N, 6) float array; ParameterError otherwise."""
    X0 = np.atleast_2d(np.asarray(x0, dtype=float))
    if X0.ndim != 2 or X0.shape[1] != 6:
        raise ParameterError(f"`x0` must have shape (6,) or (N, 6), got {np.shape(x0)}", field="x0")
    if not np.all(np.isfinite(X0)):
        raise ParameterError("`x0` must be finite", field="x0")
    return np.ascontiguousarray(X0)


#: Bytes the engine holds per trajectory besides its records: the parameter row (15
#: doubles), gains, errors (bias, scale), the carry (state, outcome, event time, step
#: counts, timers) and the batch's copies, rounded up.
ROW_BYTES = 640


def _check_memory(n: int, sampling) -> None:
    """Refuse a batch whose rows alone would not fit in memory, before any is made."""
    from ..budget import check_memory

    per = ROW_BYTES + 8 * (sampling.delay + 1)
    check_memory(
        n * per,
        what=f"`x0` holds {n:,} initial states ({per} bytes each in the engine)",
        field="x0",
        value=n,
    )


def _per_row(name: str, values: ArrayLike, n: int, what: str) -> NDArray[np.float64]:
    """``values`` of shape (5,) or (n, 5), finite, as an (n, 5) C array."""
    arr = np.asarray(values, dtype=float)
    if arr.shape == (5,):
        arr = np.tile(arr, (n, 1))
    if arr.shape != (n, 5) or not np.all(np.isfinite(arr)):
        raise ParameterError(
            f"`{name}` must be 5 finite numbers {what} or an array of shape ({n}, 5), got "
            f"shape {np.shape(values)}",
            field=name,
        )
    return np.ascontiguousarray(arr)


def _error_rows(
    errors: MeasurementErrors | Sequence[MeasurementErrors] | None, n: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bias and 1 + proportional error per trajectory, each (n, 5)."""
    if errors is None:
        return np.zeros((n, 5)), np.ones((n, 5))
    if isinstance(errors, MeasurementErrors):
        return np.tile(errors.bias, (n, 1)), np.tile(1.0 + errors.proportional, (n, 1))
    rows = list(errors)
    if len(rows) != n or not all(isinstance(e, MeasurementErrors) for e in rows):
        raise ParameterError(
            f"`errors` must be one MeasurementErrors or a sequence of {n} (one per "
            f"trajectory), got {type(errors).__name__} of length {len(rows)}",
            field="errors",
        )
    bias = np.array([e.bias for e in rows])
    return bias, 1.0 + np.array([e.proportional for e in rows])


def _errors_json(errors: object) -> object:
    if errors is None or isinstance(errors, MeasurementErrors):
        return None if errors is None else asdict(errors)
    return "one MeasurementErrors per trajectory"


#: The default option groups, made once (frozen; validating one costs ~5 us a call).
_DEFAULT_SAMPLING = Sampling()
_DEFAULT_LIMITS = Limits()
_DEFAULT_CONVERGENCE = Convergence()


def simulate(
    params: RobotParams | Sequence[RobotParams] | ArrayLike,
    x0: ArrayLike,
    *,
    gains: ArrayLike,
    duration: float,
    sampling: Sampling | None = None,
    limits: Limits | None = None,
    convergence: Convergence | None = None,
    errors: MeasurementErrors | Sequence[MeasurementErrors] | None = None,
    save_every: int | None = None,
    law: SelfTuningLaw | None = None,
) -> Batch:
    """Simulate N closed-loop trajectories of (1.6) + (4.1) under the law (4.5).

    The voltage is u = clip(k . x_m, -u0, u0) (4.5), rounded to multiples of the
    quantization (and kept within +-u0), where x_m is the *measured* reduced state
    (alpha, beta, alpha', beta', phi') with the linear error structure of section 6,
    x_m = bias + (1 + proportional) x componentwise.

    Parameters
    ----------
    params
        One :class:`RobotParams`, a sequence of N, or an ``(N, 15)`` array with columns
        :data:`equilibrist.params.PARAM_FIELDS` (see :func:`~.core.params_matrix`).
    x0
        Initial states ``(alpha, beta, phi, alpha', beta', phi')``, shape (6,) or (N, 6).
    gains
        Voltage gains k1..k5 of (4.3), shape (5,) or (N, 5).
    duration
        Simulated time, s; a whole number of steps ``sampling.dt``.
    sampling
        RK4 step, control rate (None: continuous control, u re-evaluated at every RK4
        stage), delay in samples and quantization (:class:`~.options.Sampling`;
        default 1 ms, continuous).
    limits
        When the model stops holding: board, friction, fall angle, divergence
        (:class:`~.options.Limits`).
    convergence
        The convergence ball and hold time (:class:`~.options.Convergence`).
    errors
        Constant and proportional measurement errors of section 6
        (:class:`~equilibrist.analysis.camera.MeasurementErrors`), one for all or one
        per trajectory (default none).
    save_every
        Record every ``save_every``-th step (None: record nothing).  Memory is
        N x (steps/save_every + 1) x 12 doubles.
    law
        The self-tuning law (:class:`~equilibrist.design.selftuning.SelfTuningLaw`, registered
        as ``self-tuning``) instead of (4.3) with fixed gains: ``gains`` are then its
        starting gains, the errors act on the measured state, and it needs the
        control rate it was made for and RK4 steps (None: the law (4.3)).

    Returns
    -------
    Batch
        Outcomes, event times, final states and (optionally) records.

    Raises
    ------
    ParameterError
        For invalid options or array shapes (never for a trajectory that fails), and for
        an RK4 step at which the linearized closed loop is unstable
        (:func:`~.stepcheck.check_step`).

    Warns
    -----
    CoarseStepWarning
        If the RK4 step integrates a pole of the linearized loop more than 1 % off.

    Examples
    --------
    >>> from equilibrist.design.paper import paper_slow_gains
    >>> b = simulate(RobotParams(), [0.002, 0, 0, 0, 0, 0], gains=paper_slow_gains(),
    ...              duration=30.0)
    >>> b.outcome_names
    ['converged']
    """
    X0 = validated_x0(x0)
    n = X0.shape[0]
    sampling = _DEFAULT_SAMPLING if sampling is None else sampling
    _check_memory(n, sampling)
    P = params_matrix(params, n)
    K = _per_row("gains", gains, n, "k1..k5 of (4.3)")
    check_magnitude("gains", K, MAX_GAIN, "gains (V per SI unit)")
    limits = _DEFAULT_LIMITS if limits is None else limits
    convergence = _DEFAULT_CONVERGENCE if convergence is None else convergence
    plan = plan_run(duration, sampling, save_every=save_every, n_trajectories=n)
    bias, scale = _error_rows(errors, n)
    lp = ls = None
    if law is not None:
        from .selftuning import check_law, law_state, law_vector

        lp = law_vector(law, sampling.delay)
        check_law(law, sampling.rate, sampling.method)
        ls = law_state(n, sampling.delay)
    if not sampling.adaptive:
        check_step(P, K * scale, dt=sampling.dt, law=sampling.rate is None)

    carry = Carry.start(X0)
    records = np.empty((n, plan.n_save, 12)) if plan.n_save else None
    advance(
        carry,
        P,
        mode=CONTINUOUS if sampling.rate is None else SAMPLED,
        sampling=sampling,
        limits=limits,
        convergence=convergence,
        n_end=plan.n_steps,
        gains=K,
        bias=bias,
        scale=scale,
        save_every=plan.save_every,
        records=records,
        ubuf=np.zeros((n, sampling.delay + 1)),
        law=lp,
        law_state=ls,
    )
    options = run_options(
        duration, sampling, limits, convergence, save_every, errors=_errors_json(errors)
    )
    if law is not None:
        options["law"] = law.to_json()
    return Batch(
        outcome=carry.outcome,
        t_event=carry.t_event,
        final_state=carry.X,
        records=records,
        gains=K,
        params=P,
        duration=float(duration),
        sampling=sampling,
        limits=limits,
        convergence=convergence,
        save_every=save_every,
        options=options,
        steps=carry.steps,
    )
