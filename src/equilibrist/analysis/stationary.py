"""Stationary motions and the harmonic transfer manoeuvre of section 1, eqs. (1.6)-(1.11).

Section 1 of Golubev (2002) lists four regimes obtained by choosing the flywheel
acceleration phi'' appropriately:

1. ``alpha = const`` (alpha' = 0): beta'' = -g c sin(alpha) / (R a'_bb(alpha)) is constant,
   and the first equation of (1.6) is the *consistency condition* that fixes phi''.
2. ``alpha = 0``: beta'' = 0 and phi'' = -g c beta / (R a_alphaphi).
3. ``alpha = beta = 0, phi' = const`` with Q = 0: a stationary motion (an equilibrium of
   the reduced state, phi being cyclic).
4. The harmonic transfer alpha'' + omega^2 alpha = 0 (1.9) from alpha0 to -alpha0, with
   the linear beta law (1.10) and the increment formula (1.11).

Every regime is turned into a motor voltage u through the drive law Q = c1 u - c2 phi'
(4.1), ``u = (Q + c2 phi') / c1``, and checked by integrating the full nonlinear model
:mod:`equilibrist.model.dynamics` under that voltage.  No saturation is applied: the peak
voltage is *reported* so that the caller can compare it with u0 (12 V for the section 7
robot).

Notes
-----
Two identities make the linear law transparent: k = b + c, so ``2k + e = a_alphabeta``,
and ``4c + e = a_betabeta`` (2.2).  The linearized (1.8) used for (1.10) is therefore
exactly the second row of the linear system (2.1).

Checked against the full model (section 7 robot, flywheel starting at rest):

* (1.11) is correct as printed; with beta0 = beta'0 = 0 its relative error is
  0.28 alpha0^2 (omega = 2) ... 0.30 alpha0^2 (omega = 20), i.e. O(alpha0^2), because
  (1.8) is odd in (alpha, beta).  :func:`beta_increment_corrected` adds the third-order
  terms, which (1.11) omits, including a beta0 alpha0^2 term.
* The transfer costs a lot of voltage: from rest, about 470 V per radian of alpha0 at
  the best frequency omega ~ 6-7 rad/s, so |u| <= 12 V allows only alpha0 ~ 0.025 rad.

References
----------
Yu. F. Golubev, "Robot-equilibrist", Keldysh Institute preprint, 2002, sect. 1.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..model import dynamics
from ..params import RobotParams

__all__ = [
    "AlphaConstMode",
    "ManoeuvreResult",
    "ModeSimulation",
    "alpha_const_beta_ddot",
    "alpha_const_mode",
    "alpha_const_phi_ddot",
    "alpha_zero_mode",
    "alpha_zero_phi_ddot",
    "beta_gain",
    "beta_increment_approx",
    "beta_increment_corrected",
    "beta_increment_nonlinear",
    "beta_linear_law",
    "computed_torque",
    "harmonic_alpha",
    "manoeuvre_error_table",
    "simulate_alpha_const_mode",
    "simulate_manoeuvre",
    "stationary_state",
    "stationary_voltage",
]

#: Default integrator tolerances.  rtol = 1e-10 is what the checks of this module are
#: sized for; atol is small enough that angles of order 1e-3 rad keep ~9 digits.
RTOL = 1e-10
ATOL = 1e-13


def _coeffs(params: RobotParams, alpha: ArrayLike, beta: ArrayLike) -> tuple[NDArray, ...]:
    """a'_aa, a'_ab, a'_bb and I of (1.4), (1.6) at (alpha, beta)."""
    return dynamics.configuration_coefficients(params, alpha, beta)


def _voltage(params: RobotParams, Q: ArrayLike, phi_dot: ArrayLike) -> NDArray:
    """Invert the drive law (4.1): u = (Q + c2 phi') / c1 (floats stay floats)."""
    if isinstance(Q, float) and isinstance(phi_dot, float):
        return (Q + params.c2 * phi_dot) / params.c1
    return (np.asarray(Q, dtype=float) + params.c2 * np.asarray(phi_dot, dtype=float)) / params.c1


