"""Advance a batch of robots by one control period under given voltages.

The batched engine (:func:`equilibrist.sim.engine.simulate`) owns its control loop: it
evaluates the law (4.5) itself.  An agent that chooses the voltage from outside - a
reinforcement-learning policy, a hardware-in-the-loop controller, a notebook - needs
the opposite contract: *given* a state and a voltage, where is the robot one control
period later, and is the model (1.6) still valid there?  :class:`Stepper` answers that
for N robots at once.

The physics is not written again here.  The right-hand side and the contact forces
are the njit functions :func:`equilibrist.sim._kernel.accelerations` and
:func:`equilibrist.sim._kernel.forces` of the engine, and each RK4 substep has the
engine's arithmetic, so a run of :class:`Stepper` with the voltages of the law (4.5)
reproduces ``simulate(..., rate=1/period)`` to rounding (tested).  The outcome checks
follow the engine's order of severity and use its codes (:class:`Outcome`).

The voltage is held over the period (zero-order hold) and applied as given: clipping
to +-u0 is the caller's business, as it is the controller's in (4.5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numba import njit, prange
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..errors import require as _check
from ..params import PARAM_FIELDS, RobotParams
from . import _kernel as kn
from .engine import DEFAULT_BOARD_HALF_LENGTH, DEFAULT_MU, Outcome, params_matrix

__all__ = ["RUNNING", "TERMINAL_OUTCOMES", "StepResult", "Stepper"]

#: Outcome code of a trajectory that is still valid at the end of the period
#: (:attr:`Outcome.TIMEOUT`: "no event").
RUNNING: int = int(Outcome.TIMEOUT)

#: Outcomes after which the model (1.6) no longer describes the robot.
TERMINAL_OUTCOMES: frozenset[Outcome] = frozenset(
    {
        Outcome.FALLEN,
        Outcome.FLOOR,
        Outcome.ROLLED_OFF,
        Outcome.LIFT,
        Outcome.SLIP,
        Outcome.DIVERGED,
    }
)

# float options of the kernel
_F_DT, _F_FALL, _F_HALF_LENGTH, _F_MU_BOARD, _F_MU_FLOOR, _F_DIVERGE = range(6)
_N_FOPT = 6

# Not cached on disk: numba's cache is invalidated only by changes to *this* file, so a
# cached copy would keep stale physics after an edit of _kernel.py, whose njit
# functions are compiled into these kernels.
_JIT = {"cache": False, "fastmath": False}

#: Batches at least this large use the thread-parallel kernel; smaller ones avoid the
#: thread wake-up, which costs more than a serial pass below a few hundred rows (one row
#: of 4 RK4 steps is about 0.6 us).  Both run the same row function, so the results do
#: not depend on the choice.
PARALLEL_THRESHOLD = 512


@njit(**_JIT)
def _classify(x0, x1, x2, x3, x4, x5, a1, b1, p1, sa, ca, nb, tb, nf, tf, R, fopt):
    """Outcome code of one state, most severe first, as in the engine's time loop."""
    half_len = fopt[_F_HALF_LENGTH]
    check_floor = math.isfinite(half_len)
    s = x0 + x1 + x2 + x3 + x4 + x5 + a1 + b1 + p1
    if not math.isfinite(s) or max(abs(x3), abs(x4), abs(x5)) > fopt[_F_DIVERGE]:
        return kn.DIVERGED
    if abs(x0) >= fopt[_F_FALL]:
        return kn.FALLEN
    if check_floor and R * (1.0 + ca + x1 * sa) - half_len * abs(sa) <= 0.0:
        return kn.FLOOR
    if check_floor and R * abs(x1) >= half_len:
        return kn.ROLLED_OFF
    if nb <= 0.0 or nf <= 0.0:
        return kn.LIFT
    if abs(tb) > fopt[_F_MU_BOARD] * nb or abs(tf) > fopt[_F_MU_FLOOR] * nf:
        return kn.SLIP
    return kn.TIMEOUT


