"""The stepping core: compiled (numba) (1.4)-(1.6) with the drive (4.1), the voltage rule
(4.5), the outcome checks, the contact forces and the RK4 step, each written once; and
the one law with memory the engine evaluates itself, the self-tuning law of
:mod:`equilibrist.design.selftuning` (its estimator, Riccati and Lyapunov solvers).

This module is private; :mod:`equilibrist.sim.core` is its Python face.  Its physics is
*not* an independent definition: it is a scalar transcription of
:func:`equilibrist.model.dynamics.rhs` and :func:`equilibrist.model.contact.contact_forces`
(the numpy oracle), verified against them to 1e-12 by ``tests/test_sim_core.py``.
Everything lives in this one file on purpose: numba's on-disk cache of a function is
invalidated only by changes to the file that defines it, so compiled code split over
several files could run stale after an edit of one of them.

One time loop, three callers.  :func:`run` advances a set of trajectories from a carried
state (state, held voltage, step count, convergence bookkeeping) and serves

* the batched engine (:func:`equilibrist.sim.simulate`): the law (4.5) evaluated by the
  kernel itself, at every RK4 stage (continuous control) or at the control samples
  (zero-order hold, delay, quantization), for the whole run in one call;
* the Gymnasium :class:`~equilibrist.sim.stepper.Stepper`: a voltage given from outside,
  held for one control period;
* :func:`equilibrist.sim.loop.simulate_loop`: a voltage given by a Python controller at
  each sample, held until the next sample, where the trajectory pauses and hands back
  its carried state.

Every step checks the outcome at the step's start (:func:`event_code`), and the last
step of the run also at its end, so the three callers see the same sequence of checks.

Speed.  One trajectory is a chain of dependent RK4 stages, each waiting on sin/cos and
two divisions, so a scalar loop over one trajectory is latency-bound.  :func:`run`
therefore advances ``LANES`` trajectories of one worker together, stage by stage, in
short loops over a ``(rows, LANES)`` scratch array that LLVM vectorizes (AVX2/AVX-512)
and whose lanes are independent, so their latencies overlap.  sin and cos come from one
branch-free :func:`sincos` (fdlibm's kernels and Cody-Waite reduction, < 1 ulp in
tests) that vectorizes where libm's scalar calls cannot; the rare argument beyond
``SINCOS_FAST_MAX`` falls back to libm.  Lane arithmetic does not depend on the lane or
on the other lanes, so results are the same for any thread count, batch composition or
lane placement.  A lane whose trajectory stops (any event) or pauses is refilled with
the worker's next trajectory at the next step, and trajectories are dealt to workers
round-robin, so clustered early stops (a region sweep) neither idle a lane nor a thread.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange

from .results import RECORD_COLUMNS, Outcome

# Column order of the per-trajectory parameter matrix: equilibrist.params.PARAM_FIELDS.
P_L, P_A, P_JU, P_JM, P_R, P_M, P_C1, P_J, P_M0, P_U0, P_C2, P_J0, P_GAMMA, P_MF, P_G = range(15)

# Outcome codes, from the one public definition (compile-time constants here).
TIMEOUT = int(Outcome.TIMEOUT)
CONVERGED = int(Outcome.CONVERGED)
FALLEN = int(Outcome.FALLEN)
FLOOR = int(Outcome.FLOOR)
ROLLED_OFF = int(Outcome.ROLLED_OFF)
LIFT = int(Outcome.LIFT)
SLIP = int(Outcome.SLIP)
DIVERGED = int(Outcome.DIVERGED)
#: Outcome array value of a trajectory that has not ended (paused or never advanced).
RUNNING = -1

# How the voltage is made.
MODE_CONTINUOUS, MODE_SAMPLED, MODE_HELD = range(3)

# Float options vector.
(
    F_DT,
    F_CONV_TOL,
    F_CONV_TOL_PHI_DOT,
    F_FALL_ANGLE,
    F_HALF_LENGTH,
    F_MU_BOARD,
    F_MU_FLOOR,
    F_DIVERGE,
    F_QUANT,
    F_HOLD,
    F_RTOL,
    F_ATOL,
    F_HOLD_TIME,
) = range(13)
N_FOPT = 13

# Integer options vector.
I_MODE, I_N_END, I_PAUSE_AT, I_CTRL_EVERY, I_DELAY, I_SAVE_EVERY, I_N_SAVE = range(7)
N_IOPT = 7

# Columns of the recorded trajectories.
N_REC = len(RECORD_COLUMNS)

#: Trajectories advanced together by one worker (see the module docstring).
LANES = 32

# Rows of a worker's float scratch array, shape (N_ROWS, LANES): per-lane coefficients,
# state, voltage, stage values, RK4 sums, convergence bookkeeping.
(
    L_B,
    L_C,
    L_D,
    L_E,
    L_K,
    L_GR,
    L_C1,
    L_C2,
    L_S1,
    L_S2,
    L_IPP,
    L_AAP,
    L_R,
    L_U0,
    L_G,
    L_M0,
    L_MM,
    L_ZC,
    L_K1,
    L_K2,
    L_K3,
    L_K4,
    L_K5,
    L_V0,
    L_X0,
    L_X1,
    L_X2,
    L_X3,
    L_X4,
    L_X5,
    L_U,
    L_SA,
    L_CA,
    L_Y0,
    L_Y1,
    L_Y3,
    L_Y4,
    L_Y5,
    L_S0X,
    L_S1X,
    L_S2X,
    L_S3X,
    L_S4X,
    L_S5X,
    L_NB,
    L_TB,
    L_NF,
    L_TF,
    L_CODE,
    L_T,
    L_INSIDE,
    L_TENTER,
) = range(52)
N_ROWS = 52
# L is flat, L[row * LANES + lane], so that every row offset is a compile-time constant
# and LLVM sees that rows do not overlap (it then vectorizes across lanes).
O_B = L_B * LANES
O_C = L_C * LANES
O_D = L_D * LANES
O_E = L_E * LANES
O_K = L_K * LANES
O_GR = L_GR * LANES
O_C1 = L_C1 * LANES
O_C2 = L_C2 * LANES
O_S1 = L_S1 * LANES
O_S2 = L_S2 * LANES
O_IPP = L_IPP * LANES
O_AAP = L_AAP * LANES
O_R = L_R * LANES
O_U0 = L_U0 * LANES
O_G = L_G * LANES
O_M0 = L_M0 * LANES
O_MM = L_MM * LANES
O_ZC = L_ZC * LANES
O_K1 = L_K1 * LANES
O_K2 = L_K2 * LANES
O_K3 = L_K3 * LANES
O_K4 = L_K4 * LANES
O_K5 = L_K5 * LANES
O_V0 = L_V0 * LANES
O_X0 = L_X0 * LANES
O_X1 = L_X1 * LANES
O_X2 = L_X2 * LANES
O_X3 = L_X3 * LANES
O_X4 = L_X4 * LANES
O_X5 = L_X5 * LANES
O_U = L_U * LANES
O_SA = L_SA * LANES
O_CA = L_CA * LANES
O_Y0 = L_Y0 * LANES
O_Y1 = L_Y1 * LANES
O_Y3 = L_Y3 * LANES
O_Y4 = L_Y4 * LANES
O_Y5 = L_Y5 * LANES
O_S0X = L_S0X * LANES
O_S1X = L_S1X * LANES
O_S2X = L_S2X * LANES
O_S3X = L_S3X * LANES
O_S4X = L_S4X * LANES
O_S5X = L_S5X * LANES
O_NB = L_NB * LANES
O_TB = L_TB * LANES
O_NF = L_NF * LANES
O_TF = L_TF * LANES
O_CODE = L_CODE * LANES
O_T = L_T * LANES
O_INSIDE = L_INSIDE * LANES
O_TENTER = L_TENTER * LANES

# Rows of a worker's integer scratch array (scalar bookkeeping only).
J_TRAJ, J_STEP, J_CTRL, J_NSAMP, J_SAVE, J_JSAVE = range(6)
N_JROWS = 6

# sin/cos: Cody-Waite reduction by pi/2 in three parts (pi/2 = PIO2_1 + PIO2_2 + PIO2_3,
# the first two with 33 significant bits, so n * PIO2_{1,2} is exact for |n| < 2**20),
# then the fdlibm (FreeBSD k_sin.c, k_cos.c) minimax kernels on [-pi/4, pi/4].
TWO_OVER_PI = 6.36619772367581382433e-01
PIO2_1 = 1.57079632673412561417e00
PIO2_2 = 6.07710050630396597660e-11
PIO2_3 = 2.02226624871116645580e-21
#: Largest |x| given to the branch-free reduction; beyond it (and for non-finite x) libm.
SINCOS_FAST_MAX = 1.0e5
S1 = -1.66666666666666324348e-01
S2 = 8.33333333332248946124e-03
S3 = -1.98412698298579493134e-04
S4 = 2.75573137070700676789e-06
S5 = -2.50507602534068634195e-08
S6 = 1.58969099521155010221e-10
C1 = 4.16666666666666019037e-02
C2 = -1.38888888888741095749e-03
C3 = 2.48015872894767294178e-05
C4 = -2.75573143513906633035e-07
C5 = 2.08757232129817482790e-09
C6 = -1.13596475577881948265e-11


def _probe():  # pragma: no cover - never called, only decorated
    return 0


def _cache_setting() -> bool:
    """Whether numba can cache the kernels on disk; arranges a place if it can.

    numba keeps compiled code beside this file (``__pycache__``) or in the user's cache
    folder.  With neither writable (a read-only install and no writable home: a service
    account, a read-only container) it refuses to decorate at all ("no locator"); then
    a private temporary folder is used, or, if even that fails, no cache: the kernels
    are compiled in every process.  Either way one warning says so.
    """
    import tempfile
    import warnings

    from ..errors import EquilibristWarning

    try:
        njit(cache=True)(_probe)
        return True
    except RuntimeError as err:
        reason = str(err).splitlines()[0]
    folder = tempfile.mkdtemp(prefix="equilibrist-numba-")
    numba.config.CACHE_DIR = folder
    try:
        njit(cache=True)(_probe)
        ok = True
        where = f"in the temporary folder {folder} (set NUMBA_CACHE_DIR to keep it)"
    except RuntimeError:
        ok = False
        where = "nowhere: the kernels are compiled in every process (about 20 s)"
    warnings.warn(
        f"numba cannot cache beside the package or in the home folder ({reason}); caching {where}",
        EquilibristWarning,
        stacklevel=2,
    )
    return ok


_JIT = {"cache": _cache_setting(), "fastmath": False, "error_model": "numpy"}


@njit(**_JIT)
def sincos_fast(x):
    """(sin x, cos x) without branches, accurate for |x| <= SINCOS_FAST_MAX."""
    n = np.floor(x * TWO_OVER_PI + 0.5)
    r = ((x - n * PIO2_1) - n * PIO2_2) - n * PIO2_3
    z = r * r
    v = z * r
    s = r + v * (S1 + z * (S2 + z * (S3 + z * (S4 + z * (S5 + z * S6)))))
    w = z * z
    q = z * (C1 + z * (C2 + z * C3)) + w * w * (C4 + z * (C5 + z * C6))
    hz = 0.5 * z
    w = 1.0 - hz
    c = w + (((1.0 - w) - hz) + z * q)
    # quadrant n mod 4 in floating point (exact): rotate (s, c) by n quarter turns
    quad = n - 4.0 * np.floor(n * 0.25)
    odd = (quad == 1.0) | (quad == 3.0)
    sn = c if odd else s
    cs = s if odd else c
    sn = -sn if quad >= 2.0 else sn
    cs = -cs if (quad == 1.0) | (quad == 2.0) else cs
    return sn, cs


@njit(**_JIT)
def sincos(x):
    """(sin x, cos x): :func:`sincos_fast`, or libm for |x| > SINCOS_FAST_MAX or non-finite x."""
    if abs(x) <= SINCOS_FAST_MAX:
        return sincos_fast(x)
    return math.sin(x), math.cos(x)


@njit(**_JIT)
def sincos_batch(X, OUT):
    """:func:`sincos` over an array (test entry point): OUT[:, 0] = sin, OUT[:, 1] = cos."""
    for j in range(X.shape[0]):
        s, c = sincos(X[j])
        OUT[j, 0] = s
        OUT[j, 1] = c


@njit(**_JIT)
def coefficients(P, i):
    """Derived coefficients of (1.4) for row ``i`` of the parameter matrix.

    Returns b, c, d, e, k, g/R, c1, c2 and, hoisted for :func:`accelerations_sc`,
    a_alphaphi/a_phiphi, a_alphaphi^2/a_phiphi, 1/a_phiphi, a_alphaphi; then z'_c and
    M + m for :func:`forces`.  The only compiled place where (1.4) is written.
    """
    R = P[i, P_R]
    M = P[i, P_M]
    m = P[i, P_MF]
    mm = M + m
    z_c = (P[i, P_A] * M + P[i, P_L] * m) / mm
    b = R * mm * (R + z_c)
    c = mm * R * R
    e = P[i, P_J0] + P[i, P_M0] * R * R
    d = M * P[i, P_A] ** 2 + m * P[i, P_L] ** 2 + P[i, P_J] + P[i, P_JM] + P[i, P_JU] + e
    k = R * mm * (2.0 * R + z_c)
    gam = P[i, P_GAMMA]
    a_pp = P[i, P_JM] + gam * gam * P[i, P_JU]
    a_ap = P[i, P_JM] + gam * P[i, P_JU]
    gR = P[i, P_G] / R
    s1 = a_ap / a_pp
    s2 = a_ap * s1
    i_pp = 1.0 / a_pp
    return b, c, d, e, k, gR, P[i, P_C1], P[i, P_C2], s1, s2, i_pp, a_ap, z_c, mm


@njit(**_JIT)
def accelerations_sc(sa, ca, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap):
    """(alpha'', beta'', phi'') of (1.6) with Q = c1 u - c2 phi' (4.1), closed-form solve.

    ``sa``, ``ca`` are sin(alpha), cos(alpha).  The mass matrix [[A, -B, P], [-B, C, 0],
    [P, 0, F]] (P = a_alphaphi, F = a_phiphi) is eliminated row by row:
    phi'' = (Q - P alpha'')/F, beta'' = (f2 + B alpha'')/C, then the first row gives
    alpha'' = (C f1 + B f2 - C Q P/F) / (C (A - P^2/F) - B^2).  One division serves both
    1/C and 1/D.  ``s1 = P/F``, ``s2 = P^2/F``, ``i_pp = 1/F`` are hoisted by the caller.
    """
    one_ca = 1.0 + ca
    c_be = c * be
    A = 2.0 * b * one_ca + c_be * (be + 2.0 * sa) + d
    Cbb = 2.0 * c * one_ca + e
    Bab = k * one_ca + c_be * sa + e
    inertia = b * sa - c_be * ca
    da2 = da * da
    cdadb = 2.0 * c * da * db
    f1 = inertia * (da2 + gR) - cdadb * (be + sa)
    f2 = (c_be - inertia) * da2 + cdadb * sa - gR * c * sa
    Q = c1 * u - c2 * dp
    D = Cbb * (A - s2) - Bab * Bab
    r = 1.0 / (D * Cbb)
    dda = (Cbb * (f1 - s1 * Q) + Bab * f2) * Cbb * r
    ddb = (f2 + Bab * dda) * D * r
    ddp = (Q - a_ap * dda) * i_pp
    return dda, ddb, ddp


@njit(**_JIT)
def accelerations(al, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap):
    """:func:`accelerations_sc` at angle ``al``; also returns sin(alpha), cos(alpha)."""
    sa, ca = sincos(al)
    dda, ddb, ddp = accelerations_sc(
        sa, ca, be, da, db, dp, u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
    )
    return dda, ddb, ddp, sa, ca


@njit(**_JIT)
def forces(be, da, db, dda, ddb, sa, ca, R, z_c, mm, m0, g):
    """Contact forces (N_board, T_board, N_floor, T_floor) from Newton's second law.

    Transcription of :func:`equilibrist.model.contact.contact_forces`.
    """
    one_ca = 1.0 + ca
    Rz = R + z_c
    dadb2 = 2.0 * da * db
    da2 = da * da
    ax = (
        (-R * one_ca - R * be * sa - z_c * ca) * dda
        + R * one_ca * ddb
        + (Rz * sa - R * be * ca) * da2
        - R * sa * dadb2
    )
    az = (-Rz * sa + R * be * ca) * dda + R * sa * ddb + (-Rz * ca - R * be * sa) * da2
    az += R * ca * dadb2
    fx = mm * ax
    fz = mm * (az + g)
    n_board = -sa * fx + ca * fz
    t_board = ca * fx + sa * fz
    n_floor = fz + m0 * g
    t_floor = fx - m0 * R * (dda - ddb)
    return n_board, t_board, n_floor, t_floor


@njit(**_JIT)
def rhs_single(P, i, x, u, out):
    """x' for one state ``x`` (6,) and voltage ``u`` with the parameters of row ``i``."""
    b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, _, _ = coefficients(P, i)
    dda, ddb, ddp, _, _ = accelerations(
        x[0], x[1], x[3], x[4], x[5], u, b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
    )
    out[0] = x[3]
    out[1] = x[4]
    out[2] = x[5]
    out[3] = dda
    out[4] = ddb
    out[5] = ddp