def _integrate(
    params: RobotParams,
    x0: ArrayLike,
    t_span: tuple[float, float],
    voltage: Callable[[float, NDArray], float],
    t_eval: ArrayLike | None,
    rtol: float,
    atol: float,
) -> tuple[NDArray, NDArray, NDArray]:
    """Integrate the full model (1.6)+(4.1) under ``u = voltage(t, x)``.

    Returns ``(t, x, u)`` with ``x`` of shape ``(n, 6)``.  DOP853 is used because the
    checks here need ~1e-10 accuracy on smooth solutions.
    """

    from scipy.integrate import solve_ivp  # here: the computed torque needs no scipy

    def f(t: float, x: NDArray) -> NDArray:
        return dynamics.rhs(params, x, voltage(t, x))

    sol = solve_ivp(
        f,
        t_span,
        np.asarray(x0, dtype=float),
        method="DOP853",
        rtol=rtol,
        atol=atol,
        t_eval=None if t_eval is None else np.asarray(t_eval, dtype=float),
        dense_output=False,
    )
    if not sol.success:  # pragma: no cover - not seen on these smooth problems
        raise RuntimeError(f"integration failed: {sol.message}")
    x = sol.y.T
    u = np.array([voltage(float(t), xi) for t, xi in zip(sol.t, x, strict=True)])
    return sol.t, x, u


# --------------------------------------------------------------------------- computed torque
def computed_torque(
    params: RobotParams, state: ArrayLike, alpha_ddot: float
) -> tuple[float, float, float, float]:
    """Flywheel input that makes the full model (1.6) produce a prescribed alpha''.

    With alpha'' given, the second equation of (1.6) (equivalently (1.7)/(1.8)) fixes
    beta''; the first one, the consistency condition, fixes phi''; the third gives Q and
    (4.1) the voltage.

    Parameters
    ----------
    params : RobotParams
        Robot parameters.
    state : array_like, shape (6,)
        ``(alpha, beta, phi, alpha', beta', phi')``.
    alpha_ddot : float
        Desired alpha''.

    Returns
    -------
    beta_ddot, phi_ddot, Q, u : float
        beta'' and phi'' of (1.7), the generalized force Q = a_ap alpha'' + a_pp phi''
        (third eq. of (1.6)) and the voltage u = (Q + c2 phi') / c1 (4.1).
    """
    p = params
    alpha, beta, _, da, db, dphi = (float(v) for v in np.asarray(state, dtype=float))
    a_aa, a_ab, a_bb, I = (float(v) for v in _coeffs(p, alpha, beta))
    sa = math.sin(alpha)
    # second eq. of (1.7)
    beta_ddot = (
        a_ab * alpha_ddot
        + (p.c * beta - I) * da**2
        + 2.0 * p.c * da * db * sa
        - p.g * p.c / p.R * sa
    ) / a_bb
    # first eq. of (1.7): the consistency condition
    phi_ddot = (
        -a_aa * alpha_ddot
        + a_ab * beta_ddot
        + I * (da**2 + p.g / p.R)
        - 2.0 * p.c * (beta + sa) * da * db
    ) / p.a_alphaphi
    Q = p.a_alphaphi * alpha_ddot + p.a_phiphi * phi_ddot
    u = float(_voltage(p, Q, dphi))
    return beta_ddot, phi_ddot, Q, u


# --------------------------------------------------------------------------- cases 1 and 2
def alpha_const_beta_ddot(params: RobotParams, alpha: float) -> float:
    """beta'' of the ``alpha = const`` mode (sect. 1, case 1).

    beta'' = -g c sin(alpha) / (R a'_bb(alpha)), a'_bb = 2c(1 + cos alpha) + e (1.4).
    a'_bb does not depend on beta, so beta'' is an exact constant: beta(t) is a parabola
    without any small-angle approximation.
    """
    p = params
    a_bb = 2.0 * p.c * (1.0 + math.cos(alpha)) + p.e
    return -p.g * p.c * math.sin(alpha) / (p.R * a_bb)


