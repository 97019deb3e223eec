"""Linear margins at the plant input: gain, phase and delay, with python-control.

The loop is broken at the motor voltage: an input u_in goes through the voltage plant
x' = A_u x + B_u u (3.1) + (4.2) and the law (4.3) returns u_out = k . x, so the loop
transfer in python-control's negative-feedback convention is

    L(s) = -k (sI - A_u)^-1 B_u,          closed loop: 1 + L(s) = 0  <=>  eig(A_u + B_u k).

:func:`control.stability_margins` (``returnall=True``) gives every gain crossing (where
L(jw) is real and negative) and every phase crossing (|L(jw)| = 1).  The plant is open-
loop unstable (one real pole lam > 0), so the loop has a *lower* gain margin: scaling
the input by g keeps it stable only for g in (g_low, g_high); g_low < 1 is the input
gain loss it tolerates, g_high > 1 (inf if none) the gain increase.  At each gain
crossover w_i the phase lag that brings L(jw_i) onto -1 is pm_i mod 360 degrees (an
open-loop unstable loop may be stable with a negative pm_i in python-control's
convention); the phase margin is the smallest such lag, and the delay margin the
smallest (pm_i mod 360) / w_i: a pure input delay tau puts a closed-loop root on the
imaginary axis at w_i when tau = (pm_i mod 360) / w_i.
Both are checked independently in the tests (eigenvalues of A_u + g B_u k at the
gain margins, a Pade-free root of 1 + L(jw) e^{-jw tau} at the delay margin).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = ["InputMargins", "input_margins", "loop_transfer"]


@dataclass(frozen=True)
class InputMargins:
    """Margins of the loop broken at the plant input (module docstring).

    Attributes
    ----------
    stable
        Whether eig(A_u + B_u k) all have negative real part (the margins below are of
        a stable loop only; NaN otherwise).
    gain_low, gain_high
        The loop stays stable for input gains g in (gain_low, gain_high); inf: no upper
        limit.
    phase_margin
        Smallest destabilizing phase lag over the gain crossovers, degrees.
    crossover
        Gain crossover frequency of the delay margin, rad/s.
    delay_margin
        Smallest (pm_i mod 360) / w_i over the crossovers, s: the input delay the loop
        tolerates.
    """

    stable: bool
    gain_low: float
    gain_high: float
    phase_margin: float
    crossover: float
    delay_margin: float

    def to_json(self) -> dict[str, Any]:
        return {
            k: (v if not isinstance(v, float) or math.isfinite(v) else None)
            for k, v in asdict(self).items()
        }


def loop_transfer(params: RobotParams, gains: ArrayLike):
    """L(s) = -k (sI - A_u)^-1 B_u as a :class:`control.StateSpace`."""
    import control

    A, B = voltage_state_space(params)
    k = np.asarray(gains, dtype=float).reshape(1, 5)
    return control.ss(A, B, -k, np.zeros((1, 1)))


def input_margins(params: RobotParams, gains: ArrayLike) -> InputMargins:
    """Gain, phase and delay margins at the plant input (:func:`control.stability_margins`).

    Requires the ``control`` extra (``pip install 'equilibrist[control]'``).
    """
    try:
        import control
    except ImportError:  # pragma: no cover - depends on the environment
        from ..errors import DesignError

        raise DesignError(
            "margins need python-control: pip install 'equilibrist[control]'"
        ) from None
    A, B = voltage_state_space(params)
    k = np.asarray(gains, dtype=float)
    stable = bool(np.linalg.eigvals(A + B @ k[None, :]).real.max() < 0)
    nan = math.nan
    if not stable:
        return InputMargins(False, nan, nan, nan, nan, nan)
    gm, pm, _sm, _wpc, wgc, _wms = control.stability_margins(
        loop_transfer(params, k), returnall=True
    )
    gm = np.atleast_1d(np.asarray(gm, dtype=float))
    gm = gm[np.isfinite(gm)]
    low = float(gm[gm < 1].max()) if np.any(gm < 1) else 0.0
    high = float(gm[gm > 1].min()) if np.any(gm > 1) else math.inf
    pm = np.atleast_1d(np.asarray(pm, dtype=float))
    wgc = np.atleast_1d(np.asarray(wgc, dtype=float))
    keep = np.isfinite(pm) & np.isfinite(wgc) & (wgc > 0)
    if not np.any(keep):
        return InputMargins(True, low, high, math.inf, nan, math.inf)
    # the phase lag that brings crossover i onto -1 is pm_i mod 360 (an open-loop
    # unstable loop can be stable with pm_i < 0 in python-control's convention)
    lag = np.mod(pm[keep], 360.0)
    wgc = wgc[keep]
    delays = np.deg2rad(lag) / wgc
    i = int(np.argmin(delays))
    return InputMargins(
        stable=True,
        gain_low=low,
        gain_high=high,
        phase_margin=float(lag.min()),
        crossover=float(wgc[i]),
        delay_margin=float(delays[i]),
    )