@njit(**_JIT)
def _advance_row(P, i, X, U, fopt, n_sub, X_out, code_out, t_out, F_out):
    """Row ``i``: ``n_sub`` RK4 steps of length ``fopt[_F_DT]`` with the voltage held.

    The state is checked before every substep and at the end (with the held voltage);
    at the first event the row stops there, with the time of the event into the period.
    """
    dt = fopt[_F_DT]
    h2 = 0.5 * dt
    h6 = dt / 6.0
    b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap = kn.coefficients(P, i)
    R = P[i, kn.P_R]
    g = P[i, kn.P_G]
    m0 = P[i, kn.P_M0]
    mm = P[i, kn.P_M] + P[i, kn.P_MF]
    z_c = (P[i, kn.P_A] * P[i, kn.P_M] + P[i, kn.P_L] * P[i, kn.P_MF]) / mm
    u = U[i]
    x0 = X[i, 0]
    x1 = X[i, 1]
    x2 = X[i, 2]
    x3 = X[i, 3]
    x4 = X[i, 4]
    x5 = X[i, 5]
    code = kn.TIMEOUT
    t_hit = n_sub * dt
    nb = tb = nf = tf = 0.0
    for sub in range(n_sub + 1):
        a1, b1, p1, sa, ca = kn.accelerations(
            x0, x1, x3, x4, x5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        nb, tb, nf, tf = kn.forces(x1, x3, x4, a1, b1, sa, ca, R, z_c, mm, m0, g)
        code = _classify(x0, x1, x2, x3, x4, x5, a1, b1, p1, sa, ca, nb, tb, nf, tf, R, fopt)
        if code != kn.TIMEOUT:
            t_hit = sub * dt
            break
        if sub == n_sub:
            break
        # the engine's RK4 (sampled control: u held over the step), term by term
        y0 = x0 + h2 * x3
        y1 = x1 + h2 * x4
        y3 = x3 + h2 * a1
        y4 = x4 + h2 * b1
        y5 = x5 + h2 * p1
        a2, b2, p2, _, _ = kn.accelerations(
            y0, y1, y3, y4, y5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        z0 = x0 + h2 * y3
        z1 = x1 + h2 * y4
        z3 = x3 + h2 * a2
        z4 = x4 + h2 * b2
        z5 = x5 + h2 * p2
        a3, b3, p3, _, _ = kn.accelerations(
            z0, z1, z3, z4, z5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        w0 = x0 + dt * z3
        w1 = x1 + dt * z4
        w3 = x3 + dt * a3
        w4 = x4 + dt * b3
        w5 = x5 + dt * p3
        a4, b4, p4, _, _ = kn.accelerations(
            w0, w1, w3, w4, w5, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        x0 += h6 * (x3 + 2.0 * y3 + 2.0 * z3 + w3)
        x1 += h6 * (x4 + 2.0 * y4 + 2.0 * z4 + w4)
        x2 += h6 * (x5 + 2.0 * y5 + 2.0 * z5 + w5)
        x3 += h6 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        x4 += h6 * (b1 + 2.0 * b2 + 2.0 * b3 + b4)
        x5 += h6 * (p1 + 2.0 * p2 + 2.0 * p3 + p4)
    X_out[i, 0] = x0
    X_out[i, 1] = x1
    X_out[i, 2] = x2
    X_out[i, 3] = x3
    X_out[i, 4] = x4
    X_out[i, 5] = x5
    code_out[i] = code
    t_out[i] = t_hit
    F_out[i, 0] = nb
    F_out[i, 1] = tb
    F_out[i, 2] = nf
    F_out[i, 3] = tf


@njit(**_JIT)
def advance_serial(P, X, U, fopt, n_sub, X_out, code_out, t_out, F_out):
    """:func:`_advance_row` over a batch, one thread."""
    for i in range(X.shape[0]):
        _advance_row(P, i, X, U, fopt, n_sub, X_out, code_out, t_out, F_out)


@njit(parallel=True, **_JIT)
def advance_parallel(P, X, U, fopt, n_sub, X_out, code_out, t_out, F_out):
    """:func:`_advance_row` over a batch, parallel over rows."""
    for i in prange(X.shape[0]):
        _advance_row(P, i, X, U, fopt, n_sub, X_out, code_out, t_out, F_out)


@dataclass(frozen=True, eq=False)
class StepResult:
    """Result of :meth:`Stepper.advance`: one row per robot.

    Attributes
    ----------
    states
        States ``(alpha, beta, phi, alpha', beta', phi')`` at the end of the period, or
        at the event for a row that had one, shape ``(N, 6)``.
    outcome
        Outcome codes (:class:`Outcome` values; :data:`RUNNING` = no event), ``(N,)``.
    t_event
        Time of the event into the period, s (``period`` for no event), ``(N,)``.
    contact_forces
        (N_board, T_board, N_floor, T_floor) at the returned state under the held
        voltage, N, shape ``(N, 4)``.
    """

    states: NDArray[np.float64]
    outcome: NDArray[np.int8]
    t_event: NDArray[np.float64]
    contact_forces: NDArray[np.float64]

    @property
    def terminal(self) -> NDArray[np.bool_]:
        """True where the outcome is in :data:`TERMINAL_OUTCOMES`."""
        return self.outcome != RUNNING


class Stepper:
    """One control period of (1.6) + (4.1) for N robots, voltages given.

    Parameters
    ----------
    params
        One :class:`RobotParams` (shared by every row), a sequence of N, or an
        ``(N, 15)`` matrix (see :func:`equilibrist.sim.engine.params_matrix`).
    period
        Control period, s: the voltage is held for this long.
    substeps
        RK4 steps per period (the step is ``period / substeps``).
    board_half_length, mu_board, mu_floor, fall_angle, diverge_limit
        Outcome checks, as in :func:`equilibrist.sim.engine.simulate`.

    Raises
    ------
    ParameterError
        For invalid options.

    Examples
    --------
    >>> import numpy as np
    >>> from equilibrist import RobotParams
    >>> stepper = Stepper(RobotParams(), period=0.004, substeps=4)
    >>> r = stepper.advance(np.zeros((2, 6)), np.array([0.0, 1.0]))
    >>> r.outcome.tolist(), r.states.shape
    ([0, 0], (2, 6))
    """

    def __init__(
        self,
        params: RobotParams | Sequence[RobotParams] | ArrayLike,
        *,
        period: float,
        substeps: int = 4,
        board_half_length: float = DEFAULT_BOARD_HALF_LENGTH,
        mu_board: float = DEFAULT_MU,
        mu_floor: float = DEFAULT_MU,
        fall_angle: float = math.pi / 2,
        diverge_limit: float = 1e6,
    ) -> None:
        _check("period", period, math.isfinite(period) and period > 0, "> 0 (s)")
        _check(
            "substeps",
            substeps,
            isinstance(substeps, int | np.integer)
            and not isinstance(substeps, bool)
            and substeps >= 1,
            "an integer >= 1",
        )
        _check("board_half_length", board_half_length, board_half_length > 0, "> 0 (m)")
        _check("mu_board", mu_board, mu_board >= 0, ">= 0 (inf allowed)")
        _check("mu_floor", mu_floor, mu_floor >= 0, ">= 0 (inf allowed)")
        _check("fall_angle", fall_angle, fall_angle > 0, "> 0 (rad)")
        _check("diverge_limit", diverge_limit, diverge_limit > 0, "> 0 (rad/s)")
        self.period = float(period)
        self.substeps = int(substeps)
        self._fopt = np.empty(_N_FOPT)
        self._fopt[_F_DT] = self.period / self.substeps
        self._fopt[_F_FALL] = fall_angle
        self._fopt[_F_HALF_LENGTH] = board_half_length
        self._fopt[_F_MU_BOARD] = mu_board
        self._fopt[_F_MU_FLOOR] = mu_floor
        self._fopt[_F_DIVERGE] = diverge_limit
        self._shared = params if isinstance(params, RobotParams) else None
        self._P: NDArray[np.float64] | None = None
        if self._shared is None:
            shape = np.shape(params)
            if isinstance(params, Sequence) and not isinstance(params, str):
                n = len(params)
            elif len(shape) == 2:
                n = shape[0]
            else:
                raise ParameterError(
                    f"`params` must be one RobotParams, a sequence of them or an array of "
                    f"shape (N, {len(PARAM_FIELDS)}); got shape {shape}",
                    field="params",
                )
            self._P = params_matrix(params, n)

    @property
    def dt(self) -> float:
        """RK4 step, s."""
        return float(self._fopt[_F_DT])

    def _params_for(self, n: int) -> NDArray[np.float64]:
        if self._P is None or self._P.shape[0] != n:
            if self._shared is None:
                raise ParameterError(
                    f"`states` must have {self._P.shape[0]} rows, one per parameter row; "  # type: ignore[union-attr]
                    f"got {n}",
                    field="states",
                )
            self._P = params_matrix(self._shared, n)
        return self._P

    def advance(self, states: ArrayLike, voltages: ArrayLike) -> StepResult:
        """Advance every row by one period with its voltage held.

        Parameters
        ----------
        states
            ``(alpha, beta, phi, alpha', beta', phi')``, shape ``(N, 6)`` (or ``(6,)``).
        voltages
            Motor voltage of each row, V, shape ``(N,)`` (or a scalar); not clipped.

        Returns
        -------
        StepResult
            New states, outcome codes, event times and contact forces.  A row that
            falls is a result, not an error.
        """
        X = np.ascontiguousarray(np.atleast_2d(np.asarray(states, dtype=float)))
        if X.ndim != 2 or X.shape[1] != 6:
            raise ParameterError(
                f"`states` must have shape (6,) or (N, 6), got {np.shape(states)}",
                field="states",
            )
        n = X.shape[0]
        U = np.asarray(voltages, dtype=float)
        if U.ndim == 0:
            U = np.full(n, float(U))
        if U.shape != (n,):
            raise ParameterError(
                f"`voltages` must be a scalar or have shape ({n},), got {np.shape(voltages)}",
                field="voltages",
            )
        U = np.ascontiguousarray(U)
        P = self._params_for(n)
        X_out = np.empty_like(X)
        code = np.empty(n, dtype=np.int8)
        t_ev = np.empty(n)
        F = np.empty((n, 4))
        kernel = advance_parallel if n >= PARALLEL_THRESHOLD else advance_serial
        kernel(P, X, U, self._fopt, self.substeps, X_out, code, t_ev, F)
        return StepResult(states=X_out, outcome=code, t_event=t_ev, contact_forces=F)