def alpha_const_phi_ddot(params: RobotParams, alpha: float, beta: ArrayLike) -> NDArray:
    """Flywheel acceleration fixed by the consistency condition of case 1 (sect. 1).

    From the first eq. of (1.6) with alpha'' = alpha' = 0:
    ``-a'_ab beta'' = -a_ap phi'' + (g/R) I``, i.e.
    ``phi'' = [(g/R) I + a'_ab beta''] / a_alphaphi``.

    Both a'_ab = k(1 + cos a) + c beta sin a + e and I = b sin a - c beta cos a depend on
    beta, so phi'' is *not* constant along the mode: it is affine in beta(t), hence a
    quadratic polynomial in t.
    """
    p = params
    _, a_ab, _, I = _coeffs(p, alpha, beta)
    return (p.g / p.R * I + a_ab * alpha_const_beta_ddot(p, alpha)) / p.a_alphaphi


@dataclass(frozen=True)
class AlphaConstMode:
    """The ``alpha = const`` mode (cases 1 and 2 of sect. 1) sampled at times ``t``.

    Attributes
    ----------
    t, beta, beta_dot, phi, phi_dot, phi_ddot, Q, u : ndarray
        Time (from the start of the mode), beta, beta', phi, phi', phi'', Q and u.
    alpha : float
        The constant board angle.
    beta_ddot : float
        The constant beta''.
    """

    t: NDArray
    alpha: float
    beta_ddot: float
    beta: NDArray
    beta_dot: NDArray
    phi: NDArray
    phi_dot: NDArray
    phi_ddot: NDArray
    Q: NDArray
    u: NDArray

    def state(self) -> NDArray:
        """The model state ``(alpha, beta, phi, 0, beta', phi')``, shape ``(n, 6)``."""
        n = self.t.shape[0]
        return np.column_stack(
            [np.full(n, self.alpha), self.beta, self.phi, np.zeros(n), self.beta_dot, self.phi_dot]
        )


def alpha_const_mode(
    params: RobotParams,
    alpha: float,
    t: ArrayLike,
    beta0: float = 0.0,
    beta_dot0: float = 0.0,
    phi0: float = 0.0,
    phi_dot0: float = 0.0,
) -> AlphaConstMode:
    """Closed-form ``alpha = const`` mode (sect. 1, case 1) and its feed-forward voltage.

    beta(t) = beta0 + beta'0 t + beta'' t^2/2 with beta'' of :func:`alpha_const_beta_ddot`.
    The consistency condition gives ``a_ap phi'' = A0 + A1 beta(t)`` with
    ``A0 = (g/R) b sin a + beta'' (k(1 + cos a) + e)`` and
    ``A1 = c (beta'' sin a - (g/R) cos a)``, which is integrated exactly for phi', phi.
    Since alpha'' = 0, the third eq. of (1.6) gives Q = a_pp phi'' and (4.1)
    u = (Q + c2 phi') / c1.

    Parameters
    ----------
    params : RobotParams
        Robot parameters.
    alpha : float
        The constant board angle, rad.
    t : array_like
        Times since the start of the mode, s.
    beta0, beta_dot0, phi0, phi_dot0 : float
        Initial beta, beta', phi, phi'.

    Returns
    -------
    AlphaConstMode

    Notes
    -----
    phi' grows like t^3 when beta'' != 0 (like t^2 when alpha = 0, beta'0 != 0), so the
    back-EMF part c2 phi' / c1 of the voltage grows without bound: the mode can only be
    held for a limited time with |u| <= u0.
    """
    p = params
    t = np.asarray(t, dtype=float)
    sa, ca = math.sin(alpha), math.cos(alpha)
    bdd = alpha_const_beta_ddot(p, alpha)
    beta = beta0 + beta_dot0 * t + 0.5 * bdd * t**2
    beta_dot = beta_dot0 + bdd * t
    A0 = (p.g / p.R * p.b * sa + bdd * (p.k * (1.0 + ca) + p.e)) / p.a_alphaphi
    A1 = p.c * (bdd * sa - p.g / p.R * ca) / p.a_alphaphi
    phi_ddot = A0 + A1 * beta
    # integrals of beta(t): int_0^t beta, and int_0^t int_0^s beta
    int1 = beta0 * t + beta_dot0 * t**2 / 2.0 + bdd * t**3 / 6.0
    int2 = beta0 * t**2 / 2.0 + beta_dot0 * t**3 / 6.0 + bdd * t**4 / 24.0
    phi_dot = phi_dot0 + A0 * t + A1 * int1
    phi = phi0 + phi_dot0 * t + A0 * t**2 / 2.0 + A1 * int2
    Q = p.a_phiphi * phi_ddot
    u = _voltage(p, Q, phi_dot)
    return AlphaConstMode(
        t=t,
        alpha=float(alpha),
        beta_ddot=bdd,
        beta=beta,
        beta_dot=beta_dot,
        phi=phi,
        phi_dot=phi_dot,
        phi_ddot=phi_ddot,
        Q=Q,
        u=u,
    )


