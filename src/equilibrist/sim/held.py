"""``held``: the honest outcome of a noisy loop that balances.

Under noise a loop never enters the convergence ball of a noise-free run and stays
there, so ``converged`` says little; and a loop that chatters between the rails is not
``timeout``-good either.  A run is *held* when, over the horizon, it did not fail
(outcome ``converged`` or ``timeout``) and over the last ``window`` seconds

* |alpha| <= ``alpha_band`` and |beta| <= ``beta_band`` at every control sample, and
* the voltage's fluctuation - the RMS of u minus its mean over the window - is at most
  ``voltage_rms``.

The mean voltage is left out on purpose: a misaligned camera makes the law hold a
constant voltage against a constant flywheel speed (6.5), which is balancing, not
chatter; it is reported beside (:func:`held`'s ``voltage_mean``).
"""

from __future__ import annotations

import math
import warnings
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from ..errors import ParameterError
from .results import Outcome

__all__ = ["HeldBand", "held", "wilson"]


@dataclass(frozen=True)
class HeldBand:
    """The band and window of :func:`held` (rad, rad, V, s).

    The defaults suit the camera suite (noise 2.8e-4 rad on alpha, 1.7e-3 rad on beta):
    about 20 and 10 times the nominal loop's noise RMS of alpha (2.8e-4) and beta (3e-3)
    (docs/sensors.md), and 1 V of fluctuation, twice the 0.5 V a good law needs.
    """

    alpha_band: float = 5e-3
    beta_band: float = 0.03
    voltage_rms: float = 1.0
    window: float = 10.0

    def __post_init__(self) -> None:
        for name in ("alpha_band", "beta_band", "voltage_rms", "window"):
            v = getattr(self, name)
            ok = isinstance(v, int | float) and not isinstance(v, bool)
            if not (ok and math.isfinite(v) and v > 0):
                raise ParameterError(f"`{name}` must be > 0: {v!r}", field=name, value=v)


def held(batch: Any, band: HeldBand | None = None) -> dict[str, NDArray]:
    """Per trajectory of a run: ``held`` (bool), ``no_failure``, ``in_band``,
    ``voltage_rms`` (fluctuation, V), ``voltage_mean`` (V), ``alpha_max``, ``beta_max``
    and ``phi_dot_mean_abs`` over the window.

    Judged on the control samples of a sampled-loop run recorded with
    ``record_samples=True`` (every sample), else on the saved records
    (``save_every``; a coarse save judges the window on fewer points, so a maximum
    between them can be missed).  A run shorter than the window is judged on what it
    has.

    Raises
    ------
    ParameterError
        If the batch has neither samples nor records.
    """
    band = HeldBand() if band is None else band
    s = getattr(batch, "samples", None)
    if s is not None:
        t, x, u = s.t, s.state, s.u
        cols = (0, 1, 5)
    elif getattr(batch, "records", None) is not None:
        rec = batch.records
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)  # columns after every run stopped
            t = np.nanmax(rec[:, :, 0], axis=0)  # the save times (NaN where a run stopped)
        x, u = rec, rec[:, :, 7]
        cols = (1, 2, 6)
    else:
        raise ParameterError(
            "`held` needs the run's samples or records: simulate_loop(..., "
            "record_samples=True) or save_every",
            field="batch",
        )
    outcome = np.asarray(batch.outcome)
    ok = np.isin(outcome, [int(Outcome.CONVERGED), int(Outcome.TIMEOUT)])
    end = float(batch.duration) if hasattr(batch, "duration") else float(np.nanmax(t))
    last = t >= end - band.window - 1e-12
    if not last.any():  # every run stopped before the window began: none is held
        last = np.zeros_like(t, dtype=bool)
        last[-1] = True
        ok = ok & (outcome == int(Outcome.CONVERGED))
    x, u = x[:, last], u[:, last]
    with np.errstate(invalid="ignore"), warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)  # all-NaN windows of failed runs
        a_max = np.nanmax(np.abs(x[:, :, cols[0]]), axis=1)
        b_max = np.nanmax(np.abs(x[:, :, cols[1]]), axis=1)
        v_mean = np.nanmean(u, axis=1)
        v_rms = np.sqrt(np.nanmean((u - v_mean[:, None]) ** 2, axis=1))
        phi = np.nanmean(np.abs(x[:, :, cols[2]]), axis=1)
    converged = outcome == int(Outcome.CONVERGED)
    in_band = converged | ((a_max <= band.alpha_band) & (b_max <= band.beta_band))
    quiet = converged | (v_rms <= band.voltage_rms)
    return {
        "held": ok & in_band & quiet,
        "no_failure": ok,
        "in_band": in_band,
        "voltage_rms": v_rms,
        "voltage_mean": v_mean,
        "alpha_max": a_max,
        "beta_max": b_max,
        "phi_dot_mean_abs": phi,
    }


def wilson(k: int, n: int, confidence: float = 0.95) -> tuple[float, float]:
    """Wilson score interval of k successes in n (:func:`scipy.stats.binomtest`)."""
    from scipy.stats import binomtest

    if n == 0:
        return (0.0, 1.0)
    ci = binomtest(int(k), int(n)).proportion_ci(confidence_level=confidence, method="wilson")
    return float(ci.low), float(ci.high)
