"""Optimal input design: which excitation lines, how strong, with which phases.

An identification run (:mod:`.experiment`) adds an excitation e to the voltage of a
stabilizing law on a Kalman observer.  What the fit can learn depends only on the
voltage the motor got (the output-error fit plays it back, :mod:`.output_error`), and
what keeps the robot safe depends on it too: the unstable mode z = w . x of the voltage
plant obeys z' = lam z + u exactly (:mod:`equilibrist.analysis.null_controllable`).  For a
multisine e = sum_k a_k cos(w_k t + p_k) every signal of the (linear, sampled) closed
loop is a sum of the same lines, so the design reduces to per-line numbers:

1. **Per-line gains** (:func:`line_gains`): the complex amplitude of the voltage u, of
   the null-controllable value lam (w . x) / u0 and of the tilt alpha per volt of
   excitation at each line, for every robot the tolerance allows (the loop of
   :func:`~.observer_loop.observer_loop_growth` with the excitation as its input).
2. **Per-line information** (:func:`line_information`): the Fisher information about
   the relative parameter changes that a line of unit voltage amplitude gives the
   multiple-shooting fit, in closed form.  In steady state the plant's sampled outputs
   are y_j = Re(G(z) U z^j), z = exp(i w T); over a segment the model output is that
   sinusoid plus the free response C A_d^j x0 of the segment's initial state, which the
   fit estimates.  So the information is that of dG/d theta U z^j with the free
   responses projected out, whitened by the sensor noise, summed over the segments.
   It agrees with the simulation-based information of the fit
   (:func:`~.output_error.information`) to a few per cent (tested) and costs
   milliseconds per robot.  A frequency-domain bound without the segments would not do:
   near the lightly damped swing of the robot on its cylinder (-0.0013 +- 2.69i 1/s for
   section 7) it claims a hundred times more than a 2 s segment can hold.
3. **Powers** (:func:`optimal_powers`): the share of the power per line that minimizes
   the largest relative standard error of the unknowns over every drawn robot, at the
   largest scale the RMS of u, of the null-controllable value and of alpha allow on
   every drawn robot (each against its limit).  A share :data:`FLAT_SHARE` of the power
   is spread evenly over all lines, so that no design rests on one or two lines (a
   robot not among the drawn ones, a model error).
4. **Phases** (:func:`low_crest_phases`): the limits are on peaks, not RMS, so the
   phases minimize the largest peak / limit of those signals over the drawn robots,
   starting from Schroeder's phases for the designed spectrum.
5. **Fade-in** (:func:`fade_in`): switched on at once, the lines start a transient of
   the lightly damped closed loop that doubled the peak null-controllable value in the
   first second; a raised-cosine ramp over a few seconds removes it.

The amplitude itself is then set, as for every excitation, by the nonlinear runs of
:func:`~.experiment.design_experiment` on the drawn robots.

What the design finds (docs/identification.md): most of the power goes to lines just
below the swing frequency (0.35-0.45 Hz for robots near section 7).  There the law
cancels most of the excitation - the plant moves a lot for little voltage - so the board
rocks on its cylinder (beta, alpha) while the voltage and the unstable mode stay small:
signal for free as far as the safety limits are concerned.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import minimize

from ..params import RobotParams

__all__ = [
    "FLAT_SHARE",
    "fade_in",
    "line_gains",
    "line_information",
    "linear_peaks",
    "low_crest_phases",
    "optimal_powers",
    "schroeder_phases",
    "synthesize",
]

#: Share of the excitation power spread evenly over all lines of the band (the rest is
#: placed by the optimization).  With 0.1-0.3 the worst expected error over robots
#: not among the drawn ones was within 20 % of the unconstrained optimum's, which put
#: everything on one or two lines.
FLAT_SHARE = 0.2
#: Relative step of the finite differences in the parameters.
_PARAM_STEP = 1e-6
#: Sharpness of the smooth maxima (log-sum-exp of the logarithms): a value 10 % below
#: the largest weighs exp(-20 ln(1/0.9)) = 0.12 of it.
_SHARPNESS = 20.0
#: Exponent of the p-norm that stands in for the peak in the phase optimization.
_PEAK_NORM = 16


def _sampled_plant(robot: RobotParams, period: float) -> tuple[NDArray, NDArray]:
    """A_d, B_d of the voltage plant with zero-order hold at ``period``."""
    from scipy.signal import cont2discrete

    from ..model.linear import voltage_state_space

    A, B = voltage_state_space(robot)
    Ad, Bd, _, _, _ = cont2discrete((A, B, np.eye(5), np.zeros((5, 1))), period)
    return Ad, Bd[:, 0]


_OUTPUTS = (0, 1, 4)  # alpha, beta, phi' of the reduced state


def _frequency_response(Ad: NDArray, Bd: NDArray, z: NDArray) -> NDArray[np.complex128]:
    """(alpha, beta, phi') per volt at the points z: (n, 3)."""
    eye = np.eye(Ad.shape[0])
    rhs = np.broadcast_to(Bd[:, None], (z.size, 5, 1))
    X = np.linalg.solve(z[:, None, None] * eye[None] - Ad[None], rhs)[..., 0]
    return X[:, _OUTPUTS]


def line_information(
    robot: RobotParams,
    freqs: ArrayLike,
    *,
    rate: float,
    sensor_std: ArrayLike,
    free: tuple[str, ...],
    segment_samples: int,
    segments: int,
) -> NDArray[np.float64]:
    """Fisher information per line of unit voltage amplitude (see the module), whitened.

    Parameters
    ----------
    robot
        The robot the run is on (its linear voltage plant, (3.1) + (4.2)).
    freqs
        Line frequencies, Hz, (n,).
    rate
        Control rate, Hz (the voltage is held over each sample).
    sensor_std
        White noise of the measured alpha, beta (rad) and phi' (rad/s).
    free
        The unknowns: the information is about their relative changes.
    segment_samples, segments
        Samples per shooting segment (L) and number of segments (K).

    Returns
    -------
    ndarray, shape (n, len(free), len(free))
        Information of the whole run (K segments) about the relative changes, for a
        voltage line u_j = cos(w t_j + p) of amplitude 1 V (averaged over the phase).
    """
    T = 1.0 / float(rate)
    w = 2.0 * math.pi * np.asarray(freqs, dtype=float)
    z = np.exp(1j * w * T)
    inv_std = 1.0 / np.maximum(np.asarray(sensor_std, dtype=float), 1e-12)
    Ad, Bd = _sampled_plant(robot, T)
    g0 = _frequency_response(Ad, Bd, z)
    D = np.empty((w.size, 3, len(free)), dtype=complex)
    for j, name in enumerate(free):
        value = getattr(robot, name)
        moved = replace(robot, **{name: value * (1.0 + _PARAM_STEP)})
        D[:, :, j] = (_frequency_response(*_sampled_plant(moved, T), z) - g0) / _PARAM_STEP
    L = int(segment_samples)
    # free responses of a segment's initial state, whitened: an orthonormal basis
    free_resp = np.empty((L, 3, 5))
    x = np.eye(5)
    for j in range(L):
        free_resp[j] = x[list(_OUTPUTS)]
        x = Ad @ x
    basis, _ = np.linalg.qr((free_resp * inv_std[None, :, None]).reshape(3 * L, 5))
    steps = np.exp(1j * np.outer(w, np.arange(L) * T))  # (n, L)
    Q = steps[:, :, None, None] * (D * inv_std[None, :, None])[:, None]  # (n, L, 3, p)
    Q = Q.reshape(w.size, 3 * L, len(free))
    Q = Q - basis[None] @ (basis.T[None] @ Q)
    info = np.einsum("nmi,nmj->nij", Q.real, Q.real) + np.einsum("nmi,nmj->nij", Q.imag, Q.imag)
    return 0.5 * int(segments) * info


def line_gains(robot: RobotParams, observer, freqs: ArrayLike) -> NDArray[np.complex128]:
    """Complex amplitude per volt of excitation of (u, lam (w . x) / u0, alpha): (3, n).

    The sampled closed loop of ``robot`` under ``observer``'s law (an
    :class:`~equilibrist.sim.controllers.ObserverFeedback` designed on another robot)
    with the excitation e_j added to the voltage and told to the observer
    (:class:`~equilibrist.sim.excitation.ExcitedController`), in steady state.
    """
    from ..analysis.null_controllable import unstable_voltage_mode
    from .observer_loop import loop_input, loop_matrix

    Z = loop_matrix(robot, observer)
    b, c_u = loop_input(robot, observer)
    lam, wv = unstable_voltage_mode(robot)
    z = np.exp(2j * math.pi * np.asarray(freqs, dtype=float) * observer.period)
    eye = np.eye(10)
    rhs = np.broadcast_to(b[:, None], (z.size, 10, 1))
    X = np.linalg.solve(z[:, None, None] * eye[None] - Z[None], rhs)[..., 0]
    u = X @ c_u + 1.0
    nc = lam * (X[:, :5] @ wv) / robot.u0
    return np.array([u, nc, X[:, 0]])


def linear_peaks(robots, observer, excitation: ArrayLike) -> NDArray[np.float64]:
    """Peaks of |u|, |lam (w . x) / u0| and |alpha| along a run, per robot: (R, 3).

    The sampled linear closed loop of each robot under ``observer``'s law (the loop of
    :func:`line_gains`) from rest, stepped through the whole ``excitation`` (fade-in
    and switch-on transients included), all robots at once.  It matched the nonlinear
    loop's peaks to 0.2 % on the identification runs (tested): fast enough to check the
    limits on hundreds of robots drawn from the tolerance, where the nonlinear runs of
    :func:`~.experiment.design_experiment` check a few.
    """
    from ..analysis.null_controllable import unstable_voltage_mode
    from .observer_loop import loop_input, loop_matrix

    robots = list(robots)
    Z = np.array([loop_matrix(r, observer) for r in robots])
    bc = [loop_input(r, observer) for r in robots]
    b = np.array([x[0] for x in bc])
    c_u = np.array([x[1] for x in bc])
    c_nc = np.zeros_like(c_u)
    for i, r in enumerate(robots):
        lam, wv = unstable_voltage_mode(r)
        c_nc[i, :5] = lam * wv / r.u0
    e = np.asarray(excitation, dtype=float)
    # sample j: the state before the step; u_j = c_u . s_j + e_j, s_{j+1} = Z s_j + b e_j
    s = np.zeros((len(robots), 10))
    peak = np.zeros((len(robots), 3))
    Zt = np.ascontiguousarray(Z.transpose(0, 2, 1))
    for ej in e:
        u = np.einsum("ri,ri->r", c_u, s) + ej
        nc = np.einsum("ri,ri->r", c_nc, s)
        np.maximum(peak, np.abs(np.column_stack([u, nc, s[:, 0]])), out=peak)
        s = np.einsum("ri,rij->rj", s, Zt) + b * ej
    return peak


def _smooth_max_log(values: NDArray) -> tuple[float, NDArray]:
    """Smooth maximum of log(values) and its gradient with respect to the values."""
    x = np.log(values.ravel())
    m = x.max()
    e = np.exp(_SHARPNESS * (x - m))
    s = e.sum()
    weights = (e / s) / values.ravel()
    return float(m + math.log(s) / _SHARPNESS), weights.reshape(values.shape)


def optimal_powers(
    info: NDArray[np.float64],
    cost: NDArray[np.float64],
    *,
    flat_share: float | None = None,
) -> NDArray[np.float64]:
    """Squared amplitudes of the lines that minimize the worst relative standard error.

    Parameters
    ----------
    info
        Information per unit squared excitation amplitude, per robot and line,
        (R, n, p, p) (:func:`line_information` times |u gain|^2).
    cost
        Mean square per unit squared excitation amplitude of each limited signal,
        divided by its limit squared, per robot: (R, C, n) (|gain|^2 / 2 / limit^2).
    flat_share
        Share of the power spread evenly over the lines (None: :data:`FLAT_SHARE`).

    Returns
    -------
    ndarray, shape (n,)
        Squared amplitudes a_k^2 at which the largest RMS / limit over robots and
        signals is 1.

    The criterion: the smooth maximum over robots r and unknowns i of the variance
    (F_r^-1)_ii, F_r = sum_k a_k^2 info[r, k], with the amplitudes scaled to the limits;
    in the share s of the free part (softmax of q), a_k^2 = ((1 - f) s_k + f / n) / c,
    c = max_{r,c} sum_k ((1 - f) s_k + f / n) cost[r, c, k].  Minimized over q by
    L-BFGS with the exact gradient, from the flat spectrum and from two seeded starts.
    """
    n = info.shape[1]
    f = FLAT_SHARE if flat_share is None else float(flat_share)

    def shares(q: NDArray) -> tuple[NDArray, NDArray]:
        e = np.exp(q - q.max())
        s = e / e.sum()
        return (1.0 - f) * s + f / n, s

    def objective(q: NDArray) -> tuple[float, NDArray]:
        x, s = shares(q)
        F = np.einsum("k,rkij->rij", x, info)
        try:
            Finv = np.linalg.inv(F)
        except np.linalg.LinAlgError:
            return 1e6, np.zeros_like(q)
        var = np.einsum("rii->ri", Finv)
        if np.any(var <= 0) or not np.all(np.isfinite(var)):
            return 1e6, np.zeros_like(q)
        load = np.einsum("k,rck->rc", x, cost)
        a, wa = _smooth_max_log(var)
        b, wb = _smooth_max_log(load)
        # d var_ri / d x_k = -(Finv info_k Finv)_ii
        dvar = -np.einsum("rij,rkjl,rli->rik", Finv, info, Finv)
        g_x = np.einsum("ri,rik->k", wa, dvar) + np.einsum("rc,rck->k", wb, cost)
        g_s = (1.0 - f) * g_x
        return a + b, s * (g_s - s @ g_s)

    best = None
    rng = np.random.default_rng(0)
    for q0 in (np.zeros(n), rng.normal(0.0, 1.0, n), rng.normal(0.0, 1.0, n)):
        res = minimize(objective, q0, jac=True, method="L-BFGS-B", options={"maxiter": 2000})
        if best is None or res.fun < best.fun:
            best = res
    x, _ = shares(best.x)
    return x / np.max(np.einsum("k,rck->rc", x, cost))


def schroeder_phases(powers: ArrayLike) -> NDArray[np.float64]:
    """Schroeder's phases for lines of the given powers (his formula for a non-flat
    spectrum: p_k = -2 pi sum_{l<k} (k - l) P_l / sum P; equal powers give the
    -pi k (k - 1) / N of :func:`~equilibrist.sim.excitation.multisine`)."""
    P = np.asarray(powers, dtype=float)
    P = P / P.sum()
    k = np.arange(P.size)
    return np.array([-2.0 * math.pi * np.sum((j - k[:j]) * P[:j]) for j in range(P.size)])


def low_crest_phases(
    freqs: ArrayLike,
    amplitudes: ArrayLike,
    gains: NDArray[np.complex128],
    times: ArrayLike,
    *,
    iterations: int = 200,
) -> tuple[NDArray[np.float64], float, float]:
    """Phases that lower the largest peak of the limited signals (see the module).

    Parameters
    ----------
    freqs, amplitudes
        Lines (Hz) and their excitation amplitudes, (n,).
    gains
        Complex gain of each limited signal, divided by its limit, per line: (S, n).
    times
        Where the peaks are taken, s (one period of the multisine suffices).

    Returns
    -------
    (phases, before, after)
        The phases and the largest |signal| / limit with Schroeder's phases and with
        these.
    """
    f = np.asarray(freqs, dtype=float)
    a = np.asarray(amplitudes, dtype=float)
    arg = 2.0 * math.pi * np.outer(f, np.asarray(times, dtype=float))
    cos, sin = np.cos(arg), np.sin(arg)
    A = gains * a[None, :]
    p = _PEAK_NORM

    def signals(phases: NDArray) -> tuple[NDArray, NDArray]:
        c = A * np.exp(1j * phases)[None, :]
        return c.real @ cos - c.imag @ sin, c

    def objective(phases: NDArray) -> tuple[float, NDArray]:
        s, c = signals(phases)
        m = np.abs(s).max()
        r = np.abs(s) / m
        norm = np.sum(r**p) ** (1.0 / p)
        w = np.sign(s) * r ** (p - 1) / norm ** (p - 1)  # d norm / d |s|, per sample
        # d s / d phase_k = -Im(c_k) cos - Re(c_k) sin
        g = -np.einsum("sk,kt,st->k", c.imag, cos, w) - np.einsum("sk,kt,st->k", c.real, sin, w)
        return float(m * norm), g

    start = schroeder_phases(a**2)
    res = minimize(objective, start, jac=True, method="L-BFGS-B", options={"maxiter": iterations})
    before = float(np.abs(signals(start)[0]).max())
    after = float(np.abs(signals(res.x)[0]).max())
    if after >= before:
        return start, before, before
    return np.mod(res.x, 2.0 * math.pi), before, after


def fade_in(n: int, *, rate: float, seconds: float) -> NDArray[np.float64]:
    """Raised-cosine ramp from 0 to 1 over ``seconds``, then 1: ``n`` samples at ``rate``.

    Examples
    --------
    >>> fade_in(5, rate=1.0, seconds=2.0).round(12).tolist()
    [0.0, 0.5, 1.0, 1.0, 1.0]
    """
    t = np.arange(int(n)) / float(rate)
    if seconds <= 0:
        return np.ones(t.size)
    x = np.clip(t / float(seconds), 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(math.pi * x)


def synthesize(
    n: int, *, rate: float, freqs: ArrayLike, amplitudes: ArrayLike, phases: ArrayLike
) -> NDArray[np.float64]:
    """sum_k a_k cos(2 pi f_k t + p_k) at ``n`` samples of ``rate`` Hz."""
    t = np.arange(int(n)) / float(rate)
    f = np.asarray(freqs, dtype=float)
    arg = 2.0 * math.pi * f[:, None] * t[None, :] + np.asarray(phases, dtype=float)[:, None]
    return np.asarray(amplitudes, dtype=float) @ np.cos(arg)
