"""Reference single-run simulation with :func:`scipy.integrate.solve_ivp`.

Plain NumPy, no compiled code: the right-hand side is
:func:`equilibrist.model.dynamics.rhs` under the continuous saturated law (4.5).  It is
the yardstick the batched engine is tested against, not a production path.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.integrate import solve_ivp

from ..errors import ParameterError
from ..model.dynamics import rhs
from ..params import RobotParams

__all__ = ["ReferenceRun", "closed_loop_rhs", "simulate_reference"]


@dataclass(frozen=True, eq=False)
class ReferenceRun:
    """Result of :func:`simulate_reference`.

    Attributes
    ----------
    t
        Output times, s, shape ``(n,)``.
    states
        States at ``t``, shape ``(n, 6)``.
    u
        Voltage (4.5) at ``t``, shape ``(n,)``.
    status, message
        ``solve_ivp``'s status (0: reached the end, -1: integration failed) and message.
    nfev
        Number of right-hand-side evaluations.
    """

    t: NDArray[np.float64]
    states: NDArray[np.float64]
    u: NDArray[np.float64]
    status: int
    message: str
    nfev: int


def _voltage(params: RobotParams, gains: NDArray, x: NDArray) -> NDArray:
    reduced = x[..., [0, 1, 3, 4, 5]]
    return np.clip(reduced @ gains, -params.u0, params.u0)


def closed_loop_rhs(params: RobotParams, gains: ArrayLike):
    """``f(t, x)`` of (1.6) + (4.1) with u = clip(k . x, -u0, u0) (4.5), for solve_ivp."""
    k = np.asarray(gains, dtype=float)

    def f(t: float, x: NDArray) -> NDArray:
        return rhs(params, x, _voltage(params, k, x))

    return f


def simulate_reference(
    params: RobotParams,
    x0: ArrayLike,
    *,
    gains: ArrayLike,
    duration: float,
    t_eval: ArrayLike | None = None,
    method: str = "DOP853",
    rtol: float = 1e-11,
    atol: float = 1e-13,
) -> ReferenceRun:
    """Integrate one trajectory of the continuous closed loop with ``solve_ivp``.

    Parameters
    ----------
    params
        Robot parameters.
    x0
        Initial state (6,).
    gains
        Voltage gains k1..k5 of (4.3).
    duration
        End time, s.
    t_eval
        Output times (default: the solver's own steps).
    method, rtol, atol
        Passed to :func:`scipy.integrate.solve_ivp`.

    Returns
    -------
    ReferenceRun
        A failed integration is reported in ``status``/``message``, not raised.
    """
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (6,):
        raise ParameterError(f"`x0` must have shape (6,), got {x0.shape}", field="x0")
    k = np.asarray(gains, dtype=float)
    if k.shape != (5,):
        raise ParameterError(f"`gains` must be 5 numbers, got shape {k.shape}", field="gains")
    sol = solve_ivp(
        closed_loop_rhs(params, k),
        (0.0, float(duration)),
        x0,
        method=method,
        t_eval=None if t_eval is None else np.asarray(t_eval, dtype=float),
        rtol=rtol,
        atol=atol,
    )
    states = sol.y.T.copy()
    return ReferenceRun(
        t=sol.t,
        states=states,
        u=_voltage(params, k, states),
        status=int(sol.status),
        message=str(sol.message),
        nfev=int(sol.nfev),
    )
