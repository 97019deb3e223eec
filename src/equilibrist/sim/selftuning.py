"""The self-tuning law (:mod:`equilibrist.design.selftuning`) in the engine and in the loop.

The estimator and the gain update are compiled once, in the stepping core
(:func:`equilibrist.sim.kernel.selftuning.selftuning_step`).  :func:`law_vector` turns an
:class:`~equilibrist.design.selftuning.SelfTuningLaw` into the core's law vector;
:func:`equilibrist.sim.simulate` (``law=``) runs it at the control samples of every
trajectory, and :class:`SelfTuningFeedback` runs the same compiled step as a controller
of :func:`~equilibrist.sim.loop.simulate_loop` (sensors, observers, a camera), so that
both give the same numbers bit for bit with ideal sensors.
"""

from __future__ import annotations

from collections import deque

import numpy as np
from numpy.typing import NDArray

from ..design.selftuning import SelfTuningLaw
from ..errors import ParameterError
from ..model.linear import REDUCED_STATE_NAMES
from .core import limit_voltage
from .kernel import selftuning as kn
from .measurement import _check_outputs

__all__ = ["SelfTuningFeedback", "check_law", "law_state", "law_vector"]


def law_vector(law: SelfTuningLaw, delay: int = 0) -> NDArray[np.float64]:
    """The stepping core's vector of ``law`` (layout ``AL_*`` of :mod:`.kernel.selftuning`)
    in a loop with ``delay`` samples of delay (with delay 0 the voltage it regresses on
    was commanded from the sample whose noise is in the differenced velocities)."""
    if not isinstance(law, SelfTuningLaw):
        raise ParameterError(
            f"`law` must be an SelfTuningLaw or None, got {type(law).__name__}", field="law"
        )
    v = np.zeros(kn.N_AL)
    s = law.update_samples()
    v[kn.AL_NUPD] = s.size
    v[kn.AL_UPD : kn.AL_UPD + s.size] = s
    mu = np.asarray(law.prior_mean)
    for j, c in enumerate(np.asarray(law.prior_covariance)):
        lam = np.linalg.inv(c)
        lam = 0.5 * (lam + lam.T)
        v[kn.AL_LAM + 16 * j : kn.AL_LAM + 16 * (j + 1)] = lam.reshape(-1)
        v[kn.AL_LMU + 4 * j : kn.AL_LMU + 4 * (j + 1)] = lam @ mu[j]
    v[kn.AL_W : kn.AL_W + 3] = 1.0 / np.asarray(law.model_error) ** 2
    v[kn.AL_Q : kn.AL_Q + 5] = law.q
    v[kn.AL_R] = law.r
    v[kn.AL_T] = 1.0 / law.rate
    v[kn.AL_U0] = law.u0
    v[kn.AL_SV : kn.AL_SV + 5] = np.asarray(law.sensor_std) ** 2
    v[kn.AL_D0] = 1.0 if delay == 0 else 0.0
    return v


def law_state(n: int, delay: int = 0) -> NDArray[np.float64]:
    """A fresh law state for ``n`` trajectories of a loop with ``delay`` samples of delay
    (the first sample initializes it)."""
    return np.zeros((n, kn.N_AS + delay + 1))


def check_law(law: SelfTuningLaw, rate: float | None, method: str = "rk4") -> None:
    """Refuse a run the law cannot serve: continuous control, another rate, Tsit5.

    Raises
    ------
    ParameterError
        Naming the option, its value and what the law needs.
    """
    if rate is None:
        raise ParameterError(
            "the self-tuning law acts at control samples: give `rate` (Hz), e.g. "
            f"Sampling(rate={law.rate:g})",
            field="rate",
        )
    if abs(rate - law.rate) > 1e-9 * law.rate:
        raise ParameterError(
            f"`rate` must be the self-tuning law's {law.rate:g} Hz (it differences the "
            f"velocities over its period): {rate!r}",
            field="rate",
            value=rate,
        )
    if method != "rk4":
        raise ParameterError(
            f"the self-tuning law runs on fixed RK4 steps: `method` must be 'rk4': {method!r}",
            field="method",
            value=method,
        )


class SelfTuningFeedback:
    """The self-tuning law as a controller of :func:`~equilibrist.sim.loop.simulate_loop`.

    It measures the whole reduced state (``outputs`` all five), knows the voltage it
    applied (its own commands, ``delay`` samples late, through the drive's rule (4.5)
    with the law's ``u0`` and ``quantization``) and runs the compiled step of the engine.

    Parameters
    ----------
    law
        The :class:`~equilibrist.design.selftuning.SelfTuningLaw`.
    delay, quantization
        The loop's delay (samples) and quantization (V).
    outputs
        Must be the whole reduced state (the estimator differences alpha', beta', phi').
    """

    def __init__(
        self,
        law: SelfTuningLaw,
        *,
        delay: int = 0,
        quantization: float = 0.0,
        outputs: tuple[str, ...] = REDUCED_STATE_NAMES,
    ) -> None:
        self.law = law
        if tuple(_check_outputs(outputs)) != REDUCED_STATE_NAMES:
            raise ParameterError(
                "the self-tuning law needs the whole reduced state (alpha, beta, alpha', "
                f"beta', phi') measured: outputs {tuple(outputs)!r}",
                field="outputs",
            )
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
            raise ParameterError(f"`delay` must be an integer >= 0: {delay!r}", field="delay")
        self._lp = law_vector(law, delay)
        self.outputs = REDUCED_STATE_NAMES
        self.rate = law.rate
        self.period = 1.0 / law.rate
        self.delay = delay
        self.u0 = law.u0
        self.quantization = float(quantization)
        self.gains = np.asarray(law.initial_gains)
        self._state = law_state(0)
        self._sent: deque[NDArray[np.float64]] = deque(maxlen=delay + 1)
        self._ns = 0

    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """Forget the estimate and the commands: a fresh law for ``n`` trajectories."""
        self._state = law_state(n)
        self._sent = deque(maxlen=self.delay + 1)
        self._ns = 0

    @property
    def current_gains(self) -> NDArray[np.float64]:
        """The gains in use, (n, 5)."""
        return self._state[:, kn.AS_K : kn.AS_K + 5].copy()

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The command of this sample (before the drive's rule), from the measured y."""
        Y = np.ascontiguousarray(y, dtype=float)
        n = Y.shape[0]
        if Y.ndim != 2 or Y.shape[1] != 5:
            raise ParameterError(f"`y` must have shape (n, 5), got {Y.shape}", field="y")
        if self._state.shape[0] != n:
            self.reset(n, rng=np.random.default_rng(0))
        ns = self._ns
        # the voltage applied since the last sample: the command of sample ns - 1 - delay
        # through the drive's rule (the oldest kept), 0 before the first delayed command
        applied = self._sent[0] if ns - 1 - self.delay >= 0 else np.zeros(n)
        K0 = np.ascontiguousarray(np.broadcast_to(self.gains, (n, 5)))
        out = np.empty(n)
        kn.selftuning_batch(self._lp, self._state, K0, Y, np.ascontiguousarray(applied), ns, out)
        self._sent.append(limit_voltage(out, self.u0, self.quantization))
        self._ns = ns + 1
        return out

    def __repr__(self) -> str:
        return f"SelfTuningFeedback(rate={self.rate!r}, delay={self.delay!r}, u0={self.u0!r})"
