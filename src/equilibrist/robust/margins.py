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

A sampled loop (``rate``: zero-order hold at T = 1/rate, ``delay`` whole samples, as the
engine runs it) has the margins of its own discrete loop: the plant discretized at the
rate (A_d = e^{A_u T}, B_d, :func:`equilibrist.design.lqr.discretize`), the delay as
z^-d, so that L(z) = -k (zI - A_d)^-1 B_d z^-d, stability meaning a spectral radius
below 1, and the crossings taken on the unit circle up to the Nyquist frequency
(python-control's margins of a system with ``dt = T``).  The delay margin is then the
further delay, s, that the sampled loop tolerates.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np
from numpy.typing import ArrayLike

from ..model.linear import voltage_state_space
from ..params import RobotParams

__all__ = [
    "InputMargins",
    "closed_loop_growth",
    "input_margins",
    "loop_transfer",
    "sampled_crossings",
    "sampled_loop",
]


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


def sampled_loop(
    params: RobotParams, gains: ArrayLike, *, rate: float, delay: int = 0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(A, B, C) of the sampled loop broken at the plant input (module docstring).

    The state is (x_j, u_{j-1}, ..., u_{j-d}): x_{j+1} = A_d x_j + B_d u_{j-d}, the
    output -k x_j; with d = 0 the input acts at once.
    """
    from ..design.lqr import discretize

    if not (isinstance(rate, int | float) and math.isfinite(rate) and rate > 0):
        raise ValueError(f"`rate` must be > 0 Hz: {rate!r}")
    if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
        raise ValueError(f"`delay` must be an integer >= 0: {delay!r}")
    A, B = voltage_state_space(params)
    Ad, Bd = discretize(A, B, 1.0 / rate)
    n = 5 + delay
    Aa = np.zeros((n, n))
    Ba = np.zeros((n, 1))
    Aa[:5, :5] = Ad
    if delay == 0:
        Ba[:5, 0] = np.asarray(Bd).reshape(5)
    else:
        Aa[:5, n - 1] = np.asarray(Bd).reshape(5)  # the oldest input acts now
        Ba[5, 0] = 1.0  # the newest enters the queue
        for d in range(1, delay):
            Aa[5 + d, 5 + d - 1] = 1.0
    C = np.zeros((1, n))
    C[0, :5] = -np.asarray(gains, dtype=float).reshape(5)
    return Aa, Ba, C


def loop_transfer(
    params: RobotParams, gains: ArrayLike, *, rate: float | None = None, delay: int = 0
):
    """L(s) = -k (sI - A_u)^-1 B_u as a :class:`control.StateSpace`; with ``rate`` the
    sampled loop L(z) = -k (zI - A_d)^-1 B_d z^-d (``dt`` = 1/rate)."""
    import control

    if rate is None:
        A, B = voltage_state_space(params)
        k = np.asarray(gains, dtype=float).reshape(1, 5)
        return control.ss(A, B, -k, np.zeros((1, 1)))
    A, B, C = sampled_loop(params, gains, rate=rate, delay=delay)
    return control.ss(A, B, C, np.zeros((1, 1)), dt=1.0 / rate)


#: Points of the unit circle's upper half searched for crossings (then refined).
_GRID = 20000


def _frequency_response(A, B, C, T: float, w: np.ndarray) -> np.ndarray:
    """L(e^{j w T}) = C (zI - A)^-1 B of a discrete single-input single-output loop."""
    z = np.exp(1j * np.asarray(w, dtype=float) * T)
    n = A.shape[0]
    M = z[:, None, None] * np.eye(n)[None] - A[None]
    x = np.linalg.solve(M, np.broadcast_to(B.astype(complex), (len(z), n, 1)))
    return (C[None] @ x)[:, 0, 0]


def sampled_crossings(
    A: np.ndarray, B: np.ndarray, C: np.ndarray, rate: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Gain margins, phase margins (deg, python-control's convention) and gain
    crossover frequencies (rad/s) of the discrete loop L(z) = C (zI - A)^-1 B sampled at
    ``rate``, from its frequency response on the unit circle, 0 <= w <= pi rate.

    Phase crossings are where L is real and negative (w = 0 and the Nyquist frequency
    included: the open-loop unstable pole makes the lower gain margin at w = 0), gain
    crossings where |L| = 1; each is bracketed on a log grid and refined by Brent's
    method.  Computed here rather than by python-control, whose discrete margins miss
    the w = 0 crossing (0.405 instead of 0.4142 for lqr at 100 Hz; the tests compare the
    phase margins with its own and the gain margins with the closed-loop eigenvalues).
    """
    from scipy.optimize import brentq

    T = 1.0 / rate
    nyq = math.pi / T
    w = np.concatenate([[0.0], np.geomspace(1e-6 * nyq, nyq, _GRID)])
    w[-1] = nyq
    L = _frequency_response(A, B, C, T, w)

    def f_im(x: float) -> float:
        return float(_frequency_response(A, B, C, T, np.array([x]))[0].imag)

    def f_mag(x: float) -> float:
        return float(abs(_frequency_response(A, B, C, T, np.array([x]))[0]) - 1.0)

    gm: list[float] = []
    for x in (0, len(w) - 1):  # real at both ends of the half circle
        if L[x].real < 0:
            gm.append(-1.0 / L[x].real)
    im = L.imag
    for i in np.flatnonzero(np.sign(im[1:-1]) * np.sign(im[2:]) < 0) + 1:
        x = brentq(f_im, w[i], w[i + 1], xtol=1e-13 * nyq)
        v = _frequency_response(A, B, C, T, np.array([x]))[0]
        if v.real < 0:
            gm.append(-1.0 / v.real)
    mag = np.abs(L) - 1.0
    pm: list[float] = []
    wgc: list[float] = []
    for i in np.flatnonzero(np.sign(mag[:-1]) * np.sign(mag[1:]) < 0):
        x = brentq(f_mag, w[i], w[i + 1], xtol=1e-13 * nyq)
        v = _frequency_response(A, B, C, T, np.array([x]))[0]
        pm.append(float(np.degrees(np.angle(v))) + 180.0)
        wgc.append(float(x))
    return np.array(gm), np.array(pm), np.array(wgc)


def closed_loop_growth(
    params: RobotParams, gains: ArrayLike, *, rate: float | None = None, delay: int = 0
) -> float:
    """max Re eig(A_u + B_u k) (continuous), or the spectral radius minus 1 of the
    sampled loop: below 0 for a stable loop."""
    k = np.asarray(gains, dtype=float)
    if rate is None:
        A, B = voltage_state_space(params)
        return float(np.linalg.eigvals(A + B @ k[None, :]).real.max())
    A, B, C = sampled_loop(params, k, rate=rate, delay=delay)
    return float(np.abs(np.linalg.eigvals(A - B @ C)).max() - 1.0)


def input_margins(
    params: RobotParams, gains: ArrayLike, *, rate: float | None = None, delay: int = 0
) -> InputMargins:
    """Gain, phase and delay margins at the plant input (:func:`control.stability_margins`)
    of the loop that is run: continuous (``rate`` None) or sampled at ``rate`` Hz with
    zero-order hold and ``delay`` samples of delay (module docstring).

    Requires the ``control`` extra (``pip install 'equilibrist[control]'``).
    """
    try:
        import control
    except ImportError:  # pragma: no cover - depends on the environment
        from ..errors import DesignError

        raise DesignError(
            "margins need python-control: pip install 'equilibrist[control]'"
        ) from None
    k = np.asarray(gains, dtype=float)
    stable = closed_loop_growth(params, k, rate=rate, delay=delay) < 0
    nan = math.nan
    if not stable:
        return InputMargins(False, nan, nan, nan, nan, nan)
    if rate is None:
        gm, pm, _sm, _wpc, wgc, _wms = control.stability_margins(
            loop_transfer(params, k), returnall=True
        )
    else:
        gm, pm, wgc = sampled_crossings(*sampled_loop(params, k, rate=rate, delay=delay), rate)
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