@njit(parallel=True, **_JIT)
def rhs_batch(P, X, U, OUT):
    """:func:`rhs_single` over a batch (entry point of :func:`~.core.compiled_rhs`)."""
    for i in prange(X.shape[0]):
        rhs_single(P, i, X[i], U[i], OUT[i])


@njit(parallel=True, **_JIT)
def forces_batch(P, X, U, OUT):
    """Contact forces over a batch (entry point of :func:`~.core.compiled_contact_forces`)."""
    for i in prange(X.shape[0]):
        b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, z_c, mm = coefficients(P, i)
        x = X[i]
        dda, ddb, _, sa, ca = accelerations(
            x[0], x[1], x[3], x[4], x[5], U[i], b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        nb, tb, nf, tf = forces(
            x[1], x[3], x[4], dda, ddb, sa, ca, P[i, P_R], z_c, mm, P[i, P_M0], P[i, P_G]
        )
        OUT[i, 0] = nb
        OUT[i, 1] = tb
        OUT[i, 2] = nf
        OUT[i, 3] = tf


# ---------------------------------------------------------------- the voltage rule (4.5)
@njit(**_JIT)
def limit(v, u0, quant):
    """The drive's voltage rule: saturation (4.5) to [-u0, u0], then rounding to
    multiples of ``quant`` (ties up), moved one step inwards if that left [-u0, u0].

    Written without branches, so it vectorizes; ``quant`` = 0 means no rounding.  The
    only place the rule is written: the engine's law, the Python loop, the observer,
    MPC, the Gymnasium environment and the python-control adapter all use it.
    """
    v = u0 if v > u0 else v
    v = -u0 if v < -u0 else v
    vq = quant * np.floor(v / quant + 0.5)
    vq = vq - quant if vq > u0 else (vq + quant if vq < -u0 else vq)
    return vq if quant > 0.0 else v


@njit(**_JIT)
def limit_array(V, u0, quant, OUT):
    """:func:`limit` over an array; ``u0`` has one value per element."""
    for j in range(V.shape[0]):
        OUT[j] = limit(V[j], u0[j], quant)


@njit(**_JIT)
def _law(al, be, da, db, dp, v0, k1, k2, k3, k4, k5, u0, quant):
    """The paper's law V = k . x (4.3) on the measured state, through :func:`limit`.

    The measurement errors of section 6 are folded into the gains by the caller:
    k . (bias + (1 + scale) x) = v0 + (k (1 + scale)) . x.
    """
    return limit(v0 + k1 * al + k2 * be + k3 * da + k4 * db + k5 * dp, u0, quant)


# ---------------------------------------------------------------- the outcome checks
@njit(**_JIT)
def event_code(
    x0, x1, x3, x4, x5, s, sa, ca, nb, tb, nf, tf, R, check_floor, half_len, fall, mu_b, mu_f, big
):
    """Outcome code of one state, as a float: :data:`TIMEOUT` (no event) or the most
    severe event (a float so that the lane loop stays in one type and vectorizes).

    Checked in order of severity, the most severe assigned last so that it wins, as
    listed in :class:`~equilibrist.sim.results.Outcome`: slip, lift, rolled off, floor,
    fallen, diverged.  ``s`` is any sum of the state and its derivative (non-finite if
    any term is).  Written without branches (it vectorizes across lanes).
    """
    code = float(TIMEOUT)
    if (abs(tb) > mu_b * nb) | (abs(tf) > mu_f * nf):
        code = float(SLIP)
    if (nb <= 0.0) | (nf <= 0.0):
        code = float(LIFT)
    if check_floor & (R * abs(x1) >= half_len):
        code = float(ROLLED_OFF)
    if check_floor & (R * (1.0 + ca + x1 * sa) - half_len * abs(sa) <= 0.0):
        code = float(FLOOR)
    if abs(x0) >= fall:
        code = float(FALLEN)
    big_rate = (abs(x3) > big) | (abs(x4) > big) | (abs(x5) > big)
    if (not (abs(s) < math.inf)) | big_rate:
        code = float(DIVERGED)
    return code


@njit(parallel=True, **_JIT)
def events_batch(P, X, U, fopt, OUT):
    """:func:`event_code` of a batch of states under voltages ``U`` (test entry point)."""
    fall = fopt[F_FALL_ANGLE]
    half_len = fopt[F_HALF_LENGTH]
    check_floor = math.isfinite(half_len)
    for i in prange(X.shape[0]):
        b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, z_c, mm = coefficients(P, i)
        x = X[i]
        dda, ddb, ddp, sa, ca = accelerations(
            x[0], x[1], x[3], x[4], x[5], U[i], b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap
        )
        R = P[i, P_R]
        nb, tb, nf, tf = forces(
            x[1], x[3], x[4], dda, ddb, sa, ca, R, z_c, mm, P[i, P_M0], P[i, P_G]
        )
        s = x[0] + x[1] + x[2] + x[3] + x[4] + x[5] + dda + ddb + ddp
        OUT[i] = event_code(
            x[0],
            x[1],
            x[3],
            x[4],
            x[5],
            s,
            sa,
            ca,
            nb,
            tb,
            nf,
            tf,
            R,
            check_floor,
            half_len,
            fall,
            fopt[F_MU_BOARD],
            fopt[F_MU_FLOOR],
            fopt[F_DIVERGE],
        )


# ---------------------------------------------------------------- the self-tuning law
# A law with memory, evaluated at the control samples of the RK4 path only
# (:mod:`equilibrist.design.selftuning` derives it; :mod:`equilibrist.sim.selftuning` builds
# the vectors below and runs the same step in the Python loop).  At every sample the
# measured reduced state m and the voltage u applied over the last period give one row
# of a least-squares problem for the accelerations of the linear plant (3.1) + (4.2):
#     (m_{j+1} - m_j)_{alpha', beta', phi'} / T = theta_r . (alpha, beta, phi', u)_{mid}
# for r = alpha'', beta'', phi'' (midpoint regressors); at the scheduled samples the
# posterior mean of theta (Gaussian prior, one 4x4 block per row) is the plant estimate
# and the gains become the LQR of that plant (the matrix sign function of its
# Hamiltonian, then Kleinman's Newton iteration, whose positive definite Lyapunov
# solutions certify that the gains stabilize the estimate).  Law vector (shared by the
# trajectories of a call):
AL_NUPD = 0  # number of scheduled updates
AL_UPD = 1  # their sample indices, ascending (ST_MAX_UPDATES slots)
ST_MAX_UPDATES = 16
AL_LAM = AL_UPD + ST_MAX_UPDATES  # prior precision, 3 row blocks of 4x4, row-major
AL_LMU = AL_LAM + 48  # prior precision times prior mean, 3 x 4
AL_W = AL_LMU + 12  # 1 / sigma^2 of each row's data
AL_Q = AL_W + 3  # diagonal of the LQR state weight
AL_R = AL_Q + 5  # LQR input weight
AL_T = AL_R + 1  # control period, s
AL_U0 = AL_T + 1  # the supply voltage the law knows, V (the nominal robot's)
N_AL = AL_U0 + 1
# Law state, one row per trajectory (kept across calls like the delay buffer):
AS_G = 0  # Gram matrix of the regressors, 4x4
AS_BV = 16  # regressors times accelerations, 3 x 4
AS_PREV = 28  # the previous sample's measured reduced state
AS_K = 33  # the gains in use
AS_NEXT = 38  # index of the next scheduled update
AS_HIST = 39  # then delay + 1 slots: the voltages it commanded, as it knows them applied
N_AS = 39
#: Kleinman iterations at most, and the relative change of the gains that ends them.
KLEINMAN_MAX = 60
KLEINMAN_TOL = 1e-11


@njit(**_JIT)
def _pivot(A, c):
    """(row of the largest |A[r, c]| for r >= c, that magnitude): partial pivoting."""
    p = c
    big = abs(A[c, c])
    for r in range(c + 1, A.shape[0]):
        if abs(A[r, c]) > big:
            big = abs(A[r, c])
            p = r
    return p, big


@njit(**_JIT)
def small_solve(M, rhs):
    """x with M x = rhs (Gaussian elimination, partial pivoting) and whether it worked.

    For the 4x4 normal equations and the 25x25 Lyapunov systems of the self-tuning law:
    no LAPACK call (no exception inside a worker, the same rounding on every machine).
    ``M`` and ``rhs`` are overwritten.
    """
    n = rhs.shape[0]
    for c in range(n):
        p, big = _pivot(M, c)
        if not (big > 0.0) or not math.isfinite(big):
            return rhs, False
        if p != c:
            for q in range(c, n):
                tmp = M[c, q]
                M[c, q] = M[p, q]
                M[p, q] = tmp
            tmp = rhs[c]
            rhs[c] = rhs[p]
            rhs[p] = tmp
        for r in range(c + 1, n):
            f = M[r, c] / M[c, c]
            if f != 0.0:
                for q in range(c, n):
                    M[r, q] -= f * M[c, q]
                rhs[r] -= f * rhs[c]
    for c in range(n - 1, -1, -1):
        s = rhs[c]
        for q in range(c + 1, n):
            s -= M[c, q] * rhs[q]
        rhs[c] = s / M[c, c]
    ok = True
    for c in range(n):
        ok = ok and math.isfinite(rhs[c])
    return rhs, ok


@njit(**_JIT)
def lyapunov(Acl, Mq):
    """P with Acl^T P + P Acl + Mq = 0 (5x5, via the 25x25 Kronecker system), ok flag."""
    n = Acl.shape[0]
    K = np.zeros((n * n, n * n))
    rhs = np.empty(n * n)
    for r in range(n):
        for c in range(n):
            e = r * n + c
            rhs[e] = -Mq[r, c]
            for a in range(n):
                K[e, a * n + c] += Acl[a, r]
                K[e, r * n + a] += Acl[a, c]
    x, ok = small_solve(K, rhs)
    P = np.empty((n, n))
    for r in range(n):
        for c in range(n):
            P[r, c] = 0.5 * (x[r * n + c] + x[c * n + r])
    return P, ok


@njit(**_JIT)
def positive_definite(P):
    """Whether the symmetric P is positive definite (Cholesky pivots > 0)."""
    n = P.shape[0]
    Lc = np.zeros((n, n))
    for j in range(n):
        s = P[j, j]
        for q in range(j):
            s -= Lc[j, q] * Lc[j, q]
        if not (s > 0.0):
            return False
        Lc[j, j] = math.sqrt(s)
        for r in range(j + 1, n):
            t = P[r, j]
            for q in range(j):
                t -= Lc[r, q] * Lc[j, q]
            Lc[r, j] = t / Lc[j, j]
    return True


@njit(**_JIT)
def kleinman(A, b, qdiag, R, k0):
    """LQR gains k (u = k . x) of x' = A x + b u by Kleinman's iteration from k0.

    Each iterate solves (A + b k)^T P + P (A + b k) + Q + R k k^T = 0 and sets
    k = -b^T P / R; with Q > 0 a positive definite P certifies that A + b k is stable,
    and then every later iterate is stabilizing and the iteration converges
    (quadratically) to the stabilizing solution of the Riccati equation.  Returns
    (k, True) on convergence, (k0, False) if k0 does not stabilize A or the iteration
    does not converge in :data:`KLEINMAN_MAX` steps.
    """
    n = A.shape[0]
    k = k0.copy()
    Acl = np.empty((n, n))
    Mq = np.empty((n, n))
    kn = np.empty(n)
    for _it in range(KLEINMAN_MAX):
        for r in range(n):
            for c in range(n):
                Acl[r, c] = A[r, c] + b[r] * k[c]
                Mq[r, c] = R * k[r] * k[c] + (qdiag[r] if r == c else 0.0)
        P, ok = lyapunov(Acl, Mq)
        if not ok or not positive_definite(P):
            return k0, False
        change = 0.0
        size = 0.0
        for c in range(n):
            s = 0.0
            for r in range(n):
                s += b[r] * P[r, c]
            kn[c] = -s / R
            change = max(change, abs(kn[c] - k[c]))
            size = max(size, abs(kn[c]))
        for c in range(n):
            k[c] = kn[c]
        if change <= KLEINMAN_TOL * size:
            return k, True
    return k0, False


@njit(**_JIT)
def small_inverse(M):
    """(M^-1, log |det M|, ok) by Gauss-Jordan elimination with partial pivoting."""
    n = M.shape[0]
    A = M.copy()
    inv = np.eye(n)
    logdet = 0.0
    for c in range(n):
        p, big = _pivot(A, c)
        if not (big > 0.0) or not math.isfinite(big):
            return inv, 0.0, False
        if p != c:
            for q in range(n):
                tmp = A[c, q]
                A[c, q] = A[p, q]
                A[p, q] = tmp
                tmp = inv[c, q]
                inv[c, q] = inv[p, q]
                inv[p, q] = tmp
        piv = A[c, c]
        logdet += math.log(abs(piv))
        for q in range(n):
            A[c, q] /= piv
            inv[c, q] /= piv
        for r in range(n):
            if r != c:
                f = A[r, c]
                if f != 0.0:
                    for q in range(n):
                        A[r, q] -= f * A[c, q]
                        inv[r, q] -= f * inv[c, q]
    return inv, logdet, True


#: Matrix sign iterations at most, and the relative change that ends them.
SIGN_MAX = 100
SIGN_TOL = 1e-13


@njit(**_JIT)
def care_sign(A, b, qdiag, R):
    """The stabilizing Riccati solution's LQR gains via the matrix sign function.

    W = sign(H) of the Hamiltonian H = [[A, -b b^T / R], [-Q, -A^T]] by Newton's
    iteration with determinant scaling, Z <- (Z / c + c Z^-1) / 2, c = |det Z|^(1/2n)
    (Roberts 1971, Byers 1987); the stable invariant subspace [I; P] of H solves
    (W + I) [I; P] = 0, i.e. [W12; W22 + I] P = -[W11 + I; W21] (least squares).
    Needs no stabilizing start.  Returns (k, ok).
    """
    n = A.shape[0]
    m = 2 * n
    Z = np.zeros((m, m))
    for r in range(n):
        for c in range(n):
            Z[r, c] = A[r, c]
            Z[r, n + c] = -b[r] * b[c] / R
            Z[n + r, n + c] = -A[c, r]
        Z[n + r, r] = -qdiag[r]
    ok = False
    for _it in range(SIGN_MAX):
        Zi, logdet, good = small_inverse(Z)
        if not good:
            return b.copy(), False
        cs = math.exp(logdet / m)
        change = 0.0
        size = 0.0
        for r in range(m):
            for c in range(m):
                zn = 0.5 * (Z[r, c] / cs + cs * Zi[r, c])
                change += abs(zn - Z[r, c])
                size += abs(zn)
                Z[r, c] = zn
        if change <= SIGN_TOL * size:
            ok = True
            break
    if not ok:
        return b.copy(), False
    # normal equations of [W12; W22 + I] P = -[W11 + I; W21]
    N = np.zeros((n, n))
    rhs = np.zeros((n, n))
    for r in range(n):
        for c in range(n):
            sN = 0.0
            sR = 0.0
            for q in range(m):
                mr = Z[q, n + r] + (1.0 if q == n + r else 0.0)
                mc = Z[q, n + c] + (1.0 if q == n + c else 0.0)
                sN += mr * mc
                rq = Z[q, c] + (1.0 if q == c else 0.0)
                sR -= mr * rq
            N[r, c] = sN
            rhs[r, c] = sR
    Ni, _ld, good = small_inverse(N)
    if not good:
        return b.copy(), False
    k = np.empty(n)
    for c in range(n):
        s = 0.0
        for r in range(n):
            pr = 0.0
            for q in range(n):
                pr += Ni[r, q] * rhs[q, c]
            s += b[r] * pr
        k[c] = -s / R
    fin = True
    for c in range(n):
        fin = fin and math.isfinite(k[c])
    return k, fin


@njit(**_JIT)
def selftuning_update(lp, s, k_start):
    """The scheduled update: the posterior-mean plant (A3), then its LQR gains.

    The gains of :func:`care_sign`, polished and certified by :func:`kleinman`; failing
    that, Kleinman's iteration from the starting gains ``k_start`` (the ``robust`` gains,
    which stabilize every robot within the tolerances), then from the gains in use; if
    none stabilizes the estimated plant, the gains in use stay.
    """
    A = np.zeros((5, 5))
    b = np.zeros(5)
    A[0, 2] = 1.0
    A[1, 3] = 1.0
    M = np.empty((4, 4))
    rhs = np.empty(4)
    for j in range(3):
        w = lp[AL_W + j]
        for p in range(4):
            rhs[p] = lp[AL_LMU + 4 * j + p] + w * s[AS_BV + 4 * j + p]
            for q in range(4):
                M[p, q] = lp[AL_LAM + 16 * j + 4 * p + q] + w * s[AS_G + 4 * p + q]
        th, ok = small_solve(M, rhs)
        if not ok:
            return
        A[2 + j, 0] = th[0]
        A[2 + j, 1] = th[1]
        A[2 + j, 4] = th[2]
        b[2 + j] = th[3]
    qd = lp[AL_Q : AL_Q + 5]
    k, ok = care_sign(A, b, qd, lp[AL_R])
    if ok:
        # Kleinman from there: polishes the gains and certifies that they stabilize
        k, ok = kleinman(A, b, qd, lp[AL_R], k)
    if not ok:
        k, ok = kleinman(A, b, qd, lp[AL_R], k_start.copy())
    if not ok:
        k0 = np.empty(5)
        for c in range(5):
            k0[c] = s[AS_K + c]
        k, ok = kleinman(A, b, qd, lp[AL_R], k0)
    if ok:
        for c in range(5):
            s[AS_K + c] = k[c]


@njit(**_JIT)
def selftuning_step(lp, s, ns, m0, m1, m2, m3, m4, u_prev, k_start):
    """One control sample of the self-tuning law for one trajectory: the commanded
    voltage k . m (before the voltage rule), with the law state ``s`` updated.

    ``ns`` is the sample index (0 starts the law: the gains ``k_start``, no data),
    ``m`` the measured reduced state, ``u_prev`` the voltage applied since the last
    sample.
    """
    if ns == 0:
        for j in range(AS_PREV):
            s[j] = 0.0
        for c in range(5):
            s[AS_K + c] = k_start[c]
        s[AS_NEXT] = 0.0
    else:
        T = lp[AL_T]
        r = (
            0.5 * (s[AS_PREV + 0] + m0),
            0.5 * (s[AS_PREV + 1] + m1),
            0.5 * (s[AS_PREV + 4] + m4),
            u_prev,
        )
        acc = ((m2 - s[AS_PREV + 2]) / T, (m3 - s[AS_PREV + 3]) / T, (m4 - s[AS_PREV + 4]) / T)
        for p in range(4):
            for q in range(4):
                s[AS_G + 4 * p + q] += r[p] * r[q]
            for j in range(3):
                s[AS_BV + 4 * j + p] += acc[j] * r[p]
    nxt = int(s[AS_NEXT])
    if nxt < int(lp[AL_NUPD]) and ns >= lp[AL_UPD + nxt]:
        selftuning_update(lp, s, k_start)
        s[AS_NEXT] = nxt + 1.0
    s[AS_PREV + 0] = m0
    s[AS_PREV + 1] = m1
    s[AS_PREV + 2] = m2
    s[AS_PREV + 3] = m3
    s[AS_PREV + 4] = m4
    return (
        s[AS_K + 0] * m0 + s[AS_K + 1] * m1 + s[AS_K + 2] * m2 + s[AS_K + 3] * m3 + s[AS_K + 4] * m4
    )


@njit(**_JIT)
def selftuning_batch(lp, LS, K, Y, u_prev, ns, OUT):
    """:func:`selftuning_step` for trajectories in a batch (the Python loop's controller):
    measured states ``Y`` (n, 5), applied voltages ``u_prev`` (n,), start gains ``K``
    (n, 5); commanded voltages into ``OUT``."""
    for i in range(Y.shape[0]):
        OUT[i] = selftuning_step(
            lp, LS[i], ns, Y[i, 0], Y[i, 1], Y[i, 2], Y[i, 3], Y[i, 4], u_prev[i], K[i]
        )


@njit(**_JIT)
def _selftuning_voltage(L, l, i, ns, lp, ls, K, bias, scale, quant, delay):
    """The self-tuning law at a control sample of lane ``l`` (trajectory ``i``), through
    :func:`limit`; the measurement errors of section 6 act on the state as
    x_m = bias + scale x (the linear law folds them into its gains instead).

    The voltage it regresses on is the one it knows it applied: its command of
    ``delay`` samples before the last, through the voltage rule with the supply voltage
    of the law vector (the drive's own u0 limits what is applied; the two agree when u0
    is known, as in the tolerances of :mod:`~equilibrist.design.robust`)."""
    nbuf = delay + 1
    j = ns - 1 - delay
    u_prev = ls[i, AS_HIST + j % nbuf] if j >= 0 else 0.0
    v = selftuning_step(
        lp,
        ls[i],
        ns,
        bias[i, 0] + scale[i, 0] * L[O_X0 + l],
        bias[i, 1] + scale[i, 1] * L[O_X1 + l],
        bias[i, 2] + scale[i, 2] * L[O_X3 + l],
        bias[i, 3] + scale[i, 3] * L[O_X4 + l],
        bias[i, 4] + scale[i, 4] * L[O_X5 + l],
        u_prev,
        K[i],
    )
    ls[i, AS_HIST + ns % nbuf] = limit(v, lp[AL_U0], quant)  # read above before written
    return limit(v, L[O_U0 + l], quant)


# ---------------------------------------------------------------- lanes
@njit(inline="always", **_JIT)
def _lane_voltage(L, l, al, be, da, db, dp, quant):
    return _law(
        al,
        be,
        da,
        db,
        dp,
        L[O_V0 + l],
        L[O_K1 + l],
        L[O_K2 + l],
        L[O_K3 + l],
        L[O_K4 + l],
        L[O_K5 + l],
        L[O_U0 + l],
        quant,
    )


@njit(inline="always", **_JIT)
def _lane_accelerations(L, l, be, da, db, dp, u):
    return accelerations_sc(
        L[O_SA + l],
        L[O_CA + l],
        be,
        da,
        db,
        dp,
        u,
        L[O_B + l],
        L[O_C + l],
        L[O_D + l],
        L[O_E + l],
        L[O_K + l],
        L[O_GR + l],
        L[O_C1 + l],
        L[O_C2 + l],
        L[O_S1 + l],
        L[O_S2 + l],
        L[O_IPP + l],
        L[O_AAP + l],
    )


@njit(**_JIT)
def _lane_sincos(L, off, nl):
    """sin/cos of the row at offset ``off`` of every lane into rows L_SA, L_CA."""
    n_slow = 0
    for l in range(nl):
        s, c = sincos_fast(L[off + l])
        L[O_SA + l] = s
        L[O_CA + l] = c
        n_slow += not (abs(L[off + l]) <= SINCOS_FAST_MAX)
    if n_slow:
        for l in range(nl):
            x = L[off + l]
            if not (abs(x) <= SINCOS_FAST_MAX):
                L[O_SA + l] = math.sin(x)
                L[O_CA + l] = math.cos(x)


@njit(**_JIT)
def _load_lane(L, J, l, i, X, P, K, bias, scale, U, step, inside, t_enter, dt, iopt):
    """Start (or resume) trajectory ``i`` in lane ``l`` from its carried state.

    Every input is read before the first write to ``L`` (interleaved, each write may
    alias the next read for the compiler).
    """
    b, c, d, e, k, gR, c1, c2, s1, s2, i_pp, a_ap, z_c, mm = coefficients(P, i)
    R = P[i, P_R]
    u0 = P[i, P_U0]
    g = P[i, P_G]
    m0 = P[i, P_M0]
    law = iopt[I_MODE] != MODE_HELD
    if law:
        k1 = K[i, 0] * scale[i, 0]
        k2 = K[i, 1] * scale[i, 1]
        k3 = K[i, 2] * scale[i, 2]
        k4 = K[i, 3] * scale[i, 3]
        k5 = K[i, 4] * scale[i, 4]
        v0 = (
            K[i, 0] * bias[i, 0]
            + K[i, 1] * bias[i, 1]
            + K[i, 2] * bias[i, 2]
            + K[i, 3] * bias[i, 3]
            + K[i, 4] * bias[i, 4]
        )
    else:
        k1 = k2 = k3 = k4 = k5 = v0 = 0.0
    x0 = X[i, 0]
    x1 = X[i, 1]
    x2 = X[i, 2]
    x3 = X[i, 3]
    x4 = X[i, 4]
    x5 = X[i, 5]
    s = step[i]
    u = U[i]
    ins = inside[i]
    te = t_enter[i]
    L[O_B + l] = b
    L[O_C + l] = c
    L[O_D + l] = d
    L[O_E + l] = e
    L[O_K + l] = k
    L[O_GR + l] = gR
    L[O_C1 + l] = c1
    L[O_C2 + l] = c2
    L[O_S1 + l] = s1
    L[O_S2 + l] = s2
    L[O_IPP + l] = i_pp
    L[O_AAP + l] = a_ap
    L[O_R + l] = R
    L[O_U0 + l] = u0
    L[O_G + l] = g
    L[O_M0 + l] = m0
    L[O_MM + l] = mm
    L[O_ZC + l] = z_c
    if law:
        L[O_K1 + l] = k1
        L[O_K2 + l] = k2
        L[O_K3 + l] = k3
        L[O_K4 + l] = k4
        L[O_K5 + l] = k5
        L[O_V0 + l] = v0
    L[O_X0 + l] = x0
    L[O_X1 + l] = x1
    L[O_X2 + l] = x2
    L[O_X3 + l] = x3
    L[O_X4 + l] = x4
    L[O_X5 + l] = x5
    L[O_U + l] = u
    L[O_T + l] = s * dt
    L[O_INSIDE + l] = ins
    L[O_TENTER + l] = te
    J[J_TRAJ, l] = i
    J[J_STEP, l] = s
    ce = iopt[I_CTRL_EVERY]
    if ce > 0:
        J[J_CTRL, l] = (ce - s % ce) % ce  # steps until the next control sample
        J[J_NSAMP, l] = (s + ce - 1) // ce  # samples taken so far
    se = iopt[I_SAVE_EVERY]
    if se > 0:
        J[J_SAVE, l] = (se - s % se) % se  # steps until the next record
        J[J_JSAVE, l] = (s + se - 1) // se  # records written so far


@njit(**_JIT)
def _stage_first(
    L,
    nl,
    quant,
    cont,
    h2,
    conv_tol,
    conv_tol_dp,
    fall,
    check_floor,
    half_len,
    mu_b,
    mu_f,
    big,
    hold,
):
    """RK4 stage 1 at x for every lane, with the contact forces and the outcome check."""
    _lane_sincos(L, O_X0, nl)
    for l in range(nl):
        x0 = L[O_X0 + l]
        x1 = L[O_X1 + l]
        x2 = L[O_X2 + l]
        x3 = L[O_X3 + l]
        x4 = L[O_X4 + l]
        x5 = L[O_X5 + l]
        u_held = L[O_U + l]
        u = _lane_voltage(L, l, x0, x1, x3, x4, x5, quant) if cont else u_held
        L[O_U + l] = u
        a1, b1, p1 = _lane_accelerations(L, l, x1, x3, x4, x5, u)
        sa = L[O_SA + l]
        ca = L[O_CA + l]
        R = L[O_R + l]
        nb, tb, nf, tf = forces(
            x1, x3, x4, a1, b1, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
        )
        L[O_NB + l] = nb
        L[O_TB + l] = tb
        L[O_NF + l] = nf
        L[O_TF + l] = tf
        s = x0 + x1 + x2 + x3 + x4 + x5 + a1 + b1 + p1
        code = event_code(
            x0,
            x1,
            x3,
            x4,
            x5,
            s,
            sa,
            ca,
            nb,
            tb,
            nf,
            tf,
            R,
            check_floor,
            half_len,
            fall,
            mu_b,
            mu_f,
            big,
        )
        in_ball = (
            (abs(x0) <= conv_tol)
            & (abs(x1) <= conv_tol)
            & (abs(x3) <= conv_tol)
            & (abs(x4) <= conv_tol)
            & (abs(x5) <= conv_tol_dp)
        )
        inside = L[O_INSIDE + l]
        t = L[O_T + l]
        t_enter = L[O_TENTER + l]
        L[O_TENTER + l] = t if in_ball & (inside == 0.0) else t_enter
        inside = inside + 1.0 if in_ball else 0.0
        L[O_INSIDE + l] = inside
        if (code == float(TIMEOUT)) & (inside > hold):
            code = float(CONVERGED)
        L[O_CODE + l] = code
        # RK4 sums and the argument of stage 2
        L[O_S0X + l] = x3
        L[O_S1X + l] = x4
        L[O_S2X + l] = x5
        L[O_S3X + l] = a1
        L[O_S4X + l] = b1
        L[O_S5X + l] = p1
        L[O_Y0 + l] = x0 + h2 * x3
        L[O_Y1 + l] = x1 + h2 * x4
        L[O_Y3 + l] = x3 + h2 * a1
        L[O_Y4 + l] = x4 + h2 * b1
        L[O_Y5 + l] = x5 + h2 * p1


@njit(**_JIT)
def _stage_mid(L, nl, quant, cont, hk):
    """RK4 stage 2 (``hk = dt/2``) or 3 (``hk = dt``) at y; writes the next stage's y."""
    _lane_sincos(L, O_Y0, nl)
    for l in range(nl):
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u_held = L[O_U + l]
        u = _lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else u_held
        ak, bk, pk = _lane_accelerations(L, l, y1, y3, y4, y5, u)
        L[O_S0X + l] = L[O_S0X + l] + 2.0 * y3
        L[O_S1X + l] = L[O_S1X + l] + 2.0 * y4
        L[O_S2X + l] = L[O_S2X + l] + 2.0 * y5
        L[O_S3X + l] = L[O_S3X + l] + 2.0 * ak
        L[O_S4X + l] = L[O_S4X + l] + 2.0 * bk
        L[O_S5X + l] = L[O_S5X + l] + 2.0 * pk
        L[O_Y0 + l] = L[O_X0 + l] + hk * y3
        L[O_Y1 + l] = L[O_X1 + l] + hk * y4
        L[O_Y3 + l] = L[O_X3 + l] + hk * ak
        L[O_Y4 + l] = L[O_X4 + l] + hk * bk
        L[O_Y5 + l] = L[O_X5 + l] + hk * pk


@njit(**_JIT)
def _stage_last(L, nl, quant, cont, h6):
    """RK4 stage 4 at y and the update x += dt/6 (k1 + 2 k2 + 2 k3 + k4)."""
    _lane_sincos(L, O_Y0, nl)
    for l in range(nl):
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u_held = L[O_U + l]
        u = _lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else u_held
        ak, bk, pk = _lane_accelerations(L, l, y1, y3, y4, y5, u)
        L[O_X0 + l] = L[O_X0 + l] + h6 * (L[O_S0X + l] + y3)
        L[O_X1 + l] = L[O_X1 + l] + h6 * (L[O_S1X + l] + y4)
        L[O_X2 + l] = L[O_X2 + l] + h6 * (L[O_S2X + l] + y5)
        L[O_X3 + l] = L[O_X3 + l] + h6 * (L[O_S3X + l] + ak)
        L[O_X4 + l] = L[O_X4 + l] + h6 * (L[O_S4X + l] + bk)
        L[O_X5 + l] = L[O_X5 + l] + h6 * (L[O_S5X + l] + pk)


@njit(**_JIT)
def _store(L, J, l, i, X, U, step, inside, t_enter):
    """Hand back the carried state of the trajectory in lane ``l`` (reads before writes,
    as in :func:`_load_lane`)."""
    x0 = L[O_X0 + l]
    x1 = L[O_X1 + l]
    x2 = L[O_X2 + l]
    x3 = L[O_X3 + l]
    x4 = L[O_X4 + l]
    x5 = L[O_X5 + l]
    u = L[O_U + l]
    s = J[J_STEP, l]
    ins = L[O_INSIDE + l]
    te = L[O_TENTER + l]
    X[i, 0] = x0
    X[i, 1] = x1
    X[i, 2] = x2
    X[i, 3] = x3
    X[i, 4] = x4
    X[i, 5] = x5
    U[i] = u
    step[i] = s
    inside[i] = ins
    t_enter[i] = te


@njit(**_JIT)
def _free_lane(L, J, l):
    J[J_TRAJ, l] = -1
    # the rest of this step then maps x = 0 to x = 0 in this lane
    for row in range(L_X0, L_S5X + 1):
        L[row * LANES + l] = 0.0


@njit(**_JIT)
def _worker(
    w,
    n_workers,
    nl,
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
    lp,
    ls,
):
    """Trajectories idx[w], idx[w + n_workers], ... of :func:`run`, ``LANES`` at a time."""
    n = idx.shape[0]
    n_mine = (n - w + n_workers - 1) // n_workers
    nl = min(nl, n_mine)  # a small batch does not pay for idle lanes
    dt = fopt[F_DT]
    conv_tol = fopt[F_CONV_TOL]
    conv_tol_dp = fopt[F_CONV_TOL_PHI_DOT]
    fall = fopt[F_FALL_ANGLE]
    half_len = fopt[F_HALF_LENGTH]
    mu_b = fopt[F_MU_BOARD]
    mu_f = fopt[F_MU_FLOOR]
    big = fopt[F_DIVERGE]
    quant = fopt[F_QUANT]
    hold = fopt[F_HOLD]
    mode = iopt[I_MODE]
    n_end = iopt[I_N_END]
    pause_at = iopt[I_PAUSE_AT]
    ctrl_every = iopt[I_CTRL_EVERY]
    delay = iopt[I_DELAY]
    save_every = iopt[I_SAVE_EVERY]
    n_save = iopt[I_N_SAVE]
    nbuf = delay + 1
    cont = mode == MODE_CONTINUOUS
    sampled = mode == MODE_SAMPLED
    tuning = lp.shape[0] > 0  # the self-tuning law instead of (4.3) at the samples
    can_pause = pause_at <= n_end
    check_floor = math.isfinite(half_len)  # an infinite board never ends
    h2 = 0.5 * dt
    h6 = dt / 6.0
    L = np.zeros(N_ROWS * LANES)
    J = np.full((N_JROWS, LANES), -1, dtype=np.int64)
    n_next = 0  # trajectories of this worker started so far
    n_active = 0
    while True:
        if can_pause:
            # a trajectory at its pause step hands back its state, unchecked: the next
            # call checks that step with the voltage it brings
            for l in range(nl):
                i = J[J_TRAJ, l]
                if i >= 0 and J[J_STEP, l] == pause_at:
                    _store(L, J, l, i, X, U, step, inside, t_enter)
                    _free_lane(L, J, l)
                    n_active -= 1
        # (re)fill free lanes; an idle lane keeps the state x = 0, which stays 0
        if n_active < nl and n_next < n_mine:
            for l in range(nl):
                if J[J_TRAJ, l] < 0 and n_next < n_mine:
                    i = idx[w + n_next * n_workers]
                    _load_lane(L, J, l, i, X, P, K, bias, scale, U, step, inside, t_enter, dt, iopt)
                    n_next += 1
                    n_active += 1
        if n_active == 0:
            break
        if sampled:
            # sampled-data control: zero-order hold with `delay` samples of latency
            for l in range(nl):
                i = J[J_TRAJ, l]
                if i >= 0 and J[J_CTRL, l] == 0:
                    J[J_CTRL, l] = ctrl_every
                    ns = J[J_NSAMP, l]
                    if tuning:
                        v = _selftuning_voltage(L, l, i, ns, lp, ls, K, bias, scale, quant, delay)
                    else:
                        v = _lane_voltage(
                            L,
                            l,
                            L[O_X0 + l],
                            L[O_X1 + l],
                            L[O_X3 + l],
                            L[O_X4 + l],
                            L[O_X5 + l],
                            quant,
                        )
                    ubuf[i, ns % nbuf] = v
                    if ns >= delay:
                        L[O_U + l] = ubuf[i, (ns - delay) % nbuf]
                    J[J_NSAMP, l] = ns + 1
                J[J_CTRL, l] -= 1

        # stage 1 at x: accelerations, contact forces, outcome check
        _stage_first(
            L,
            nl,
            quant,
            cont,
            h2,
            conv_tol,
            conv_tol_dp,
            fall,
            check_floor,
            half_len,
            mu_b,
            mu_f,
            big,
            hold,
        )

        # records, then stop lanes with an event or at the end
        for l in range(nl):
            i = J[J_TRAJ, l]
            if i < 0:
                continue
            s = J[J_STEP, l]
            if save_every > 0:
                if J[J_SAVE, l] == 0:
                    J[J_SAVE, l] = save_every
                    j = J[J_JSAVE, l]
                    J[J_JSAVE, l] = j + 1
                    if j < n_save:
                        rec[i, j, 0] = L[O_T + l]
                        for col in range(6):
                            rec[i, j, 1 + col] = L[O_X0 + col * LANES + l]
                        rec[i, j, 7] = L[O_U + l]
                        rec[i, j, 8] = L[O_NB + l]
                        rec[i, j, 9] = L[O_TB + l]
                        rec[i, j, 10] = L[O_NF + l]
                        rec[i, j, 11] = L[O_TF + l]
                J[J_SAVE, l] -= 1
            code = int(L[O_CODE + l])
            if code != TIMEOUT or s == n_end:
                _store(L, J, l, i, X, U, step, inside, t_enter)
                outcome[i] = code
                if code == TIMEOUT:
                    t_event[i] = n_end * dt
                elif code == CONVERGED:
                    t_event[i] = L[O_TENTER + l]
                else:
                    t_event[i] = L[O_T + l]
                F_out[i, 0] = L[O_NB + l]
                F_out[i, 1] = L[O_TB + l]
                F_out[i, 2] = L[O_NF + l]
                F_out[i, 3] = L[O_TF + l]
                if save_every > 0:
                    # rows after the stop are NaN: the trajectory ended there
                    for j in range(J[J_JSAVE, l], n_save):
                        for col in range(N_REC):
                            rec[i, j, col] = np.nan
                _free_lane(L, J, l)
                n_active -= 1
            else:
                J[J_STEP, l] = s + 1
                L[O_T + l] = (s + 1) * dt

        # stages 2 to 4; the voltage is held over the step when sampled or given,
        # re-evaluated per stage when continuous
        _stage_mid(L, nl, quant, cont, h2)
        _stage_mid(L, nl, quant, cont, dt)
        _stage_last(L, nl, quant, cont, h6)


@njit(parallel=True, **_JIT)
def run_workers(
    n_workers,
    nl,
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
    lp,
    ls,
):
    """The parallel part of :func:`run`: one :func:`_worker` per thread."""
    for w in prange(n_workers):
        _worker(
            w,
            n_workers,
            nl,
            idx,
            X,
            P,
            K,
            bias,
            scale,
            U,
            step,
            inside,
            t_enter,
            fopt,
            iopt,
            outcome,
            t_event,
            F_out,
            rec,
            ubuf,
            lp,
            ls,
        )


@njit(**_JIT)
def run_serial(
    nl,
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
    lp,
    ls,
):
    """:func:`run` on the calling thread (small batches: no thread wake-up)."""
    _worker(
        0,
        1,
        nl,
        idx,
        X,
        P,
        K,
        bias,
        scale,
        U,
        step,
        inside,
        t_enter,
        fopt,
        iopt,
        outcome,
        t_event,
        F_out,
        rec,
        ubuf,
        lp,
        ls,
    )


#: The law vector and state of a call without the self-tuning law (empty: the law (4.3)).
_NO_LAW = np.zeros(0)
_NO_LAW_STATE = np.zeros((1, N_AS + 1))

#: Batches smaller than this run on the calling thread: waking the thread pool costs
#: more than it saves below a few lanes' worth of trajectories.  Results do not depend
#: on the choice (lane arithmetic is independent of the lane and of the thread).
SERIAL_BELOW = 2 * LANES
#: Calls with less work than this (trajectory-steps, as estimated by the caller) run on
#: the calling thread too: a few milliseconds on one core, less than the thread pool's
#: wake-up costs whenever another process holds a core (the call then waits for the
#: late thread: 3-9 ms a call measured on a loaded 2-core machine, against 26 us).
SERIAL_WORK = 2**17


def run(
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
    lp=None,
    ls=None,
    work=None,
):
    """Advance the trajectories ``idx`` from their carried state.

    Arrays are per trajectory (row i of each belongs to trajectory i), updated in place:
    ``X`` (N, 6) state, ``U`` (N,) held voltage, ``step`` (N,) steps taken, ``inside``
    and ``t_enter`` (N,) convergence bookkeeping; ``outcome``, ``t_event`` (N,) and
    ``F_out`` (N, 4) are written for trajectories that end (an event, or the final check
    at step ``iopt[I_N_END]``); a trajectory reaching step ``iopt[I_PAUSE_AT]`` (if that
    is at or before the end) pauses there unchecked, to be checked by the next call.
    ``K``, ``bias``, ``scale`` (N, 5) are the gains and the measurement errors of
    section 6 (law modes), ``rec`` the records
    ``rec[i, j, :] = (t, x[6], u, N_b, T_b, N_f, T_f)`` at steps that are multiples of
    ``iopt[I_SAVE_EVERY]`` (if > 0), ``ubuf`` (N, delay + 1) the delayed voltages of
    the sampled law.  ``lp`` (:data:`N_AL`,) and ``ls`` (N, :data:`N_AS`) are the
    self-tuning law's vector and per-trajectory state (None: the law (4.3) with ``K``);
    with them the samples run :func:`selftuning_step`, ``K`` giving its starting gains.
    Trajectory idx[j] is advanced by worker j mod (number of
    threads); results do not depend on that.  ``work``, the caller's estimate of the
    trajectory-steps of the call, keeps a small call on the calling thread
    (:data:`SERIAL_WORK`).
    """
    n = idx.shape[0]
    if lp is None:
        lp = _NO_LAW
        ls = _NO_LAW_STATE
    # LANES is passed at run time on purpose: with a compile-time trip count LLVM fully
    # unrolls the lane loops, and numba leaves the SLP vectorizer off, so nothing would
    # vectorize; with an opaque count the loop vectorizer takes them
    if n < SERIAL_BELOW or (work is not None and work < SERIAL_WORK):
        run_serial(
            LANES,
            idx,
            X,
            P,
            K,
            bias,
            scale,
            U,
            step,
            inside,
            t_enter,
            fopt,
            iopt,
            outcome,
            t_event,
            F_out,
            rec,
            ubuf,
            lp,
            ls,
        )
        return
    n_workers = min(numba.get_num_threads(), n)
    run_workers(
        n_workers,
        LANES,
        idx,
        X,
        P,
        K,
        bias,
        scale,
        U,
        step,
        inside,
        t_enter,
        fopt,
        iopt,
        outcome,
        t_event,
        F_out,
        rec,
        ubuf,
        lp,
        ls,
    )


# ---------------------------------------------------------------- error-controlled steps
# Tsitouras' 5(4) pair "Tsit5" (Ch. Tsitouras, Comput. Math. Appl. 62 (2011) 770-775), the
# coefficients as diffrax and OrdinaryDiffEq print them; FSAL: stage 7 is f at the new
# state.  The lanes, the physics, the voltage rule and the outcome checks are those of the
# RK4 path above; only the step differs, and each lane has its own time and step.
TS_A21 = 0.161
TS_A31 = -0.008480655492356988544
TS_A32 = 0.3354806554923569885
TS_A41 = 2.897153057105493432
TS_A42 = -6.359448489975074843
TS_A43 = 4.362295432869581411
TS_A51 = 5.325864828439256604
TS_A52 = -11.74888356406282788
TS_A53 = 7.495539342889836208
TS_A54 = -0.09249506636175524926
TS_A61 = 5.861455442946420029
TS_A62 = -12.92096931784710929
TS_A63 = 8.159367898576158643
TS_A64 = -0.07158497328140099722
TS_A65 = -0.02826905039406838291
TS_B1 = 0.09646076681806522952
TS_B2 = 0.01
TS_B3 = 0.4798896504144995748
TS_B4 = 1.379008574103741893
TS_B5 = -3.290069515436080680
TS_B6 = 2.324710524099773982
# b - b_hat: the difference of the 5th- and the embedded 4th-order solutions
TS_E1 = TS_B1 - 0.09468075576583945807
TS_E2 = TS_B2 - 0.009183565540343253097
TS_E3 = TS_B3 - 0.4877705284247615708
TS_E4 = TS_B4 - 1.234297566930478986
TS_E5 = TS_B5 + 2.707712349983525455
TS_E6 = TS_B6 - 1.866628418170587036
TS_E7 = -1.0 / 66.0

# Step control as diffrax's PIDController (integral and proportional terms; the error
# estimate is of local order 5): after a step with scaled error err <= 1 the next step is
# h * clip(SAFETY err^-(I+P)/5 err_prev^(P/5), 1, FACTOR_MAX); a rejected step is retried
# with h * clip(..., FACTOR_MIN, SAFETY).
SAFETY = 0.9
FACTOR_MIN = 0.2
FACTOR_MAX = 10.0
PCOEFF = 0.0
ICOEFF = 1.0
CTRL_B1 = (ICOEFF + PCOEFF) / 5.0
CTRL_B2 = PCOEFF / 5.0
#: A step proposal within this fraction of the distance to the next grid boundary (control
#: sample, pause, end) is stretched to reach it, instead of leaving a sliver of a step.
REACH_STRETCH = 1.01
#: A step below HMIN_REL * max(1 s, t) ends the trajectory as diverged.
HMIN_REL = 1e-12

# Rows of the adaptive worker's scratch array, after the RK4 rows (whose coefficient,
# state, voltage, stage-argument, force and bookkeeping rows it shares): the step, the
# proposal, log of the previous error, the error, the time of the next boundary, whether
# the step reaches it, the checks at the new state, the new state, and the 7 stages.
(
    A_H,
    A_HP,
    A_LEP,
    A_ERR,
    A_TSEG,
    A_REACH,
    A_INB1,
    A_CODE1,
    A_U1,
    A_NB1,
    A_TB1,
    A_NF1,
    A_TF1,
    A_Z0,
    A_Z1,
    A_Z2,
    A_Z3,
    A_Z4,
    A_Z5,
    A_FAC,
    A_LE,
    A_SPECIAL,
    A_TREC,
    A_NACC,
    A_NREJ,
    A_BKIND,
    A_FASTB,
) = range(N_ROWS, N_ROWS + 27)
A_KS1 = N_ROWS + 27  # stage j, component c: row A_KS1 + 6 (j - 1) + c
N_AROWS = A_KS1 + 42
O_H = A_H * LANES
O_HP = A_HP * LANES
O_LEP = A_LEP * LANES
O_ERR = A_ERR * LANES
O_TSEG = A_TSEG * LANES
O_REACH = A_REACH * LANES
O_INB1 = A_INB1 * LANES
O_CODE1 = A_CODE1 * LANES
O_U1 = A_U1 * LANES
O_NB1 = A_NB1 * LANES
O_TB1 = A_TB1 * LANES
O_NF1 = A_NF1 * LANES
O_TF1 = A_TF1 * LANES
O_Z0 = A_Z0 * LANES
O_FAC = A_FAC * LANES
O_LE = A_LE * LANES
O_SPECIAL = A_SPECIAL * LANES
O_TREC = A_TREC * LANES
O_NACC = A_NACC * LANES
O_NREJ = A_NREJ * LANES
O_BKIND = A_BKIND * LANES
O_FASTB = A_FASTB * LANES
O_KS1 = A_KS1 * LANES
O_KS2 = O_KS1 + 6 * LANES
O_KS3 = O_KS2 + 6 * LANES
O_KS4 = O_KS3 + 6 * LANES
O_KS5 = O_KS4 + 6 * LANES
O_KS6 = O_KS5 + 6 * LANES
O_KS7 = O_KS6 + 6 * LANES
# offsets of the state components 0..5 within a block of 6 rows
C0, C1_, C2_, C3_, C4_, C5_ = (0, LANES, 2 * LANES, 3 * LANES, 4 * LANES, 5 * LANES)

# Integer row of the adaptive worker, after the RK4 ones: the grid index of the next
# boundary.
J_BOUND = N_JROWS
N_JROWS_A = N_JROWS + 1


@njit(**_JIT)
def _ts_weights(th):
    """Tsit5's dense-output weights b_1..b_7 at theta in [0, 1] (as diffrax writes them)."""
    t2 = th * th
    w1 = (
        -1.0530884977290216
        * th
        * (th - 1.3299890189751412)
        * (t2 - 1.4364028541716351 * th + 0.7139816917074209)
    )
    w2 = 0.1017 * t2 * (t2 - 2.1966568338249754 * th + 1.2949852507374631)
    w3 = 2.490627285651252793 * t2 * (t2 - 2.38535645472061657 * th + 1.57803468208092486)
    w4 = -16.54810288924490272 * (th - 1.21712927295533244) * (th - 0.61620406037800089) * t2
    w5 = 47.37952196281928122 * (th - 1.203071208372362603) * (th - 0.658047292653547382) * t2
    w6 = -34.87065786149660974 * (th - 1.2) * (th - 0.666666666666666667) * t2
    w7 = 2.5 * (th - 1.0) * (th - 0.6) * t2
    return w1, w2, w3, w4, w5, w6, w7


@njit(**_JIT)
def _arg2(L, c, l, h):
    return L[O_X0 + c + l] + h * (TS_A21 * L[O_KS1 + c + l])


@njit(**_JIT)
def _arg3(L, c, l, h):
    return L[O_X0 + c + l] + h * (TS_A31 * L[O_KS1 + c + l] + TS_A32 * L[O_KS2 + c + l])


@njit(**_JIT)
def _arg4(L, c, l, h):
    return L[O_X0 + c + l] + h * (
        TS_A41 * L[O_KS1 + c + l] + TS_A42 * L[O_KS2 + c + l] + TS_A43 * L[O_KS3 + c + l]
    )


@njit(**_JIT)
def _arg5(L, c, l, h):
    return L[O_X0 + c + l] + h * (
        TS_A51 * L[O_KS1 + c + l]
        + TS_A52 * L[O_KS2 + c + l]
        + TS_A53 * L[O_KS3 + c + l]
        + TS_A54 * L[O_KS4 + c + l]
    )


@njit(**_JIT)
def _arg6(L, c, l, h):
    return L[O_X0 + c + l] + h * (
        TS_A61 * L[O_KS1 + c + l]
        + TS_A62 * L[O_KS2 + c + l]
        + TS_A63 * L[O_KS3 + c + l]
        + TS_A64 * L[O_KS4 + c + l]
        + TS_A65 * L[O_KS5 + c + l]
    )


@njit(**_JIT)
def _arg7(L, c, l, h):
    """Component ``c`` of the new state (the 5th-order solution, also stage 7's argument)."""
    return L[O_X0 + c + l] + h * (
        TS_B1 * L[O_KS1 + c + l]
        + TS_B2 * L[O_KS2 + c + l]
        + TS_B3 * L[O_KS3 + c + l]
        + TS_B4 * L[O_KS4 + c + l]
        + TS_B5 * L[O_KS5 + c + l]
        + TS_B6 * L[O_KS6 + c + l]
    )


@njit(**_JIT)
def _err_term(L, c, l, h, z, rtol, atol):
    """(error / scale)^2 of component ``c``: the embedded estimate over atol + rtol |y|."""
    e = h * (
        TS_E1 * L[O_KS1 + c + l]
        + TS_E2 * L[O_KS2 + c + l]
        + TS_E3 * L[O_KS3 + c + l]
        + TS_E4 * L[O_KS4 + c + l]
        + TS_E5 * L[O_KS5 + c + l]
        + TS_E6 * L[O_KS6 + c + l]
        + TS_E7 * L[O_KS7 + c + l]
    )
    q = e / (atol + rtol * max(abs(L[O_X0 + c + l]), abs(z)))
    return q * q


@njit(**_JIT)
def _put6(L, off, l, f0, f1, f2, f3, f4, f5):
    L[off + l] = f0
    L[off + C1_ + l] = f1
    L[off + C2_ + l] = f2
    L[off + C3_ + l] = f3
    L[off + C4_ + l] = f4
    L[off + C5_ + l] = f5


@njit(**_JIT)
def _ts_rates(L, nl, quant, cont, out):
    """f(y) of the stage argument y (at ``O_Y*``, sines and cosines done) into the stage
    slope at offset ``out``: the law (4.5) (``cont``) or the held voltage, then (1.6)."""
    for l in range(nl):
        # written out, not a helper returning the six values: such a helper keeps LLVM
        # from vectorizing the loop (6x slower, measured)
        y0 = L[O_Y0 + l]
        y1 = L[O_Y1 + l]
        y3 = L[O_Y3 + l]
        y4 = L[O_Y4 + l]
        y5 = L[O_Y5 + l]
        u = _lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else L[O_U + l]
        a, b, p = _lane_accelerations(L, l, y1, y3, y4, y5, u)
        _put6(L, out, l, y3, y4, y5, a, b, p)


@njit(**_JIT)
def _ts_stage2(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg2(L, C0, l, h)
        L[O_Y1 + l] = _arg2(L, C1_, l, h)
        L[O_Y3 + l] = _arg2(L, C3_, l, h)
        L[O_Y4 + l] = _arg2(L, C4_, l, h)
        L[O_Y5 + l] = _arg2(L, C5_, l, h)
    _lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS2)


@njit(**_JIT)
def _ts_stage3(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg3(L, C0, l, h)
        L[O_Y1 + l] = _arg3(L, C1_, l, h)
        L[O_Y3 + l] = _arg3(L, C3_, l, h)
        L[O_Y4 + l] = _arg3(L, C4_, l, h)
        L[O_Y5 + l] = _arg3(L, C5_, l, h)
    _lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS3)


@njit(**_JIT)
def _ts_stage4(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg4(L, C0, l, h)
        L[O_Y1 + l] = _arg4(L, C1_, l, h)
        L[O_Y3 + l] = _arg4(L, C3_, l, h)
        L[O_Y4 + l] = _arg4(L, C4_, l, h)
        L[O_Y5 + l] = _arg4(L, C5_, l, h)
    _lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS4)


@njit(**_JIT)
def _ts_stage5(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg5(L, C0, l, h)
        L[O_Y1 + l] = _arg5(L, C1_, l, h)
        L[O_Y3 + l] = _arg5(L, C3_, l, h)
        L[O_Y4 + l] = _arg5(L, C4_, l, h)
        L[O_Y5 + l] = _arg5(L, C5_, l, h)
    _lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS5)


@njit(**_JIT)
def _ts_stage6(L, nl, quant, cont):
    for l in range(nl):
        h = L[O_H + l]
        L[O_Y0 + l] = _arg6(L, C0, l, h)
        L[O_Y1 + l] = _arg6(L, C1_, l, h)
        L[O_Y3 + l] = _arg6(L, C3_, l, h)
        L[O_Y4 + l] = _arg6(L, C4_, l, h)
        L[O_Y5 + l] = _arg6(L, C5_, l, h)
    _lane_sincos(L, O_Y0, nl)
    _ts_rates(L, nl, quant, cont, O_KS6)


@njit(**_JIT)
def _ts_stage7(
    L,
    nl,
    quant,
    cont,
    rtol,
    atol,
    conv_tol,
    conv_tol_dp,
    fall,
    check_floor,
    half_len,
    mu_b,
    mu_f,
    big,
):
    """The new state z, f(z) (stage 7, FSAL), the checks at z and the scaled error."""
    for l in range(nl):
        h = L[O_H + l]
        L[O_Z0 + l] = _arg7(L, C0, l, h)
        L[O_Z0 + C1_ + l] = _arg7(L, C1_, l, h)
        L[O_Z0 + C2_ + l] = _arg7(L, C2_, l, h)
        L[O_Z0 + C3_ + l] = _arg7(L, C3_, l, h)
        L[O_Z0 + C4_ + l] = _arg7(L, C4_, l, h)
        L[O_Z0 + C5_ + l] = _arg7(L, C5_, l, h)
    _lane_sincos(L, O_Z0, nl)
    for l in range(nl):
        h = L[O_H + l]
        z0 = L[O_Z0 + l]
        z1 = L[O_Z0 + C1_ + l]
        z2 = L[O_Z0 + C2_ + l]
        z3 = L[O_Z0 + C3_ + l]
        z4 = L[O_Z0 + C4_ + l]
        z5 = L[O_Z0 + C5_ + l]
        u = _lane_voltage(L, l, z0, z1, z3, z4, z5, quant) if cont else L[O_U + l]
        a, b, p = _lane_accelerations(L, l, z1, z3, z4, z5, u)
        _put6(L, O_KS7, l, z3, z4, z5, a, b, p)
        sa = L[O_SA + l]
        ca = L[O_CA + l]
        R = L[O_R + l]
        nb, tb, nf, tf = forces(
            z1, z3, z4, a, b, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
        )
        L[O_U1 + l] = u
        L[O_NB1 + l] = nb
        L[O_TB1 + l] = tb
        L[O_NF1 + l] = nf
        L[O_TF1 + l] = tf
        s = z0 + z1 + z2 + z3 + z4 + z5 + a + b + p
        L[O_CODE1 + l] = event_code(
            z0,
            z1,
            z3,
            z4,
            z5,
            s,
            sa,
            ca,
            nb,
            tb,
            nf,
            tf,
            R,
            check_floor,
            half_len,
            fall,
            mu_b,
            mu_f,
            big,
        )
        in_ball = (
            (abs(z0) <= conv_tol)
            & (abs(z1) <= conv_tol)
            & (abs(z3) <= conv_tol)
            & (abs(z4) <= conv_tol)
            & (abs(z5) <= conv_tol_dp)
        )
        L[O_INB1 + l] = 1.0 if in_ball else 0.0
        acc = _err_term(L, C0, l, h, z0, rtol, atol)
        acc += _err_term(L, C1_, l, h, z1, rtol, atol)
        acc += _err_term(L, C2_, l, h, z2, rtol, atol)
        acc += _err_term(L, C3_, l, h, z3, rtol, atol)
        acc += _err_term(L, C4_, l, h, z4, rtol, atol)
        acc += _err_term(L, C5_, l, h, z5, rtol, atol)
        L[O_ERR + l] = math.sqrt(acc / 6.0)


@njit(**_JIT)
def _ts_prepare(L, nl):
    """Each lane's step: its proposal, or what is left to the next boundary if that is
    within :data:`REACH_STRETCH` of it."""
    for l in range(nl):
        t = L[O_T + l]
        hp = L[O_HP + l]
        tseg = L[O_TSEG + l]
        reach = t + REACH_STRETCH * hp >= tseg
        L[O_H + l] = tseg - t if reach else hp
        L[O_REACH + l] = 1.0 if reach else 0.0


@njit(**_JIT)
def _dense(L, l, th, h):
    """The state at theta in [0, 1] of the current step (Tsit5's interpolant; z at 1)."""
    if th >= 1.0:
        return (
            L[O_Z0 + l],
            L[O_Z0 + C1_ + l],
            L[O_Z0 + C2_ + l],
            L[O_Z0 + C3_ + l],
            L[O_Z0 + C4_ + l],
            L[O_Z0 + C5_ + l],
        )
    w1, w2, w3, w4, w5, w6, w7 = _ts_weights(th)
    out0 = L[O_X0 + l] + h * (
        w1 * L[O_KS1 + l]
        + w2 * L[O_KS2 + l]
        + w3 * L[O_KS3 + l]
        + w4 * L[O_KS4 + l]
        + w5 * L[O_KS5 + l]
        + w6 * L[O_KS6 + l]
        + w7 * L[O_KS7 + l]
    )
    out1 = _dense_c(L, C1_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out2 = _dense_c(L, C2_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out3 = _dense_c(L, C3_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out4 = _dense_c(L, C4_, l, h, w1, w2, w3, w4, w5, w6, w7)
    out5 = _dense_c(L, C5_, l, h, w1, w2, w3, w4, w5, w6, w7)
    return out0, out1, out2, out3, out4, out5


@njit(**_JIT)
def _dense_c(L, c, l, h, w1, w2, w3, w4, w5, w6, w7):
    return L[O_X0 + c + l] + h * (
        w1 * L[O_KS1 + c + l]
        + w2 * L[O_KS2 + c + l]
        + w3 * L[O_KS3 + c + l]
        + w4 * L[O_KS4 + c + l]
        + w5 * L[O_KS5 + c + l]
        + w6 * L[O_KS6 + c + l]
        + w7 * L[O_KS7 + c + l]
    )


@njit(**_JIT)
def _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt):
    """Voltage, accelerations, contact forces and outcome check at a state of lane ``l``.

    The scalar twin of a stage of the lane loops (same operations, so the same numbers).
    """
    sa, ca = sincos(y0)
    u = _lane_voltage(L, l, y0, y1, y3, y4, y5, quant) if cont else L[O_U + l]
    a, b, p = accelerations_sc(
        sa,
        ca,
        y1,
        y3,
        y4,
        y5,
        u,
        L[O_B + l],
        L[O_C + l],
        L[O_D + l],
        L[O_E + l],
        L[O_K + l],
        L[O_GR + l],
        L[O_C1 + l],
        L[O_C2 + l],
        L[O_S1 + l],
        L[O_S2 + l],
        L[O_IPP + l],
        L[O_AAP + l],
    )
    R = L[O_R + l]
    nb, tb, nf, tf = forces(
        y1, y3, y4, a, b, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
    )
    half_len = fopt[F_HALF_LENGTH]
    s = y0 + y1 + y2 + y3 + y4 + y5 + a + b + p
    code = event_code(
        y0,
        y1,
        y3,
        y4,
        y5,
        s,
        sa,
        ca,
        nb,
        tb,
        nf,
        tf,
        R,
        math.isfinite(half_len),
        half_len,
        fopt[F_FALL_ANGLE],
        fopt[F_MU_BOARD],
        fopt[F_MU_FLOOR],
        fopt[F_DIVERGE],
    )
    return u, a, b, p, nb, tb, nf, tf, code


@njit(**_JIT)
def _in_ball(y0, y1, y3, y4, y5, fopt):
    tol = fopt[F_CONV_TOL]
    return (
        (abs(y0) <= tol)
        & (abs(y1) <= tol)
        & (abs(y3) <= tol)
        & (abs(y4) <= tol)
        & (abs(y5) <= fopt[F_CONV_TOL_PHI_DOT])
    )


@njit(**_JIT)
def _locate_event(L, l, h, quant, cont, fopt, lo, hi):
    """Theta (to rtol of the step) at which the interpolant has an outcome, by bisection
    between ``lo`` (none) and ``hi`` (one)."""
    tol = fopt[F_RTOL]
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        y0, y1, y2, y3, y4, y5 = _dense(L, l, mid, h)
        code = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)[8]
        if code != float(TIMEOUT):
            hi = mid
        else:
            lo = mid
    return hi


@njit(**_JIT)
def _locate_ball(L, l, h, fopt, entering):
    """Theta (to rtol of the step) at which the interpolant enters (``entering``) or
    leaves the convergence ball, by bisection."""
    lo = 0.0
    hi = 1.0
    tol = fopt[F_RTOL]
    while hi - lo > tol:
        mid = 0.5 * (lo + hi)
        y0, y1, _, y3, y4, y5 = _dense(L, l, mid, h)
        if _in_ball(y0, y1, y3, y4, y5, fopt) == entering:
            hi = mid
        else:
            lo = mid
    return hi


@njit(**_JIT)
def _set_point(L, l, th, h, quant, cont, fopt):
    """Make the state at theta of the current step the lane's current point (rows X, U
    and the forces), e.g. where the trajectory stops."""
    if th >= 1.0:
        for c in range(6):
            L[O_X0 + c * LANES + l] = L[O_Z0 + c * LANES + l]
        L[O_U + l] = L[O_U1 + l]
        L[O_NB + l] = L[O_NB1 + l]
        L[O_TB + l] = L[O_TB1 + l]
        L[O_NF + l] = L[O_NF1 + l]
        L[O_TF + l] = L[O_TF1 + l]
        return L[O_CODE1 + l]
    y0, y1, y2, y3, y4, y5 = _dense(L, l, th, h)
    u, _, _, _, nb, tb, nf, tf, code = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)
    L[O_X0 + l] = y0
    L[O_X1 + l] = y1
    L[O_X2 + l] = y2
    L[O_X3 + l] = y3
    L[O_X4 + l] = y4
    L[O_X5 + l] = y5
    L[O_U + l] = u
    L[O_NB + l] = nb
    L[O_TB + l] = tb
    L[O_NF + l] = nf
    L[O_TF + l] = tf
    return code


@njit(**_JIT)
def _write_record(rec, i, j, t, y0, y1, y2, y3, y4, y5, u, nb, tb, nf, tf):
    rec[i, j, 0] = t
    rec[i, j, 1] = y0
    rec[i, j, 2] = y1
    rec[i, j, 3] = y2
    rec[i, j, 4] = y3
    rec[i, j, 5] = y4
    rec[i, j, 6] = y5
    rec[i, j, 7] = u
    rec[i, j, 8] = nb
    rec[i, j, 9] = tb
    rec[i, j, 10] = nf
    rec[i, j, 11] = tf


@njit(**_JIT)
def _records_in_step(L, J, l, i, t0, h, t_lim, bound, rec, quant, cont, fopt, iopt):
    """Records at the grid times in (t0, t_lim] of the current step (those before grid
    index ``bound`` when that is >= 0), from the interpolant."""
    se = iopt[I_SAVE_EVERY]
    n_save = iopt[I_N_SAVE]
    dt = fopt[F_DT]
    while J[J_JSAVE, l] < n_save:
        j = J[J_JSAVE, l]
        g = j * se
        tj = g * dt
        if (bound >= 0 and g >= bound) or tj > t_lim:
            break
        th = (tj - t0) / h
        y0, y1, y2, y3, y4, y5 = _dense(L, l, th, h)
        u, _, _, _, nb, tb, nf, tf, _ = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)
        _write_record(rec, i, j, tj, y0, y1, y2, y3, y4, y5, u, nb, tb, nf, tf)
        J[J_JSAVE, l] = j + 1


