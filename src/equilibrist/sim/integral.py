"""A controller with integral action on the flywheel speed (:mod:`equilibrist.design.integral`).

:class:`IntegralFeedback` runs in :func:`~equilibrist.sim.loop.simulate_loop`: at each
sample it forms the reduced-state estimate (the measurement itself, or backward
differences of the camera's angles), adds k_I I to the law (4.3) and integrates the
measured flywheel speed, I_{j+1} = I_j + T phi'_m,j (the encoder's angle).  While the
command is saturated the integral is held (clamping anti-windup): during a recovery
the flywheel runs up to its no-load speed on purpose, and integrating that would only
ask for voltage the drive does not have.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ParameterError
from ..model.linear import REDUCED_STATE_NAMES
from .controllers import FiniteDifferenceFeedback, ObserverFeedback, _check_y, _gains, _period
from .measurement import _check_outputs

__all__ = ["IntegralFeedback"]


class IntegralFeedback:
    """V = k . x-hat + k_I I (I1) with I the integral of the measured flywheel speed.

    Parameters
    ----------
    gains
        k1..k5 of (4.3), shape (5,).
    integral_gain
        k_I, V per rad (:func:`~equilibrist.design.integral.flywheel_integral_gain`).
    rate
        Control rate, Hz; must equal the loop's.
    u0
        Voltage limit of the drive (the integral is held while |V| > u0).
    outputs
        Columns of ``y``: the whole reduced state (the measurement is the estimate), or
        columns with alpha, beta and phi_dot (alpha', beta' by backward differences,
        :class:`~equilibrist.sim.controllers.FiniteDifferenceFeedback`).
    anti_windup
        Hold the integral while the command is saturated.
    observer
        An observer (:class:`~equilibrist.sim.controllers.ObserverFeedback`, with these
        ``gains`` and ``outputs``) that estimates the state instead of the backward
        differences: V = observer(y, feedforward = k_I I), so that its model knows the
        integral's voltage too, and I integrates the measured phi'.  Under camera noise
        the differences put the robot on the floor (issue 20); the robust filter holds it.
    """

    def __init__(
        self,
        gains: ArrayLike,
        integral_gain: float,
        *,
        rate: float,
        u0: float,
        outputs: Sequence[str] = REDUCED_STATE_NAMES,
        anti_windup: bool = True,
        observer: ObserverFeedback | None = None,
    ) -> None:
        self.gains = _gains(gains)
        if self.gains.ndim != 1:
            raise ParameterError("`gains` must be 5 numbers (one law for the batch)", field="gains")
        if not (isinstance(integral_gain, int | float) and math.isfinite(integral_gain)):
            raise ParameterError(
                f"`integral_gain` must be a finite number (V/rad): {integral_gain!r}",
                field="integral_gain",
            )
        if not (isinstance(u0, int | float) and math.isfinite(u0) and u0 > 0):
            raise ParameterError(f"`u0` must be > 0 (V): {u0!r}", field="u0", value=u0)
        self.integral_gain = float(integral_gain)
        self.rate = float(rate)
        self.period = _period(rate)
        self.u0 = float(u0)
        self.outputs = _check_outputs(outputs)
        self.anti_windup = bool(anti_windup)
        self.observer = observer
        if observer is not None:
            if not isinstance(observer, ObserverFeedback):
                raise ParameterError(
                    f"`observer` must be an ObserverFeedback, got {type(observer).__name__}",
                    field="observer",
                )
            if observer.outputs != self.outputs or not np.array_equal(observer.gains, self.gains):
                raise ParameterError(
                    "`observer` must have the law's gains and outputs", field="observer"
                )
            self.delay = observer.delay
        self._phi = self.outputs.index("phi_dot") if "phi_dot" in self.outputs else None
        self._fd = (
            None
            if self.outputs == REDUCED_STATE_NAMES or observer is not None
            else FiniteDifferenceFeedback(self.gains, rate=rate, outputs=self.outputs)
        )
        self.integral: NDArray[np.float64] | None = None

    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """Zero the integral (and forget the previous camera frame)."""
        self.integral = np.zeros(n)
        if self._fd is not None:
            self._fd.reset(n, rng=rng)
        if self.observer is not None:
            self.observer.reset(n, rng=rng)

    def estimate(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The reduced-state estimate (n, 5) of this sample."""
        if self._fd is not None:
            return self._fd.estimate(y)
        return _check_y(y, 5, "the reduced state alpha, beta, alpha', beta', phi'")

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """V_j = k . x-hat_j + k_I I_j; then I_{j+1} = I_j + T phi'_m,j where not saturated."""
        if self.observer is not None:
            y = np.asarray(y, dtype=float)
            if self.integral is None or self.integral.shape != (y.shape[0],):
                self.integral = np.zeros(y.shape[0])
            v = self.observer(t, y, feedforward=self.integral_gain * self.integral)
            grow = np.abs(v) < self.u0 if self.anti_windup else np.ones(v.shape, dtype=bool)
            self.integral = self.integral + np.where(grow, self.period * y[:, self._phi], 0.0)
            return v
        x = self.estimate(y)
        if self.integral is None or self.integral.shape != (x.shape[0],):
            self.integral = np.zeros(x.shape[0])
        v = x @ self.gains + self.integral_gain * self.integral
        grow = np.abs(v) < self.u0 if self.anti_windup else np.ones(v.shape, dtype=bool)
        self.integral = self.integral + np.where(grow, self.period * x[:, 4], 0.0)
        return v

    def __repr__(self) -> str:
        return (
            f"IntegralFeedback(gains={self.gains.tolist()!r}, integral_gain="
            f"{self.integral_gain!r}, rate={self.rate!r}, outputs={self.outputs!r})"
        )