def alpha_zero_phi_ddot(params: RobotParams, beta: ArrayLike) -> NDArray:
    """phi'' = -g c beta / (R a_alphaphi) of the ``alpha = 0`` mode (sect. 1, case 2)."""
    p = params
    return -p.g * p.c * np.asarray(beta, dtype=float) / (p.R * p.a_alphaphi)


def alpha_zero_mode(
    params: RobotParams,
    t: ArrayLike,
    beta0: float = 0.0,
    beta_dot0: float = 0.0,
    phi0: float = 0.0,
    phi_dot0: float = 0.0,
) -> AlphaConstMode:
    """The ``alpha = 0`` mode (sect. 1, case 2): beta'' = 0, phi'' = -g c beta/(R a_ap).

    The board stays horizontal and slides uniformly, beta = beta0 + beta'0 t; this is
    :func:`alpha_const_mode` at alpha = 0 (there A0 = 0, A1 = -g c/(R a_ap)).
    """
    return alpha_const_mode(params, 0.0, t, beta0, beta_dot0, phi0, phi_dot0)


@dataclass(frozen=True)
class ModeSimulation:
    """Full nonlinear simulation of an ``alpha = const`` mode next to its closed form.

    Attributes
    ----------
    t : ndarray
        Sample times, s.
    state : ndarray, shape (n, 6)
        Simulated ``(alpha, beta, phi, alpha', beta', phi')``.
    u : ndarray
        Voltage applied, V.
    mode : AlphaConstMode
        The closed-form mode at the same times.
    alpha_error : float
        max |alpha(t) - alpha| over the run, rad.
    beta_error : float
        max |beta(t) - beta_mode(t)| over the run, rad.
    """

    t: NDArray
    state: NDArray
    u: NDArray
    mode: AlphaConstMode
    alpha_error: float
    beta_error: float


def simulate_alpha_const_mode(
    params: RobotParams,
    alpha: float,
    t_end: float,
    beta0: float = 0.0,
    beta_dot0: float = 0.0,
    phi_dot0: float = 0.0,
    *,
    closed_loop: bool = False,
    n_eval: int = 201,
    rtol: float = RTOL,
    atol: float = ATOL,
) -> ModeSimulation:
    """Integrate the full model (1.6)+(4.1) under the case-1 feed-forward voltage.

    Parameters
    ----------
    params : RobotParams
        Robot parameters.
    alpha : float
        The constant board angle, rad (0 gives case 2).
    t_end : float
        Duration, s.
    beta0, beta_dot0, phi_dot0 : float
        Initial conditions; alpha' = 0 and phi = 0 initially.
    closed_loop : bool, optional
        False (default): the open-loop time function u(t) of :func:`alpha_const_mode`.
        The mode is unstable (the upright robot with a prescribed torque has a real
        root of about +3.4 1/s for the section 7 robot), so integration error grows
        like exp(3.4 t) and only short runs stay on the mode to ~1e-8.  True: the
        computed-torque voltage :func:`computed_torque` with alpha'' = 0 evaluated on the
        simulated state, which holds alpha exactly for any duration.
    n_eval : int, optional
        Number of output samples.
    rtol, atol : float, optional
        solve_ivp tolerances.

    Returns
    -------
    ModeSimulation
    """
    t_eval = np.linspace(0.0, t_end, n_eval)
    x0 = np.array([alpha, beta0, 0.0, 0.0, beta_dot0, phi_dot0])
    if closed_loop:

        def voltage(t: float, x: NDArray) -> float:
            return computed_torque(params, x, 0.0)[3]
    else:

        def voltage(t: float, x: NDArray) -> float:
            return float(alpha_const_mode(params, alpha, t, beta0, beta_dot0, 0.0, phi_dot0).u)

    t, x, u = _integrate(params, x0, (0.0, t_end), voltage, t_eval, rtol, atol)
    mode = alpha_const_mode(params, alpha, t, beta0, beta_dot0, 0.0, phi_dot0)
    return ModeSimulation(
        t=t,
        state=x,
        u=u,
        mode=mode,
        alpha_error=float(np.max(np.abs(x[:, 0] - alpha))),
        beta_error=float(np.max(np.abs(x[:, 1] - mode.beta))),
    )