@njit(**_JIT)
def _ts_store(L, J, l, i, X, U, step, inside, t_enter, hcar, lcar, nsteps, dt):
    """Hand back the carried state of lane ``l``, with its step proposal and counts."""
    for col in range(6):
        X[i, col] = L[O_X0 + col * LANES + l]
    U[i] = L[O_U + l]
    s = J[J_STEP, l]
    step[i] = s if s >= 0 else int(L[O_T + l] / dt)
    inside[i] = L[O_INSIDE + l]
    t_enter[i] = L[O_TENTER + l]
    hcar[i] = L[O_HP + l]
    lcar[i] = L[O_LEP + l]
    nsteps[i, 0] = int(L[O_NACC + l])
    nsteps[i, 1] = int(L[O_NREJ + l])


@njit(**_JIT)
def _ts_free(L, J, l):
    J[J_TRAJ, l] = -1
    # an idle lane steps x = 0 by h = 0: finite, and nothing is read from it
    for row in range(L_X0, L_S5X + 1):
        L[row * LANES + l] = 0.0
    for row in range(N_ROWS, N_AROWS):
        L[row * LANES + l] = 0.0
    L[O_T + l] = 0.0


@njit(**_JIT)
def _ts_stop(
    L,
    J,
    l,
    code,
    t_ev,
    X,
    U,
    step,
    inside,
    t_enter,
    hcar,
    lcar,
    nsteps,
    outcome,
    t_event,
    F_out,
    rec,
    fopt,
    iopt,
):
    """End the trajectory of lane ``l`` at its current point with ``code`` at ``t_ev``."""
    i = J[J_TRAJ, l]
    _ts_store(L, J, l, i, X, U, step, inside, t_enter, hcar, lcar, nsteps, fopt[F_DT])
    outcome[i] = code
    t_event[i] = t_ev
    F_out[i, 0] = L[O_NB + l]
    F_out[i, 1] = L[O_TB + l]
    F_out[i, 2] = L[O_NF + l]
    F_out[i, 3] = L[O_TF + l]
    if iopt[I_SAVE_EVERY] > 0:
        for j in range(J[J_JSAVE, l], iopt[I_N_SAVE]):
            for col in range(N_REC):
                rec[i, j, col] = np.nan
    _ts_free(L, J, l)


