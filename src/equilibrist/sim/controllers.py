"""Controllers for the sampled closed loop: measurement in, voltage out, own state.

A controller is any object with the two methods of :class:`Controller`: ``reset(n,
rng=...)`` before a run of ``n`` trajectories and ``__call__(t, y)`` at every control
sample, mapping the measurements ``y`` of shape ``(n, m)`` to the commanded voltages
``(n,)``.  The loop (:func:`equilibrist.sim.loop.simulate_loop`) saturates them to
[-u0, u0] (4.5), quantizes and delays them; a controller need not do it itself.
A plain class with these two methods is a controller - no base class is needed.

Provided:

* :class:`StateFeedback` - the paper's law (4.3), V = k . x, on a measured reduced
  state x = (alpha, beta, alpha', beta', phi') (:class:`~.measurement.IdealMeasurement`);
* :class:`FiniteDifferenceFeedback` - (4.3) with alpha', beta' replaced by backward
  differences of the measured angles, for a camera that gives alpha, beta only
  (:class:`~.measurement.CameraMeasurement`);
* :class:`ObserverFeedback` - (4.3) on the estimate of a discrete observer (steady-state
  Kalman filter or pole placement) designed on the linear voltage plant
  :func:`~equilibrist.model.linear.voltage_state_space` discretized with zero-order
  hold at the control period.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.linalg import solve_discrete_are
from scipy.signal import cont2discrete, place_poles

from ..errors import MAX_STD, ParameterError, check_magnitude
from ..model.linear import REDUCED_STATE_NAMES, voltage_state_space
from ..params import RobotParams
from .core import limit_voltage
from .measurement import CAMERA_OUTPUTS
from .measurement import _check_outputs as _outputs

__all__ = [
    "Controller",
    "FiniteDifferenceFeedback",
    "ObserverFeedback",
    "Reference",
    "StateFeedback",
    "kalman_gain",
]


@runtime_checkable
class Controller(Protocol):
    """What the sampled loop needs from a controller.

    A controller may also have a ``gains`` attribute (shape (5,) or (n, 5)), recorded
    in :attr:`Batch.gains <equilibrist.sim.Batch.gains>`, and a ``period`` attribute
    (s), which the loop checks against its control period.
    """

    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """Clear the internal state for a run of ``n`` trajectories.

        ``rng`` is the run's generator, for controllers that draw random numbers.
        """
        ...

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Commanded voltages ``(n,)`` for the measurements ``y`` ``(n, m)`` at ``t``."""
        ...


class Reference(Protocol):
    """A trajectory to track: the reduced reference state and the feed-forward voltage.

    ``at(t)`` returns ``(x_ref, u_ff)``: x_ref (5,) in the order (alpha, beta, alpha',
    beta', phi'), u_ff in volts (see :class:`equilibrist.manoeuvre.Manoeuvre`).
    """

    def at(self, t: float) -> tuple[NDArray[np.float64], float]: ...


def _tracking(
    reference: Reference | None, t: float, lead: float
) -> tuple[NDArray[np.float64] | float, float]:
    """(x_ref, u_ff) for the law V = u_ff(t + lead) + k . (x - x_ref(t)); zeros without a
    reference.  ``lead`` is the delay of the command (it acts ``lead`` seconds later)."""
    if reference is None:
        return 0.0, 0.0
    x_ref, _ = reference.at(t)
    _, u_ff = reference.at(t + lead)
    return np.asarray(x_ref, dtype=float), float(u_ff)


def _gains(gains: ArrayLike) -> NDArray[np.float64]:
    k = np.array(gains, dtype=float)
    if k.ndim not in (1, 2) or k.shape[-1] != 5 or not np.all(np.isfinite(k)):
        raise ParameterError(
            "`gains` must be 5 finite numbers k1..k5 of (4.3) or an array of shape "
            f"(n, 5), got shape {k.shape}",
            field="gains",
        )
    return k


def _check_n(gains: NDArray, n: int) -> None:
    if gains.ndim == 2 and gains.shape[0] != n:
        raise ParameterError(
            f"`gains` has {gains.shape[0]} rows but the batch has {n} trajectories",
            field="gains",
        )


