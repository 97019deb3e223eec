"""Excitation signals for identification runs, and a controller that adds one.

An identification run needs the robot to move, but it must stay balanced: a
stabilizing controller keeps it upright and an excitation signal is added to its
voltage (:class:`ExcitedController`).  Two signals, both sampled at the control rate:

* :func:`multisine` - a sum of cosines on the frequency grid of its period with
  Schroeder's phases, which keep the crest factor (peak / RMS) low, so that the signal
  carries much power for its peak voltage (M. R. Schroeder, "Synthesis of low-peak-
  factor signals and binary sequences with low autocorrelation", IEEE Trans. Inf.
  Theory 16, 1970);
* :func:`prbs` - a maximum-length pseudo-random binary sequence
  (:func:`scipy.signal.max_len_seq`), held for ``hold`` samples per bit: flat power up
  to about 0.44 / (hold T) and crest factor 1.

Both are normalised to a given RMS voltage.
"""

from __future__ import annotations

import math

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError

__all__ = ["EXCITATIONS", "ExcitedController", "multisine", "prbs"]

#: The excitation signals :func:`excitation` makes.
EXCITATIONS: tuple[str, ...] = ("multisine", "prbs")


def _positive(name: str, value: object) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ParameterError(f"`{name}` must be a finite number > 0: {value!r}", field=name)
    if value <= 0:
        raise ParameterError(f"`{name}` must be > 0: {value!r}", field=name, value=value)
    return float(value)


def multisine(
    n: int, *, rate: float, rms: float, band: tuple[float, float], period: float
) -> NDArray[np.float64]:
    """A Schroeder-phased multisine of ``n`` samples at ``rate`` Hz.

    The lines are the multiples of 1/``period`` within ``band`` (Hz), all of equal
    amplitude, with phases phi_k = -pi k (k - 1) / N (Schroeder 1970); the signal is
    scaled to the RMS voltage ``rms`` and repeats every ``period`` seconds.

    Raises
    ------
    ParameterError
        For a band that is empty, reaches the Nyquist frequency or holds no line.

    Examples
    --------
    >>> u = multisine(4000, rate=200.0, rms=1.0, band=(0.1, 2.0), period=20.0)
    >>> round(float(np.sqrt(np.mean(u**2))), 6)
    1.0
    """
    lo, hi = float(band[0]), float(band[1])
    rate = _positive("rate", rate)
    period = _positive("period", period)
    rms = _positive("rms", rms)
    if not (0 < lo < hi < rate / 2):
        raise ParameterError(
            f"`band` must be 0 < low < high < rate / 2 = {rate / 2:g} Hz: {band!r}", field="band"
        )
    k = np.arange(math.ceil(lo * period - 1e-9), math.floor(hi * period + 1e-9) + 1)
    k = k[k > 0]
    if k.size == 0:
        raise ParameterError(
            f"`band` {band!r} holds no multiple of 1/period = {1 / period:g} Hz: widen the "
            "band or lengthen the period",
            field="band",
        )
    N = k.size
    phases = -math.pi * np.arange(1, N + 1) * np.arange(N) / N
    t = np.arange(int(n)) / rate
    u = np.cos(2.0 * math.pi * (k[:, None] / period) * t[None, :] + phases[:, None]).sum(axis=0)
    # the RMS of N unit cosines over whole periods is sqrt(N / 2); scale by it, not by
    # the sample RMS, so that a run of any length has the designed amplitude
    return u * (rms / math.sqrt(N / 2.0))


def prbs(n: int, *, rms: float, hold: int, seed: int = 0) -> NDArray[np.float64]:
    """A maximum-length binary sequence of +-``rms`` volts, each bit held ``hold`` samples.

    The register length is the smallest whose sequence covers the run; ``seed`` picks
    the register's initial state (a nonzero one).

    Examples
    --------
    >>> u = prbs(100, rms=2.0, hold=4)
    >>> sorted(set(u.tolist()))
    [-2.0, 2.0]
    """
    from scipy.signal import max_len_seq

    rms = _positive("rms", rms)
    if isinstance(hold, bool) or not isinstance(hold, int) or hold < 1:
        raise ParameterError(f"`hold` must be an integer >= 1: {hold!r}", field="hold")
    bits_needed = -(-int(n) // hold)
    nbits = max(3, math.ceil(math.log2(bits_needed + 1)))
    state = np.random.default_rng(seed).integers(0, 2, nbits)
    if not state.any():
        state[0] = 1
    seq = max_len_seq(nbits, state=state, length=bits_needed)[0]
    return rms * (2.0 * np.repeat(seq, hold)[: int(n)] - 1.0)


class ExcitedController:
    """A controller whose voltage gets a recorded excitation added: V_j = base(t_j, y_j) + e_j.

    A base controller with a model of the plant
    (:class:`~.controllers.ObserverFeedback`) gets e_j as its ``feedforward``, so that
    its estimate knows the whole voltage the motor got; to a memoryless one
    (:class:`~.controllers.StateFeedback`) it is simply added.

    Parameters
    ----------
    base
        The stabilizing controller (any :class:`~.controllers.Controller`).
    excitation
        e_j, V, one value per control sample from t = 0 (after the last one: 0).
    rate
        Control rate, Hz (the sample index is round(t * rate)).
    """

    def __init__(self, base: object, excitation: NDArray[np.float64], *, rate: float) -> None:
        e = np.asarray(excitation, dtype=float)
        if e.ndim != 1 or not np.all(np.isfinite(e)):
            raise ParameterError(
                "`excitation` must be a finite 1-D array of voltages", field="excitation"
            )
        self.base = base
        self.excitation = e
        self.rate = _positive("rate", rate)
        self.period = 1.0 / self.rate
        for name in ("gains", "outputs", "delay"):
            if hasattr(base, name):
                setattr(self, name, getattr(base, name))

    def reset(self, n: int, *, rng: np.random.Generator) -> None:
        """Reset the base controller."""
        self.base.reset(n, rng=rng)  # type: ignore[attr-defined]

    def __call__(self, t: float, y: NDArray[np.float64]) -> NDArray[np.float64]:
        """The base controller's voltage plus the excitation of this sample."""
        from .controllers import ObserverFeedback

        j = round(t * self.rate)
        e = float(self.excitation[j]) if 0 <= j < self.excitation.size else 0.0
        if isinstance(self.base, ObserverFeedback):
            return self.base(t, y, feedforward=e)
        return np.asarray(self.base(t, y), dtype=float) + e  # type: ignore[operator]

    def __repr__(self) -> str:
        rms = float(np.sqrt(np.mean(self.excitation**2))) if self.excitation.size else 0.0
        return f"ExcitedController(base={self.base!r}, excitation_rms={rms:.4g} V)"