@njit(**_JIT)
def _initial_step(L, l, quant, cont, fopt):
    """First step of a trajectory: Hairer, Norsett and Wanner's estimate (as scipy's
    ``select_initial_step`` and diffrax), from f at the start (rows KS1)."""
    rtol = fopt[F_RTOL]
    atol = fopt[F_ATOL]
    d0 = 0.0
    d1 = 0.0
    for c in range(6):
        x = L[O_X0 + c * LANES + l]
        sc = atol + rtol * abs(x)
        d0 += (x / sc) ** 2
        d1 += (L[O_KS1 + c * LANES + l] / sc) ** 2
    d0 = math.sqrt(d0 / 6.0)
    d1 = math.sqrt(d1 / 6.0)
    h0 = 1e-6 if (d0 < 1e-5) | (d1 < 1e-5) else 0.01 * d0 / d1
    y0 = L[O_X0 + l] + h0 * L[O_KS1 + l]
    y1 = L[O_X1 + l] + h0 * L[O_KS1 + C1_ + l]
    y2 = L[O_X2 + l] + h0 * L[O_KS1 + C2_ + l]
    y3 = L[O_X3 + l] + h0 * L[O_KS1 + C3_ + l]
    y4 = L[O_X4 + l] + h0 * L[O_KS1 + C4_ + l]
    y5 = L[O_X5 + l] + h0 * L[O_KS1 + C5_ + l]
    _, a, b, p, _, _, _, _, _ = _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)
    f1 = (y3, y4, y5, a, b, p)
    d2 = 0.0
    for c in range(6):
        sc = atol + rtol * abs(L[O_X0 + c * LANES + l])
        d2 += ((f1[c] - L[O_KS1 + c * LANES + l]) / sc) ** 2
    d2 = math.sqrt(d2 / 6.0) / h0
    dmax = max(d1, d2)
    h1 = max(1e-6, h0 * 1e-3) if dmax <= 1e-15 else (0.01 / dmax) ** 0.2
    return min(100.0 * h0, h1)


