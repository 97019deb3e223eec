"""Advance a batch of robots by one control period under given voltages.

The batched engine (:func:`equilibrist.sim.simulate`) owns its control loop: it
evaluates the law (4.5) itself.  An agent that chooses the voltage from outside - a
reinforcement-learning policy, a hardware-in-the-loop controller, a notebook - needs
the opposite contract: *given* a state and a voltage, where is the robot one control
period later, and is the model (1.6) still valid there?  :class:`Stepper` answers that
for N robots at once.

Nothing is written again here: :meth:`Stepper.advance` is one call of the stepping core
(:func:`equilibrist.sim.core.advance`) with the voltage held, so a run of
:class:`Stepper` with the voltages of the law (4.5) reproduces
``simulate(..., sampling=Sampling(rate=1/period))`` bit for bit (tested).  The state is
checked before every RK4 step and at the end of the period.

The voltage is held over the period (zero-order hold) and applied as given: clipping
to +-u0 is the caller's business, as it is the controller's in (4.5).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..errors import require as _check
from ..params import PARAM_FIELDS, RobotParams
from .core import HELD, Carry, advance, params_matrix
from .options import Limits, Sampling
from .results import RUNNING, TERMINAL_OUTCOMES, StepResult
from .stepcheck import check_step

__all__ = ["RUNNING", "TERMINAL_OUTCOMES", "StepResult", "Stepper"]


class Stepper:
    """One control period of (1.6) + (4.1) for N robots, voltages given.

    Parameters
    ----------
    params
        One :class:`RobotParams` (shared by every row), a sequence of N, or an
        ``(N, 15)`` matrix (see :func:`equilibrist.sim.core.params_matrix`).
    period
        Control period, s: the voltage is held for this long.
    substeps
        RK4 steps per period (the step is ``period / substeps``).
    limits
        Outcome checks (:class:`~equilibrist.sim.options.Limits`).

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
    >>> float(np.abs(r.states[0]).max())  # the upright robot at rest and 0 V stays put
    0.0
    """

    def __init__(
        self,
        params: RobotParams | Sequence[RobotParams] | ArrayLike,
        *,
        period: float,
        substeps: int = 4,
        limits: Limits | None = None,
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
        self.period = float(period)
        self.substeps = int(substeps)
        self.sampling = Sampling(dt=self.period / self.substeps)
        self.limits = Limits() if limits is None else limits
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
        check_step(
            params_matrix(self._shared, 1) if self._P is None else self._P,
            None,
            dt=self.dt,
            law=False,
            spelling={"dt": "period / substeps", "method": None},
        )

    @property
    def dt(self) -> float:
        """RK4 step, s."""
        return self.sampling.dt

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
        X = np.atleast_2d(np.asarray(states, dtype=float))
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
        carry = Carry.start(X, U)
        advance(
            carry,
            self._params_for(n),
            mode=HELD,
            sampling=self.sampling,
            limits=self.limits,
            convergence=None,
            n_end=self.substeps,
        )
        return StepResult(
            states=carry.X,
            outcome=carry.outcome,
            t_event=carry.t_event,
            contact_forces=carry.forces,
        )
