"""The stepping core's Python face: one call advances trajectories of the closed loop.

:func:`advance` prepares the arrays of :func:`equilibrist.sim.kernel.run` and calls it;
the engine, the Gymnasium stepper and the Python loop all go through it, so the RK4
step, the outcome checks and the voltage rule (4.5) exist once, in compiled code.
:func:`limit_voltage` is that voltage rule for arrays; :func:`compiled_rhs`,
:func:`compiled_contact_forces` and :func:`compiled_events` expose the compiled physics
and checks so that tests can hold them against the numpy model.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..params import PARAM_FIELDS, RobotParams
from .kernel import dispatch
from .kernel import layout as ly
from .kernel import physics as kp
from .options import Convergence, Limits, Sampling
from .results import UNFINISHED

__all__ = [
    "Carry",
    "advance",
    "compiled_contact_forces",
    "compiled_events",
    "compiled_ready",
    "compiled_rhs",
    "limit_voltage",
    "params_matrix",
]

#: How the voltage is made in :func:`advance`.
CONTINUOUS, SAMPLED, HELD = ly.MODE_CONTINUOUS, ly.MODE_SAMPLED, ly.MODE_HELD


def compiled_ready(n_trajectories: int = 1, method: str = "rk4") -> bool:
    """Whether the core that advances ``n_trajectories`` by ``method`` steps (``"rk4"``
    or ``"tsit5"``) is compiled already (in this process or fresh in numba's disk cache).

    False before the first run after an install (or an edit of the kernel): the first
    call then compiles for some 20 s, and a command says so instead of sitting silent.
    """
    return dispatch.compiled_ready(n_trajectories, method)


def params_matrix(
    params: RobotParams | Sequence[RobotParams] | ArrayLike, n: int
) -> NDArray[np.float64]:
    """Per-trajectory parameter matrix, shape ``(n, 15)``, columns :data:`PARAM_FIELDS`.

    A single :class:`RobotParams` is repeated; a sequence gives one row each.  A raw
    array is taken as is (rows are *not* validated: use ``RobotParams`` for that).
    """
    if isinstance(params, RobotParams):
        row = np.array([getattr(params, f) for f in PARAM_FIELDS])
        return np.tile(row, (n, 1))
    if isinstance(params, Sequence) and params and isinstance(params[0], RobotParams):
        P = np.array([[getattr(p, f) for f in PARAM_FIELDS] for p in params])
    else:
        P = np.array(params, dtype=float)
        if P.ndim == 1:
            P = np.tile(P, (n, 1))
    if P.shape != (n, len(PARAM_FIELDS)):
        raise ParameterError(
            f"`params` must be one RobotParams, a sequence of {n} or an array of shape "
            f"({n}, {len(PARAM_FIELDS)}) with columns {', '.join(PARAM_FIELDS)}; got {P.shape}",
            field="params",
        )
    return np.ascontiguousarray(P)


def limit_voltage(
    u: ArrayLike, u0: float | ArrayLike, quantization: float = 0.0
) -> NDArray[np.float64]:
    """The drive's voltage rule: saturation (4.5) to [-u0, u0], then rounding.

    Rounding is to the nearest multiple of ``quantization`` volts (ties up), moved one
    step inwards if it left [-u0, u0].  This is the compiled rule every simulation path
    applies (:func:`equilibrist.sim.kernel.physics.limit`).

    Examples
    --------
    >>> limit_voltage([-20.0, 0.024, 0.026, 20.0], 12.0, 0.05).tolist()
    [-12.0, 0.0, 0.05, 12.0]
    """
    v = np.asarray(u, dtype=float)
    flat = np.ascontiguousarray(v.reshape(-1))
    limits = np.ascontiguousarray(np.broadcast_to(np.asarray(u0, dtype=float), v.shape).reshape(-1))
    out = np.empty_like(flat)
    kp.limit_array(flat, limits, float(quantization), out)
    return out.reshape(v.shape)


@dataclass
class Carry:
    """The state a trajectory carries from one :func:`advance` call to the next.

    Attributes
    ----------
    X
        States ``(alpha, beta, phi, alpha', beta', phi')``, shape (N, 6).
    u
        Held voltage, V, (N,).
    step
        RK4 steps taken since the start of the run, (N,).
    inside, t_enter
        Steps spent in the convergence ball in a row and the time of entry, (N,).
    outcome, t_event, forces
        Written when a trajectory ends: its :class:`~.results.Outcome` code
        (:data:`~.results.UNFINISHED` while running), the time and the contact forces at
        its last check.
    h, log_err, steps
        Error-controlled steps only (``method="tsit5"``): the next step's proposal (0:
        not chosen yet), the log of the last accepted step's scaled error (the step
        controller's memory) and the accepted and rejected steps so far, (N, 2).
    """

    X: NDArray[np.float64]
    u: NDArray[np.float64]
    step: NDArray[np.int64]
    inside: NDArray[np.float64]
    t_enter: NDArray[np.float64]
    outcome: NDArray[np.int8]
    t_event: NDArray[np.float64]
    forces: NDArray[np.float64]
    h: NDArray[np.float64] | None = None
    log_err: NDArray[np.float64] | None = None
    steps: NDArray[np.int64] | None = None

    @classmethod
    def start(cls, X0: NDArray[np.float64], u: ArrayLike | None = None) -> Carry:
        n = X0.shape[0]
        return cls(
            X=np.array(X0, dtype=float, order="C"),
            u=np.zeros(n) if u is None else np.array(np.broadcast_to(u, (n,)), dtype=float),
            step=np.zeros(n, dtype=np.int64),
            inside=np.zeros(n),
            t_enter=np.zeros(n),
            outcome=np.full(n, UNFINISHED, dtype=np.int8),
            t_event=np.zeros(n),
            forces=np.zeros((n, 4)),
        )

    def adaptive_state(self) -> tuple[NDArray, NDArray, NDArray]:
        """``h``, ``log_err``, ``steps``, made on first use (error-controlled steps)."""
        if self.h is None or self.log_err is None or self.steps is None:
            n = self.X.shape[0]
            self.h = np.zeros(n)
            self.log_err = np.zeros(n)
            self.steps = np.zeros((n, 2), dtype=np.int64)
        return self.h, self.log_err, self.steps


#: What a trajectory costs a call besides its steps, in RK4 steps of one lane: loading
#: it into a lane, the final check with its contact forces, storing it (measured:
#: 0.2-0.3 us a trajectory against 20-25 ns a step on one core; ``bench_engine.py``
#: section (e)).  Counted in the work that decides between one thread and all.
TRAJECTORY_WORK = 10


def advance(
    carry: Carry,
    P: NDArray[np.float64],
    *,
    mode: int,
    sampling: Sampling,
    limits: Limits,
    convergence: Convergence | None,
    n_end: int,
    pause_at: int | None = None,
    rows: NDArray[np.int64] | None = None,
    gains: NDArray[np.float64] | None = None,
    bias: NDArray[np.float64] | None = None,
    scale: NDArray[np.float64] | None = None,
    save_every: int = 0,
    records: NDArray[np.float64] | None = None,
    ubuf: NDArray[np.float64] | None = None,
    law: NDArray[np.float64] | None = None,
    law_state: NDArray[np.float64] | None = None,
) -> None:
    """Advance the trajectories ``rows`` of ``carry`` in place (options already valid).

    Parameters
    ----------
    carry
        The trajectories' carried state (:class:`Carry`), updated in place.
    P
        Parameter matrix (N, 15).
    mode
        :data:`CONTINUOUS` or :data:`SAMPLED` (the law (4.5) with ``gains``, ``bias``,
        ``scale``, evaluated by the kernel) or :data:`HELD` (``carry.u`` held).
    n_end
        Step of the final check: a trajectory still running there ends as a timeout.
    pause_at
        Step at which running trajectories pause, unchecked (None: none before the end).
    convergence
        None: never converge (the Gymnasium stepper).
    rows
        Trajectories to advance (default all).
    save_every, records
        Record every ``save_every``-th step (global step count) into ``records``
        (N, n_save, 12).
    ubuf
        Delay buffer (N, delay + 1) of the sampled law.
    law, law_state
        The self-tuning law's vector and its state (N, ``N_AS``) (:mod:`.selftuning`;
        :data:`SAMPLED` mode and RK4 steps only), ``gains`` its starting gains; None:
        the law (4.3).
    """
    n = carry.X.shape[0]
    idx = np.arange(n, dtype=np.int64) if rows is None else np.ascontiguousarray(rows, np.int64)
    if idx.size == 0:
        return
    conv = convergence
    fopt = np.empty(ly.N_FOPT)
    fopt[ly.F_DT] = sampling.dt
    fopt[ly.F_CONV_TOL] = -1.0 if conv is None else conv.tol
    fopt[ly.F_CONV_TOL_PHI_DOT] = -1.0 if conv is None else conv.tol_phi_dot
    fopt[ly.F_FALL_ANGLE] = limits.fall_angle
    fopt[ly.F_HALF_LENGTH] = limits.board_half_length
    fopt[ly.F_MU_BOARD] = limits.mu_board
    fopt[ly.F_MU_FLOOR] = limits.mu_floor
    fopt[ly.F_DIVERGE] = limits.diverge_limit
    fopt[ly.F_QUANT] = sampling.quantization
    fopt[ly.F_HOLD] = np.inf if conv is None else float(round(conv.hold_time / sampling.dt))
    fopt[ly.F_RTOL] = sampling.rtol if sampling.adaptive else 0.0
    fopt[ly.F_ATOL] = sampling.atol if sampling.adaptive else 0.0
    fopt[ly.F_HOLD_TIME] = np.inf if conv is None else conv.hold_time
    iopt = np.empty(ly.N_IOPT, dtype=np.int64)
    iopt[ly.I_MODE] = mode
    iopt[ly.I_N_END] = n_end
    iopt[ly.I_PAUSE_AT] = n_end + 1 if pause_at is None else pause_at
    iopt[ly.I_CTRL_EVERY] = sampling.ctrl_every if mode == SAMPLED else 0
    iopt[ly.I_DELAY] = sampling.delay if mode == SAMPLED else 0
    iopt[ly.I_SAVE_EVERY] = save_every if records is not None else 0
    iopt[ly.I_N_SAVE] = records.shape[1] if records is not None else 0
    zeros = np.zeros((n, 5))
    gains = zeros if gains is None else gains
    bias = zeros if bias is None else bias
    scale = zeros + 1.0 if scale is None else scale
    rec = np.empty((1, 1, ly.N_REC)) if records is None else records
    ubuf = np.zeros((n, 1)) if ubuf is None else ubuf
    # grid steps of the call, at most: what decides between one thread and all of them
    span = min(n_end, iopt[ly.I_PAUSE_AT]) - int(carry.step[idx].min())
    if law is not None and (sampling.adaptive or mode != SAMPLED or law_state is None):
        raise ParameterError(
            "the self-tuning law runs at the control samples of the RK4 step: it needs a "
            "control rate, method 'rk4' and its state"
        )
    arrays = (
        idx, carry.X, P, gains, bias, scale, carry.u, carry.step, carry.inside,
        carry.t_enter, fopt, iopt, carry.outcome, carry.t_event, carry.forces, rec, ubuf,
    )  # fmt: skip
    if sampling.adaptive:
        h, log_err, steps = carry.adaptive_state()
        # an error-controlled step costs about two RK4 steps and spans tens of grid steps
        work = idx.size * (max(1, span) // 16 + TRAJECTORY_WORK)
        dispatch.run("tsit5", *arrays, hcar=h, lcar=log_err, nsteps=steps, work=work)
        return
    work = idx.size * (max(1, span) + TRAJECTORY_WORK)
    dispatch.run("rk4", *arrays, lp=law, ls=law_state, work=work)


def _batch_inputs(params, state, u) -> tuple[NDArray, NDArray, NDArray]:
    X = np.ascontiguousarray(np.atleast_2d(np.asarray(state, dtype=float)))
    n = X.shape[0]
    U = np.ascontiguousarray(np.broadcast_to(np.asarray(u, dtype=float), (n,)))
    return params_matrix(params, n), X, U


def compiled_rhs(
    params: RobotParams | ArrayLike, state: ArrayLike, u: ArrayLike
) -> NDArray[np.float64]:
    """The compiled core's x' for a batch of states, shape ``(N, 6)``.

    Exposed to verify the core against :func:`equilibrist.model.dynamics.rhs`.
    """
    P, X, U = _batch_inputs(params, state, u)
    out = np.empty_like(X)
    kp.rhs_batch(P, X, U, out)
    return out


def compiled_contact_forces(
    params: RobotParams | ArrayLike, state: ArrayLike, u: ArrayLike
) -> NDArray[np.float64]:
    """The core's contact forces (N_b, T_b, N_f, T_f), shape ``(N, 4)``.

    Exposed to verify the core against :func:`equilibrist.model.contact.contact_forces`.
    """
    P, X, U = _batch_inputs(params, state, u)
    out = np.empty((X.shape[0], 4))
    kp.forces_batch(P, X, U, out)
    return out


def compiled_events(
    params: RobotParams | ArrayLike, state: ArrayLike, u: ArrayLike, limits: Limits
) -> NDArray[np.int8]:
    """The core's outcome check of each state under voltage ``u`` (no convergence).

    Exposed to verify the check against the numpy model (tests).
    """
    P, X, U = _batch_inputs(params, state, u)
    fopt = np.zeros(ly.N_FOPT)
    fopt[ly.F_FALL_ANGLE] = limits.fall_angle
    fopt[ly.F_HALF_LENGTH] = limits.board_half_length
    fopt[ly.F_MU_BOARD] = limits.mu_board
    fopt[ly.F_MU_FLOOR] = limits.mu_floor
    fopt[ly.F_DIVERGE] = limits.diverge_limit
    out = np.empty(X.shape[0], dtype=np.int8)
    kp.events_batch(P, X, U, fopt, out)
    return out