@njit(**_JIT)
def _at_grid(
    L,
    J,
    l,
    arrived,
    X,
    U,
    step,
    inside,
    t_enter,
    hcar,
    lcar,
    nsteps,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
):
    """A lane at grid index J_STEP: just loaded (``arrived`` False) or reached by a step.

    In order: pause (unchecked, as the RK4 path), control sample, the check of the point
    with the voltage now held (re-evaluated after a load or a sample), its record, the end,
    and the next boundary.  Returns False if the lane was freed.
    """
    i = J[J_TRAJ, l]
    s = J[J_STEP, l]
    dt = fopt[F_DT]
    quant = fopt[F_QUANT]
    mode = iopt[I_MODE]
    cont = mode == MODE_CONTINUOUS
    n_end = iopt[I_N_END]
    pause_at = iopt[I_PAUSE_AT]
    can_pause = pause_at <= n_end
    ce = iopt[I_CTRL_EVERY]
    if arrived and can_pause and s == pause_at:
        _ts_store(L, J, l, i, X, U, step, inside, t_enter, hcar, lcar, nsteps, dt)
        _ts_free(L, J, l)
        return False
    fresh = not arrived
    if mode == MODE_SAMPLED and s == J[J_NSAMP, l] * ce:
        delay = iopt[I_DELAY]
        nbuf = delay + 1
        ns = J[J_NSAMP, l]
        ubuf[i, ns % nbuf] = _lane_voltage(
            L, l, L[O_X0 + l], L[O_X1 + l], L[O_X3 + l], L[O_X4 + l], L[O_X5 + l], quant
        )
        if ns >= delay:
            L[O_U + l] = ubuf[i, (ns - delay) % nbuf]
        J[J_NSAMP, l] = ns + 1
        fresh = True
    t = L[O_T + l]
    if fresh:
        y0 = L[O_X0 + l]
        y1 = L[O_X1 + l]
        y3 = L[O_X3 + l]
        y4 = L[O_X4 + l]
        y5 = L[O_X5 + l]
        u, a, b, p, nb, tb, nf, tf, code = _point(
            L, l, y0, y1, L[O_X2 + l], y3, y4, y5, quant, cont, fopt
        )
        _put6(L, O_KS1, l, y3, y4, y5, a, b, p)
        L[O_U + l] = u
        L[O_NB + l] = nb
        L[O_TB + l] = tb
        L[O_NF + l] = nf
        L[O_TF + l] = tf
        L[O_CODE + l] = code
    se = iopt[I_SAVE_EVERY]
    if se > 0:
        j = J[J_JSAVE, l]
        if j < iopt[I_N_SAVE] and j * se == s:
            _write_record(
                rec,
                i,
                j,
                t,
                L[O_X0 + l],
                L[O_X1 + l],
                L[O_X2 + l],
                L[O_X3 + l],
                L[O_X4 + l],
                L[O_X5 + l],
                L[O_U + l],
                L[O_NB + l],
                L[O_TB + l],
                L[O_NF + l],
                L[O_TF + l],
            )
            J[J_JSAVE, l] = j + 1
    code = int(L[O_CODE + l])
    if code != TIMEOUT:
        _ts_stop(
            L,
            J,
            l,
            code,
            t,
            X,
            U,
            step,
            inside,
            t_enter,
            hcar,
            lcar,
            nsteps,
            outcome,
            t_event,
            F_out,
            rec,
            fopt,
            iopt,
        )
        return False
    if not arrived:
        # the ball at a loaded point (a step's end updates it in the step)
        if _in_ball(L[O_X0 + l], L[O_X1 + l], L[O_X3 + l], L[O_X4 + l], L[O_X5 + l], fopt):
            if L[O_INSIDE + l] == 0.0:
                L[O_INSIDE + l] = 1.0
                L[O_TENTER + l] = t
            if t >= L[O_TENTER + l] + fopt[F_HOLD_TIME]:
                _ts_stop(
                    L,
                    J,
                    l,
                    CONVERGED,
                    L[O_TENTER + l],
                    X,
                    U,
                    step,
                    inside,
                    t_enter,
                    hcar,
                    lcar,
                    nsteps,
                    outcome,
                    t_event,
                    F_out,
                    rec,
                    fopt,
                    iopt,
                )
                return False
        else:
            L[O_INSIDE + l] = 0.0
    if s == n_end:
        _ts_stop(
            L,
            J,
            l,
            TIMEOUT,
            n_end * dt,
            X,
            U,
            step,
            inside,
            t_enter,
            hcar,
            lcar,
            nsteps,
            outcome,
            t_event,
            F_out,
            rec,
            fopt,
            iopt,
        )
        return False
    bound = n_end
    if can_pause and pause_at > s:
        bound = min(bound, pause_at)
    if mode == MODE_SAMPLED:
        bound = min(bound, J[J_NSAMP, l] * ce)
    J[J_BOUND, l] = bound
    J[J_STEP, l] = -1
    L[O_TSEG + l] = bound * dt
    L[O_BKIND + l] = _bkind(J, l, bound, iopt)
    if L[O_HP + l] <= 0.0:
        L[O_HP + l] = _initial_step(L, l, quant, cont, fopt)
    _next_record(L, J, l, fopt, iopt)
    return True