# --------------------------------------------------------------------------- case 3
def stationary_voltage(params: RobotParams, phi_dot: ArrayLike) -> NDArray:
    """Voltage that keeps Q = 0 at flywheel speed phi' (sect. 1, case 3).

    Q = c1 u - c2 phi' = 0 (4.1) requires u = c2 phi' / c1: the motor must be driven
    just to cancel its own back-EMF/damping, so a spinning flywheel is "free" (Q = 0)
    only under this voltage, not at u = 0 (unless c2 = 0).
    """
    return params.c2 * np.asarray(phi_dot, dtype=float) / params.c1


def stationary_state(phi_dot: float, phi: float = 0.0) -> NDArray:
    """The stationary motion alpha = beta = 0, alpha' = beta' = 0, phi' = const (case 3)."""
    return np.array([0.0, 0.0, phi, 0.0, 0.0, phi_dot])


# --------------------------------------------------------------------------- case 4
def harmonic_alpha(
    t: ArrayLike, alpha0: float, omega: float, t0: float = 0.0
) -> tuple[NDArray, NDArray, NDArray]:
    """alpha, alpha', alpha'' of (1.9) with alpha(t0) = alpha0, alpha'(t0) = 0."""
    s = omega * (np.asarray(t, dtype=float) - t0)
    a = alpha0 * np.cos(s)
    return a, -alpha0 * omega * np.sin(s), -(omega**2) * a


def beta_gain(params: RobotParams, omega: float) -> float:
    """K = (g c/(R omega^2) + 2k + e) / (4c + e), the alpha-to-beta gain of (1.10).

    Derivation (checked): the linearized (1.8) is (4c + e) beta'' = -(gc/R) alpha
    + (2k + e) alpha''; with alpha = -alpha''/omega^2 from (1.9),
    beta'' = K alpha'', so beta = K alpha + C1 (t - t0) + C0 -- the paper's sign.
    """
    p = params
    return (p.g * p.c / (p.R * omega**2) + 2.0 * p.k + p.e) / (4.0 * p.c + p.e)


def beta_linear_law(
    params: RobotParams,
    t: ArrayLike,
    alpha0: float,
    omega: float,
    beta0: float = 0.0,
    beta_dot0: float = 0.0,
    t0: float = 0.0,
) -> NDArray:
    """beta(t) of the linear law (1.10).

    beta - beta0 = K (alpha - alpha0) + (t - t0) beta'0, with alpha(t) of (1.9) and K of
    :func:`beta_gain`; C1 = beta'0 because alpha'(t0) = 0.
    """
    t = np.asarray(t, dtype=float)
    a, _, _ = harmonic_alpha(t, alpha0, omega, t0)
    return beta0 + beta_gain(params, omega) * (a - alpha0) + (t - t0) * beta_dot0


def beta_increment_approx(
    params: RobotParams, alpha0: float, omega: float, beta_dot0: float = 0.0
) -> float:
    """Approximate beta increment over the transfer alpha0 -> -alpha0, eq. (1.11).

    beta(t1) - beta0 = -2 alpha0 K + pi beta'0 / omega, t1 - t0 = pi/omega, K of (1.10).
    """
    return -2.0 * alpha0 * beta_gain(params, omega) + math.pi * beta_dot0 / omega


