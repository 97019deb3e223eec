"""Model-predictive control with the voltage bound |u| <= u0 as a hard constraint.

At every control sample j the controller solves the condensed quadratic programme

    minimise   sum_{i=0}^{N-1} (x_i^T Q_d x_i + R_d u_i^2) + x_N^T P x_N
    subject to x_{i+1} = A_d x_i + B_d u_i,   x_0 = x(t_j),   |u_i| <= u0,       (M1)

on the voltage plant (3.1) + (4.2) discretized with zero-order hold at the control
period T (:func:`~equilibrist.design.lqr.discretize`), and applies u_0.  The weights are
those of the sampled LQR (:func:`~equilibrist.design.lqr.dlqr`: Q_d = Q T, R_d = R T,
Bryson's rule by default) and P is its discrete Riccati solution, so the unconstrained
optimum of (M1) *is* the LQR law u = k . x: MPC and LQR agree wherever the bound is
inactive, and MPC differs only where the LQR voltage would be clipped (4.5).

Condensed form: with x_i = A_d^i x_0 + sum_{l<i} A_d^{i-1-l} B_d u_l, stacking
X = Phi x_0 + Gamma U and Qbar = diag(Q_d, ..., Q_d, P), (M1) is

    minimise 1/2 V^T H V + (F x_0)^T V,   -1 <= V <= 1,                              (M2)

with V = U / u0, H = 2 u0^2 (Gamma^T Qbar Gamma + R_d I), F = 2 u0 Gamma^T Qbar Phi (the
voltage scaled to [-1, 1] so that the problem is well conditioned).  Input bounds only:
(M2) is always feasible.  It is solved by OSQP, one solver per trajectory of a batch,
warm-started from the previous solution shifted by one sample.

References
----------
B. Stellato et al., "OSQP: an operator splitting solver for quadratic programs",
Math. Prog. Comp. 12 (2020) 637-672.  J. B. Rawlings, D. Q. Mayne, M. M. Diehl,
*Model Predictive Control: Theory, Computation, and Design*, 2nd ed., 2017, ch. 1-2.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..design.lqr import discretize, dlqr
from ..errors import DesignError
from ..model.linear import REDUCED_STATE_NAMES, voltage_state_space
from ..params import RobotParams
from .controllers import kalman_gain
from .core import limit_voltage

__all__ = ["CondensedQP", "MPCController", "condensed_qp"]

#: Default prediction horizon, samples (0.25 s at 200 Hz: about one time constant
#: 1/lam = 0.30 s of the unstable mode; the terminal cost covers the rest).
DEFAULT_HORIZON = 50


def _osqp():
    try:
        import osqp
    except ImportError:  # pragma: no cover - depends on the environment
        raise DesignError("MPC needs OSQP: pip install osqp") from None
    return osqp


@dataclass(frozen=True)
class CondensedQP:
    """Matrices of the condensed programme (M2).

    Attributes
    ----------
    H
        Hessian in the scaled input V = U / u0, shape (N, N).
    F
        Linear term q = F x_0, shape (N, 5).
    Phi, Gamma
        Prediction X = Phi x_0 + Gamma U of x_1..x_N, shapes (5N, 5) and (5N, N).
    u0
        Voltage bound, V.
    """

    H: NDArray[np.float64]
    F: NDArray[np.float64]
    Phi: NDArray[np.float64]
    Gamma: NDArray[np.float64]
    u0: float

    @property
    def horizon(self) -> int:
        return int(self.H.shape[0])

    def unconstrained(self, x0: ArrayLike) -> NDArray[np.float64]:
        """Minimiser U (volts) of (M1) without the bound: -H^-1 F x_0 u0."""
        return -self.u0 * np.linalg.solve(self.H, self.F @ np.asarray(x0, dtype=float))


def condensed_qp(
    Ad: ArrayLike,
    Bd: ArrayLike,
    Qd: ArrayLike,
    Rd: float,
    P: ArrayLike,
    *,
    horizon: int,
    u0: float,
) -> CondensedQP:
    """Condense (M1) into (M2) for a horizon of N samples.

    Raises
    ------
    DesignError
        If ``horizon`` is not an integer >= 1 or ``u0`` not > 0.
    """
    if isinstance(horizon, bool) or not isinstance(horizon, int | np.integer) or horizon < 1:
        raise DesignError(f"`horizon` must be an integer >= 1 (samples): {horizon!r}")
    if not (math.isfinite(u0) and u0 > 0):
        raise DesignError(f"`u0` must be > 0 (V): {u0!r}")
    A = np.asarray(Ad, dtype=float)
    b = np.asarray(Bd, dtype=float).reshape(-1)
    n, N = A.shape[0], int(horizon)
    Phi = np.empty((n * N, n))
    Gamma = np.zeros((n * N, N))
    Ak = np.eye(n)
    cols = [b]  # A^i b, i = 0..N-1
    for i in range(N):
        Ak = A @ Ak
        Phi[i * n : (i + 1) * n] = Ak
        if i:
            cols.append(A @ cols[-1])
    for i in range(N):
        for m in range(i + 1):
            Gamma[i * n : (i + 1) * n, m] = cols[i - m]
    Qbar = np.zeros((n * N, n * N))
    for i in range(N - 1):
        Qbar[i * n : (i + 1) * n, i * n : (i + 1) * n] = Qd
    Qbar[(N - 1) * n :, (N - 1) * n :] = P
    GQ = Gamma.T @ Qbar
    H = 2.0 * u0**2 * (GQ @ Gamma + Rd * np.eye(N))
    H = 0.5 * (H + H.T)
    # the x_0 term of the stage cost does not depend on U and is dropped
    F = 2.0 * u0 * GQ @ Phi
    return CondensedQP(H=H, F=F, Phi=Phi, Gamma=Gamma, u0=float(u0))


class MPCController:
    """Constrained MPC (M1) as a controller for :func:`equilibrist.sim.loop.simulate_loop`.

    Parameters
    ----------
    params
        Robot parameters of the prediction model.
    rate
        Control rate, Hz (T = 1/rate; must equal the loop's ``rate``).
    horizon
        Prediction horizon N, samples.
    Q, R
        Continuous weights (default Bryson's rule, :func:`~equilibrist.design.lqr.bryson_weights`);
        the programme uses Q T and R T, and the terminal cost is the discrete Riccati
        solution for them.
    delay
        Whole samples between measurement and voltage (must equal the loop's): the
        state is predicted ``delay`` samples ahead with the commands still pending.
    quantization
        Voltage resolution of the loop, V (the prediction uses the voltage the motor
        really gets).
    outputs
        Columns of the measurement ``y``.  The full reduced state (default) is used as
        is; any other choice (e.g. the camera's alpha, beta, phi_dot) is filtered by a
        steady-state Kalman filter in current form, as
        :class:`~equilibrist.sim.controllers.ObserverFeedback` does.
    measurement_std, process_std
        Noise levels of that filter (one per output; V for the voltage disturbance).
    eps
        Absolute and relative tolerance of OSQP.
    max_iter
        OSQP iteration limit per solve; if it is reached without a solution the
        controller falls back to the clipped LQR voltage (counted in ``fallbacks``).

    Attributes
    ----------
    lqr_gains
        The terminal sampled-LQR gains k (u = k . x where the bound is inactive).
    solve_times
        Wall-clock seconds of every OSQP solve since the last ``reset``.
    cpu_times
        CPU seconds of this thread in every solve (wall time minus preemption).
    iterations
        OSQP iterations of every solve since the last ``reset``.
    fallbacks
        How many solves fell back to the LQR law.

    Raises
    ------
    DesignError
        For a rate, horizon, delay or filter setting that is not allowed.

    Examples
    --------
    >>> mpc = MPCController(RobotParams(), rate=200.0)
    >>> mpc.reset(1, rng=np.random.default_rng(0))
    >>> u = mpc(0.0, np.array([[0.001, 0.0, 0.0, 0.0, 0.0]]))
    >>> bool(abs(u[0] - mpc.lqr_gains[0] * 0.001) < 1e-3)
    True
    """

    def __init__(
        self,
        params: RobotParams,
        *,
        rate: float,
        horizon: int = DEFAULT_HORIZON,
        Q: ArrayLike | None = None,
        R: float | None = None,
        delay: int = 0,
        quantization: float = 0.0,
        outputs: Sequence[str] = REDUCED_STATE_NAMES,
        measurement_std: ArrayLike | None = None,
        process_std: float = 0.3,
        eps: float = 1e-6,
        max_iter: int = 4000,
    ) -> None:
        if not isinstance(params, RobotParams):
            raise DesignError(f"`params` must be RobotParams, got {type(params).__name__}")
        design = dlqr(params, rate=rate, Q=Q, R=R)
        if isinstance(delay, bool) or not isinstance(delay, int | np.integer) or delay < 0:
            raise DesignError(f"`delay` must be an integer >= 0 (samples): {delay!r}")
        if not (math.isfinite(quantization) and quantization >= 0):
            raise DesignError(f"`quantization` must be >= 0 (V): {quantization!r}")
        if not (math.isfinite(eps) and eps > 0):
            raise DesignError(f"`eps` must be > 0: {eps!r}")
        self.params = params
        self.rate = float(rate)
        self.period = 1.0 / self.rate
        self.delay = int(delay)
        self.quantization = float(quantization)
        self.eps = float(eps)
        self.max_iter = int(max_iter)
        self.lqr_gains = design.gains
        self.P = design.P
        A, B = voltage_state_space(params)
        self.A_d, Bd = discretize(A, B, self.period)
        self.B_d = Bd[:, 0]
        self.qp = condensed_qp(
            self.A_d, self.B_d, design.Q, design.R, design.P, horizon=horizon, u0=params.u0
        )
        self.horizon = self.qp.horizon
        out = tuple(outputs)
        bad = [o for o in out if o not in REDUCED_STATE_NAMES]
        if not out or bad or len(set(out)) != len(out):
            raise DesignError(
                f"`outputs` must be distinct names from {', '.join(REDUCED_STATE_NAMES)}: "
                f"{list(out)!r}"
            )
        self.outputs = out
        self.C = np.zeros((len(out), 5))
        self.C[np.arange(len(out)), [REDUCED_STATE_NAMES.index(o) for o in out]] = 1.0
        self.full_state = out == REDUCED_STATE_NAMES
        self.M = None if self.full_state else self._kalman(measurement_std, process_std)
        self.solve_times: list[float] = []
        self.cpu_times: list[float] = []
        self.iterations: list[int] = []
        self.fallbacks = 0
        self._solvers: list = []
        self._prev: list[NDArray[np.float64] | None] = []
        self._xbar: NDArray[np.float64] | None = None
        self._pending: list[NDArray[np.float64]] = []

    # ------------------------------------------------------------------ observer
    def _kalman(self, measurement_std: ArrayLike | None, process_std: float) -> NDArray:
        std = np.full(self.C.shape[0], 1e-4) if measurement_std is None else measurement_std
        return kalman_gain(self.A_d, self.B_d, self.C, std, process_std, outputs=self.outputs)

    def estimate(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Reduced-state estimate ``(n, 5)`` at this sample (measurement update)."""
        if self.full_state:
            return y
        if self._xbar is None:
            self._xbar = y @ np.linalg.pinv(self.C).T
        return self._xbar + (y - self._xbar @ self.C.T) @ self.M.T

    # ------------------------------------------------------------------ QP
    def _new_solver(self):
        import scipy.sparse as sp

        osqp = _osqp()
        N = self.horizon
        s = osqp.OSQP()
        s.setup(
            sp.triu(sp.csc_matrix(self.qp.H), format="csc"),
            np.zeros(N),
            sp.identity(N, format="csc"),
            -np.ones(N),
            np.ones(N),
            verbose=False,
            warm_starting=True,
            polishing=False,
            eps_abs=self.eps,
            eps_rel=self.eps,
            max_iter=self.max_iter,
        )
        return s

    def _solve_one(self, i: int, x: NDArray[np.float64]) -> NDArray[np.float64]:
        osqp = _osqp()
        s = self._solvers[i]
        s.update(q=self.qp.F @ x)
        prev = self._prev[i]
        if prev is not None:
            s.warm_start(x=np.append(prev[1:], prev[-1]))
        t0, c0 = time.perf_counter(), time.thread_time()
        res = s.solve(raise_error=False)  # a failed solve falls back to LQR below
        self.solve_times.append(time.perf_counter() - t0)
        self.cpu_times.append(time.thread_time() - c0)
        self.iterations.append(int(res.info.iter))
        ok = res.info.status_val in (
            osqp.SolverStatus.OSQP_SOLVED,
            osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
        )
        if not ok or res.x is None or not np.all(np.isfinite(res.x)):
            self.fallbacks += 1
            self._prev[i] = None
            v = float(np.clip(self.lqr_gains @ x / self.qp.u0, -1.0, 1.0))
            return np.full(self.horizon, v) * self.qp.u0
        V = np.clip(res.x, -1.0, 1.0)
        self._prev[i] = V
        return V * self.qp.u0

    def solve(self, x: ArrayLike) -> NDArray[np.float64]:
        """Optimal voltage sequence u_0..u_{N-1} of (M1) from one reduced state, V.

        Uses (and warm-starts) the solver of trajectory 0; call :meth:`reset` first.
        """
        if not self._solvers:
            self.reset(1, rng=np.random.default_rng(0))
        return self._solve_one(0, np.asarray(x, dtype=float))

    # ------------------------------------------------------------------ protocol
    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """New solvers for ``n`` trajectories; forget estimates, commands and timings."""
        if len(self._solvers) != n:
            self._solvers = [self._new_solver() for _ in range(n)]
        self._prev = [None] * n
        self._xbar = None
        self._pending = []
        self.solve_times = []
        self.cpu_times = []
        self.iterations = []
        self.fallbacks = 0

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """First voltage of (M1) for every trajectory, shape ``(n,)``."""
        y = np.asarray(y, dtype=float)
        if y.ndim != 2 or y.shape[1] != len(self.outputs):
            raise DesignError(
                f"`y` must have shape (n, {len(self.outputs)}) (columns "
                f"{', '.join(self.outputs)}), got {y.shape}"
            )
        xhat = self.estimate(y)
        # predict to the sample at which this command will act, with the pending ones
        xp = xhat
        for u in self._pending[len(self._pending) - self.delay :] if self.delay else []:
            xp = xp @ self.A_d.T + u[:, None] * self.B_d
        v = np.array([self._solve_one(i, xp[i])[0] for i in range(xp.shape[0])])
        self._pending.append(limit_voltage(v, self.params.u0, self.quantization))
        applied = self._pending.pop(0) if len(self._pending) > self.delay else np.zeros_like(v)
        if not self.full_state:
            self._xbar = xhat @ self.A_d.T + applied[:, None] * self.B_d
        return v

    def timing(self) -> dict[str, float]:
        """Solve-time statistics since ``reset``, s.

        ``median``, ``p99``, ``max``: wall clock; ``cpu_median``, ``cpu_p99``: CPU time
        of the solving thread, which leaves out preemption by other processes (on a
        loaded machine the wall-clock tail is mostly scheduling, not the solver).
        """
        t, c = np.asarray(self.solve_times), np.asarray(self.cpu_times)
        if t.size == 0:
            nan = math.nan
            return {
                "n": 0,
                "median": nan,
                "p99": nan,
                "max": nan,
                "cpu_median": nan,
                "cpu_p99": nan,
                "iterations_max": 0,
            }
        return {
            "n": int(t.size),
            "median": float(np.median(t)),
            "p99": float(np.percentile(t, 99)),
            "max": float(t.max()),
            "cpu_median": float(np.median(c)),
            "cpu_p99": float(np.percentile(c, 99)),
            "iterations_max": int(max(self.iterations)),
        }

    def __repr__(self) -> str:
        return (
            f"MPCController(rate={self.rate!r}, horizon={self.horizon!r}, "
            f"delay={self.delay!r}, outputs={self.outputs!r})"
        )