def _period(rate: float) -> float:
    if (
        isinstance(rate, bool)
        or not isinstance(rate, int | float | np.floating)
        or not math.isfinite(rate)
        or rate <= 0
    ):
        raise ParameterError(f"`rate` must be > 0 (Hz): {rate!r}", field="rate", value=rate)
    return 1.0 / float(rate)


def _check_y(y: NDArray, m: int, what: str) -> NDArray[np.float64]:
    y = np.asarray(y, dtype=float)
    if y.ndim != 2 or y.shape[1] != m:
        raise ParameterError(f"`y` must have shape (n, {m}) ({what}), got {y.shape}", field="y")
    return y


#: Default noise levels of :class:`ObserverFeedback` per output (rad, rad/s).
_DEFAULT_STD = {"alpha": 1e-4, "beta": 1e-3, "alpha_dot": 1e-2, "beta_dot": 1e-2, "phi_dot": 1e-2}


def kalman_gain(
    A_d: NDArray[np.float64],
    B_d: NDArray[np.float64],
    C: NDArray[np.float64],
    measurement_std: ArrayLike,
    process_std: float,
    *,
    outputs: Sequence[str],
    state_std: ArrayLike | None = None,
) -> NDArray[np.float64]:
    """Steady-state Kalman gain M of the "current" filter x-hat = x-bar + M (y - C x-bar).

    For x_{j+1} = A_d x_j + B_d (u_j + w_j), y_j = C x_j + v_j with white noises of
    standard deviations ``process_std`` (V, a voltage disturbance standing for model
    error) and ``measurement_std`` (one per output; values below 1e-9 are raised to
    1e-9: the filter needs R > 0), from :func:`scipy.linalg.solve_discrete_are`.
    ``state_std`` (one per state, None: none) adds an independent white disturbance of
    each state per sample: model error that does not enter through the voltage.

    Raises
    ------
    ParameterError
        For noise levels that are not allowed.
    """
    m = C.shape[0]
    std = np.asarray(measurement_std, dtype=float)
    if std.shape != (m,) or not np.all(np.isfinite(std)) or np.any(std < 0):
        raise ParameterError(
            f"`measurement_std` must be {m} finite numbers >= 0 (one per output "
            f"{', '.join(outputs)}): {np.asarray(measurement_std).tolist()!r}",
            field="measurement_std",
        )
    if not (
        isinstance(process_std, int | float) and math.isfinite(process_std) and process_std > 0
    ):
        raise ParameterError(
            f"`process_std` must be > 0 (V): {process_std!r}",
            field="process_std",
            value=process_std,
        )
    check_magnitude("measurement_std", std, MAX_STD, "standard deviations")
    check_magnitude("process_std", process_std, MAX_STD, "a standard deviation (V)")
    Rn = np.diag(np.maximum(std, 1e-9) ** 2)
    Qn = process_std**2 * np.outer(B_d, B_d)
    if state_std is not None:
        q = np.asarray(state_std, dtype=float)
        if q.shape != (A_d.shape[0],) or not np.all(np.isfinite(q)) or np.any(q < 0):
            raise ParameterError(
                f"`state_std` must be {A_d.shape[0]} finite numbers >= 0 (one per state): "
                f"{np.asarray(state_std).tolist()!r}",
                field="state_std",
            )
        Qn = Qn + np.diag(q**2)
    P = solve_discrete_are(A_d.T, C.T, Qn, Rn)
    return P @ C.T @ np.linalg.inv(C @ P @ C.T + Rn)