def beta_increment_corrected(
    params: RobotParams,
    alpha0: float,
    omega: float,
    beta_dot0: float = 0.0,
    beta0: float = 0.0,
) -> float:
    """(1.11) plus the next-order terms of the nonlinear (1.8) (not in the paper).

    (1.8) is linear in beta with coefficients even in alpha, and its forcing is odd in
    alpha, so the exact increment has the structure F(alpha0) + beta0 G(alpha0) +
    beta'0 H(alpha0) with F odd and G, H even.  Expanding (1.8) to third order about
    the linear solution (1.10) and integrating over t1 - t0 = pi/omega gives::

        beta(t1) - beta0 = -2 K alpha0 + pi beta'0 / omega            (1.11)
                           + C3 alpha0^3
                           + pi^2 c / (4 (4c + e)) * beta0 alpha0^2
                           + pi c (3 + pi^2) / (12 omega (4c + e)) * beta'0 alpha0^2
                           + O(alpha0^5, beta0 alpha0^4, beta'0 alpha0^4),

        C3 = -(A + B g / (R omega^2)) / (108 (4c + e)^2),
        A  = 48 b (4c + e) + 144 c e + 27 pi^2 c (2k + e) - 48 c k - 84 e k,
        B  = (32 + 27 pi^2) c^2 - 28 c e.

    For the section 7 robot C3 / (-2K) = 0.277 (omega = 2) ... 0.300 (omega = 20), the
    relative error of (1.11) for beta0 = beta'0 = 0.
    """
    p = params
    b, c, e, k = p.b, p.c, p.e, p.k
    abb = 4.0 * c + p.e
    pi2 = math.pi**2
    A = (
        48.0 * b * abb
        + 144.0 * c * e
        + 27.0 * pi2 * c * (2.0 * k + e)
        - 48.0 * c * k
        - 84.0 * e * k
    )
    B = (32.0 + 27.0 * pi2) * c**2 - 28.0 * c * e
    C3 = -(A + B * p.g / (p.R * omega**2)) / (108.0 * abb**2)
    a2 = alpha0**2
    return (
        beta_increment_approx(p, alpha0, omega, beta_dot0)
        + C3 * alpha0**3
        + pi2 * c / (4.0 * abb) * beta0 * a2
        + math.pi * c * (3.0 + pi2) / (12.0 * omega * abb) * beta_dot0 * a2
    )


@dataclass(frozen=True)
class ManoeuvreResult:
    """Full nonlinear simulation of the harmonic transfer (1.9) under computed torque.

    Attributes
    ----------
    t : ndarray
        Sample times, s (t0 ... t0 + pi/omega).
    state : ndarray, shape (n, 6)
        Simulated ``(alpha, beta, phi, alpha', beta', phi')``.
    u : ndarray
        Voltage, V, along the run (not clipped).
    beta_increment : float
        beta(t1) - beta0.
    alpha_end : float
        alpha(t1); equals -alpha0 up to integration error.
    u_peak : float
        max |u| over the ``n_eval`` output samples, V; compare with ``params.u0``.
    phi_dot_peak : float
        max |phi'| over the run, rad/s.
    """

    t: NDArray
    state: NDArray
    u: NDArray
    beta_increment: float
    alpha_end: float
    u_peak: float
    phi_dot_peak: float