@njit(**_JIT)
def _ts_after_step(
    L,
    J,
    l,
    X,
    U,
    step,
    inside,
    t_enter,
    hcar,
    lcar,
    nsteps,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
):
    """Accept or reject the step of lane ``l``; locate an outcome, the entry into the
    ball or convergence inside an accepted step; records; the next step.  Returns False
    if the lane was freed."""
    h = L[O_H + l]
    err = L[O_ERR + l]
    t0 = L[O_T + l]
    quant = fopt[F_QUANT]
    cont = iopt[I_MODE] == MODE_CONTINUOUS
    fac = L[O_FAC + l]
    if not (err <= 1.0):
        L[O_NREJ + l] += 1.0
        hn = h * min(SAFETY, max(FACTOR_MIN, fac))
        L[O_HP + l] = hn
        if hn < HMIN_REL * max(1.0, t0):
            _ts_stop(
                L,
                J,
                l,
                DIVERGED,
                t0,
                X,
                U,
                step,
                inside,
                t_enter,
                hcar,
                lcar,
                nsteps,
                outcome,
                t_event,
                F_out,
                rec,
                fopt,
                iopt,
            )
            return False
        return True
    L[O_NACC + l] += 1.0
    reach = L[O_REACH + l] != 0.0
    t1 = L[O_TSEG + l] if reach else t0 + h
    hn = h * min(FACTOR_MAX, max(1.0, fac))
    if reach:
        hn = max(hn, L[O_HP + l])  # a step shortened to reach a boundary keeps its proposal
    L[O_HP + l] = hn
    L[O_LEP + l] = L[O_LE + l]
    # an outcome inside the step
    t_e = math.inf
    th_e = 2.0
    u0 = L[O_U0 + l]
    if cont and _saturation(L[O_U + l], u0) != _saturation(L[O_U1 + l], u0):
        # the forces' corners: where k . x crosses +-u0 inside the step
        for level in (u0, -u0):
            th_c = _locate_corner(L, l, h, level)
            if th_c < min(th_e, 1.0):
                y0, y1, y2, y3, y4, y5 = _dense(L, l, th_c, h)
                if _point(L, l, y0, y1, y2, y3, y4, y5, quant, cont, fopt)[8] != float(TIMEOUT):
                    th_e = _locate_event(L, l, h, quant, cont, fopt, 0.0, th_c)
    if th_e > 1.0 and L[O_CODE1 + l] != float(TIMEOUT):
        th_e = _locate_event(L, l, h, quant, cont, fopt, 0.0, 1.0)
    if th_e <= 1.0:
        t_e = t1 if th_e >= 1.0 else t0 + th_e * h
    # the convergence ball: entry, exit, and the hold time completed inside the step
    hold_t = fopt[F_HOLD_TIME]
    in1 = L[O_INB1 + l] != 0.0
    t_c = math.inf
    if L[O_INSIDE + l] != 0.0:
        t_x = math.inf if in1 else t0 + _locate_ball(L, l, h, fopt, False) * h
        tc = L[O_TENTER + l] + hold_t
        if tc <= t1 and tc <= t_x:
            t_c = tc
        elif not in1:
            L[O_INSIDE + l] = 0.0
    elif in1:
        th_b = _locate_ball(L, l, h, fopt, True)
        t_b = t1 if th_b >= 1.0 else t0 + th_b * h
        if t_b < t_e:
            L[O_INSIDE + l] = 1.0
            L[O_TENTER + l] = t_b
            if t_b + hold_t <= t1:
                t_c = t_b + hold_t
    save = iopt[I_SAVE_EVERY] > 0
    if t_c < t_e:
        if save:
            _records_in_step(L, J, l, J[J_TRAJ, l], t0, h, t_c, -1, rec, quant, cont, fopt, iopt)
        th = 1.0 if t_c >= t1 else max(0.0, (t_c - t0) / h)
        _set_point(L, l, th, h, quant, cont, fopt)
        _ts_stop(
            L,
            J,
            l,
            CONVERGED,
            L[O_TENTER + l],
            X,
            U,
            step,
            inside,
            t_enter,
            hcar,
            lcar,
            nsteps,
            outcome,
            t_event,
            F_out,
            rec,
            fopt,
            iopt,
        )
        return False
    if t_e < math.inf:
        if save:
            _records_in_step(L, J, l, J[J_TRAJ, l], t0, h, t_e, -1, rec, quant, cont, fopt, iopt)
        th = 1.0 if t_e >= t1 else (t_e - t0) / h
        code = int(_set_point(L, l, th, h, quant, cont, fopt))
        _ts_stop(
            L,
            J,
            l,
            code,
            t_e,
            X,
            U,
            step,
            inside,
            t_enter,
            hcar,
            lcar,
            nsteps,
            outcome,
            t_event,
            F_out,
            rec,
            fopt,
            iopt,
        )
        return False
    if save:
        bound = J[J_BOUND, l] if reach else -1
        _records_in_step(L, J, l, J[J_TRAJ, l], t0, h, t1, bound, rec, quant, cont, fopt, iopt)
    # accept: the new state becomes the current point; stage 7 is the next stage 1 (FSAL)
    for c in range(6):
        L[O_X0 + c * LANES + l] = L[O_Z0 + c * LANES + l]
        L[O_KS1 + c * LANES + l] = L[O_KS7 + c * LANES + l]
    L[O_U + l] = L[O_U1 + l]
    L[O_NB + l] = L[O_NB1 + l]
    L[O_TB + l] = L[O_TB1 + l]
    L[O_NF + l] = L[O_NF1 + l]
    L[O_TF + l] = L[O_TF1 + l]
    L[O_CODE + l] = L[O_CODE1 + l]
    L[O_T + l] = t1
    if reach:
        J[J_STEP, l] = J[J_BOUND, l]
        return _at_grid(
            L,
            J,
            l,
            True,
            X,
            U,
            step,
            inside,
            t_enter,
            hcar,
            lcar,
            nsteps,
            fopt,
            iopt,
            outcome,
            t_event,
            F_out,
            rec,
            ubuf,
        )
    _next_record(L, J, l, fopt, iopt)
    return True