class StateFeedback:
    """The paper's linear law (4.3), V = k . x, on the measured reduced state.

    Parameters
    ----------
    gains
        k1..k5 (V per SI unit), shape (5,), or one row per trajectory, shape (n, 5),
        e.g. :func:`~equilibrist.design.paper.paper_slow_gains`.
    reference
        A trajectory to track (:class:`Reference`, e.g. a manoeuvre of section 1):
        V = u_ff(t + lead) + k . (x - x_ref(t)).  None: regulate to the upright robot.
    lead
        Seconds between the measurement and the voltage taking effect (the loop's delay),
        by which the feed-forward is taken ahead.

    Notes
    -----
    ``y`` must be the reduced state (alpha, beta, alpha', beta', phi'), as given by
    :class:`~equilibrist.sim.measurement.IdealMeasurement`.  Memoryless: with it and
    ideal sensors :func:`~equilibrist.sim.loop.simulate_loop` is the compiled engine
    :func:`~equilibrist.sim.simulate` with the same ``rate``.
    """

    def __init__(
        self, gains: ArrayLike, *, reference: Reference | None = None, lead: float = 0.0
    ) -> None:
        self.gains = _gains(gains)
        self.reference = reference
        self.lead = float(lead)

    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """Check the number of gain rows; there is no other state."""
        _check_n(self.gains, n)

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """V = k . y (4.3), shape ``(n,)``; with a reference, u_ff + k . (y - x_ref)."""
        y = _check_y(y, 5, "the reduced state alpha, beta, alpha', beta', phi'")
        if self.reference is None:
            return np.sum(y * self.gains, axis=1)
        x_ref, u_ff = _tracking(self.reference, t, self.lead)
        return u_ff + np.sum((y - x_ref) * self.gains, axis=1)

    def __repr__(self) -> str:
        return f"StateFeedback(gains={self.gains.tolist()!r})"