def simulate_manoeuvre(
    params: RobotParams,
    alpha0: float,
    omega: float,
    beta_dot0: float = 0.0,
    beta0: float = 0.0,
    phi_dot0: float = 0.0,
    *,
    t0: float = 0.0,
    n_eval: int = 201,
    rtol: float = RTOL,
    atol: float = ATOL,
) -> ManoeuvreResult:
    """Simulate the transfer alpha0 -> -alpha0 of (1.9)-(1.11) on the full model.

    The voltage is the closed computed torque: at each instant alpha''_des = -omega^2
    alpha (1.9) is evaluated on the *simulated* state, beta'' and phi'' are solved from
    the first two equations of the nonlinear (1.6), Q from the third and
    u = (Q + c2 phi')/c1 from (4.1) (:func:`computed_torque`).  The full model then has
    alpha'' = -omega^2 alpha exactly, so alpha follows alpha0 cos(omega (t - t0)) up to
    integration error and the unstable beta dynamics are driven by the true nonlinear
    (1.8).  (An open-loop u(t) precomputed along the ideal trajectory would drift away
    exponentially because the plant is unstable; the closed version is what a
    simulation, or a robot, can follow.)

    Parameters
    ----------
    params : RobotParams
        Robot parameters.
    alpha0 : float
        Initial board angle, rad; alpha'(t0) = 0.
    omega : float
        Frequency of (1.9), rad/s; the manoeuvre lasts pi/omega.
    beta_dot0, beta0, phi_dot0 : float, optional
        Initial beta', beta and flywheel speed (the flywheel starts at rest by default).
    t0 : float, optional
        Start time.
    n_eval : int, optional
        Number of output samples (u_peak is taken over them).
    rtol, atol : float, optional
        solve_ivp tolerances.

    Returns
    -------
    ManoeuvreResult
    """
    if omega <= 0.0:
        raise ValueError(f"`omega` must be > 0, got {omega!r}")
    t1 = t0 + math.pi / omega
    x0 = np.array([alpha0, beta0, 0.0, 0.0, beta_dot0, phi_dot0])
    w2 = omega**2

    def voltage(t: float, x: NDArray) -> float:
        return computed_torque(params, x, -w2 * x[0])[3]

    t, x, u = _integrate(params, x0, (t0, t1), voltage, np.linspace(t0, t1, n_eval), rtol, atol)
    return ManoeuvreResult(
        t=t,
        state=x,
        u=u,
        beta_increment=float(x[-1, 1] - beta0),
        alpha_end=float(x[-1, 0]),
        u_peak=float(np.max(np.abs(u))),
        phi_dot_peak=float(np.max(np.abs(x[:, 5]))),
    )


def beta_increment_nonlinear(
    params: RobotParams,
    alpha0: float,
    omega: float,
    beta_dot0: float = 0.0,
    beta0: float = 0.0,
    phi_dot0: float = 0.0,
    *,
    rtol: float = RTOL,
    atol: float = ATOL,
) -> float:
    """beta(t1) - beta0 over t1 - t0 = pi/omega from the full nonlinear model.

    The nonlinear counterpart of (1.11); see :func:`simulate_manoeuvre`.  Unlike (1.11)
    it depends (at second order in alpha0) on beta0, through the c beta [...] term of
    (1.8); the flywheel speed phi'0 changes only the voltage, not beta.
    """
    res = simulate_manoeuvre(
        params, alpha0, omega, beta_dot0, beta0, phi_dot0, n_eval=2, rtol=rtol, atol=atol
    )
    return res.beta_increment


def manoeuvre_error_table(
    params: RobotParams,
    alpha0s: Sequence[float],
    omegas: Sequence[float],
    beta_dot0: float = 0.0,
    beta0: float = 0.0,
) -> list[dict[str, float]]:
    """Compare (1.11) with the full nonlinear model over a grid of (alpha0, omega).

    Returns
    -------
    list of dict
        One row per (alpha0, omega), alpha0 varying slowest, with keys ``alpha0``,
        ``omega``, ``duration`` (pi/omega), ``approx`` ((1.11)), ``nonlinear``,
        ``abs_err`` (approx - nonlinear), ``rel_err`` (abs(abs_err) / abs(nonlinear),
        NaN if the increment is 0), ``corrected`` and ``corrected_rel_err``
        (:func:`beta_increment_corrected`), ``u_peak`` (V, unclipped) and
        ``phi_dot_peak`` (rad/s), the flywheel starting at rest.
    """
    rows: list[dict[str, float]] = []
    for a0 in alpha0s:
        for w in omegas:
            approx = beta_increment_approx(params, a0, w, beta_dot0)
            corrected = beta_increment_corrected(params, a0, w, beta_dot0, beta0)
            res = simulate_manoeuvre(params, a0, w, beta_dot0, beta0, n_eval=401)
            nl = res.beta_increment
            err = approx - nl
            denom = abs(nl) if nl != 0.0 else math.nan
            rows.append(
                {
                    "alpha0": float(a0),
                    "omega": float(w),
                    "duration": math.pi / w,
                    "approx": approx,
                    "nonlinear": nl,
                    "abs_err": err,
                    "rel_err": abs(err) / denom,
                    "corrected": corrected,
                    "corrected_rel_err": abs(corrected - nl) / denom,
                    "u_peak": res.u_peak,
                    "phi_dot_peak": res.phi_dot_peak,
                }
            )
    return rows