@njit(**_JIT)
def _next_record(L, J, l, fopt, iopt):
    """Time of lane ``l``'s next record (inf: none), for :func:`_ts_commit`."""
    j = J[J_JSAVE, l]
    se = iopt[I_SAVE_EVERY]
    L[O_TREC + l] = j * se * fopt[F_DT] if se > 0 and j < iopt[I_N_SAVE] else math.inf


@njit(**_JIT)
def _saturation(u, u0):
    """+1 or -1 where the voltage (4.5) is saturated at +u0 or -u0, else 0."""
    return (1.0 if u >= u0 else 0.0) - (1.0 if u <= -u0 else 0.0)


@njit(**_JIT)
def _law_raw(L, l, y0, y1, y3, y4, y5):
    """The law k . x (4.3) of lane ``l`` before the saturation (4.5)."""
    return (
        L[O_V0 + l]
        + L[O_K1 + l] * y0
        + L[O_K2 + l] * y1
        + L[O_K3 + l] * y3
        + L[O_K4 + l] * y4
        + L[O_K5 + l] * y5
    )


@njit(**_JIT)
def _locate_corner(L, l, h, level):
    """Theta (to rtol of the step... bisection) where k . x crosses ``level`` inside the
    step, or 2 if it does not change sides between the step's ends."""
    y0, y1, _, y3, y4, y5 = _dense(L, l, 0.0, h)
    below0 = _law_raw(L, l, y0, y1, y3, y4, y5) < level
    y0, y1, _, y3, y4, y5 = _dense(L, l, 1.0, h)
    if (_law_raw(L, l, y0, y1, y3, y4, y5) < level) == below0:
        return 2.0
    lo = 0.0
    hi = 1.0
    while hi - lo > 1e-12:
        mid = 0.5 * (lo + hi)
        y0, y1, _, y3, y4, y5 = _dense(L, l, mid, h)
        if (_law_raw(L, l, y0, y1, y3, y4, y5) < level) == below0:
            lo = mid
        else:
            hi = mid
    return hi


@njit(**_JIT)
def _ts_factor(L, nl):
    """The step controller's factor and the log of each lane's error (this loop stays
    scalar: libm's log and exp)."""
    for l in range(nl):
        err = L[O_ERR + l]
        le = 0.0
        if err == 0.0:
            fac = FACTOR_MAX
        elif err < math.inf:
            le = math.log(err)
            fac = SAFETY * math.exp(-CTRL_B1 * le + CTRL_B2 * L[O_LEP + l])
        else:  # inf or NaN: the step left the region where f is finite
            fac = FACTOR_MIN
        L[O_LE + l] = le
        L[O_FAC + l] = fac