class FiniteDifferenceFeedback:
    """(4.3) with alpha', beta' from backward differences of the measured angles.

    At sample j the controller forms x_j = (alpha_j, beta_j, (alpha_j - alpha_{j-1})/T,
    (beta_j - beta_{j-1})/T, phi'_j) and returns k . x_j.  At the first sample the
    velocity estimates are 0 (no previous frame).  The difference lags the true
    velocity by T/2 and multiplies white measurement noise by sqrt(2)/T; use
    :class:`ObserverFeedback` when the camera is noisy.

    Parameters
    ----------
    gains
        k1..k5 of (4.3), shape (5,) or (n, 5).
    rate
        Control (frame) rate, Hz; T = 1/rate.  Must equal the loop's ``rate``.
    outputs
        Names of the columns of ``y``; must contain alpha, beta and phi_dot (default
        :data:`~equilibrist.sim.measurement.CAMERA_OUTPUTS`).
    reference, lead
        A trajectory to track and the command's delay, s, as for :class:`StateFeedback`.
    """

    def __init__(
        self,
        gains: ArrayLike,
        *,
        rate: float,
        outputs: Sequence[str] = CAMERA_OUTPUTS,
        reference: Reference | None = None,
        lead: float = 0.0,
    ) -> None:
        self.gains = _gains(gains)
        self.rate = float(rate)
        self.period = _period(rate)
        self.outputs = _outputs(outputs)
        self.reference = reference
        self.lead = float(lead)
        missing = [o for o in ("alpha", "beta", "phi_dot") if o not in self.outputs]
        if missing:
            raise ParameterError(
                f"`outputs` must contain alpha, beta and phi_dot, missing {missing!r}",
                field="outputs",
                value=list(self.outputs),
            )
        self._cols = [self.outputs.index(o) for o in ("alpha", "beta", "phi_dot")]
        self._prev: NDArray[np.float64] | None = None

    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """Forget the previous frame."""
        _check_n(self.gains, n)
        self._prev = None

    def estimate(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Reduced-state estimate ``(n, 5)`` from this frame; remembers the angles."""
        y = _check_y(y, len(self.outputs), f"columns {', '.join(self.outputs)}")
        ang = y[:, self._cols[:2]]
        vel = np.zeros_like(ang) if self._prev is None else (ang - self._prev) / self.period
        self._prev = ang.copy()
        return np.column_stack([ang, vel, y[:, self._cols[2]]])

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """V = k . x-hat (4.3) with differenced velocities, shape ``(n,)`` (with a
        reference: u_ff + k . (x-hat - x_ref))."""
        x_ref, u_ff = _tracking(self.reference, t, self.lead)
        return u_ff + np.sum((self.estimate(y) - x_ref) * self.gains, axis=1)

    def __repr__(self) -> str:
        return f"FiniteDifferenceFeedback(gains={self.gains.tolist()!r}, rate={self.rate!r})"


class ObserverFeedback:
    """(4.3) on the estimate of a discrete observer of the linear voltage plant.

    The plant x' = A_u x + B_u u (:func:`~equilibrist.model.linear.voltage_state_space`,
    (3.1) with (4.2)) is discretized with zero-order hold at T = 1/rate
    (:func:`scipy.signal.cont2discrete`): x_{j+1} = A_d x_j + B_d u_j, y_j = C x_j with C
    selecting ``outputs``.  The observer is in the "current" (filter) form:

        x-hat_j = x-bar_j + M (y_j - C x-bar_j),        V_j = k . x-hat_j,
        x-bar_{j+1} = A_d x-hat_j + B_d u_j,

    where u_j is the voltage the motor really gets over [t_j, t_{j+1}): the command of
    ``delay`` samples earlier, saturated and quantized as the loop does (4.5), 0 before
    the first delayed command.  The error obeys e_{j+1} = (I - M C) A_d e_j.

    M is the steady-state Kalman gain (:func:`scipy.linalg.solve_discrete_are`) for
    white measurement noise of standard deviations ``measurement_std`` and a white
    voltage disturbance of standard deviation ``process_std`` entering through B_d (it
    stands for model error: nonlinearity, friction, biases), unless ``poles`` are given:
    then M places the eigenvalues of (I - M C) A_d at exp(poles T)
    (:func:`scipy.signal.place_poles`, a Luenberger observer).

    Parameters
    ----------
    params
        Robot parameters of the model (the true robot's or a nominal one).
    gains
        k1..k5 of (4.3), shape (5,) or (n, 5).
    rate
        Control rate, Hz; must equal the loop's ``rate``.
    delay
        Whole samples between measurement and voltage; must equal the loop's ``delay``.
    quantization
        Voltage resolution of the loop, V (so that the model gets the true voltage).
    outputs
        Names of the columns of ``y`` (default alpha, beta, phi_dot: camera and encoder).
    measurement_std
        Noise standard deviation of each output (rad, rad/s), in ``outputs`` order;
        e.g. :meth:`CameraMeasurement.angle_noise_std
        <equilibrist.sim.measurement.CameraMeasurement.angle_noise_std>` and the
        encoder noise.  Values below 1e-9 are raised to 1e-9 (the filter needs R > 0).
        Default: 1e-4 rad for alpha, 1e-3 rad for beta (the camera's beta is about ten
        times noisier, (6.4)), 1e-2 rad/s for a velocity.
    process_std
        Standard deviation of the voltage disturbance, V.
    poles
        Continuous-time observer exponents (5 numbers with negative real part, 1/s)
        for pole placement instead of the Kalman gain.
    reference
        A trajectory to track (as for :class:`StateFeedback`; the feed-forward is taken
        ``delay`` samples ahead).
    acceleration_std
        Standard deviations of unmodelled accelerations of alpha, beta and phi
        (rad/s^2, each held over a sample: a disturbance of (0, 0, q T) on the
        velocities per sample) for the Kalman gain; None: none.  Model error the
        voltage disturbance cannot stand for - a robot whose inertias differ from the
        model's - needs it: with ``process_std`` alone the filter follows the lightly
        damped swing of the model, not of the robot (docs/identification.md).

    Raises
    ------
    ParameterError
        For gains, rates, noise levels or poles that are not allowed.
    """

    def __init__(
        self,
        params: RobotParams,
        gains: ArrayLike,
        *,
        rate: float,
        delay: int = 0,
        quantization: float = 0.0,
        outputs: Sequence[str] = CAMERA_OUTPUTS,
        measurement_std: ArrayLike | None = None,
        process_std: float = 0.3,
        poles: ArrayLike | None = None,
        reference: Reference | None = None,
        acceleration_std: ArrayLike | None = None,
    ) -> None:
        if not isinstance(params, RobotParams):
            raise ParameterError(
                f"`params` must be RobotParams, got {type(params).__name__}", field="params"
            )
        self.params = params
        self.gains = _gains(gains)
        self.reference = reference
        self.rate = float(rate)
        self.period = _period(rate)
        if isinstance(delay, bool) or not isinstance(delay, int | np.integer) or delay < 0:
            raise ParameterError(
                f"`delay` must be an integer >= 0 (samples): {delay!r}", field="delay", value=delay
            )
        self.delay = int(delay)
        if not (math.isfinite(quantization) and quantization >= 0):
            raise ParameterError(
                f"`quantization` must be >= 0 (V): {quantization!r}",
                field="quantization",
                value=quantization,
            )
        self.quantization = float(quantization)
        self.outputs = _outputs(outputs)
        idx = [REDUCED_STATE_NAMES.index(o) for o in self.outputs]
        C = np.zeros((len(idx), 5))
        C[np.arange(len(idx)), idx] = 1.0
        A_u, B_u = voltage_state_space(params)
        Ad, Bd, _, _, _ = cont2discrete((A_u, B_u, C, np.zeros((len(idx), 1))), self.period)
        self.A_d, self.B_d, self.C = Ad, Bd[:, 0], C
        if poles is None:
            if measurement_std is None:
                measurement_std = [_DEFAULT_STD[o] for o in self.outputs]
            state_std = None
            if acceleration_std is not None:
                q = np.asarray(acceleration_std, dtype=float)
                if q.shape != (3,) or not np.all(np.isfinite(q)) or np.any(q < 0):
                    raise ParameterError(
                        "`acceleration_std` must be 3 finite numbers >= 0 (rad/s^2 for "
                        f"alpha'', beta'', phi''): {np.asarray(acceleration_std).tolist()!r}",
                        field="acceleration_std",
                    )
                check_magnitude("acceleration_std", q, MAX_STD, "standard deviations")
                state_std = np.concatenate([[0.0, 0.0], q * self.period])
            self.M = kalman_gain(
                Ad,
                Bd[:, 0],
                C,
                measurement_std,
                process_std,
                outputs=self.outputs,
                state_std=state_std,
            )
        else:
            s = np.asarray(poles, dtype=complex)
            if s.shape != (5,) or not np.all(np.isfinite(s)) or np.any(s.real >= 0):
                raise ParameterError(
                    "`poles` must be 5 finite exponents with negative real part (1/s): "
                    f"{np.asarray(poles).tolist()!r}",
                    field="poles",
                )
            z = np.exp(s * self.period)
            z = z.real if np.all(s.imag == 0) else z
            try:
                self.M = place_poles(Ad.T, (C @ Ad).T, z).gain_matrix.T
            except ValueError as err:
                raise ParameterError(f"`poles` cannot be placed: {err}", field="poles") from None
        self._xbar: NDArray[np.float64] | None = None
        self._queue: list[NDArray[np.float64]] = []

    def error_matrix(self) -> NDArray[np.float64]:
        """(I - M C) A_d, the matrix of the estimation error e_{j+1} = (.) e_j."""
        return (np.eye(5) - self.M @ self.C) @ self.A_d

    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """Forget the estimate and the pending commands."""
        _check_n(self.gains, n)
        self._xbar = None
        self._queue = []

    def estimate(self, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """Measurement update: x-hat_j ``(n, 5)`` from the prior and ``y`` ``(n, m)``.

        At the first sample the prior is the least-squares state C^+ y (measured
        components as measured, the rest 0).
        """
        y = _check_y(y, self.C.shape[0], f"columns {', '.join(self.outputs)}")
        if self._xbar is None:
            self._xbar = y @ np.linalg.pinv(self.C).T
        return self._xbar + (y - self._xbar @ self.C.T) @ self.M.T

    def __call__(
        self, t: float, y: NDArray[np.float64], *, feedforward: ArrayLike = 0.0
    ) -> NDArray[np.float64]:
        """V_j = k . x-hat_j (4.3) (with a reference: u_ff + k . (x-hat_j - x_ref)) +
        ``feedforward``; advances the prior with the applied voltage.

        ``feedforward`` (V, scalar or (n,)) is added to the command before the model
        sees it, so that the estimate knows a voltage added to the law (an
        identification excitation, :class:`~.excitation.ExcitedController`).
        """
        xhat = self.estimate(y)
        x_ref, u_ff = _tracking(self.reference, t, self.delay * self.period)
        v = u_ff + np.sum((xhat - x_ref) * self.gains, axis=1)
        v = v + np.asarray(feedforward, dtype=float)
        self._queue.append(limit_voltage(v, self.params.u0, self.quantization))
        u = self._queue.pop(0) if len(self._queue) > self.delay else np.zeros_like(v)
        self._xbar = xhat @ self.A_d.T + u[:, None] * self.B_d
        return v

    def __repr__(self) -> str:
        return (
            f"ObserverFeedback(gains={self.gains.tolist()!r}, rate={self.rate!r}, "
            f"delay={self.delay!r}, outputs={self.outputs!r})"
        )