@njit(**_JIT)
def _ts_commit(L, nl, hold_t, cont):
    """The common case of every lane, vectorized: a rejected step shrinks, an accepted
    one with nothing to locate or record becomes the current point (stage 7 the next
    stage 1, FSAL).  Lanes with anything else are marked for :func:`_ts_after_step`:
    an outcome, a change of the convergence ball, convergence, a record, a boundary,
    and, under continuous control, a change of the voltage's saturation (4.5) - the
    contact forces have a corner there, where a brief lift or slip can peak between
    the step's ends."""
    for l in range(nl):
        err = L[O_ERR + l]
        h = L[O_H + l]
        fac = L[O_FAC + l]
        t0 = L[O_T + l]
        acc = err <= 1.0
        rej = not acc
        reach = L[O_REACH + l] != 0.0
        t1 = L[O_TSEG + l] if reach else t0 + h
        inside = L[O_INSIDE + l]
        hp = L[O_HP + l]
        hn = h * (min(FACTOR_MAX, max(1.0, fac)) if acc else min(SAFETY, max(FACTOR_MIN, fac)))
        # a step shortened to reach a boundary keeps its proposal
        hn = max(hn, hp) if acc & reach else hn
        special = acc & (
            (reach & (L[O_BKIND + l] == 0.0))
            | (L[O_CODE1 + l] != float(TIMEOUT))
            | (L[O_INB1 + l] != inside)
            | ((inside != 0.0) & (L[O_TENTER + l] + hold_t <= t1))
            | (L[O_TREC + l] <= t1)
            | (
                cont
                & (_saturation(L[O_U + l], L[O_U0 + l]) != _saturation(L[O_U1 + l], L[O_U0 + l]))
            )
        )
        special = special | (rej & (hn < HMIN_REL * max(1.0, t0)))
        c = acc & (not special)
        r = rej & (not special)
        L[O_SPECIAL + l] = 1.0 if special else 0.0
        L[O_X0 + l] = L[O_Z0 + l] if c else L[O_X0 + l]
        L[O_X1 + l] = L[O_Z0 + C1_ + l] if c else L[O_X1 + l]
        L[O_X2 + l] = L[O_Z0 + C2_ + l] if c else L[O_X2 + l]
        L[O_X3 + l] = L[O_Z0 + C3_ + l] if c else L[O_X3 + l]
        L[O_X4 + l] = L[O_Z0 + C4_ + l] if c else L[O_X4 + l]
        L[O_X5 + l] = L[O_Z0 + C5_ + l] if c else L[O_X5 + l]
        L[O_KS1 + l] = L[O_KS7 + l] if c else L[O_KS1 + l]
        L[O_KS1 + C1_ + l] = L[O_KS7 + C1_ + l] if c else L[O_KS1 + C1_ + l]
        L[O_KS1 + C2_ + l] = L[O_KS7 + C2_ + l] if c else L[O_KS1 + C2_ + l]
        L[O_KS1 + C3_ + l] = L[O_KS7 + C3_ + l] if c else L[O_KS1 + C3_ + l]
        L[O_KS1 + C4_ + l] = L[O_KS7 + C4_ + l] if c else L[O_KS1 + C4_ + l]
        L[O_KS1 + C5_ + l] = L[O_KS7 + C5_ + l] if c else L[O_KS1 + C5_ + l]
        L[O_U + l] = L[O_U1 + l] if c else L[O_U + l]
        L[O_NB + l] = L[O_NB1 + l] if c else L[O_NB + l]
        L[O_TB + l] = L[O_TB1 + l] if c else L[O_TB + l]
        L[O_NF + l] = L[O_NF1 + l] if c else L[O_NF + l]
        L[O_TF + l] = L[O_TF1 + l] if c else L[O_TF + l]
        L[O_T + l] = t1 if c else t0
        L[O_LEP + l] = L[O_LE + l] if c else L[O_LEP + l]
        L[O_HP + l] = hn if c | r else hp
        L[O_NACC + l] = L[O_NACC + l] + (1.0 if c else 0.0)
        L[O_NREJ + l] = L[O_NREJ + l] + (1.0 if r else 0.0)
        L[O_FASTB + l] = 1.0 if c & reach else 0.0


@njit(**_JIT)
def _bkind(J, l, bound, iopt):
    """1.0 if grid index ``bound`` is a plain control sample of an undelayed sampled law
    (not the end, no pause, no record there): :func:`_ts_samples` then takes it in the
    lane loops instead of :func:`_at_grid`."""
    if iopt[I_MODE] != MODE_SAMPLED or iopt[I_DELAY] != 0:
        return 0.0
    if bound >= iopt[I_N_END] or bound != J[J_NSAMP, l] * iopt[I_CTRL_EVERY]:
        return 0.0
    if iopt[I_PAUSE_AT] <= iopt[I_N_END] and bound == iopt[I_PAUSE_AT]:
        return 0.0
    se = iopt[I_SAVE_EVERY]
    if se > 0 and J[J_JSAVE, l] < iopt[I_N_SAVE] and J[J_JSAVE, l] * se == bound:
        return 0.0
    return 1.0


@njit(**_JIT)
def _ts_samples(L, J, nl, quant, fopt, iopt, ev):
    """Control samples of the lanes whose step just reached one (:func:`_bkind`), in
    the lane loops: the law (4.5) at the new state, f, the contact forces and the
    outcome check there under the new voltage, and the next boundary - what
    :func:`_at_grid` does, with the same operations.  Returns True if some lane has an
    outcome at its sample (for :func:`_at_grid`'s caller to stop)."""
    dt = fopt[F_DT]
    ce = iopt[I_CTRL_EVERY]
    n_end = iopt[I_N_END]
    pause_at = iopt[I_PAUSE_AT]
    can_pause = pause_at <= n_end
    n_fast = 0
    for l in range(nl):
        if L[O_FASTB + l] != 0.0:
            n_fast += 1
            s = J[J_BOUND, l]
            ns = J[J_NSAMP, l] + 1
            J[J_NSAMP, l] = ns
            bound = min(n_end, ns * ce)
            if can_pause and pause_at > s:
                bound = min(bound, pause_at)
            J[J_BOUND, l] = bound
            L[O_TSEG + l] = bound * dt
            L[O_BKIND + l] = _bkind(J, l, bound, iopt)
    if n_fast == 0:
        return False
    for l in range(nl):
        fast = L[O_FASTB + l] != 0.0
        v = _lane_voltage(
            L, l, L[O_X0 + l], L[O_X1 + l], L[O_X3 + l], L[O_X4 + l], L[O_X5 + l], quant
        )
        L[O_U + l] = v if fast else L[O_U + l]
    fall, check_floor, half_len, mu_b, mu_f, big = ev
    _lane_sincos(L, O_X0, nl)
    any_event = False
    for l in range(nl):
        fast = L[O_FASTB + l] != 0.0
        x0 = L[O_X0 + l]
        x1 = L[O_X1 + l]
        x2 = L[O_X2 + l]
        x3 = L[O_X3 + l]
        x4 = L[O_X4 + l]
        x5 = L[O_X5 + l]
        a, b, p = _lane_accelerations(L, l, x1, x3, x4, x5, L[O_U + l])
        sa = L[O_SA + l]
        ca = L[O_CA + l]
        R = L[O_R + l]
        nb, tb, nf, tf = forces(
            x1, x3, x4, a, b, sa, ca, R, L[O_ZC + l], L[O_MM + l], L[O_M0 + l], L[O_G + l]
        )
        sm = x0 + x1 + x2 + x3 + x4 + x5 + a + b + p
        code = event_code(
            x0, x1, x3, x4, x5, sm, sa, ca, nb, tb, nf, tf, R, check_floor, half_len, fall,
            mu_b, mu_f, big,
        )  # fmt: skip
        L[O_KS1 + C3_ + l] = a if fast else L[O_KS1 + C3_ + l]
        L[O_KS1 + C4_ + l] = b if fast else L[O_KS1 + C4_ + l]
        L[O_KS1 + C5_ + l] = p if fast else L[O_KS1 + C5_ + l]
        L[O_NB + l] = nb if fast else L[O_NB + l]
        L[O_TB + l] = tb if fast else L[O_TB + l]
        L[O_NF + l] = nf if fast else L[O_NF + l]
        L[O_TF + l] = tf if fast else L[O_TF + l]
        L[O_CODE + l] = code if fast else L[O_CODE + l]
        any_event = any_event | (fast & (code != float(TIMEOUT)))
    return any_event


@njit(**_JIT)
def _worker_ts(
    w,
    n_workers,
    nl,
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    hcar,
    lcar,
    nsteps,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
):
    """:func:`_worker` with error-controlled Tsit5 steps: trajectories idx[w],
    idx[w + n_workers], ..., ``LANES`` at a time, each lane at its own time and step."""
    n = idx.shape[0]
    n_mine = (n - w + n_workers - 1) // n_workers
    nl = min(nl, n_mine)
    dt = fopt[F_DT]
    conv_tol = fopt[F_CONV_TOL]
    conv_tol_dp = fopt[F_CONV_TOL_PHI_DOT]
    fall = fopt[F_FALL_ANGLE]
    half_len = fopt[F_HALF_LENGTH]
    mu_b = fopt[F_MU_BOARD]
    mu_f = fopt[F_MU_FLOOR]
    big = fopt[F_DIVERGE]
    quant = fopt[F_QUANT]
    rtol = fopt[F_RTOL]
    atol = fopt[F_ATOL]
    hold_t = fopt[F_HOLD_TIME]
    cont = iopt[I_MODE] == MODE_CONTINUOUS
    check_floor = math.isfinite(half_len)
    sampled = iopt[I_MODE] == MODE_SAMPLED
    ev = (fall, check_floor, half_len, mu_b, mu_f, big)
    L = np.zeros(N_AROWS * LANES)
    J = np.full((N_JROWS_A, LANES), -1, dtype=np.int64)
    n_next = 0
    n_active = 0
    while True:
        # (re)fill free lanes; a trajectory that ends at its first point frees its lane
        # again at once
        if n_active < nl and n_next < n_mine:
            for l in range(nl):
                while J[J_TRAJ, l] < 0 and n_next < n_mine:
                    i = idx[w + n_next * n_workers]
                    n_next += 1
                    _load_lane(L, J, l, i, X, P, K, bias, scale, U, step, inside, t_enter, dt, iopt)
                    L[O_HP + l] = hcar[i]
                    L[O_LEP + l] = lcar[i]
                    L[O_NACC + l] = nsteps[i, 0]
                    L[O_NREJ + l] = nsteps[i, 1]
                    if _at_grid(
                        L,
                        J,
                        l,
                        False,
                        X,
                        U,
                        step,
                        inside,
                        t_enter,
                        hcar,
                        lcar,
                        nsteps,
                        fopt,
                        iopt,
                        outcome,
                        t_event,
                        F_out,
                        rec,
                        ubuf,
                    ):
                        n_active += 1
        if n_active == 0:
            break
        _ts_prepare(L, nl)
        _ts_stage2(L, nl, quant, cont)
        _ts_stage3(L, nl, quant, cont)
        _ts_stage4(L, nl, quant, cont)
        _ts_stage5(L, nl, quant, cont)
        _ts_stage6(L, nl, quant, cont)
        _ts_stage7(
            L,
            nl,
            quant,
            cont,
            rtol,
            atol,
            conv_tol,
            conv_tol_dp,
            fall,
            check_floor,
            half_len,
            mu_b,
            mu_f,
            big,
        )
        _ts_factor(L, nl)
        _ts_commit(L, nl, hold_t, cont)
        for l in range(nl):
            if J[J_TRAJ, l] >= 0 and L[O_SPECIAL + l] != 0.0:
                if not _ts_after_step(
                    L,
                    J,
                    l,
                    X,
                    U,
                    step,
                    inside,
                    t_enter,
                    hcar,
                    lcar,
                    nsteps,
                    fopt,
                    iopt,
                    outcome,
                    t_event,
                    F_out,
                    rec,
                    ubuf,
                ):
                    n_active -= 1
        if sampled and _ts_samples(L, J, nl, quant, fopt, iopt, ev):
            for l in range(nl):
                code = int(L[O_CODE + l])
                if L[O_FASTB + l] != 0.0 and code != TIMEOUT:
                    # an outcome at the sample, under the new voltage: the trajectory
                    # ends there, at the grid point
                    J[J_STEP, l] = round(L[O_T + l] / dt)
                    _ts_stop(
                        L,
                        J,
                        l,
                        code,
                        L[O_T + l],
                        X,
                        U,
                        step,
                        inside,
                        t_enter,
                        hcar,
                        lcar,
                        nsteps,
                        outcome,
                        t_event,
                        F_out,
                        rec,
                        fopt,
                        iopt,
                    )
                    n_active -= 1


@njit(parallel=True, **_JIT)
def run_workers_ts(
    n_workers,
    nl,
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    hcar,
    lcar,
    nsteps,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
):
    """The parallel part of :func:`run_ts`: one :func:`_worker_ts` per thread."""
    for w in prange(n_workers):
        _worker_ts(
            w,
            n_workers,
            nl,
            idx,
            X,
            P,
            K,
            bias,
            scale,
            U,
            step,
            inside,
            t_enter,
            hcar,
            lcar,
            nsteps,
            fopt,
            iopt,
            outcome,
            t_event,
            F_out,
            rec,
            ubuf,
        )


@njit(**_JIT)
def run_serial_ts(
    nl,
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    hcar,
    lcar,
    nsteps,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
):
    """:func:`run_ts` on the calling thread."""
    _worker_ts(
        0,
        1,
        nl,
        idx,
        X,
        P,
        K,
        bias,
        scale,
        U,
        step,
        inside,
        t_enter,
        hcar,
        lcar,
        nsteps,
        fopt,
        iopt,
        outcome,
        t_event,
        F_out,
        rec,
        ubuf,
    )


def run_ts(
    idx,
    X,
    P,
    K,
    bias,
    scale,
    U,
    step,
    inside,
    t_enter,
    hcar,
    lcar,
    nsteps,
    fopt,
    iopt,
    outcome,
    t_event,
    F_out,
    rec,
    ubuf,
    work=None,
):
    """:func:`run` with error-controlled Tsit5 steps (tolerances ``fopt[F_RTOL]``,
    ``fopt[F_ATOL]``).

    The extra carried arrays are per trajectory: ``hcar`` the next step's proposal (0:
    choose the first step), ``lcar`` the log of the last accepted step's scaled error,
    ``nsteps`` (N, 2) accepted and rejected steps.  ``step`` holds the grid index
    (multiples of ``fopt[F_DT]``) where a trajectory paused; control samples, pauses
    and the end are grid points every step lands on, records are interpolated at grid
    points, and outcomes, the entry into the convergence ball and convergence are
    located inside the step by bisection on Tsit5's interpolant, to ``rtol`` of the step.
    """
    n = idx.shape[0]
    a = (X, P, K, bias, scale, U, step, inside, t_enter, hcar, lcar, nsteps, fopt, iopt)
    if n < SERIAL_BELOW or (work is not None and work < SERIAL_WORK):
        run_serial_ts(LANES, idx, *a, outcome, t_event, F_out, rec, ubuf)
        return
    n_workers = min(numba.get_num_threads(), n)
    run_workers_ts(n_workers, LANES, idx, *a, outcome, t_event, F_out, rec, ubuf)
